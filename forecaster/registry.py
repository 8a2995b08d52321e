"""The one way to get a forecaster: a registered name or ``package.module:ClassName``.

Built-in models are listed here by import path, so this module imports no model (and no
model imports it: no import circle). Third-party code may add names with ``register``.
``import_object`` is the ``package.module:Class`` resolution that the testbed's controller
loader uses too.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from typing import Any, Callable

from forecaster.api import Forecaster, HasCheckpointId
from forecaster.digest import source_digest


@dataclass(frozen=True)
class RegistryEntry:
    """Attributes: target ('module:attr' of a class or factory, or the object itself), description,
    evaluation_only (needs the logged future: an oracle)."""

    target: str | Callable[..., Forecaster]
    description: str
    evaluation_only: bool = False


_REGISTRY: dict[str, RegistryEntry] = {
    "static": RegistryEntry("forecaster.models.baselines:Static", "no motion: every agent stays where it was last seen (K=1)"),
    "cv": RegistryEntry("forecaster.models.baselines:ConstantVelocity",
                        "constant velocity fitted over the history (K=1), robust to NaN-padded histories"),
    "cv-noise": RegistryEntry("forecaster.models.baselines:ConstantVelocityNoise",
                              "K samples of CV with heading/speed/velocity noise fitted on the validation split"),
    "oracle": RegistryEntry("forecaster.models.baselines:Oracle",
                            "the logged future (evaluation/closed-loop upper bracket; a LoggedFutureForecaster)", True),
    "oracle-dense": RegistryEntry("forecaster.models.baselines:DenseOracle",
                                  "the logged future at 0.1 s, between the 0.4 s samples too (closed loop only)", True),
    "p2t": RegistryEntry("forecaster.models:make_p2t",
                         "seed paper: goal heatmap + max-ent IRL reward + grid plans + attention-GRU generator, 200 roll-outs k-means'd to K"),
    "p2t-pedestrian": RegistryEntry("forecaster.models:make_p2t_pedestrian",
                                    "p2t with every agent forecast as a pedestrian (the ablation of its class input)"),
    "p2t-no-cv": RegistryEntry("forecaster.models:make_p2t_no_cv",
                               "p2t without its constant-velocity mode (the ablation of that mode)"),
}


def register(name: str, description: str, evaluation_only: bool = False):
    """Class decorator adding a forecaster to the name registry (for third-party packages)."""

    def wrap(cls):
        _REGISTRY[name] = RegistryEntry(cls, description, evaluation_only)
        return cls

    return wrap


def available_forecasters() -> dict[str, str]:
    """Registered names and one-line descriptions."""
    return {k: v.description for k, v in sorted(_REGISTRY.items())}


def import_object(spec: str, kind: str) -> Any:
    """The attribute named by ``package.module:Name``; ValueError naming ``kind``, the spec and what is missing."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"{kind} import path {spec!r} must look like 'package.module:ClassName'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"{kind} {spec!r}: cannot import module {module_name!r}: {exc}") from exc
    if not hasattr(module, attr):
        raise ValueError(f"{kind} {spec!r}: module {module_name!r} has no attribute {attr!r}")
    return getattr(module, attr)


def _accepted(factory: Callable[..., Any], options: dict[str, Any]) -> dict[str, Any]:
    """Only the options the factory takes (k and seed are offered to every forecaster)."""
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return options
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return options
    return {k: v for k, v in options.items() if k in params}


def check_spec(spec: str) -> None:
    """ValueError listing the registered names unless ``spec`` is one of them or looks like an import path
    (checked before anything is loaded or run)."""
    if spec not in _REGISTRY and ":" not in spec:
        raise ValueError(f"unknown forecaster {spec!r}; registered names: {', '.join(sorted(_REGISTRY))}, "
                         "or give an import path 'package.module:ClassName'")


def load_forecaster(spec: str, k: int | None = None, seed: int | None = None, **options: Any) -> Forecaster:
    """A new forecaster from a registered name or ``package.module:ClassName``.

    ``k`` and ``seed`` are passed only to forecasters whose constructor accepts them; other
    ``options`` are passed as given. Raises ValueError for an unknown name (listing the valid
    ones), a module that cannot be imported (naming it), or an object without ``predict``.
    """
    check_spec(spec)
    if spec in _REGISTRY:
        target = _REGISTRY[spec].target
        factory = import_object(target, "forecaster") if isinstance(target, str) else target
    else:
        factory = import_object(spec, "forecaster")
    offered = {**{n: v for n, v in (("k", k), ("seed", seed)) if v is not None}}
    return checked_plugin(factory(**_accepted(factory, offered), **options), spec, "forecaster", ("predict",))


def checked_plugin(obj: Any, spec: str, kind: str, methods: tuple[str, ...]) -> Any:
    """``obj`` if it has the protocol's methods (ValueError naming the missing ones), named ``spec`` if unnamed."""
    missing = [m for m in methods if not callable(getattr(obj, m, None))]
    if missing:
        raise ValueError(f"{kind} {spec!r}: object of type {type(obj).__name__} does not implement the {kind} protocol "
                         f"(missing {', '.join(f'{m}()' for m in missing)})")
    if not getattr(obj, "name", None):
        try:
            obj.name = spec
        except AttributeError:
            pass
    return obj


def checkpoint_id(forecaster: Forecaster) -> str:
    """What a forecaster's output depends on, as a 16-hex digest: its own ``checkpoint_id()`` when it
    declares one (HasCheckpointId), else a digest of its class's source file."""
    if isinstance(forecaster, HasCheckpointId):
        return str(forecaster.checkpoint_id())
    return source_digest(type(forecaster))
