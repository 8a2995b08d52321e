"""Built-in forecasters; importing this package registers them by name."""

from forecaster.models.baselines import ConstantVelocity, ConstantVelocityNoise, Oracle, Static

__all__ = ["ConstantVelocity", "ConstantVelocityNoise", "Oracle", "Static"]
