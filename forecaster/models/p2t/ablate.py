"""``forecaster ablate p2t``: which part of ``p2t`` carries its accuracy.

Every variant is the committed ``p2t`` with one piece swapped, run on the same seeded samples
with the same sampling seed (so the random draws line up as far as the variant allows):

* ``p2t``: as shipped.
* ``const-reward``: soft value iteration on a constant reward (CONSTANT_REWARD, the uniform reward
  fitted on val) instead of the learned one, also in the generator's reward feature.
* ``cv-goals``: goals sampled from the constant-velocity heatmap instead of the goal model.
* ``neutral-crop``: scene inputs replaced by the neutral crop (grey, all walkable, no labels).
* ``z=0``: the generator's noise switched off.
* ``no-plans``: every plan replaced by the start cell alone (the generator attends to nothing ahead).
* ``no-class``: every agent forecast as a pedestrian: no speed-normalised grid, no class embedding
  (the class input's ablation; the same as ``p2t`` on pedestrian-only sets such as TrajNet's).
* ``no-cv-mode``: no constant-velocity mode in place of the least likely one (all K modes decoded).
* ``no-still-jitter``: still agents keep their generator modes (no cv-noise samples in their place).
* ``cv-noise``: the baseline, for reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from forecaster.data.trajnet import TrajnetSamples
from forecaster.evaluate import EvalResult, evaluate

VARIANTS: dict[str, dict] = {
    "p2t": {},
    "const-reward": {"ablation": "constant_reward"},
    "cv-goals": {"ablation": "cv_goals"},
    "neutral-crop": {"neutral_scene": True},
    "z=0": {"noise_scale": 0.0},
    "no-plans": {"ablation": "no_plans"},
    "no-class": {"use_classes": False},
    "no-cv-mode": {"cv_mode": False},
    "no-still-jitter": {"still_jitter": 0},
}


def default_variants(samples: TrajnetSamples) -> tuple[str, ...]:
    """Every variant; ``no-class`` only where some window is not a pedestrian (elsewhere it is ``p2t``)."""
    classy = samples.agent_class is not None and bool((samples.classes != "Pedestrian").any())
    return tuple(v for v in VARIANTS if classy or v != "no-class")


def seeded_subset(samples: TrajnetSamples, n: int, seed: int = 0) -> TrajnetSamples:
    """``n`` windows drawn without replacement with ``seed`` (all of them if ``n`` is 0 or too large)."""
    if n <= 0 or n >= len(samples):
        return samples
    mask = np.zeros(len(samples), dtype=bool)
    mask[np.random.default_rng(seed).choice(len(samples), n, replace=False)] = True
    return samples.select(mask)


def unseen_scenes(samples: TrajnetSamples, data: str | Path | None = None) -> TrajnetSamples:
    """The windows whose scene (``little`` in ``little_3``) has no video in the training data
    (``train-full``, i.e. train + val): the held-out comparison that matters for new places."""
    from forecaster.data import load_split

    seen = {s.rsplit("_", 1)[0] for s in load_split("train-full", data).scenes}
    keep = np.array([s.rsplit("_", 1)[0] not in seen for s in samples.scene_id])
    if not keep.any():
        raise ValueError(f"{samples.source}: every scene also occurs in the training data ({sorted(seen)})")
    return samples.select(keep)


def run_ablation(samples: TrajnetSamples, data: str | Path | None = None, k: int = 20, seed: int = 0,
                 weights: str | Path | None = None, variants: tuple[str, ...] = tuple(VARIANTS),
                 with_cv_noise: bool = True) -> list[EvalResult]:
    """One :class:`EvalResult` per variant (``model`` = the variant's name), same samples and seed."""
    from forecaster.models.baselines import ConstantVelocityNoise
    from forecaster.models.p2t.forecaster import P2TForecaster

    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"forecaster ablate p2t: unknown variant(s) {unknown}; expected some of {list(VARIANTS)}")
    out = []
    for name in variants:
        f = P2TForecaster(k=k, seed=seed, weights=weights, **VARIANTS[name])
        f.name = name
        out.append(evaluate(f, samples, data)[0])
    if with_cv_noise:
        out.append(evaluate(ConstantVelocityNoise(k=k, seed=seed), samples, data)[0])
    return out
