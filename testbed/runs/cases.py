"""Analytic controller cases without SDD: a hand-made scene, scripted agents and scripted forecasts,
closed by the one episode core (``testbed.runs.episode.Episode``).

Used by the controller tests, ``bench_mpc`` and ``render_bimodal_case``. The scripted agents become
logged tracks of a replayed crowd; the case's forecast (its scripted modes, or constant velocity /
"stays put" from the truth) is issued by ``CaseForecaster`` on the core's 0.4 s schedule, so the
controller sees exactly what it would in ``testbed run``: aged forecasts aligned to its slots,
clipped commands, pymunk contacts, the same recorder.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from forecaster.api import Prediction, SceneContext, SceneFreeForecaster
from forecaster.constants import FORECAST_DT_S, HORIZON_STEPS
from testbed.control.base import ControlObservation, Controller, Forecast
from testbed.runs.episode import Episode, EpisodeConfig
from testbed.scenario.spec import RobotLimits, Scenario
from testbed.world.crowd import AgentTracks, CrowdParams, LoggedCrowd, history_steps_for
from testbed.world.physics import World
from testbed.world.recorder import RecorderConfig
from testbed.world.robot import RobotState, clip_command, step_unicycle
from testbed.world.scene import Scene

__all__ = [
    "AGENT_RADIUS_M", "Case", "CaseResult", "ControlObservation", "RobotState", "bimodal_case", "biker_track_end_case",
    "case_episode", "case_record", "clip_command", "ending_track", "escort_case", "head_on_case", "obstacle_case", "overlap_case",
    "plaza_scene", "polyline_track", "run_case", "spawn_on_robot_case", "spawned_track", "step_unicycle", "turning_track",
    "visible_head_on_case",
]

FORECAST_STEPS = HORIZON_STEPS
AGENT_RADIUS_M = 0.3  # the crowd's pedestrian radius (CrowdParams)
GOAL_TOLERANCE_M = 0.2  # the cases end this close to the goal


def plaza_scene(size_m: float = 20.0, meters_per_pixel: float = 0.05, blocks: tuple[tuple[float, float, float, float], ...] = ()) -> Scene:
    """A walkable ``size_m`` square; each block (x0, y0, x1, y1) in metres is a non-walkable rectangle (+ its polygon)."""
    n = int(round(size_m / meters_per_pixel))
    walkable = np.ones((n, n), dtype=bool)
    polys = []
    for x0, y0, x1, y1 in blocks:
        c0, c1 = int(round(x0 / meters_per_pixel)), int(round(x1 / meters_per_pixel))
        r0, r1 = int(round(y0 / meters_per_pixel)), int(round(y1 / meters_per_pixel))
        walkable[r0:r1, c0:c1] = False
        polys.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float))
    return Scene("plaza", meters_per_pixel, walkable, tuple(polys))


def polyline_track(points: np.ndarray, speed_mps: float) -> Callable[[float], np.ndarray]:
    """Position at time t of a walker going along ``points`` at ``speed_mps`` (held at the end)."""
    pts = np.asarray(points, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])

    def at(t: float) -> np.ndarray:
        d = np.clip(speed_mps * np.asarray(t, float), 0.0, s[-1])
        return np.stack([np.interp(d, s, pts[:, 0]), np.interp(d, s, pts[:, 1])], axis=-1)

    return at


def turning_track(start: np.ndarray, heading: float, speed: float, straight_s: float, turn_radps: float, turn_s: float) -> Callable[[float], np.ndarray]:
    """Walk straight for ``straight_s``, turn at ``turn_radps`` for ``turn_s``, then straight on (closed form, sampled)."""
    dt = 0.01
    t = np.arange(0.0, 30.0 + dt, dt)
    rate = np.where((t >= straight_s) & (t < straight_s + turn_s), turn_radps, 0.0)
    th = heading + np.concatenate([[0.0], np.cumsum(rate[:-1] * dt)])
    xy = np.asarray(start, float)[None] + np.concatenate([[[0.0, 0.0]], np.cumsum(speed * dt * np.stack([np.cos(th[:-1]), np.sin(th[:-1])], 1), 0)])

    def at(tq: float) -> np.ndarray:
        tq = np.clip(np.asarray(tq, float), 0.0, t[-1])
        return np.stack([np.interp(tq, t, xy[:, 0]), np.interp(tq, t, xy[:, 1])], axis=-1)

    return at


@dataclass
class Case:
    """One analytic case.

    Attributes:
        name: label.
        scene: the static world.
        scenario: robot start, goal, limits, dt.
        truth: per agent, time -> true position.
        modes: per agent, the predicted futures as time -> position functions, with ``probs``.
        probs: per agent, the mode probabilities.
        prediction: ``modes`` (the scripted futures), ``cv`` (constant velocity from the truth) or
            ``static`` (agents predicted to stay put).
        duration_s: closed-loop length.
    """

    name: str
    scene: Scene
    scenario: Scenario
    truth: list[Callable[[float], np.ndarray]]
    modes: list[list[Callable[[float], np.ndarray]]] = field(default_factory=list)
    probs: list[list[float]] = field(default_factory=list)
    prediction: str = "modes"
    duration_s: float = 12.0

    def forecast(self, t_issue: float) -> Forecast:
        m = len(self.truth)
        k = max([len(x) for x in self.modes] + [1]) if self.prediction == "modes" else 1
        future = t_issue + FORECAST_DT_S * np.arange(FORECAST_STEPS + 1)
        traj = np.zeros((m, k, FORECAST_STEPS + 1, 2))
        probs = np.zeros((m, k))
        for i, now in enumerate(self.truth):
            if self.prediction == "modes":
                for j, (mode, p) in enumerate(zip(self.modes[i], self.probs[i])):
                    traj[i, j] = mode(future)
                    probs[i, j] = p
            else:
                pos = now(t_issue)
                vel = (now(t_issue) - now(t_issue - 0.4)) / 0.4 if self.prediction == "cv" else np.zeros(2)
                vel = np.nan_to_num(vel)  # an agent that appeared less than 0.4 s ago: predicted to stay
                traj[i, 0] = pos[None] + (future - t_issue)[:, None] * vel[None]
                probs[i, 0] = 1.0
        return Forecast(traj, probs, np.full(m, AGENT_RADIUS_M), np.ones(m, bool), 0.0, FORECAST_DT_S)


class CaseForecaster(SceneFreeForecaster):
    """Issues a case's scripted forecast at the episode's current time (``clock``); each history row is
    matched to the scripted agent whose true position is nearest its newest point."""

    name = "case"

    def __init__(self, case: Case, clock: Callable[[], float]) -> None:
        self.case, self.clock = case, clock

    def predict(self, history: np.ndarray, scene: SceneContext | None) -> Prediction:
        t = self.clock()
        fc = self.case.forecast(t)
        truth_now = np.array([f(t) for f in self.case.truth]).reshape(-1, 2)
        d = np.linalg.norm(history[:, -1, None, :] - truth_now[None], axis=2)
        rows = np.argmin(np.where(np.isfinite(d), d, np.inf), axis=1)  # absent agents (NaN truth) never match
        return Prediction(np.nan_to_num(fc.trajectories[rows, :, 1:]), fc.probabilities[rows])


def case_tracks(case: Case, params: CrowdParams = CrowdParams()) -> AgentTracks:
    """The scripted agents as logged pedestrian tracks on the simulation grid (history and future margins)."""
    dt = case.scenario.dt_s
    k0 = history_steps_for(dt, params)
    n = int(np.ceil(case.duration_s / dt - 1e-9))
    n_future = int(np.ceil(params.future_s / dt - 1e-9)) + 1
    t = (np.arange(k0 + n + n_future + 1) - k0) * dt
    pos = np.array([[f(tk) for tk in t] for f in case.truth], float).reshape(len(case.truth), len(t), 2)
    classes = np.array(["Pedestrian"] * len(case.truth))
    return AgentTracks(np.arange(len(case.truth)), classes, params.radius_of(classes), pos, k0, dt)


@dataclass
class CaseResult:
    """Closed-loop log. Attributes: times [T], robot [T, 5] (state before each step), agents [T, M, 2],
    commands [T, 2] (as requested), stats (the MPC's ``stats`` dict; {} for other controllers), plans."""

    case: Case
    times: np.ndarray
    robot: np.ndarray
    agents: np.ndarray
    commands: np.ndarray
    stats: dict
    plans: list = field(default_factory=list)

    def surface_distance(self) -> np.ndarray:
        """[T, M] robot-agent surface distance over time."""
        d = np.linalg.norm(self.robot[:, None, :2] - self.agents, axis=2)
        return d - self.case.scenario.robot.radius_m - AGENT_RADIUS_M

    def branch_distance(self, agent: int, mode: int) -> float:
        """Smallest surface distance between the robot and a predicted branch at the same time."""
        pos = self.case.modes[agent][mode](self.times)
        d = np.linalg.norm(self.robot[:, :2] - pos, axis=1)
        return float(d.min() - self.case.scenario.robot.radius_m - AGENT_RADIUS_M)

    def reached_goal(self, tol_m: float = 0.5) -> bool:
        return bool((np.linalg.norm(self.robot[:, :2] - np.asarray(self.case.scenario.goal)[None], axis=1) < tol_m).any())

    def obstacle_clearance(self) -> float:
        """Smallest robot surface distance to non-walkable pixels along the run (m)."""
        from testbed.control.global_path import obstacle_points

        pts = obstacle_points(self.case.scene, self.case.scene.meters_per_pixel)
        d = np.linalg.norm(self.robot[:, None, :2] - pts[None], axis=2).min()
        return float(d - self.case.scenario.robot.radius_m)


def case_episode(case: Case, controller: Controller, record_plans: bool = False, forecaster=None,
                 keep_modes: int = 0) -> Episode:
    """The case's episode in the core, not yet stepped: the case's scripted forecast, or ``forecaster``
    (e.g. the oracle, which then reads the scripted tracks as the log); ``keep_modes`` forecast modes are recorded."""
    sc = case.scenario.with_(duration_s=case.duration_s, goal_tolerance_m=GOAL_TOLERANCE_M)
    config = EpisodeConfig(recorder=RecorderConfig(radius_m=1e6, keep_modes=keep_modes, keep_plans=record_plans))
    world = World(sc, case.scene, LoggedCrowd(case_tracks(case), "replay", CrowdParams(), case.scene), config.recorder,
                  check_start=False)
    fc = forecaster if forecaster is not None else CaseForecaster(case, lambda: world.time_s)
    return Episode(sc, fc, controller, config=config, world=world)


def case_record(case: Case, controller: Controller, forecaster=None):
    """Run the case to its end and return its ``EpisodeRecord`` (arrays in memory), as ``testbed run`` records it."""
    from dataclasses import asdict

    episode = case_episode(case, controller, forecaster=forecaster, keep_modes=RecorderConfig.keep_modes)
    while not episode.done:
        episode.step()
    return episode.record(case.name, {"scenario": {"robot": asdict(case.scenario.robot)}})


def run_case(case: Case, controller: Controller, record_plans: bool = False) -> CaseResult:
    """Closed loop at ``scenario.dt_s`` for ``case.duration_s`` through the episode core (ends within
    0.2 m of the goal)."""
    episode = case_episode(case, controller, record_plans)
    world = episode.world
    while not episode.done:
        episode.step()
    rec, arr = world.recorder, world.recorder.arrays()
    steps = len(rec.commands)
    agents = np.full((steps, len(case.truth), 2), np.nan)
    cols = np.searchsorted(arr["agent_ids"], np.arange(len(case.truth)))
    known = cols < len(arr["agent_ids"])
    agents[:, known] = arr["agent_xy"][:steps, cols[known]]
    plans = [None if p is None or not np.isfinite(p).any() else p for p in arr.get("plans", [])] if record_plans else []
    stats = controller.stats if isinstance(getattr(controller, "stats", None), dict) else {}
    return CaseResult(case, np.asarray(rec.times_s[:steps]), np.asarray(rec.robot[:steps]), agents,
                      np.asarray(rec.requested), stats, plans)


# ---------------------------------------------------------------- the analytic cases
def _scenario(start: tuple[float, float, float], goal: tuple[float, float], **kw) -> Scenario:
    return Scenario(name="case", scene_id="plaza", agent_source="synthetic", robot_start=start, goal=goal, robot=RobotLimits(),
                    goal_tolerance_m=GOAL_TOLERANCE_M, **kw)


def head_on_case(prediction: str = "cv", speed_mps: float = 1.2) -> Case:
    """(1) A pedestrian walks straight at the robot at ``speed_mps``; ``prediction`` is ``cv`` or ``static``."""
    walker = polyline_track(np.array([[16.0, 10.0], [-10.0, 10.0]]), speed_mps)
    return Case(f"head_on_{prediction}", plaza_scene(), _scenario((2.0, 10.0, 0.0), (18.0, 10.0)), [walker], prediction=prediction, duration_s=22.0)


def bimodal_case(p_left: float = 0.5, follow: int = 0) -> Case:
    """(2) A pedestrian walks head-on towards the robot and, about 2.5 m before they would meet, veers 45°
    to one side (mode 0, "left": -y, up the image) or the other (mode 1, "right": +y); probabilities
    (p_left, 1 - p_left); the truth is mode ``follow``. Before the fork both branches block the robot's line."""
    start, heading, speed = np.array([14.0, 10.0]), np.pi, 1.0
    turn = (np.pi / 4) / 0.8
    left = turning_track(start, heading, speed, 4.5, +turn, 0.8)  # heading π -> 5π/4: towards -y
    right = turning_track(start, heading, speed, 4.5, -turn, 0.8)  # heading π -> 3π/4: towards +y
    modes = [left, right]
    return Case(
        f"bimodal_{p_left:.2f}", plaza_scene(), _scenario((3.0, 10.0, 0.0), (18.0, 10.0)),
        [modes[follow]], [modes], [[p_left, 1.0 - p_left]], "modes", 20.0,
    )  # fmt: skip


def obstacle_case() -> Case:
    """(3) The goal is behind a building: a 4 m x 8 m block between start and goal, no agents."""
    scene = plaza_scene(blocks=((8.0, 5.0, 12.0, 15.0),))
    return Case("behind_obstacle", scene, _scenario((3.0, 10.0, 0.0), (17.0, 10.0)), [], prediction="cv", duration_s=30.0)


def overlap_case() -> Case:
    """(4) An agent stands on top of the robot at the start (infeasible clearance constraints)."""
    stand = polyline_track(np.array([[3.2, 10.0], [3.2, 10.0]]), 0.0)
    return Case("overlap", plaza_scene(), _scenario((3.0, 10.0, 0.0), (17.0, 10.0)), [stand], prediction="static", duration_s=2.0)


def wedged_case() -> Case:
    """(8) quad_2's freezing robot, made analytic: two people stand 0.9 m apart across the straight path
    (a 0.3 m gap for a 0.6 m robot). The MPC stops in front of them and, following a global path through
    the gap, would stand there for the rest of the episode; after ``stuck_s`` it plans around them."""
    pair = [polyline_track(np.array([[6.0, y], [6.0, y]]), 0.0) for y in (9.55, 10.45)]
    return Case("wedged", plaza_scene(), _scenario((2.0, 10.0, 0.0), (14.0, 10.0)), pair, prediction="static", duration_s=25.0)


def ending_track(x_m: float, y_end_m: float, speed_mps: float, t_end_s: float) -> Callable[[float], np.ndarray]:
    """An agent moving +y at ``speed_mps`` along x = ``x_m`` whose track ends (NaN) after ``t_end_s`` at ``y_end_m``."""
    def at(t):
        t = np.asarray(t, float)
        p = np.stack([np.full_like(t, x_m), y_end_m - speed_mps * (t_end_s - t)], axis=-1)
        return np.where((t <= t_end_s + 1e-9)[..., None], p, np.nan)

    return at


def spawned_track(start: tuple[float, float], velocity: tuple[float, float], t_spawn_s: float) -> Callable[[float], np.ndarray]:
    """An agent absent (NaN) before ``t_spawn_s``, then at ``start`` moving at constant ``velocity``."""
    def at(t):
        t = np.asarray(t, float)
        p = np.asarray(start, float) + (t - t_spawn_s)[..., None] * np.asarray(velocity, float)
        return np.where((t >= t_spawn_s - 1e-9)[..., None], p, np.nan)

    return at


def biker_track_end_case() -> Case:
    """(5) little_0_001's first at-fault contact, made analytic: the robot starts at rest, a 6 m/s "biker"
    crosses 1.5 m ahead and its track ends 0.3 m past the robot's line, between two 0.4 s forecast
    samples. The oracle used to hold the last sample (1.5 m short), the MPC drove into the gap and hit
    it at t = 1.8 s (before issue 13's fix of ``World.logged_future``)."""
    biker = ending_track(3.5, 10.3, 6.0, 1.9)
    return Case("biker_track_end", plaza_scene(), _scenario((2.0, 10.0, 0.0), (16.0, 10.0)), [biker], prediction="cv", duration_s=20.0)


def spawn_on_robot_case() -> Case:
    """(6) Provably unavoidable: at t = 1 s an agent appears 0.5 m (surface) ahead of the robot, which drives
    at 1 m/s, and runs onto it at 8 m/s; the contact comes 0.06 s later, the robot needs 0.67 s to stop."""
    return Case("spawn_on_robot", plaza_scene(), _scenario((2.0, 10.0, 0.0), (18.0, 10.0)),
                [spawned_track((3.82, 10.0), (-8.0, 0.0), 1.0)], prediction="cv", duration_s=3.0)


def visible_head_on_case() -> Case:
    """(7) Provably avoidable: a pedestrian visible from t = 0, 10 m ahead, walks head-on at 1.2 m/s onto
    a robot that keeps driving (contact after ~4 s; braking at first sight stops it in 0.67 s)."""
    walker = polyline_track(np.array([[12.0, 10.0], [-10.0, 10.0]]), 1.2)
    return Case("visible_head_on", plaza_scene(), _scenario((2.0, 10.0, 0.0), (18.0, 10.0)), [walker], prediction="cv", duration_s=8.0)


def escort_case(fan_rad: float = 0.35, modes: int = 3) -> Case:
    """(8) A pedestrian crosses 1.8 m ahead of the robot at about its pace: it walks +x at 1.1 m/s along y = 6.8,
    starting 2 m to the robot's left; the robot stands at (5, 5) facing its goal 10 m up (+y). Predicted by ``modes``
    constant-velocity modes fanned over ±``fan_rad``, equally likely (cv-noise's kind of forecast); the truth is the
    middle one. Letting it pass costs a short wait; racing it to get round its front carries the robot along with it
    (session 13's SDD escorts)."""
    start = np.array([3.0, 6.8])

    def track(angle: float) -> Callable[[float], np.ndarray]:  # 1.1 m/s along +x turned by ``angle``, 50 m long
        return polyline_track(np.array([start, start + 50.0 * np.array([np.cos(angle), np.sin(angle)])]), 1.1)

    fan = [track(a) for a in np.linspace(-fan_rad, fan_rad, modes)]
    return Case("escort", plaza_scene(), _scenario((5.0, 5.0, np.pi / 2), (5.0, 15.0)), [track(0.0)], [fan],
                [[1.0 / modes] * modes], "modes", 20.0)


def jumping_box_case(t_jump_s: float = 6.0) -> Case:
    """(10) nexus_5_070's kind of contact, made analytic: a box standing 0.9 m (centre) beside the robot's line
    jumps 0.7 m onto it for the three 0.1 s steps between two 0.4 s forecast samples (``t_jump_s`` + 0.1 .. + 0.3 s),
    then back, as SDD's hand-drawn car boxes do. With the default the robot reaches x = 7.6 m at t = 6.2 s, so the
    jump meets it. Every 0.4 s sample shows the box at home: only ``oracle-dense`` is told of the jump."""
    home, away = np.array([8.0, 10.9]), np.array([8.0, 10.2])

    def at(t: float) -> np.ndarray:
        t = np.asarray(t, float)
        jumped = (t > t_jump_s + 0.05) & (t < t_jump_s + 0.35)
        return np.where(jumped[..., None], away, home)

    return Case("jumping_box", plaza_scene(), _scenario((2.0, 10.0, 0.0), (16.0, 10.0)), [at], prediction="cv", duration_s=20.0)
