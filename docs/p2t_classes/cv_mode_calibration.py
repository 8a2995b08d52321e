"""A calibrated probability for p2t's CV mode, tried in session 7 and not adopted (MODEL_CARD.md): on
validation only, how often the constant-velocity mode is the closest (minADE) of the K = 20 modes, for
still (< 0.3 m/s) and moving agents, beside how often the likeliest generator mode is and the
probability k-means gave that mode. Sets: TrajNet val and the validation videos' non-pedestrians.
The pooled rates (0.54 still, 0.16 moving) were the probabilities tried.

    python docs/p2t_classes/cv_mode_calibration.py      # one JSON line per set and speed band, then the pooled rates
"""

from __future__ import annotations

import json

import numpy as np

from forecaster.data import load_split
from forecaster.evaluate import predict_samples
from forecaster.models.baselines import fit_velocity
from forecaster.models.p2t.class_data import class_samples, class_videos
from forecaster.models.p2t.forecaster import is_still
from forecaster.registry import load_forecaster


def main() -> None:
    sets = {"trajnet_val": load_split("val"), "val_videos_nonped": class_samples(class_videos("val"), stride=4)}
    fc = load_forecaster("p2t", k=20, seed=0, still_jitter=0)  # the CV mode sits in the least likely slot
    pooled: dict[str, list[int]] = {"still": [0, 0], "moving": [0, 0]}
    for name, s in sets.items():
        traj, prob = predict_samples(fc, s)
        err = np.linalg.norm(traj * s.meters_per_pixel[:, None, None, None] - s.future_m[:, None], axis=-1)
        best, cv, top = err.mean(-1).argmin(1), prob.argmin(1), prob.argmax(1)
        still = is_still(fit_velocity(s.history_m, 4))
        for band, m in (("still", still), ("moving", ~still)):
            pooled[band][0] += int((best[m] == cv[m]).sum())
            pooled[band][1] += int(m.sum())
            print(json.dumps({"set": name, "band": band, "windows": int(m.sum()),
                              "cv_mode_closest": round(float((best[m] == cv[m]).mean()), 3),
                              "likeliest_mode_closest": round(float((best[m] == top[m]).mean()), 3),
                              "likeliest_mode_probability": round(float(prob[m].max(1).mean()), 3)}), flush=True)
    print(json.dumps({"pooled_cv_mode_closest": {b: round(c / max(n, 1), 3) for b, (c, n) in pooled.items()},
                      "windows": {b: n for b, (_, n) in pooled.items()}}))


if __name__ == "__main__":
    main()
