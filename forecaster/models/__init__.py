"""Built-in forecasters (registered by import path in forecaster/registry.py)."""

from forecaster.models.baselines import ConstantVelocity, ConstantVelocityNoise, Oracle, Static


def make_p2t(k: int = 20, seed: int = 0, **kwargs):
    """Lazy factory of :class:`forecaster.models.p2t.forecaster.P2TForecaster` (torch is imported on use).
    200 roll-outs from 20 goals, k-means'd to K; fewer (``rollouts=50, goals=10``) trade accuracy for speed
    (val 7.16 / 11.97 px against 6.89 / 11.36)."""
    from forecaster.models.p2t.forecaster import P2TForecaster

    return P2TForecaster(k=k, seed=seed, **kwargs)


def make_p2t_pedestrian(k: int = 20, seed: int = 0, **kwargs):
    """``p2t`` with its class input held at Pedestrian for every agent: the class input's ablation."""
    f = make_p2t(k=k, seed=seed, use_classes=False, **kwargs)
    f.name = "p2t-pedestrian"
    return f


def make_p2t_no_cv(k: int = 20, seed: int = 0, **kwargs):
    """``p2t`` without the constant-velocity mode (all K modes from the generator): that mode's ablation."""
    f = make_p2t(k=k, seed=seed, cv_mode=False, **kwargs)
    f.name = "p2t-no-cv"
    return f


__all__ = ["ConstantVelocity", "ConstantVelocityNoise", "Oracle", "Static", "make_p2t", "make_p2t_no_cv",
           "make_p2t_pedestrian"]
