"""The validation sweep behind ``STILL_JITTER_MODES`` (MODEL_CARD.md, "Session 7"): for still agents
(< 0.3 m/s), the 2nd to (n+1)-th least likely p2t modes replaced by cv-noise's first n samples,
n = 0 / 3 / 6 / 10, on TrajNet val and per class on the validation videos' non-pedestrians;
minADE / minFDE px, cv-noise beside.

    python docs/p2t_classes/still_jitter_val.py      # one JSON line per set
"""

from __future__ import annotations

import json

import numpy as np

from forecaster.data import load_split
from forecaster.evaluate import predict_samples
from forecaster.models.baselines import fit_velocity
from forecaster.models.p2t.class_data import class_samples, class_videos
from forecaster.models.p2t.forecaster import P2TForecaster, is_still
from forecaster.registry import load_forecaster


def ade_fde_px(traj_px: np.ndarray, future_px: np.ndarray) -> list[float]:
    err = np.linalg.norm(traj_px - future_px[:, None], axis=-1)
    return [round(float(err.mean(-1).min(1).mean()), 2), round(float(err[:, :, -1].min(1).mean()), 2)]


def main() -> None:
    p2t = load_forecaster("p2t", k=20, seed=0, still_jitter=0)
    cvn = load_forecaster("cv-noise", k=20, seed=0)
    sets = {"trajnet_val": load_split("val")}
    nonped = class_samples(class_videos("val"), stride=4)
    for c in np.unique(nonped.agent_class):
        sets[f"val_videos_{c}"] = nonped.select(np.nonzero(nonped.agent_class == c)[0])
    for name, s in sets.items():
        tp, pp = predict_samples(p2t, s)
        tc, _ = predict_samples(cvn, s)
        fut = s.future_m / s.meters_per_pixel[:, None, None]
        still = is_still(fit_velocity(s.history_m, 4))
        row = {"set": name, "windows": len(s), "still": int(still.sum())}
        for n in (0, 3, 6, 10):  # the forecaster's own replacement, on its no-jitter output
            row[f"n={n}"] = ade_fde_px(P2TForecaster.with_still_jitter(tp, pp, still, tc[still], n), fut)
        row["cv-noise"] = ade_fde_px(tc, fut)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
