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
