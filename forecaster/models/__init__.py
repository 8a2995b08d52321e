"""Built-in forecasters (registered by import path in forecaster/registry.py)."""

from forecaster.models.baselines import ConstantVelocity, ConstantVelocityNoise, Oracle, Static


def make_p2t(k: int = 20, seed: int = 0, **kwargs):
    """Lazy factory of :class:`forecaster.models.p2t.forecaster.P2TForecaster` (torch is imported on use)."""
    from forecaster.models.p2t.forecaster import P2TForecaster

    return P2TForecaster(k=k, seed=seed, **kwargs)


def make_p2t_fast(k: int = 20, seed: int = 0, **kwargs):
    from forecaster.models.p2t.forecaster import P2TForecaster

    f = P2TForecaster(k=k, seed=seed, **{"rollouts": max(50, k), "goals": 10, **kwargs})
    f.name = "p2t-fast"
    return f


__all__ = ["ConstantVelocity", "ConstantVelocityNoise", "Oracle", "Static", "make_p2t", "make_p2t_fast"]
