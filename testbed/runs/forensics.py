"""Contact forensics: was an at-fault contact *avoidable* by a robot within its limits?

The world's at-fault rule (``testbed.world.contacts``: robot faster than 0.1 m/s with a velocity
component towards the partner at onset) blames the robot for every contact it was moving into,
including an annotation pop-in: a biker that first appears 0.4 m away at 5 m/s. That mixes
controller failures with contacts no controller could prevent. ``classify_contacts`` separates
them, as a pure function of the :class:`EpisodeRecord` (``testbed report`` recomputes it offline).

Rule (passive safety, Fraichard 2007: a robot is not responsible for a collision if it is at
rest when it happens, and it can only be asked to avoid what it could know; HuNavSim counts
robot-on-person and person-on-robot contacts apart in the same spirit):

1. **First sight** ``k0``: the first step of the contiguous run of recorded positions of the
   partner that contains the contact, i.e. the step it came within the 20 m forecast radius or
   first appeared in the log (the record keeps agents within 20 m; the forecaster sees the same
   agents).
2. From the robot's *recorded* state at ``k0``, a short set of evasive manoeuvres is simulated
   with the robot's limits (``testbed.control.rollout``: the world's clip_command + step_unicycle):
   brake (v → 0), hold the speed, and full speed, each with the turn rate held at 0, ±ω_max/2 or
   ±ω_max — braking, braking while turning either way, constant turns at speed (15 in all;
   ``testbed.control.safety.evasive_manoeuvres``, the set the controllers' safety filter tries).
3. Each manoeuvre is checked against the partner's **recorded** motion with the world's contact
   rule: discs overlapping at a step end; an onset counts against the manoeuvre only if it is
   at fault (speed > 0.1 m/s and moving towards the partner). A manoeuvre that is stopped when
   the partner runs into it is passively safe: a person-on-robot contact, not the robot's fault.
4. The contact is **avoidable** if at least one manoeuvre has no at-fault onset from ``k0``
   until ``POST_CONTACT_S`` after the contact time.

The partner's future is only recorded while it is within 20 m of the *actual* robot, so the
check window ``[k0, contact + 2 s]`` is cut at the end of the partner's contiguous run (or of
the episode). A partner is within about 1 m of the actual robot at the contact, so the run ends
early only where the agent's track ends in the log (little_0_001's first biker: recorded until
1.9 s, contact at 1.8 s); there the manoeuvres are judged on the recorded part (``known_until_s``
says where), which can only call more contacts avoidable, never fewer. Other agents and obstacles are ignored: a manoeuvre that avoids the
partner by running into someone else would still call the contact avoidable (a lower bound on
what a controller could have done is what is needed to excuse it). A contact whose partner has
no recorded track is counted avoidable (it cannot be excused).

5. **Foreseen** (avoidable contacts only): was the controller told at its last chance? The record keeps every
   issued forecast's 3 most probable modes and the step it became usable. The contact was foreseen if the forecast
   the controller held at ``last_avoidable_s`` (the newest usable then), issued at or after first sight, holds the
   partner, and one of its recorded modes, interpolated to the world's steps from the partner's position at issue,
   comes within contact distance of the robot's *actual* position at the same step, between that last chance and
   the contact. (An older forecast that showed the danger and was then superseded does not count: the controller
   acts on the newest.) Contact
   distance here is the radii plus the safety filter's margins for a forecast sample (``SafetyFilter.margin_m`` and
   ``SafetyFilter.sample_margin``), so a mode the filter would have counted as touching counts. Foreseen and
   avoidable: the controller held the information and a way out existed, a *controller* failure. Avoidable and not
   foreseen: the forecast did not show it in time (a wrong forecast, an agent forecast too late, a box that jumps
   between two samples), a *forecast* failure. For forecasters with more than 3 modes the unrecorded modes are not
   checked, so "foreseen" is a lower bound there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from testbed.runs.record import EpisodeRecord, held_forecast, load_arrays
from testbed.scenario.spec import RobotLimits
from testbed.control.rollout import at_fault_onsets, rollout
from testbed.control.safety import SafetyFilter, evasive_manoeuvres
from testbed.world.contacts import Contact

POST_CONTACT_S = 2.0  # a manoeuvre must stay clear until this long after the recorded contact
_FILTER = SafetyFilter()  # rule 5 counts a mode within the default filter's reach of a forecast sample as touching

__all__ = ["ContactForensics", "POST_CONTACT_S", "classify_contacts", "robot_limits"]


@dataclass(frozen=True)
class ContactForensics:
    """The verdict on one at-fault agent contact.

    Attributes:
        contact: the contact as recorded.
        avoidable: some admissible manoeuvre from first sight has no at-fault onset with the partner.
        manoeuvre: the first such manoeuvre (``brake/turn+0.5`` ...), '' when unavoidable.
        first_seen_s: time of first sight (``k0``); distance_at_first_sight_m: centre distance then.
        robot_speed_at_first_sight_mps: the robot's recorded speed at ``k0``.
        partner_speed_mps: the partner's mean speed over the second before the contact.
        known_until_s: the last time the partner's position is recorded in the check window.
        last_avoidable_s: the latest step along the robot's actual path from which a manoeuvre still
            avoids it (how late the controller left it; NaN when unavoidable).
        foreseen_s: issue time of the forecast held at the last chance, where it showed the contact (rule 5); NaN
            when it did not or the contact was unavoidable.
    """

    contact: Contact
    avoidable: bool
    manoeuvre: str
    first_seen_s: float
    distance_at_first_sight_m: float
    robot_speed_at_first_sight_mps: float
    partner_speed_mps: float
    known_until_s: float
    last_avoidable_s: float = float("nan")
    foreseen_s: float = float("nan")

    @property
    def foreseen(self) -> bool:
        """Avoidable, and shown by a forecast the controller held in time (a controller failure)."""
        return bool(np.isfinite(self.foreseen_s))


def robot_limits(rec: EpisodeRecord) -> RobotLimits:
    """The robot limits the episode ran with (its scenario's), or the defaults with the recorded radius."""
    robot = (rec.meta.get("scenario") or {}).get("robot")
    return RobotLimits(**robot) if robot else RobotLimits(radius_m=rec.robot_radius_m)


def _run(mask: np.ndarray, k: int) -> tuple[int, int]:
    """The first and last index of the run of True in ``mask`` that contains ``k``."""
    lo = k
    while lo > 0 and mask[lo - 1]:
        lo -= 1
    hi = k
    while hi + 1 < len(mask) and mask[hi + 1]:
        hi += 1
    return lo, hi


def _first_clear(robot: np.ndarray, k: int, steps: int, partner: np.ndarray, reach: float, limits: RobotLimits,
                 dt_s: float) -> str:
    """The first evasive manoeuvre from the recorded state ``robot[k]`` with no at-fault onset against ``partner``
    [steps+1, 2], or ''. Step 0 is the record's own step, its velocity the displacement from ``robot[k-1]``."""
    start = robot[k]
    moves = evasive_manoeuvres(limits, float(start[3]))
    v_cmd = np.repeat([[m[1]] for m in moves], max(steps, 1), axis=1)
    w_cmd = np.repeat([[m[2]] for m in moves], max(steps, 1), axis=1)
    paths = rollout(start, v_cmd, w_cmd, limits, dt_s)[:, : steps + 1]
    hit = at_fault_onsets(paths, partner[None], np.array([reach]), dt_s, start=robot[k - 1] if k > 0 else None)
    return next((m[0] for m, h in zip(moves, hit) if not h), "")


def _classify(rec: EpisodeRecord, c: Contact, arr: dict[str, np.ndarray], limits: RobotLimits) -> ContactForensics:
    times = np.asarray(rec.times_s, float)
    robot = rec.robot_array()
    kc = int(np.argmin(np.abs(times - c.time_s)))
    cols = np.flatnonzero(np.asarray(arr["agent_ids"]) == c.agent_id)
    if cols.size == 0:
        return ContactForensics(c, True, "no track", c.time_s, float("nan"), float(robot[kc, 3]), float("nan"), c.time_s)
    j = int(cols[0])
    xy = arr["agent_xy"][:, j].astype(float)
    seen = np.isfinite(xy).all(axis=1)
    if not seen[kc]:  # contact recorded at the step the partner left the log: use the step before
        kc = max(kc - 1, 0)
    k0, k_last = _run(seen, kc) if seen[kc] else (kc, kc)
    k_end = min(k_last, kc + int(round(POST_CONTACT_S / rec.dt_s)), len(times) - 1)
    partner = xy[k0 : k_end + 1]
    reach = rec.robot_radius_m + float(arr["agent_radius_m"][j])
    k1 = max(k0, kc - int(round(1.0 / rec.dt_s)))
    speed = float(np.linalg.norm(np.diff(xy[k1 : kc + 1], axis=0), axis=1).mean() / rec.dt_s) if kc > k1 else float("nan")
    verdict = _first_clear(robot, k0, k_end - k0, partner, reach, limits, rec.dt_s)
    last = foreseen = float("nan")
    if verdict:
        k = next(k for k in range(kc, k0 - 1, -1) if _first_clear(robot, k, k_end - k, xy[k : k_end + 1], reach, limits, rec.dt_s))
        last = float(times[k])
        foreseen = _foreseen_s(arr, c.agent_id, robot, k0, k, kc, reach, rec.dt_s)
    return ContactForensics(c, bool(verdict), verdict, float(times[k0]), float(np.linalg.norm(xy[k0] - robot[k0, :2])),
                            float(robot[k0, 3]), speed, float(times[k_end]), last, foreseen)


def _foreseen_s(arr: dict[str, np.ndarray], agent_id: int, robot: np.ndarray, k0: int, k_last: int, kc: int,
                reach: float, dt_s: float) -> float:
    """Rule 5: the issue time of the forecast the controller held at its last chance ``k_last`` (the newest usable
    then), if that forecast holds the partner and one of its recorded modes comes within contact distance of the
    robot's actual path from ``k_last`` to the contact step ``kc``; NaN otherwise."""
    held = held_forecast(arr, k_last)
    if held is None or held.issued_step < k0 or agent_id not in held.ids:
        return float("nan")
    fc, row = held.forecast, list(held.ids).index(agent_id)
    traj = fc.trajectories[row]
    ok = np.isfinite(traj).all(axis=(1, 2))  # the recorded modes (and a recorded position at issue)
    horizon = int(round((traj.shape[1] - 1) * fc.dt_s / dt_s))  # world steps the forecast covers
    steps = np.arange(k_last, min(kc, held.issued_step + horizon) + 1)
    if not ok.any() or steps.size == 0:
        return float("nan")
    at = fc.positions_at((steps - held.issued_step) * dt_s)[row][ok]  # [modes, steps, 2]
    speed = np.linalg.norm(np.diff(traj[ok], axis=1), axis=-1).max() / fc.dt_s
    margin = reach + _FILTER.margin_m + float(_FILTER.sample_margin(speed, fc.dt_s))
    hit = (np.linalg.norm(at - robot[steps, :2][None], axis=-1) <= margin).any()
    return float(held.issued_step * dt_s) if hit else float("nan")


def classify_contacts(rec: EpisodeRecord) -> list[ContactForensics]:
    """Every at-fault agent contact of the episode with its verdict (see the module docstring).

    Raises:
        FileNotFoundError: the record has no sidecar arrays (written before agents were recorded).
    """
    at_fault = [c for c in rec.contacts if c.kind == "agent" and c.at_fault]
    if not at_fault:
        return []
    arr, limits = load_arrays(rec), robot_limits(rec)
    return [_classify(rec, c, arr, limits) for c in at_fault]
