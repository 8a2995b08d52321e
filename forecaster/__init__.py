"""loopcast forecasting library: API types, SDD data, metrics, models, eval CLI."""

__version__ = "0.1.0"
