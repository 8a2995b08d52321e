"""``EpisodeRecord``: everything recorded in one closed-loop episode.

Metrics are pure functions of this record (testbed/runs/metrics.py), so ``testbed report``
recomputes every figure offline. The record has two parts:

* the JSON line in ``episodes.jsonl`` (readable, one per episode): robot states, commands,
  distances, contacts, timings, in-episode forecast errors, metadata;
* a compact NPZ sidecar (``arrays/<digest>.npz``, float32, compressed) with what would make the
  JSON line large: the agents within 20 m of the robot at every step (ids, classes, radii,
  positions) and the issued forecasts (their 3 most probable modes by default). NPZ because it
  is numpy's own format (no extra dependency), loads one episode at a time, and a 180-step
  episode with 30 nearby agents is ~20-60 kB instead of ~0.5 MB of JSON.
"""

from __future__ import annotations

import hashlib
import weakref
from functools import lru_cache
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np

from forecaster.constants import FORECAST_DT_S
from testbed.control.base import Forecast
from testbed.world.contacts import Contact

ARRAYS_DIR = "arrays"


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode.

    Attributes:
        key: unique episode key (scenario file/name, forecaster, controller, seed).
        meta: scenario fields, forecaster and controller names, versions, checkpoint ids.
        status: ``ok`` or ``failed``; reason: the failure message ('' when ok).
        dt_s, goal, goal_tolerance_m, robot_radius_m, duration_s: episode constants.
        times_s: [T+1] times of the recorded robot states.
        robot: [T+1][5] x, y, θ, v, ω after each step (row 0 = start).
        commands: [T][2] commands applied (after clipping); requested: [T][2] as asked; clipped: [T] bools.
        min_dist_agents_m / min_dist_obstacles_m: [T+1] surface distance to the nearest agent / obstacle.
        contacts: every contact (onset facts and end time).
        controller_ms: [T] wall time of each ``act`` call.
        fallback_steps, solver_failures, infeasible_steps: the controller's failure counts (ReportsStats).
        forecaster_ms: wall time of each forecast; forecast_min_ade_m / forecast_min_fde_m: per forecast-agent
            pair with a complete simulated future (K modes, minimised independently); shadow_min_ade_m /
            shadow_min_fde_m: the shadow forecaster's on the same pairs, in the same order (empty without one).
        terminated: reached the goal; truncated: hit the time limit.
        arrays_file: the NPZ sidecar, relative to the run folder (None: not written).
        arrays: the sidecar's arrays in memory (not in the JSON line; see ``load_arrays``).
        run_dir: the run folder it was read from (not in the JSON line), where ``arrays_file`` lies.
    """

    key: str
    meta: dict[str, Any]
    status: str
    reason: str = ""
    dt_s: float = 0.1
    goal: tuple[float, float] = (0.0, 0.0)
    goal_tolerance_m: float = 0.5
    robot_radius_m: float = 0.3
    duration_s: float = 0.0
    times_s: list[float] = field(default_factory=list)
    robot: list[list[float]] = field(default_factory=list)
    commands: list[list[float]] = field(default_factory=list)
    requested: list[list[float]] = field(default_factory=list)
    clipped: list[bool] = field(default_factory=list)
    min_dist_agents_m: list[float] = field(default_factory=list)
    min_dist_obstacles_m: list[float] = field(default_factory=list)
    contacts: list[Contact] = field(default_factory=list)
    controller_ms: list[float] = field(default_factory=list)
    fallback_steps: int = 0
    solver_failures: int = 0
    infeasible_steps: int = 0
    forecaster_ms: list[float] = field(default_factory=list)
    forecast_min_ade_m: list[float] = field(default_factory=list)
    forecast_min_fde_m: list[float] = field(default_factory=list)
    shadow_min_ade_m: list[float] = field(default_factory=list)
    shadow_min_fde_m: list[float] = field(default_factory=list)
    terminated: bool = False
    truncated: bool = False
    arrays_file: str | None = None
    arrays: dict[str, np.ndarray] | None = field(default=None, compare=False, repr=False)
    run_dir: str | None = field(default=None, compare=False, repr=False)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def robot_array(self) -> np.ndarray:
        return np.asarray(self.robot, dtype=float).reshape(-1, 5)

    def to_json(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("arrays", "run_dir")}
        d["contacts"] = [c.to_dict() for c in self.contacts]
        return _finite(d)

    @staticmethod
    def from_json(d: dict[str, Any]) -> "EpisodeRecord":
        """Parse one JSON line; a line that is valid JSON but not a record is a ValueError naming the field."""
        _check_line(d)
        d = dict(d)
        d["contacts"] = [Contact(**_contact_fields(c)) for c in d.get("contacts", [])]
        d["goal"] = tuple(d.get("goal", (0.0, 0.0)))
        for name in ("min_dist_agents_m", "min_dist_obstacles_m"):
            d[name] = [float("inf") if v is None else v for v in d.get(name, [])]
        known = {f.name for f in fields(EpisodeRecord)}
        return EpisodeRecord(**{k: v for k, v in d.items() if k in known})


RECORD_STATUSES = ("ok", "failed")
_LIST_FIELDS = ("times_s", "robot", "commands", "requested", "clipped", "min_dist_agents_m", "min_dist_obstacles_m",
                "contacts", "controller_ms", "forecaster_ms", "forecast_min_ade_m", "forecast_min_fde_m",
                "shadow_min_ade_m", "shadow_min_fde_m")


def _check_line(d: Any) -> None:
    if not isinstance(d, dict):
        raise ValueError(f"expected a JSON object (an episode record), got {type(d).__name__} {str(d)[:40]!r}")
    if not isinstance(d.get("key"), str) or not d["key"]:
        raise ValueError(f"field 'key' must be a non-empty string, got {d.get('key')!r}")
    if not isinstance(d.get("meta"), dict):
        raise ValueError(f"field 'meta' must be an object, got {d.get('meta')!r}")
    if d.get("status") not in RECORD_STATUSES:
        raise ValueError(f"field 'status' must be one of {RECORD_STATUSES}, got {d.get('status')!r}")
    for name in _LIST_FIELDS:
        if name in d and not isinstance(d[name], list):
            raise ValueError(f"field {name!r} must be a list, got {type(d[name]).__name__}")


def _contact_fields(c: dict[str, Any]) -> dict[str, Any]:
    known = {f.name for f in fields(Contact)}
    return {k: v for k, v in c.items() if k in known}


def arrays_name(key: str) -> str:
    """Sidecar file of an episode key (a digest: keys hold slashes and colons)."""
    return f"{ARRAYS_DIR}/{hashlib.sha256(key.encode()).hexdigest()[:20]}.npz"


def write_arrays(run_dir: Path, rec: EpisodeRecord) -> EpisodeRecord:
    """Write the record's arrays (atomically: temp file, then rename) and return it with ``arrays_file`` set."""
    if not rec.arrays:
        return rec
    name = arrays_name(rec.key)
    path = Path(run_dir) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **rec.arrays)
    tmp.replace(path)


    return replace(rec, arrays_file=name)


def load_arrays(rec: EpisodeRecord, run_dir: str | Path | None = None) -> dict[str, np.ndarray]:
    """The record's per-agent and per-forecast arrays: in memory, or read from its sidecar in ``run_dir``
    (default: the folder the record was read from)."""
    if rec.arrays is not None:
        return rec.arrays
    run_dir = run_dir if run_dir is not None else rec.run_dir
    if rec.arrays_file is None or run_dir is None:
        raise FileNotFoundError(f"episode {rec.key!r} has no arrays (written without a run folder, or failed)")
    path = Path(run_dir) / rec.arrays_file
    if not path.is_file():
        raise FileNotFoundError(f"episode {rec.key!r}: its arrays file {path} is missing")
    st = path.stat()
    return _read_npz(str(path), st.st_mtime_ns, st.st_size)


@dataclass(frozen=True)
class HeldForecast:
    """The forecast a controller could use at one step, rebuilt from the record's sidecar.

    Attributes:
        issued_step: the step it was issued at.
        ids: int [M] the forecast agents' track ids.
        forecast: the controller's view (``Forecast``, age 0 at issue): step 0 each agent's recorded position at issue
            (NaN where it is not recorded), then the recorded modes (the most probable; NaN-padded where fewer).
    """

    issued_step: int
    ids: np.ndarray
    forecast: Forecast


def held_forecast(arrays: dict[str, np.ndarray], step: int) -> HeldForecast | None:
    """The newest forecast usable at ``step`` (available by then), or None when none is or no modes were recorded.
    One reading of the ragged ``fc_*`` arrays for the renderer and the contact forensics."""
    if "fc_available_step" not in arrays or arrays["fc_traj"].shape[1] == 0:
        return None
    usable = np.flatnonzero(arrays["fc_available_step"] <= step)
    if usable.size == 0:
        return None
    f = int(usable[-1])
    a = int(np.sum(arrays["fc_rows"][:f]))
    b = a + int(arrays["fc_rows"][f])
    ids, issued = arrays["fc_ids"][a:b], int(arrays["fc_step"][f])
    col = {int(i): j for j, i in enumerate(arrays["agent_ids"])}
    cols = np.array([col.get(int(i), -1) for i in ids], int)
    known = cols >= 0
    now = np.full((len(ids), 2), np.nan)
    radius = np.zeros(len(ids))
    now[known] = arrays["agent_xy"][issued, cols[known]]
    radius[known] = arrays["agent_radius_m"][cols[known]]
    modes = arrays["fc_traj"][a:b].astype(float)
    traj = np.concatenate([np.repeat(now[:, None, None], modes.shape[1], axis=1), modes], axis=2)
    dt = float(arrays["fc_dt_s"]) if "fc_dt_s" in arrays else FORECAST_DT_S  # records before session 16: 0.4 s
    return HeldForecast(issued, ids, Forecast(traj, arrays["fc_prob"][a:b], radius, np.ones(len(ids), bool), 0.0, dt))


@lru_cache(maxsize=8)
def _read_npz(path: str, mtime_ns: int, size: int) -> dict[str, np.ndarray]:
    """One read per sidecar while its metrics are computed (TTC, encounters and forensics all need it);
    keyed by modification time and size, so a rewritten file is read again. Arrays are read-only."""
    with np.load(path) as z:
        out = {k: z[k] for k in z.files}
    for a in out.values():
        a.setflags(write=False)
    return out


def _finite(obj: Any) -> Any:
    """JSON has no inf/NaN: write them as null (distances read back as inf)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (np.floating,)):
        return _finite(float(obj))
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


__all__ = ["ARRAYS_DIR", "Contact", "EpisodeRecord", "arrays_name", "load_arrays", "write_arrays"]


_T = TypeVar("_T")


def once_per_record(cache: dict[int, Any], rec: EpisodeRecord, compute: Callable[[EpisodeRecord], _T]) -> _T:
    """``compute(rec)``, computed once per record object and kept in ``cache`` until the record is collected: the
    report's table, its paired tests and the episode browser ask the same forensics of each record. An exception
    from ``compute`` is raised and nothing is kept."""
    key = id(rec)
    if key not in cache:
        cache[key] = compute(rec)
        weakref.finalize(rec, cache.pop, key, None)
    return cache[key]
