"""Built-in forecasters; importing this package registers them by name."""

from forecaster.api import register
from forecaster.models.baselines import ConstantVelocity, ConstantVelocityNoise, Oracle, Static


@register("p2t", "seed paper: goal heatmap + max-ent IRL reward + grid plans + attention-GRU generator, k-means to K")
def p2t(k: int = 20, seed: int = 0, **kwargs):
    """Lazy factory of :class:`forecaster.models.p2t.forecaster.P2TForecaster` (torch is imported on use)."""
    from forecaster.models.p2t.forecaster import P2TForecaster

    return P2TForecaster(k=k, seed=seed, **kwargs)


@register("p2t-fast", "p2t with 50 roll-outs from 10 goals per agent (about 4x faster, for closed loop)")
def p2t_fast(k: int = 20, seed: int = 0, **kwargs):
    from forecaster.models.p2t.forecaster import P2TForecaster

    f = P2TForecaster(k=k, seed=seed, **{"rollouts": max(50, k), "goals": 10, **kwargs})
    f.name = "p2t-fast"
    return f


__all__ = ["ConstantVelocity", "ConstantVelocityNoise", "Oracle", "Static", "p2t", "p2t_fast"]
