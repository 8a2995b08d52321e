"""Load a scenario script (scenarios/*.py) and expand its ``scenarios()`` into Scenario objects."""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import sys
import traceback
import warnings
from pathlib import Path
from typing import Any

from testbed.scenario.spec import Scenario


class ScenarioFileError(ValueError):
    """A scenario file failed to import or returned bad scenarios; the message names file and line."""


def file_hash(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


class IgnoredOptionWarning(UserWarning):
    """A common option (--data, --episodes, --scene, --seed) the scenario file's scenarios() does not take."""


def load_scenarios(path: str | Path, **options: Any) -> list[Scenario]:
    """Import the file and call ``scenarios(**options)``, passing only the options it accepts (None = its default)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioFileError(f"scenario file {path} does not exist")
    name = f"loopcast_scenario_{path.stem}_{file_hash(path)}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001 - re-raised with file:line
        frames = [f for f in traceback.extract_tb(exc.__traceback__) if Path(f.filename).resolve() == path.resolve()]
        where = f"{path}:{frames[-1].lineno}" if frames else (f"{path}:{exc.lineno}" if isinstance(exc, SyntaxError) else str(path))
        raise ScenarioFileError(f"{where}: scenario file failed to import: {type(exc).__name__}: {exc}") from exc
    sys.modules[name] = module
    fn = getattr(module, "scenarios", None)
    if not callable(fn):
        raise ScenarioFileError(f"{path}: defines no scenarios() function (it must return an iterable of testbed.Scenario)")
    params = inspect.signature(fn).parameters
    kwargs = {k: v for k, v in options.items() if v is not None and k in params}
    # ``data`` is never ignored: the runner builds SDD worlds from it whether or not scenarios() takes it
    unused = sorted(k for k, v in options.items() if v is not None and k not in params and k != "data")
    if unused:  # e.g. --episodes for a one-episode tutorial file: said once, not an error
        flags = ", ".join("--" + ("scene" if k == "scenes" else k) for k in unused)
        warnings.warn(IgnoredOptionWarning(f"{path}: ignores {flags} (its scenarios() takes {list(params) or 'no options'})"),
                      stacklevel=2)
    try:
        result = list(fn(**kwargs))
    except Exception as exc:  # noqa: BLE001
        frames = [f for f in traceback.extract_tb(exc.__traceback__) if Path(f.filename).resolve() == path.resolve()]
        where = f"{path}:{frames[-1].lineno}" if frames else str(path)
        raise ScenarioFileError(f"{where}: scenarios() raised {type(exc).__name__}: {exc}") from exc
    for i, s in enumerate(result):
        if not isinstance(s, Scenario):
            raise ScenarioFileError(f"{path}: scenarios() item {i} is {type(s).__name__}, expected testbed.Scenario")
    names = [s.name for s in result]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ScenarioFileError(f"{path}: scenario names must be unique, repeated: {dup[:5]}")
    if not result:
        raise ScenarioFileError(f"{path}: scenarios() returned no scenario")
    return result


def placed_scenario(path: str | Path, name: str, data: str | None = None) -> Scenario:
    """One episode of a placed SDD scenario file by its name, ``<scene>_<slot>_<family>`` (e.g. ``nexus_5_085_crossing``,
    as ``testbed.placement`` names them): the file is expanded for that scene up to that slot, so the episode is the
    one a full run drove. ScenarioFileError naming the file and the name where it is not there."""
    parts = name.rsplit("_", 2)
    if len(parts) != 3 or not parts[1].isdigit():
        raise ScenarioFileError(f"{path}: {name!r} is not a placed episode name <scene>_<slot>_<family> "
                                "(e.g. nexus_5_085_crossing)")
    scene, slot = parts[0], int(parts[1])
    found = [s for s in load_scenarios(path, data=data, scenes=[scene], episodes=slot + 1) if s.name == name]
    if not found:
        raise ScenarioFileError(f"{path}: no episode named {name!r} among scene {scene}'s first {slot + 1} slots")
    return found[0]
