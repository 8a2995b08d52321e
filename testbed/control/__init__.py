"""Robot controllers: the :class:`Controller` protocol, the MPC, simple baselines, and a registry.

``load_controller(name_or_path, **options)`` builds a controller by name (``mpc``,
``straight``) or by import path ``package.module:ClassName`` (a team's own planner, called
with ``**options``), so ``load_controller(scenario.controller, **scenario.options)`` is all an
episode runner needs.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

from testbed.control.base import ControlObservation, Controller, Forecast

__all__ = ["CONTROLLERS", "ControlObservation", "Controller", "Forecast", "load_controller"]


def _mpc(**options: Any) -> Controller:
    from testbed.control.mpc import MPCController, MPCOptions

    return MPCController(MPCOptions.from_dict(options))


def _straight(**options: Any) -> Controller:
    from testbed.control.straight import StraightController, StraightOptions

    return StraightController(StraightOptions.from_dict(options))


CONTROLLERS: dict[str, Callable[..., Controller]] = {"mpc": _mpc, "straight": _straight}


def load_controller(name_or_path: str, **options: Any) -> Controller:
    """A new controller: ``mpc``, ``straight`` or ``package.module:ClassName`` (instantiated with ``**options``).

    Raises:
        ValueError: unknown name (the message lists the valid ones), unknown option or an option out of range.
        ImportError: the module of an import path cannot be imported.
    """
    valid = f"valid names: {sorted(CONTROLLERS)} or an import path 'package.module:ClassName'"
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ValueError(f"controller must be a non-empty string, got {name_or_path!r}; {valid}")
    if name_or_path in CONTROLLERS:
        return CONTROLLERS[name_or_path](**options)
    if ":" not in name_or_path:
        raise ValueError(f"unknown controller {name_or_path!r}; {valid}")
    module_name, _, attr = name_or_path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"controller import path {name_or_path!r} must look like 'package.module:ClassName'")
    module = importlib.import_module(module_name)
    try:
        cls = getattr(module, attr)
    except AttributeError:
        raise ValueError(f"controller import path {name_or_path!r}: module {module_name!r} has no attribute {attr!r}") from None
    controller = cls(**options)
    missing = [m for m in ("reset", "act") if not callable(getattr(controller, m, None))]
    if missing:
        raise ValueError(f"controller {name_or_path!r} does not implement the Controller protocol (missing {missing})")
    if not hasattr(controller, "name"):
        try:
            controller.name = name_or_path
        except AttributeError:
            pass
    return controller
