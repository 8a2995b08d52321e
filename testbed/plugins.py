"""The one plug-in loader: forecasters and controllers by registered name or ``package.module:ClassName``,
cached once per process (a sweep worker loads each once and reuses it across episodes).

Forecasters come from ``forecaster.registry``; controllers from ``testbed.control.CONTROLLERS``;
both resolve import paths with ``forecaster.registry.import_object``.
"""

from __future__ import annotations

import sys
from typing import Any

from forecaster.api import Forecaster
from forecaster.constants import BENCHMARK_K
from forecaster.registry import check_spec, checkpoint_id, load_forecaster
from testbed.control import CONTROLLERS, Controller, load_controller

_CACHE: dict[tuple, Any] = {}


def forecaster(spec: str) -> Forecaster:
    """The forecaster ``spec`` with K = 20 (seed 0), loaded once per process."""
    key = ("forecaster", spec)
    if key not in _CACHE:
        _CACHE[key] = load_forecaster(spec, k=BENCHMARK_K, seed=0)
    return _CACHE[key]


def controller(spec: str, options: tuple[tuple[str, Any], ...] = ()) -> Controller:
    """The controller ``spec`` with ``options``, built once per process (the MPC's CasADi problem with it)."""
    key = ("controller", spec, options)
    if key not in _CACHE:
        _CACHE[key] = load_controller(spec, **dict(options))
    return _CACHE[key]


def forecaster_checkpoint(spec: str) -> str:
    """The checkpoint id recorded with every episode of this forecaster: computed once per process, like the
    instance it describes (it hashes the weight files, and a sweep asks for it once per episode)."""
    key = ("checkpoint", spec)
    if key not in _CACHE:
        _CACHE[key] = checkpoint_id(forecaster(spec))
    return _CACHE[key]


SIMULATION_CODE = ("control", "world", "runs/episode.py", "runs/schedule.py")  # what decides an episode's outcome


def simulation_code_digest(controller_spec: str) -> str:
    """16-hex digest of the code an episode's outcome depends on besides the forecaster: the testbed's
    controllers, world and loop (``SIMULATION_CODE``), plus a ``package.module:Class`` controller's own
    source. Recorded with every episode, so a rerun after a code change redoes it. Once per process."""
    key = ("simulation_code", controller_spec)
    if key not in _CACHE:
        import hashlib
        import inspect
        from pathlib import Path

        root = Path(__file__).resolve().parent
        files = sorted(f for part in SIMULATION_CODE for f in ((root / part).rglob("*.py") if (root / part).is_dir()
                                                              else [root / part]))
        h = hashlib.sha256()
        for f in files:
            h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes())
        if controller_spec not in CONTROLLERS:
            from forecaster.registry import import_object

            src = inspect.getsourcefile(import_object(controller_spec, "controller"))
            h.update(Path(src).read_bytes() if src else controller_spec.encode())
        _CACHE[key] = h.hexdigest()[:16]
    return _CACHE[key]


def check_names(forecasters: list[str], controllers: list[str] | None = None) -> None:
    """Unknown names fail before anything runs, listing the valid ones."""
    for n in forecasters:
        check_spec(n)
    for c in controllers or []:
        if c not in CONTROLLERS and ":" not in c:
            raise ValueError(f"unknown controller {c!r}; registered: {', '.join(sorted(CONTROLLERS))} (or package.module:ClassName)")


def default_forecasters(scenarios) -> tuple[str, ...]:
    """static, cv, cv-noise, p2t when its weights load, and oracle where logged futures exist (not synthetic crowds)."""
    names = ["static", "cv", "cv-noise"]
    try:
        forecaster("p2t")
        names.append("p2t")
    except Exception as exc:  # noqa: BLE001 - the comparison still runs with the others
        print(f"p2t left out of the default forecasters: {exc}", file=sys.stderr)
    if all(s.agent_source != "synthetic" for s in scenarios):
        names.append("oracle")
    return tuple(names)
