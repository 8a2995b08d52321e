"""`testbed bench`: every closed-loop performance figure in one JSON document (medians, same-process baselines).

Parts: ``sim_only`` (the world alone), ``mpc`` (solve times, testbed.bench.mpc, and ``mpc_jit``: the compiled
solver against the uncompiled one on the same NLPs; ``mpc_budget``: the real-time iteration budget against solving
to convergence), ``episodes`` (real-time
factor per forecaster through the episode core) and ``sweep`` (1 vs 2 workers, local and Ray)."""

from __future__ import annotations

import math
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from forecaster.data.root import DataRootError, resolve_data_root

SIM_SCENE = "little_0"          # 51 s recording; the 60 s figure is scaled from its per-step rate


def simulate_only(scene_id: str, start_s: float = 0.0, duration_s: float | None = None, data: str | Path | None = None,
                  crowd_mode: str = "replay", dt_s: float = 0.1) -> dict:
    """Simulation speed with every logged agent and no controller (robot standing still on walkable ground).

    ``start_s`` before the first annotated frame starts there instead; ``duration_s`` None runs
    to the end of the annotations. Returns steps, wall time (loading excluded), steps/s, the
    real-time factor and the wall time a 60 s episode would take.
    """
    from forecaster.constants import RAW_FPS
    from forecaster.data.root import resolve_data_root
    from testbed.placement import standing_point
    from testbed.scenario.spec import Scenario
    from testbed.world.crowd import CrowdParams, tracks_from_annotations
    from testbed.world.scene import SYNTHETIC_SCENE_ID, load_scene
    from testbed.world.sources import cached_annotations, make_world

    root = resolve_data_root(data)
    t_load = time.perf_counter()
    ann = cached_annotations(scene_id, root) if scene_id != SYNTHETIC_SCENE_ID else None
    if ann is None:
        raise ValueError(f"simulate_only needs an SDD scene with annotations, got {scene_id!r}")
    start_s = max(float(start_s), float(ann.frame.min()) / RAW_FPS)
    last_s = float(ann.frame.max()) / RAW_FPS
    duration = (last_s - start_s) if duration_s is None else duration_s
    scene = load_scene(scene_id, root)
    params = CrowdParams()
    tracks = tracks_from_annotations(ann, scene.meters_per_pixel, start_s, duration, dt_s, params)
    xy = standing_point(scene, tracks)
    sc = Scenario(name=f"sim_only_{scene_id}", scene_id=scene_id, start_s=start_s, duration_s=duration,
                  robot_start=(xy[0], xy[1], 0.0), goal=xy, crowd_mode=crowd_mode, dt_s=dt_s)
    world = make_world(sc, root, params)
    setup_s = time.perf_counter() - t_load
    counts = []
    t0 = time.perf_counter()
    while not world.done:
        world.step(0.0, 0.0)
        counts.append(int(world.crowd.present.sum()))
    wall = time.perf_counter() - t0
    steps = world.step_index
    return {"scene_id": scene_id, "start_s": start_s, "duration_s": round(duration, 3), "dt_s": dt_s, "crowd_mode": crowd_mode,
            "steps": steps, "wall_s": wall, "setup_s": setup_s, "steps_per_s": steps / wall if wall > 0 else math.inf,
            "realtime_factor": steps * dt_s / wall if wall > 0 else math.inf,
            "wall_s_per_60s_episode": wall / max(steps, 1) * (60.0 / dt_s),
            "agents_mean": float(np.mean(counts)) if counts else 0.0, "agents_max": max(counts, default=0),
            "contacts": len(world.recorder.contacts)}


def bench_sim(data, quick: bool) -> dict:
    runs = [simulate_only(SIM_SCENE, 0.0, None, data) for _ in range(1 if quick else 3)]
    best = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
    return best


def bench_episodes(data, quick: bool) -> dict:
    """Real-time factor (simulated s per wall s) of one episode per forecaster, MPC controller."""
    from testbed import plugins
    from testbed.runs.episode import run_episode

    scenarios = _bench_scenarios(data, quick)
    ctrl = plugins.controller("mpc")
    out = {}
    for name in plugins.default_forecasters(scenarios):
        fc = plugins.forecaster(name)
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
    from testbed.scenario.loader import load_scenarios

    root = Path(__file__).resolve().parent.parent.parent / "scenarios"
    try:
        resolve_data_root(data)
        return load_scenarios(root / "sdd_crossings.py", data=data, scenes=["little_0"], episodes=2 if quick else 4)
    except DataRootError:
        return load_scenarios(root / "circle_crossing.py", episodes=2 if quick else 4)


def _sweep_wall_s(tasks, data, **kwargs) -> float:
    """Wall time of one sweep into a fresh folder (worker start-up included; for Ray, ray.init is not)."""
    from testbed.runs.sweep import run_sweep

    ray = None
    if kwargs.get("engine") == "ray":
        import ray

        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run_sweep(tasks, tmp, data=data, progress=False, **kwargs)
            return time.perf_counter() - t0
    finally:
        if ray is not None:
            ray.shutdown()


def bench_sweep(data, quick: bool, repeats: int = 3) -> dict:
    """Episodes/min of the same circle-crossing sweep on 1 and 2 local workers (and Ray with 2 when
    installed), for ``cv`` and for ``p2t``; the median of ``repeats`` runs of each (the spread of single
    runs on a shared machine is itself large), with every run's figure kept."""
    import importlib.util

    from testbed.runs.sweep import expand
    from testbed.scenario.loader import file_hash, load_scenarios

    path = Path(__file__).resolve().parent.parent.parent / "scenarios" / "circle_crossing.py"
    repeats = 1 if quick else repeats
    engines = [("local_1", {"workers": 1}), ("local_2", {"workers": 2})]
    if importlib.util.find_spec("ray") is not None:
        engines.append(("ray_2", {"workers": 2, "engine": "ray"}))
    out: dict = {"repeats": repeats, "scenario": "circle_crossing.py, mpc",
                 "note": "wall time includes starting the worker processes; for Ray, not ray.init (a running cluster)"}
    for fc, n in (("cv", 6 if quick else 32), ("p2t", 2 if quick else 8)):
        tasks = expand(str(path), file_hash(path), load_scenarios(path, episodes=n), [fc], "mpc")
        res: dict = {"episodes": len(tasks)}
        for label, kwargs in engines:
            walls = [_sweep_wall_s(tasks, data, **kwargs) for _ in range(repeats)]
            res[label] = {"wall_s_runs": walls, "wall_s_median": statistics.median(walls),
                          "episodes_per_min": len(tasks) / statistics.median(walls) * 60.0}
        base = res["local_1"]["episodes_per_min"]
        for label, _ in engines[1:]:
            res[label]["speedup_vs_1"] = res[label]["episodes_per_min"] / base
            res[label]["scaling_efficiency"] = res[label]["speedup_vs_1"] / 2
        out[fc] = res
    return out


def run_bench(parts: list[str], data=None, quick: bool = False) -> dict:
    out: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                             "load_avg_1m_at_start": os.getloadavg()[0]}}
    try:
        root = resolve_data_root(data)
    except DataRootError:
        root = None
    if "sim_only" in parts:
        out["sim_only"] = bench_sim(root, quick) if root else {"skipped": "needs SDD (LOOPCAST_SDD)"}
    if "mpc" in parts:
        from testbed.bench.mpc import bench_budget, bench_jit, bench_mpc

        out["mpc"] = bench_mpc(quick=quick)
        # the compiled solver on the default MPC's own NLPs (a one-off ~35 s compile per machine, then cached)
        out["mpc_jit"] = {"skipped": "--quick"} if quick else bench_jit()
        # the real-time MPC's iteration budget against solving to convergence (README "Solve times")
        out["mpc_budget"] = {"skipped": "--quick"} if quick else [bench_budget(n_modes=m) for m in (3, 5)]
    if "episodes" in parts:
        out["episodes"] = bench_episodes(root, quick)
    if "sweep" in parts:
        out["sweep"] = bench_sweep(root, quick)
    return out
