"""Validation figures of the CV mode that `forecaster ablate` does not print (MODEL_CARD.md, "The
constant-velocity mode"): minFDE in metres and per-step miss rates at 0.5 / 1 m, for p2t with and
without the CV mode and cv-noise, on TrajNet val, the train videos' non-pedestrians (stride 20; the
default generator never saw one) and gates_8's non-pedestrians (stride 4).

    python docs/p2t_classes/cv_mode_val.py      # one JSON line per set and forecaster
"""

from __future__ import annotations

import json

import numpy as np

from forecaster.data import load_split
from forecaster.evaluate import predict_samples
from forecaster.models.p2t.class_data import class_samples, class_videos
from forecaster.registry import load_forecaster


def score(traj_px: np.ndarray, s) -> dict:
    """minFDE (m) and the share of (window, step) pairs with no mode within 1 m / 0.5 m of the truth."""
    err = np.linalg.norm(traj_px * s.meters_per_pixel[:, None, None, None] - s.future_m[:, None], axis=-1)
    step_min = err.min(1)
    return {"minFDE_m": float(err[:, :, -1].min(1).mean()), "miss1m_step": float((step_min > 1.0).mean()),
            "miss05m_step": float((step_min > 0.5).mean())}


def main() -> None:
    sets = {"trajnet_val": load_split("val"),
            "train_videos_nonped": class_samples(class_videos("train"), stride=20),
            "val_videos_nonped": class_samples(class_videos("val"), stride=4)}
    for name, s in sets.items():
        for label, fc in (("cv-noise", load_forecaster("cv-noise", k=20, seed=0)),
                          ("p2t", load_forecaster("p2t", k=20, seed=0)),
                          ("p2t-no-cv", load_forecaster("p2t-no-cv", k=20, seed=0))):
            traj, _ = predict_samples(fc, s)
            print(json.dumps({"set": name, "windows": len(s), "model": label, **score(traj, s)}), flush=True)


if __name__ == "__main__":
    main()
