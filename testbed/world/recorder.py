"""``Recorder``: the one log of an episode, written by ``World.step`` (physics) and the episode core (decisions).

Per state (row 0 = the start, then one row per step): time, robot state, surface distances to
the nearest agent and obstacle, and the agents within ``radius_m`` of the robot (id and
position; classes and radii once per agent). Per step: the command applied, as asked, clipped.
Contacts are ``Contact``s whose ``end_s`` is filled in when the partners separate. The episode
core adds forecaster/controller wall times, every issued forecast (the ``keep_modes`` most
probable modes of each row) and, when asked, the controller's plans.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from forecaster.metrics import PerSampleErrors
from testbed.world.contacts import Contact
from testbed.world.robot import RobotState

NEARBY_RADIUS_M = 20.0  # agents recorded per step: those within this distance of the robot (the forecast radius)
PATH_BAND_M = 5.0  # ... and those within this distance of the straight start-goal segment (for the encounter rule)


@dataclass(frozen=True)
class RecorderConfig:
    """Attributes:
        radius_m: agents within this centre distance of the robot are recorded at each step.
        keep_modes: the most probable modes kept per forecast row (0: no trajectories; −1: all).
        keep_plans: also record the controller's planned states at every step (when it reports them).
        path_band_m: agents within this distance of the straight start-goal segment are recorded too, so the
            encounter rule (testbed/runs/encounters.py: the nominal straight-line robot) sees them wherever the
            actual robot is (0: off).
    """

    radius_m: float = NEARBY_RADIUS_M
    path_band_m: float = PATH_BAND_M
    keep_modes: int = 3
    keep_plans: bool = True


class Recorder:
    """Accumulates one episode; ``arrays()`` packs the per-agent and per-forecast data as compact numpy."""

    def __init__(self, classes: dict[int, str], radii: dict[int, float], config: RecorderConfig = RecorderConfig(),
                 path: tuple[tuple[float, float], tuple[float, float]] | None = None) -> None:
        self.config = config
        self.path = None if path is None else (np.asarray(path[0], float), np.asarray(path[1], float))
        self.classes, self.radii = classes, radii
        self.times_s: list[float] = []
        self.robot: list[list[float]] = []
        self.min_dist_agents_m: list[float] = []
        self.min_dist_obstacles_m: list[float] = []
        self.commands: list[list[float]] = []
        self.requested: list[list[float]] = []
        self.clipped: list[bool] = []
        self.contacts: list[Contact] = []
        self._open: dict[tuple[str, int], int] = {}
        self._agent_rows: list[tuple[np.ndarray, np.ndarray]] = []  # per state: (ids [n], xy [n, 2])
        self.controller_ms: list[float] = []
        self.forecaster_ms: list[float] = []
        self.forecast_dt_s = FORECAST_DT_S
        self.forecast_min_ade_m: list[float] = []
        self.forecast_min_fde_m: list[float] = []
        self.shadow_min_ade_m: list[float] = []  # the shadow forecaster's, row for row beside forecast_min_*
        self.shadow_min_fde_m: list[float] = []
        self._forecasts: list[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]] = []  # step, avail step, ids, traj, prob
        self.plans: list[np.ndarray | None] = []

    # ----- written by the World -------------------------------------------------------------------
    def record_state(self, time_s: float, robot: RobotState, d_agents: float, d_obstacles: float,
                     ids: np.ndarray, positions: np.ndarray) -> None:
        self.times_s.append(float(time_s))
        self.robot.append(robot.as_array().tolist())
        self.min_dist_agents_m.append(float(d_agents))
        self.min_dist_obstacles_m.append(float(d_obstacles))
        near = np.linalg.norm(positions - robot.position, axis=1) <= self.config.radius_m if len(ids) else np.zeros(0, bool)
        if self.path is not None and self.config.path_band_m > 0 and len(ids):
            near |= segment_distance(np.asarray(positions, float), *self.path) <= self.config.path_band_m
        self._agent_rows.append((np.asarray(ids, int)[near], np.asarray(positions, np.float32)[near]))

    def record_command(self, applied: tuple[float, float], requested: tuple[float, float], clipped: bool) -> None:
        self.commands.append([float(applied[0]), float(applied[1])])
        self.requested.append([float(requested[0]), float(requested[1])])
        self.clipped.append(bool(clipped))

    def contact_began(self, contact: Contact) -> None:
        self._open[(contact.kind, contact.agent_id)] = len(self.contacts)
        self.contacts.append(contact)

    def contact_ended(self, kind: str, agent_id: int, time_s: float) -> Contact | None:
        i = self._open.pop((kind, agent_id), None)
        if i is None:
            return None
        self.contacts[i] = replace(self.contacts[i], end_s=float(time_s))
        return self.contacts[i]

    # ----- written by the episode core ------------------------------------------------------------
    def record_forecast(self, step: int, available_step: int, ids: np.ndarray, trajectories: np.ndarray,
                        probabilities: np.ndarray, wall_ms: float, dt_s: float = FORECAST_DT_S) -> None:
        """One issued forecast: rows ``ids``, trajectories [N, K, T, 2] m (the ``keep_modes`` most probable kept),
        ``dt_s`` apart (0.4 s; finer for an oracle that declares it, the same for every forecast of an episode)."""
        self.forecaster_ms.append(float(wall_ms))
        self.forecast_dt_s = float(dt_s)
        keep = self.config.keep_modes
        traj, prob = np.asarray(trajectories), np.asarray(probabilities)
        if keep >= 0:
            order = np.argsort(-prob, axis=1, kind="stable")[:, :keep]
            traj = np.take_along_axis(traj, order[:, :, None, None], axis=1)
            prob = np.take_along_axis(prob, order, axis=1)
        self._forecasts.append((int(step), int(available_step), np.asarray(ids, int), traj.astype(np.float32),
                                prob.astype(np.float32)))

    def record_forecast_errors(self, min_ade_m: np.ndarray, min_fde_m: np.ndarray,
                               shadow: PerSampleErrors | None = None) -> None:
        """Per scored forecast row; ``shadow``: the shadow forecaster's errors on the same rows."""
        self.forecast_min_ade_m.extend(np.asarray(min_ade_m, float).tolist())
        self.forecast_min_fde_m.extend(np.asarray(min_fde_m, float).tolist())
        if shadow is not None:
            self.shadow_min_ade_m.extend(np.asarray(shadow.min_ade, float).tolist())
            self.shadow_min_fde_m.extend(np.asarray(shadow.min_fde, float).tolist())

    def record_controller(self, wall_ms: float, plan: np.ndarray | None) -> None:
        self.controller_ms.append(float(wall_ms))
        if self.config.keep_plans:
            self.plans.append(None if plan is None else np.asarray(plan, np.float32))

    # ----- packed --------------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """Compact arrays (float32): agents [T+1, A, 2] (NaN where absent or farther than ``radius_m``) with
        ``agent_ids`` / ``agent_classes`` / ``agent_radius_m`` [A]; forecasts as ragged rows (``fc_*``)."""
        ids = sorted({int(i) for row, _ in self._agent_rows for i in row})
        col = {a: j for j, a in enumerate(ids)}
        xy = np.full((len(self._agent_rows), len(ids), 2), np.nan, np.float32)
        for t, (row, pos) in enumerate(self._agent_rows):
            if len(row):
                xy[t, [col[int(i)] for i in row]] = pos
        out = {"agent_ids": np.array(ids, np.int64), "agent_xy": xy,
               "agent_classes": np.array([self.classes.get(a, "Pedestrian") for a in ids], dtype="U16"),
               "agent_radius_m": np.array([self.radii.get(a, 0.3) for a in ids], np.float32)}
        fcs = self._forecasts
        k = max((f[3].shape[1] for f in fcs), default=0)
        out["fc_step"] = np.array([f[0] for f in fcs], np.int32)
        out["fc_available_step"] = np.array([f[1] for f in fcs], np.int32)
        out["fc_rows"] = np.array([len(f[2]) for f in fcs], np.int32)
        out["fc_ids"] = np.concatenate([f[2] for f in fcs]).astype(np.int64) if fcs else np.zeros(0, np.int64)
        steps = max((f[3].shape[2] for f in fcs), default=HORIZON_STEPS)
        traj = np.full((int(out["fc_rows"].sum()), k, steps, 2), np.nan, np.float32)
        prob = np.zeros((len(traj), k), np.float32)
        r = 0
        for f in fcs:
            n, kk = f[3].shape[:2]
            traj[r:r + n, :kk], prob[r:r + n, :kk] = f[3], f[4]
            r += n
        out["fc_traj"], out["fc_prob"] = traj, prob
        out["fc_dt_s"] = np.array(self.forecast_dt_s, np.float64)
        if self.config.keep_plans and self.plans:
            n = max((p.shape[0] for p in self.plans if p is not None), default=0)
            plans = np.full((len(self.plans), n, 5), np.nan, np.float32)
            for t, p in enumerate(self.plans):
                if p is not None:
                    plans[t, : len(p)] = p[:, :5]
            out["plans"] = plans
        return out


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p [N, 2] to the segment a-b (NaN rows give NaN)."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
