"""`testbed bench`: every closed-loop performance figure in one JSON document (medians, same-process baselines)."""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from forecaster.data.root import DataRootError, resolve_data_root

SIM_SCENE = "little_0"          # 51 s recording; the 60 s figure is scaled from its per-step rate


def bench_sim(data, quick: bool) -> dict:
    from testbed.crowd import simulate_only

    runs = [simulate_only(SIM_SCENE, 0.0, None, data) for _ in range(1 if quick else 3)]
    best = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
    return best


def bench_episodes(data, quick: bool) -> dict:
    """Real-time factor (simulated s per wall s) of one episode per forecaster, MPC controller."""
    from testbed.control import load_controller
    from testbed.episode import run_episode
    from testbed.sweep import cached_forecaster

    from testbed.cli import default_forecasters

    scenarios = _bench_scenarios(data, quick)
    ctrl = load_controller("mpc")
    out = {}
    for name in default_forecasters(scenarios):
        fc = cached_forecaster(name)
        rtf, ms = [], []
        for s in scenarios:
            t0 = time.perf_counter()
            rec = run_episode(s, fc, ctrl, data=data)
            wall = time.perf_counter() - t0
            if rec.ok:
                rtf.append((rec.times_s[-1] - rec.times_s[0]) / wall)
                ms.extend(rec.forecaster_ms)
        out[name] = {"realtime_factor_median": statistics.median(rtf) if rtf else None, "episodes": len(rtf),
                     "forecaster_ms_median": statistics.median(ms) if ms else None,
                     "scenes": sorted({s.scene_id for s in scenarios})}
    return out


def _bench_scenarios(data, quick: bool):
    from testbed.scenario_file import load_scenarios

    root = Path(__file__).resolve().parent.parent / "scenarios"
    try:
        resolve_data_root(data)
        return load_scenarios(root / "sdd_crossings.py", data=data, scenes=["little_0"], episodes=2 if quick else 4)
    except DataRootError:
        return load_scenarios(root / "circle_crossing.py", episodes=2 if quick else 4)


def bench_sweep(data, quick: bool) -> dict:
    """Episodes/min of the same sweep on 1 and 2 local workers (and Ray with 2 when installed)."""
    from testbed.scenario_file import file_hash, load_scenarios
    from testbed.sweep import expand, run_sweep

    path = Path(__file__).resolve().parent.parent / "scenarios" / "circle_crossing.py"

    scen = load_scenarios(path, episodes=6 if quick else 32)
    tasks = expand(str(path), file_hash(path), scen, ["cv"], "mpc")
    out = {"episodes": len(tasks), "scenario": "circle_crossing.py, cv, mpc",
           "note": "wall time includes starting the worker processes; for Ray, not ray.init (a running cluster)"}
    for label, kwargs in (("local_1", {"workers": 1}), ("local_2", {"workers": 2}), ("ray_2", {"workers": 2, "engine": "ray"})):
        ray = None
        if kwargs.get("engine") == "ray":
            try:
                import ray
            except ImportError:
                out[label] = {"skipped": "ray not installed (pip install 'loopcast[ray]')"}
                continue
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                run_sweep(tasks, tmp, data=data, progress=False, **kwargs)
                wall = time.perf_counter() - t0
        finally:
            if ray is not None:
                ray.shutdown()
        out[label] = {"wall_s": wall, "episodes_per_min": len(tasks) / wall * 60.0}
    base = out["local_1"]["episodes_per_min"]
    for label in ("local_2", "ray_2"):
        if "episodes_per_min" in out.get(label, {}):
            out[label]["speedup_vs_1"] = out[label]["episodes_per_min"] / base
            out[label]["scaling_efficiency"] = out[label]["speedup_vs_1"] / 2
    return out


def run_bench(parts: list[str], data=None, quick: bool = False) -> dict:
    out: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()}}
    try:
        root = resolve_data_root(data)
    except DataRootError:
        root = None
    if "sim_only" in parts:
        out["sim_only"] = bench_sim(root, quick) if root else {"skipped": "needs SDD (LOOPCAST_SDD)"}
    if "mpc" in parts:
        from testbed.control.bench import bench_mpc

        out["mpc"] = bench_mpc(quick=quick)
    if "episodes" in parts:
        out["episodes"] = bench_episodes(root, quick)
    if "sweep" in parts:
        out["sweep"] = bench_sweep(root, quick)
    return out
