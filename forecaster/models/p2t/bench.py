"""`forecaster bench --p2t`: planner timings on CPU (synthetic inputs, no data needed).

Soft value iteration (40 steps, 25 x 25 grid) for 256 agents x 20 goals, plus visitation
frequencies and one roll-out per goal; medians over repeats, in milliseconds.
"""

from __future__ import annotations

import statistics
import time

import torch

from forecaster.models.p2t.grid import GridSpec
from forecaster.models.p2t.mdp import VI_STEPS, rollout, soft_value_iteration, visitation_frequencies


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def run_p2t_bench(repeats: int = 5, agents: int = 256, goals: int = 20, threads: int = 1) -> dict:
    grid = GridSpec()
    g = torch.Generator().manual_seed(0)
    b = agents * goals
    reward = -0.1 - 3.0 * torch.rand((agents, grid.size, grid.size), generator=g)
    rewards = reward.repeat_interleave(goals, 0)
    goal = torch.randint(0, grid.cells, (b,), generator=g)
    start = torch.full((b,), grid.centre_index, dtype=torch.long)
    soft_value_iteration(rewards[:8], goal[:8])  # warm-up
    policy = soft_value_iteration(rewards, goal)
    return {
        "p2t_value_iteration_ms": _median_ms(lambda: soft_value_iteration(rewards, goal), repeats),
        "p2t_visitation_ms": _median_ms(lambda: visitation_frequencies(policy, start), repeats),
        "p2t_rollout_ms": _median_ms(lambda: rollout(policy, start, 1, VI_STEPS, g), repeats),
        "agents": agents, "goals": goals, "grid": grid.size, "vi_steps": VI_STEPS, "torch_threads": threads,
        "repeats": repeats, "device": "cpu",
    }
