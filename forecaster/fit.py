"""Fit the baselines' free parameters on the validation split (never on test)."""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

from forecaster.data.trajnet import VAL_VIDEOS, load_split
from forecaster.evaluate import evaluate
from forecaster.models.baselines import CV_NOISE_PARAMS, ConstantVelocity, ConstantVelocityNoise, CVNoiseParams

HEADING_GRID = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4)
SPEED_GRID = (0.1, 0.2, 0.3, 0.4, 0.5)
VELOCITY_GRID = (0.0, 0.05, 0.1, 0.2)
FIT_STEPS_GRID = (2, 3, 4, 6, 8)


def fit_cv_noise(data: str | Path | None = None, k: int = 20, seed: int = 0, out: Path = CV_NOISE_PARAMS) -> dict:
    """Grid search on ``val``: first the CV fit window (K=1 minADE), then the noise (minADE + minFDE, px)."""
    t0 = time.perf_counter()
    val = load_split("val", data)
    ade_by_steps = {s: evaluate(ConstantVelocity(s), val, data)[0].min_ade_px for s in FIT_STEPS_GRID}
    fit_steps = min(ade_by_steps, key=ade_by_steps.get)
    best = None
    for h, s, v in itertools.product(HEADING_GRID, SPEED_GRID, VELOCITY_GRID):
        params = CVNoiseParams(h, s, v, fit_steps)
        r = evaluate(ConstantVelocityNoise(k, seed, params), val, data)[0]
        score = r.min_ade_px + r.min_fde_px
        if best is None or score < best[0]:
            best = (score, params, r)
    _, params, r = best
    record = {
        "params": params.as_dict(),
        "selected_on": {"split": "val", "videos": list(VAL_VIDEOS), "samples": r.samples, "k": k, "seed": seed,
                        "objective": "minADE_px + minFDE_px"},
        "val": {"min_ade_px": r.min_ade_px, "min_fde_px": r.min_fde_px, "cv_min_ade_px_by_fit_steps": ade_by_steps},
        "grid": {"heading_std_rad": HEADING_GRID, "speed_log_std": SPEED_GRID, "velocity_std_mps": VELOCITY_GRID,
                 "fit_steps": FIT_STEPS_GRID},
        "wall_s": time.perf_counter() - t0,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    return record
