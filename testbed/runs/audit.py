"""Contact-by-contact audit of one forecaster's at-fault contacts in a run folder (``testbed audit``), and with
``--timeouts`` its timeouts one by one (``testbed.runs.arrival``: could a wait-and-go robot on the line have arrived?).

For each at-fault agent contact: the forensics verdict (``testbed.runs.forensics``: avoidable, first
sight, the last time a manoeuvre still avoided it) and the partner's *sub-sample excursion*: how far
its recorded 0.1 s position at the contact lies from the straight line between the 0.4 s samples
around it. Forecasts are 0.4 s samples, so even a perfect one cannot show an excursion; a large one
(an annotation box that jumps) explains a contact that the oracle's controller did not see coming.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from forecaster.constants import FORECAST_DT_S
from testbed.runs.arrival import line_arrival
from testbed.runs.forensics import classify_contacts
from testbed.runs.record import EpisodeRecord, load_arrays
from testbed.runs.results import read_records


@dataclass(frozen=True)
class ContactAudit:
    """One at-fault contact. Attributes: episode (scenario name), agent_class, time_s, robot_speed_mps,
    avoidable, first_seen_s, distance_at_first_sight_m, partner_speed_mps, last_avoidable_s, excursion_m, and
    foreseen_s (forensics rule 5: the issue time of the forecast held at the last chance, where it showed an
    avoidable contact; NaN otherwise)."""

    episode: str
    agent_class: str
    time_s: float
    robot_speed_mps: float
    avoidable: bool
    first_seen_s: float
    distance_at_first_sight_m: float
    partner_speed_mps: float
    last_avoidable_s: float
    excursion_m: float
    foreseen_s: float = math.nan


def sub_sample_excursion(xy: np.ndarray, k: int, every: int) -> float:
    """Distance of ``xy[k]`` from the straight line between the samples ``every`` steps apart around it
    (NaN where either sample or the point itself is not recorded)."""
    k0 = (k // every) * every
    k1 = k0 + every
    if k1 >= len(xy) or not np.isfinite(xy[[k0, k1, k]]).all():
        return float("nan")
    line = xy[k0] + (xy[k1] - xy[k0]) * (k - k0) / every
    return float(np.linalg.norm(xy[k] - line))


def audit_record(rec: EpisodeRecord) -> list[ContactAudit]:
    """The at-fault contacts of one episode, audited (none for an episode without one)."""
    if not any(c.kind == "agent" and c.at_fault for c in rec.contacts):
        return []
    arrays = load_arrays(rec)
    ids = list(arrays.get("agent_ids", []))
    every = int(round(FORECAST_DT_S / rec.dt_s))
    out = []
    for f in classify_contacts(rec):
        c = f.contact
        k = int(round(c.time_s / rec.dt_s))
        exc = sub_sample_excursion(arrays["agent_xy"][:, ids.index(c.agent_id)], k, every) if c.agent_id in ids else math.nan
        out.append(ContactAudit(rec.meta.get("scenario", {}).get("name", rec.key), c.agent_class, c.time_s,
                                c.robot_speed_mps, f.avoidable, f.first_seen_s, f.distance_at_first_sight_m,
                                f.partner_speed_mps, f.last_avoidable_s, exc, f.foreseen_s))
    return out


@dataclass(frozen=True)
class TimeoutAudit:
    """One timeout. Attributes: episode (scenario name), duration_s, end_distance_m (from the goal when time ran out),
    freeze_s, line_arrival_s (when the wait-and-go robot on the straight line arrives, inf if not in the record's
    time; at ``speed_mps`` and ``clearance_m`` if given), and avoidable (it arrives)."""

    episode: str
    duration_s: float
    end_distance_m: float
    freeze_s: float
    line_arrival_s: float
    avoidable: bool


def audit_timeout(rec: EpisodeRecord, speed_mps: float | None = None, clearance_m: float = 0.0,
                  touch_at_rest: bool = True) -> TimeoutAudit | None:
    """The timeout of one episode, audited (None for an episode that arrived). The defaults are the metric
    ``avoidable_timeout``'s standard: the robot's own limits, no clearance, contacts at rest allowed."""
    from testbed.runs.metrics import freeze_time, timeout

    if not timeout(rec):
        return None
    arrival = line_arrival(rec, speed_mps=speed_mps, clearance_m=clearance_m, touch_at_rest=touch_at_rest)
    end = float(np.linalg.norm(rec.robot_array()[-1, :2] - np.asarray(rec.goal, float)))
    return TimeoutAudit(rec.meta.get("scenario", {}).get("name", rec.key), float(rec.duration_s), end,
                        float(freeze_time(rec)), arrival.arrival_s, arrival.arrives)


def finished_of(run_dir: str | Path, forecaster: str) -> list[EpisodeRecord]:
    """``forecaster``'s ok episodes in a run folder; ValueError naming both where there is none."""
    recs = [r for r in read_records(Path(run_dir)) if r.ok and r.meta.get("forecaster") == forecaster]
    if not recs:
        raise ValueError(f"{run_dir}: no finished episode of forecaster {forecaster!r}")
    return recs


def audit_timeouts(run_dir: str | Path, forecaster: str) -> dict:
    """Every timeout of ``forecaster``'s ok episodes: ``{"episodes", "timeouts", "avoidable_timeouts",
    "timeouts_list": [TimeoutAudit as dict, ...]}`` (``line_arrival_s`` None where the line robot does not arrive)."""
    recs = finished_of(run_dir, forecaster)
    audits = [a for a in (audit_timeout(r) for r in recs) if a is not None]
    return {"forecaster": forecaster, "episodes": len(recs), "timeouts": len(audits),
            "avoidable_timeouts": sum(a.avoidable for a in audits),
            "timeouts_list": [{**asdict(a), "line_arrival_s": a.line_arrival_s if a.avoidable else None} for a in audits]}


def audit_run(run_dir: str | Path, forecaster: str) -> dict:
    """Every at-fault contact of ``forecaster``'s ok episodes: ``{"episodes", "at_fault_episodes",
    "avoidable_episodes", "foreseen_episodes", "contacts": [ContactAudit as dict, ...]}``."""
    recs = finished_of(run_dir, forecaster)
    contacts = [a for r in recs for a in audit_record(r)]
    return {"forecaster": forecaster, "episodes": len(recs), "at_fault_episodes": len({a.episode for a in contacts}),
            "avoidable_episodes": len({a.episode for a in contacts if a.avoidable}),
            "foreseen_episodes": len({a.episode for a in contacts if np.isfinite(a.foreseen_s)}),
            "contacts": [asdict(a) for a in contacts]}
