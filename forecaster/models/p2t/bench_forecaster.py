"""``p2t`` forecaster timings on CPU: test-split throughput (samples/s, K=20) and the latency of one
``predict`` call for 20 agents (p50/p95), as a dict for ``forecaster bench``.

The latency is measured for the current (fast) path and, in the same run and interleaved call by
call, for the frozen pre-issue-15 path (:mod:`forecaster.models.p2t.legacy`): the ratio is what
holds on a noisy, shared machine. ``bench_p2t(full=True)`` evaluates the whole test split; the
default times an evenly spaced subset and extrapolates the full-split wall time from it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch


def bench_p2t(data: str | Path | None = None, samples: int = 256, latency_calls: int = 20, agents: int = 20,
              rollouts: int = 200, goals: int = 20, k: int = 20, full: bool = False, threads: int = 1,
              legacy: bool = True) -> dict:
    from forecaster.data import load_scene_assets, load_split
    from forecaster.data.root import resolve_data_root
    from forecaster.evaluate import predict_samples
    from forecaster.models.p2t.forecaster import P2TForecaster
    from forecaster.models.p2t.legacy import legacy_predict

    torch.set_num_threads(threads)
    root = resolve_data_root(data)
    test = load_split("test", root)
    f = P2TForecaster(k=k, rollouts=rollouts, goals=goals, num_threads=threads)
    sub = test if full else test.select(np.linspace(0, len(test) - 1, min(samples, len(test))).astype(int))
    t0 = time.perf_counter()
    predict_samples(f, sub, root)
    wall = time.perf_counter() - t0
    # latency: one predict call for `agents` agents of one scene (scene context prepared once, as in closed loop)
    scene = test.scenes[0]
    idx = np.nonzero(test.scene_id == scene)[0][:agents]
    ctx = load_scene_assets(scene, root).context()
    hist = test.history_m[idx]
    f.predict(hist, ctx)  # warm-up
    lat, old = [], []
    for _ in range(latency_calls):
        t = time.perf_counter()
        f.predict(hist, ctx)
        lat.append(time.perf_counter() - t)
        if legacy:
            t = time.perf_counter()
            legacy_predict(f, hist, ctx)
            old.append(time.perf_counter() - t)
    sps = len(sub) / wall
    out = {
        "p2t_samples_per_s": sps, "p2t_timed_samples": len(sub), "p2t_timed_wall_s": wall,
        "p2t_test_wall_s" if full else "p2t_test_wall_s_projected": len(test) / sps,
        "p2t_predict_ms_p50": 1000 * float(np.percentile(lat, 50)), "p2t_predict_ms_p95": 1000 * float(np.percentile(lat, 95)),
        "p2t_predict_agents": len(idx), "p2t_latency_scene": scene, "rollouts": rollouts, "goals": goals, "k": k, "torch_threads": threads,
        "device": "cpu",
    }
    if legacy:
        out.update({"p2t_legacy_predict_ms_p50": 1000 * float(np.percentile(old, 50)),
                    "p2t_legacy_predict_ms_p95": 1000 * float(np.percentile(old, 95)),
                    "p2t_speedup_p50": float(np.percentile(old, 50) / np.percentile(lat, 50)),
                    "p2t_speedup_p95": float(np.percentile(old, 95) / np.percentile(lat, 95))})
    return out


def profile_table(data: str | Path | None = None, agents: int = 20, calls: int = 10) -> str:
    """Markdown table: cumulative ms per ``predict`` by stage (cProfile), legacy vs fast, one process,
    ``agents`` agents of the first test scene; plus the unprofiled interleaved p50s and their ratio.
    Long because it times each stage of ``predict`` in sequence and formats them in one table; splitting it would scatter one measurement."""
    import cProfile
    import pstats

    from forecaster.data import load_scene_assets, load_split
    from forecaster.data.root import resolve_data_root
    from forecaster.models.p2t.forecaster import P2TForecaster
    from forecaster.models.p2t.legacy import legacy_predict

    root = resolve_data_root(data)
    test = load_split("test", root)
    scene = test.scenes[0]
    idx = np.nonzero(test.scene_id == scene)[0][:agents]
    ctx = load_scene_assets(scene, root).context()
    hist = test.history_m[idx]
    f = P2TForecaster()
    f.predict(hist, ctx)
    legacy_predict(f, hist, ctx)

    def prof(fn) -> dict:
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(calls):
            fn()
        pr.disable()
        out: dict = {}
        for (file, _, name), (_, _, _, ct, _) in pstats.Stats(pr).stats.items():
            key = (Path(file).name, name)
            out[key] = out.get(key, 0.0) + 1000 * ct / calls
        return out

    old = prof(lambda: legacy_predict(f, hist, ctx))
    new = prof(lambda: f.predict(hist, ctx))

    def g(d, *keys):
        return sum(d.get(k, 0.0) for k in keys)

    rows = [
        ("whole predict", g(old, ("legacy.py", "legacy_predict")), g(new, ("forecaster.py", "predict"))),
        ("grid data (crops)", g(old, ("legacy.py", "legacy_grid_data")), g(new, ("forecaster.py", "grid_data"))),
        ("goal + reward models, cell features", g(old, ("legacy.py", "planner_features")), g(new, ("fast.py", "features"))),
        ("of which scene FCN convolutions + pools", g(old, ("conv.py", "forward"), ("pooling.py", "forward")),
         g(new, ("conv.py", "forward"), ("pooling.py", "forward"))),
        ("soft value iteration", g(old, ("legacy.py", "soft_value_iteration")), g(new, ("mdp.py", "soft_value_iteration"))),
        ("roll-outs (24 steps)", g(old, ("legacy.py", "rollout")), g(new, ("fast.py", "rollout_table"))),
        ("way-points + generator", g(old, ("generator.py", "waypoints_from_paths"), ("generator.py", "forward")),
         g(new, ("fast.py", "decode_plans"))),
        ("k-means", g(old, ("legacy.py", "kmeans")), g(new, ("kmeans.py", "kmeans"))),
    ]
    ta, tb = [], []
    for _ in range(calls):
        t = time.perf_counter()
        f.predict(hist, ctx)
        ta.append(time.perf_counter() - t)
        t = time.perf_counter()
        legacy_predict(f, hist, ctx)
        tb.append(time.perf_counter() - t)
    lines = [f"| stage (ms per predict, {len(idx)} agents of {scene}, cProfile, {calls} calls) | before | after |", "|---|---|---|"]
    lines += [f"| {n} | {a:.1f} | {b:.1f} |" for n, a, b in rows]
    lines.append(f"\nunprofiled, interleaved: before p50 {1000 * np.median(tb):.1f} ms, after p50 {1000 * np.median(ta):.1f} ms, "
                 f"ratio {np.median(tb) / np.median(ta):.2f}")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m forecaster.models.p2t.bench_forecaster: the MODEL_CARD profile table
    torch.set_num_threads(1)
    print(profile_table())
