"""Runs: the one episode core (loop, forecast schedule, record), metrics, sweeps and reports."""
