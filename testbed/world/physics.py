"""The pymunk world of one episode: the robot, the crowd's discs, the static obstacles, and contact events.

Everything in the space is kinematic and every shape is a sensor: bodies move exactly where
the unicycle model and the crowd put them (velocity = (next − current) / dt, never written
positions), and pymunk only reports contacts (``begin`` / ``separate`` handlers), it never
pushes anything. In pymunk 7 (Munk2D) kinematic–kinematic and kinematic–static sensor pairs
do fire these handlers (tests/testbed/test_world_contacts.py checks onsets against analytic
times). Shape filters let only robot–agent and robot–obstacle pairs reach the narrow phase.

Collisions are found at the positions at the end of each step, so an onset is reported at
the first step end at which the discs overlap: at most one step after the analytic time.
Obstacles are the scene's polygons as boundary segments; the robot's centre inside an
obstacle (the scene's mask) also counts as contact, so a contact cannot end by driving
through a wall. All obstacles together are one contact partner (``agent_id`` −1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymunk

from testbed.control.base import ControlObservation
from testbed.world.contacts import AT_FAULT_SPEED_MPS, Contact
from testbed.world.crowd import AgentSnapshot, Crowd
from testbed.world.recorder import Recorder, RecorderConfig
from testbed.world.robot import RobotState, clip_command, step_unicycle
from testbed.scenario.spec import Scenario
from testbed.world.scene import Scene

ROBOT_TYPE, AGENT_TYPE, OBSTACLE_TYPE = 1, 2, 3  # pymunk collision types
CAT_ROBOT, CAT_AGENT, CAT_OBSTACLE = 0b001, 0b010, 0b100  # shape-filter categories
OBSTACLE_KEY = ("obstacle", -1)


@dataclass(frozen=True)
class StepResult:
    """What one ``World.step`` did.

    Attributes:
        time_s: episode time after the step; step_index: steps done so far.
        v, omega: the command actually applied (after clip_command); requested_v, requested_omega: as asked.
        clipped: whether the limits changed the command.
        contact_onsets: contacts that began in this step; contact_ends: contacts that ended (``end_s`` set).
        min_dist_agents_m: surface distance (radii subtracted) to the nearest agent, inf if none.
        min_dist_obstacles_m: surface distance to the nearest obstacle (negative inside), inf if none.
        nearest_agent_id: id of that agent, −1 if none.
        in_contact: any contact active after the step.
    """

    time_s: float
    step_index: int
    v: float
    omega: float
    requested_v: float
    requested_omega: float
    clipped: bool
    contact_onsets: tuple[Contact, ...]
    contact_ends: tuple[Contact, ...]
    min_dist_agents_m: float
    min_dist_obstacles_m: float
    nearest_agent_id: int
    in_contact: bool

    @property
    def command(self) -> tuple[float, float]:
        return self.v, self.omega


def _wrap(a: float) -> float:
    return float(math.atan2(math.sin(a), math.cos(a)))


def _sample(arr: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Linear interpolation of arr [N, T, 2] at fractional indices f [S] -> [N, S, 2]; NaN outside."""
    n, t = arr.shape[:2]
    lo = np.floor(f + 1e-9).astype(int)
    w = f - lo
    w[np.abs(w) < 1e-9] = 0.0
    ok = (lo >= 0) & (lo < t) & ((w == 0) | (lo + 1 < t))
    a = arr[:, np.clip(lo, 0, t - 1)]
    b = arr[:, np.clip(lo + 1, 0, t - 1)]
    wb = w[None, :, None]
    out = np.where(wb == 0, a, a * (1 - wb) + b * wb)
    out[:, ~ok] = np.nan
    return out


class World:
    """One episode's simulation: ``step(v, ω)`` advances robot and crowd by ``scenario.dt_s``.

    Build it with ``make_world(scenario, data)`` (testbed.world.sources); this constructor takes a
    ready scene and crowd (tests use it with scripted tracks). Every step is written to
    ``self.recorder``. Raises ValueError for a robot start inside an obstacle or an agent, or a
    goal off the walkable area (``check_start=False`` skips these checks, for analytic cases).
    """

    def __init__(self, scenario: Scenario, scene: Scene, crowd: Crowd, recorder: RecorderConfig = RecorderConfig(),
                 check_start: bool = True) -> None:
        self.scenario, self.scene, self.crowd = scenario, scene, crowd
        self.dt_s = float(scenario.dt_s)
        self.num_steps = int(math.ceil(scenario.duration_s / self.dt_s - 1e-9))
        self.robot = RobotState(*map(float, scenario.robot_start))
        self.step_index = 0
        self.clipped_count = 0
        self._radius = float(scenario.robot.radius_m)
        self._k0 = int(crowd.history_steps)
        self._rows = {int(i): r for r, i in enumerate(crowd.ids)}
        self._trace = np.full((len(crowd.ids), self._k0 + self.num_steps + 1, 2), np.nan)
        if self._k0:
            self._trace[:, : self._k0] = crowd.history_prefix()
        self._trace[:, self._k0] = crowd.positions
        self._vel = np.where(np.isfinite(crowd.positions), crowd.velocities, np.nan)
        self._build_space()
        if check_start:  # analytic cases may start the robot inside an agent on purpose
            self._validate()
        self._active: set[tuple[str, int]] = set()
        self._last = self._distances()
        self.recorder = Recorder({int(i): str(c) for i, c in zip(crowd.ids, crowd.classes)},
                                 {int(i): float(r) for i, r in zip(crowd.ids, crowd.radius_m)}, recorder,
                                 path=(tuple(scenario.robot_start[:2]), tuple(scenario.goal)))
        self._record_state()

    # ----- pymunk -------------------------------------------------------------------------
    def _build_space(self) -> None:
        self.space = space = pymunk.Space()
        self._touch: dict[tuple[str, int], int] = {}
        self._key: dict[pymunk.Shape, tuple[str, int]] = {}
        self._bodies: dict[int, tuple[pymunk.Body, pymunk.Shape]] = {}
        self._robot_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._robot_body.position = (self.robot.x_m, self.robot.y_m)
        self._robot_shape = pymunk.Circle(self._robot_body, self._radius)
        self._setup(self._robot_shape, ROBOT_TYPE, CAT_ROBOT, CAT_AGENT | CAT_OBSTACLE)
        space.add(self._robot_body, self._robot_shape)
        for i, poly in enumerate(self.scene.obstacles):
            p = np.asarray(poly, float)
            for a, b in zip(p, np.roll(p, -1, axis=0)):
                seg = pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0)
                self._setup(seg, OBSTACLE_TYPE, CAT_OBSTACLE, CAT_ROBOT)
                self._key[seg] = ("obstacle", i)
                space.add(seg)
        self._query = pymunk.ShapeFilter(categories=CAT_ROBOT, mask=CAT_OBSTACLE)
        self._query_radius_m = float(np.hypot(self.scene.width_m, self.scene.height_m)) + 1e3
        for other in (AGENT_TYPE, OBSTACLE_TYPE):
            space.on_collision(ROBOT_TYPE, other, begin=self._on_begin, separate=self._on_separate)
        for row in np.flatnonzero(self.crowd.present):
            self._add_agent(int(row), self.crowd.positions[row])

    @staticmethod
    def _setup(shape: pymunk.Shape, ctype: int, cat: int, mask: int) -> None:
        shape.sensor = True
        shape.collision_type = ctype
        shape.filter = pymunk.ShapeFilter(categories=cat, mask=mask)

    def _partner(self, arb: pymunk.Arbiter) -> tuple[str, int] | None:
        a, b = arb.shapes
        return self._key.get(b if a is self._robot_shape else a)

    def _on_begin(self, arb: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        key = self._partner(arb)
        if key is not None:
            self._touch[key] = self._touch.get(key, 0) + 1

    def _on_separate(self, arb: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        key = self._partner(arb)
        if key is not None and key in self._touch:
            self._touch[key] -= 1
            if self._touch[key] <= 0:
                del self._touch[key]

    def _add_agent(self, row: int, xy: np.ndarray) -> None:
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = (float(xy[0]), float(xy[1]))  # a new body is placed once, then only driven by velocity
        shape = pymunk.Circle(body, float(self.crowd.radius_m[row]))
        self._setup(shape, AGENT_TYPE, CAT_AGENT, CAT_ROBOT)
        self._key[shape] = ("agent", row)
        self._bodies[row] = (body, shape)
        self.space.add(body, shape)

    def _remove_agent(self, row: int) -> None:
        body, shape = self._bodies.pop(row)
        self.space.remove(shape, body)  # fires separate if it was touching the robot
        del self._key[shape]

    def body_positions(self) -> dict[int, np.ndarray]:
        """Agent id -> position of its pymunk body (for checks that the physics matches the crowd)."""
        return {int(self.crowd.ids[r]): np.array(b.position) for r, (b, _) in self._bodies.items()}

    # ----- validation ----------------------------------------------------------------------
    def _validate(self) -> None:
        sc, scene = self.scenario, self.scene
        start = np.array(sc.robot_start[:2], float)
        where = f"scene {scene.scene_id!r} ({scene.width_m:.1f} x {scene.height_m:.1f} m)"
        if not bool(scene.is_walkable(start)):
            raise ValueError(f"Scenario {sc.name!r}: robot_start {tuple(sc.robot_start)} is inside an obstacle or off the "
                             f"walkable area of {where}; expected a walkable point")
        d_ob = self._obstacle_distance(start)[0]
        if d_ob < 0:
            raise ValueError(f"Scenario {sc.name!r}: robot_start {tuple(sc.robot_start)} puts the robot disc (radius "
                             f"{self._radius} m) inside an obstacle of {where} (surface distance {d_ob:.2f} m); expected "
                             f"a start at least robot.radius_m from every obstacle")
        if not bool(scene.is_walkable(np.array(sc.goal, float))):
            raise ValueError(f"Scenario {sc.name!r}: goal {tuple(sc.goal)} is off the walkable area of {where}; "
                             f"expected a walkable point")
        present = np.flatnonzero(self.crowd.present)
        if present.size:
            gap = np.linalg.norm(self.crowd.positions[present] - start, axis=1) - self.crowd.radius_m[present] - self._radius
            j = int(np.argmin(gap))
            if gap[j] < 0:
                r = present[j]
                raise ValueError(f"Scenario {sc.name!r}: robot_start {tuple(sc.robot_start)} overlaps agent "
                                 f"{int(self.crowd.ids[r])} ({self.crowd.classes[r]}) at start_s={sc.start_s} (surface "
                                 f"distance {gap[j]:.2f} m); expected a start clear of every agent")

    # ----- geometry ------------------------------------------------------------------------
    def _inside_obstacle(self, xy: np.ndarray) -> bool:
        h, w = self.scene.shape_px
        px = np.floor(self.scene.to_pixels(xy)).astype(int)
        return bool(0 <= px[0] < w and 0 <= px[1] < h and not self.scene.walkable[px[1], px[0]])

    def _obstacle_distance(self, xy: np.ndarray) -> tuple[float, np.ndarray | None, int]:
        """(signed surface distance of the robot disc at xy, nearest obstacle point, polygon index)."""
        if not self.scene.obstacles:
            return math.inf, None, -1
        q = self.space.point_query_nearest((float(xy[0]), float(xy[1])), self._query_radius_m, self._query)
        if q is None:
            return math.inf, None, -1
        d = -q.distance if self._inside_obstacle(xy) else q.distance
        return float(d - self._radius), np.array(q.point), self._key.get(q.shape, OBSTACLE_KEY)[1]

    def _distances(self) -> tuple[float, int, float]:
        pos = self.robot.position
        present = np.flatnonzero(self.crowd.present)
        d_ag, nearest = math.inf, -1
        if present.size:
            gap = np.linalg.norm(self.crowd.positions[present] - pos, axis=1) - self.crowd.radius_m[present] - self._radius
            j = int(np.argmin(gap))
            d_ag, nearest = float(gap[j]), int(self.crowd.ids[present[j]])
        return d_ag, nearest, self._obstacle_distance(pos)[0]

    def surface_distances(self) -> tuple[float, float]:
        """(nearest agent, nearest obstacle) surface distance now, inf when there is none."""
        return self._last[0], self._last[2]

    # ----- stepping ------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return round(self.step_index * self.dt_s, 9)

    @property
    def done(self) -> bool:
        return self.step_index >= self.num_steps

    @property
    def goal_distance_m(self) -> float:
        return float(np.hypot(*(self.robot.position - np.asarray(self.scenario.goal, float))))

    def step(self, v: float, omega: float) -> StepResult:
        """Clip and apply (v, ω) for one step, move the crowd, run pymunk, report contacts and distances."""
        if self.done:
            raise RuntimeError(f"Scenario {self.scenario.name!r}: the episode is over after {self.num_steps} steps "
                               f"({self.scenario.duration_s} s)")
        dt = self.dt_s
        prev = self.robot
        vc, wc, clipped = clip_command(self.scenario.robot, prev, float(v), float(omega), dt)
        nxt = step_unicycle(prev, vc, wc, dt)
        before = self.crowd.present.copy()
        old = self.crowd.positions.copy()
        heading = np.array([math.cos(prev.theta_rad), math.sin(prev.theta_rad)])
        self.crowd.advance(prev.position, self._radius, prev.v_mps * heading)
        pos, after = self.crowd.positions, self.crowd.present
        for row in np.flatnonzero(before & ~after):
            self._remove_agent(int(row))
        for row in np.flatnonzero(~before & after):
            self._add_agent(int(row), pos[row])
        for row in np.flatnonzero(before & after):
            body = self._bodies[int(row)][0]
            bx, by = body.position
            body.velocity = ((pos[row, 0] - bx) / dt, (pos[row, 1] - by) / dt)
        rx, ry = self._robot_body.position
        self._robot_body.velocity = ((nxt.x_m - rx) / dt, (nxt.y_m - ry) / dt)
        self.space.step(dt)
        self.robot = nxt
        self.step_index += 1
        self.clipped_count += int(clipped)
        self._trace[:, self._k0 + self.step_index] = pos
        self._vel = np.where((before & after)[:, None], (pos - old) / dt, np.where(after[:, None], 0.0, np.nan))
        robot_vel = (nxt.position - prev.position) / dt
        onsets, ends = self._update_contacts(abs(vc), robot_vel)
        self._last = self._distances()
        res = StepResult(self.time_s, self.step_index, vc, wc, float(v), float(omega), bool(clipped), onsets, ends,
                         self._last[0], self._last[2], self._last[1], bool(self._active))
        self.recorder.record_command((vc, wc), (float(v), float(omega)), bool(clipped))
        self._record_state()
        return res

    def _record_state(self) -> None:
        rows = np.flatnonzero(self.crowd.present)
        self.recorder.record_state(self.time_s, self.robot, self._last[0], self._last[2], self.crowd.ids[rows],
                                   self.crowd.positions[rows])

    @property
    def reached_goal(self) -> bool:
        """The one definition of "goal reached": the robot's centre within ``goal_tolerance_m`` of the goal."""
        return self.goal_distance_m <= self.scenario.goal_tolerance_m

    def _update_contacts(self, speed: float, robot_vel: np.ndarray) -> tuple[tuple[Contact, ...], tuple[Contact, ...]]:
        active = {k for k, c in self._touch.items() if c > 0 and k[0] == "agent"}
        touched = sorted(k[1] for k, c in self._touch.items() if c > 0 and k[0] == "obstacle")
        if touched or self._inside_obstacle(self.robot.position):
            active.add(OBSTACLE_KEY)
        onsets = tuple(self._onset(k, speed, robot_vel, touched) for k in sorted(active - self._active))
        for c in onsets:
            self.recorder.contact_began(c)
        ends = []
        for k in sorted(self._active - active):
            kind, agent_id = k[0], (int(self.crowd.ids[k[1]]) if k[0] == "agent" else -1)
            ended = self.recorder.contact_ended(kind, agent_id, self.time_s)
            if ended is not None:
                ends.append(ended)
        self._active = active
        return onsets, tuple(ends)

    def _onset(self, key: tuple[str, int], speed: float, robot_vel: np.ndarray, touched: list[int]) -> Contact:
        here = self.robot.position
        if key[0] == "agent":
            row = key[1]
            target = self._trace[row, self._k0 + self.step_index]
            if not np.all(np.isfinite(target)):  # the agent just left: its last simulated position
                target = self._trace[row, self._k0 + self.step_index - 1]
            agent_id, cls, index = int(self.crowd.ids[row]), str(self.crowd.classes[row]), -1
        else:
            _, target, index = self._obstacle_distance(here)
            index = touched[0] if touched else index
            target = here if target is None else target
            agent_id, cls = -1, "obstacle"
        rel = np.asarray(target, float) - here
        bearing = _wrap(math.atan2(rel[1], rel[0]) - self.robot.theta_rad) if np.any(rel != 0) else 0.0
        at_fault = bool(speed > AT_FAULT_SPEED_MPS and float(robot_vel @ rel) > 0)
        return Contact(self.time_s, key[0], agent_id, cls, float(speed), bearing, at_fault, None, index)

    # ----- what others see -----------------------------------------------------------------
    def _rows_of(self, ids: np.ndarray) -> np.ndarray:
        try:
            return np.array([self._rows[int(i)] for i in np.asarray(ids).ravel()], dtype=int)
        except KeyError as exc:
            raise KeyError(f"agent id {exc.args[0]} is not in this episode's crowd") from None

    def agents_now(self) -> AgentSnapshot:
        rows = np.flatnonzero(self.crowd.present)
        c = self.crowd
        return AgentSnapshot(c.ids[rows].astype(int), c.positions[rows].copy(), np.nan_to_num(self._vel[rows]),
                             c.radius_m[rows].copy(), c.classes[rows].copy(), np.asarray(c.reacting)[rows].copy())

    def histories(self, ids: np.ndarray, steps: int = 8, dt_s: float = 0.4) -> np.ndarray:
        """float [N, steps, 2] metres, oldest first, ending now, as simulated (NaN where absent; log before the start)."""
        rows = self._rows_of(ids)
        f = (self._k0 + self.step_index) - (steps - 1 - np.arange(steps)) * (dt_s / self.dt_s)
        return _sample(self._trace[rows], f)

    def logged_future(self, ids: np.ndarray, steps: int = 12, dt_s: float = 0.4) -> np.ndarray:
        """float [N, steps, 2]: the log's positions dt_s, 2·dt_s, ... after now (NaN past the log's end;
        all NaN for synthetic agents, whose social-force future is not known in advance).

        A track that ends between two samples gets its last logged position at the first sample
        past its end: otherwise the future would stop up to ``dt_s`` short of where the agent leaves
        (a 5 m/s biker: 1.5 m; the oracle, which holds the last sample, then hit it, issue 13)."""
        rows = self._rows_of(ids)
        span = int(math.ceil(steps * dt_s / self.dt_s - 1e-9)) + 1
        grid = self.crowd.logged(self.step_index + np.arange(span + 1))[rows]
        ratio = dt_s / self.dt_s
        out = _sample(grid, np.arange(1, steps + 1) * ratio)
        gap = ~np.isfinite(out[..., 0])
        for r in np.flatnonzero(gap.any(axis=1) & np.isfinite(grid[:, 0, 0])):
            g = int(np.argmax(gap[r]))  # the first missing sample
            run_end = int(np.argmax(~np.isfinite(grid[r, :, 0]))) - 1  # the track's last step from now on
            if g * ratio + 1e-9 < run_end < (g + 1) * ratio:  # it ended strictly between samples g-1 and g
                out[r, g] = grid[r, run_end]
        return out

    def observation_slots(self) -> np.ndarray:
        """int [max_observed_agents]: ids of the present agents nearest first (surface distance), −1 padded."""
        m = self.scenario.max_observed_agents
        snap_rows = np.flatnonzero(self.crowd.present)
        gap = np.linalg.norm(self.crowd.positions[snap_rows] - self.robot.position, axis=1) - self.crowd.radius_m[snap_rows]
        order = snap_rows[np.argsort(gap, kind="stable")][:m]
        out = np.full(m, -1, dtype=int)
        out[: len(order)] = self.crowd.ids[order]
        return out

    def control_observation(self) -> ControlObservation:
        """Nearest agents first in ``max_observed_agents`` slots; empty slots NaN (radius 0)."""
        slots = self.observation_slots()
        m = len(slots)
        pos, vel, rad = np.full((m, 2), np.nan), np.full((m, 2), np.nan), np.zeros(m)
        used = slots >= 0
        if used.any():
            rows = self._rows_of(slots[used])
            pos[used], rad[used] = self.crowd.positions[rows], self.crowd.radius_m[rows]
            vel[used] = np.nan_to_num(self._vel[rows])
        return ControlObservation(self.time_s, self.robot.as_array(), np.asarray(self.scenario.goal, float), pos, vel, rad,
                                  slots)
