"""Robot controllers: the :class:`Controller` protocol, the MPC, simple baselines, and a registry.

``load_controller(name_or_path, **options)`` builds a controller by name (``mpc``,
``sampling``, ``straight``) or by import path ``package.module:ClassName`` (a team's own planner, called
with ``**options``), so ``load_controller(scenario.controller, **scenario.options)`` is all an
episode runner needs.
"""

from __future__ import annotations

from typing import Any, Callable

from testbed.control.base import ControlObservation, Controller, ControllerStats, Forecast, ReportsPlan, ReportsStats

__all__ = ["CONTROLLERS", "ControlObservation", "Controller", "ControllerStats", "Forecast", "ReportsPlan", "ReportsStats",
           "load_controller"]


def _mpc(**options: Any) -> Controller:
    from testbed.control.mpc import MPCController, MPCOptions

    return MPCController(MPCOptions.from_dict(options))


def _straight(**options: Any) -> Controller:
    from testbed.control.straight import StraightController, StraightOptions

    return StraightController(StraightOptions.from_dict(options))


def _sampling(**options: Any) -> Controller:
    from testbed.control.sampling import SamplingController, SamplingOptions

    return SamplingController(SamplingOptions.from_dict(options))


CONTROLLERS: dict[str, Callable[..., Controller]] = {"mpc": _mpc, "sampling": _sampling, "straight": _straight}


def load_controller(name_or_path: str, **options: Any) -> Controller:
    """A new controller: ``mpc``, ``sampling``, ``straight`` or ``package.module:ClassName`` (instantiated with ``**options``).

    Raises:
        ValueError: unknown name (the message lists the valid ones), a module that cannot be imported
            (naming it), unknown option or an option out of range.
    """
    from forecaster.registry import checked_plugin, import_object

    valid = f"valid names: {sorted(CONTROLLERS)} or an import path 'package.module:ClassName'"
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ValueError(f"controller must be a non-empty string, got {name_or_path!r}; {valid}")
    if name_or_path in CONTROLLERS:
        return CONTROLLERS[name_or_path](**options)
    if ":" not in name_or_path:
        raise ValueError(f"unknown controller {name_or_path!r}; {valid}")
    return checked_plugin(import_object(name_or_path, "controller")(**options), name_or_path, "controller", ("reset", "act"))
