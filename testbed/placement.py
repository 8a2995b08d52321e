"""Scenario construction helpers, in one place: interaction-rich episode families on any annotated video
(crossings of the local flow, counter-flow and along-flow runs, each anchored on a logged agent), the
circle crossing, the busiest clear line of a scene, and a free standing point."""

from __future__ import annotations

import math
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forecaster.constants import RAW_FPS
from forecaster.data.annotations import resample
from testbed.runs.encounters import CRUISE_SPEED_MPS
from testbed.scenario.spec import Scenario, SyntheticCrowd
from testbed.world.crowd import AgentTracks, tracks_from_annotations
from testbed.world.recorder import segment_distance
from testbed.world.scene import Scene, clearance_map, free_points

MOVING_SPEED_MPS = 0.3


FAMILIES = ("crossing", "counter", "along")


@dataclass(frozen=True)
class LoggedAgents:
    """A video's agents on a 0.4 s grid, for placement. Attributes: positions_m [A, T, 2] (NaN where absent),
    times_s [T], ids [A], classes [A], radius_m [A]; first_s / last_s: the annotated span (on the grid)."""

    positions_m: np.ndarray
    times_s: np.ndarray
    ids: np.ndarray
    classes: np.ndarray
    radius_m: np.ndarray
    first_s: float
    last_s: float

    @property
    def dt_s(self) -> float:
        return float(self.times_s[1] - self.times_s[0]) if len(self.times_s) > 1 else 0.4


def logged_agents(scene_id: str, data, scene: Scene) -> LoggedAgents:
    """The raw annotations of ``scene_id`` resampled at 0.4 s, in metres."""
    from forecaster.data.root import resolve_data_root
    from testbed.world.crowd import CrowdParams
    from testbed.world.sources import cached_annotations

    ann = cached_annotations(scene_id, resolve_data_root(data))
    tracks = resample(ann, 0.4)
    first_s = float(np.ceil(float(ann.frame.min()) / RAW_FPS / 0.4 - 1e-9) * 0.4)
    return LoggedAgents(tracks.positions_px * scene.meters_per_pixel, tracks.times_s, tracks.track_id.astype(int),
                        tracks.label.astype(str), CrowdParams().radius_of(tracks.label), first_s, float(tracks.times_s[-1]))


@dataclass(frozen=True)
class PlacementConfig:
    """How episodes are placed (see ``place_episodes``).

    Attributes:
        length_m: start-goal distance; shorter ones (down to ``min_length_m``) are tried where it does not fit.
        clearance_m: start and goal at least this far from obstacles; the straight line between them keeps
            ``line_clearance_m`` (so the grid planner's path exists: the line itself).
        start_gap_m: no agent within this surface distance of the robot's start at the start time.
        tries: anchor samples tried per family and slot before the family is given up for that slot.
        meet_fraction: the robot's nominal path reaches the anchor after this fraction of its length (range).
        flow_radius_m / flow_window_s: the local dominant flow is taken over agents this near the meeting point.
        anchor_speed_mps: anchors are agents at least this fast at the meeting time.
        min_duration_s: the shortest episode (a shorter recording yields no episode).
    """

    length_m: float = 12.0
    min_length_m: float = 8.0
    clearance_m: float = 0.8
    line_clearance_m: float = 0.5
    start_gap_m: float = 1.0
    tries: int = 60
    meet_fraction: tuple[float, float] = (0.3, 0.6)
    flow_radius_m: float = 6.0
    flow_window_s: float = 4.0
    anchor_speed_mps: float = 0.5
    min_duration_s: float = 12.0


@dataclass(frozen=True)
class Placement:
    """One placed episode. Attributes: slot (index of the slot it fills), family (one of ``FAMILIES``),
    start_s (video time), duration_s, start (x, y, θ) m, goal (x, y) m, flow_rad (the local flow axis),
    anchor_id (the logged agent the nominal path meets), meet_s (episode time of that meeting)."""

    slot: int
    family: str
    start_s: float
    duration_s: float
    start: tuple[float, float, float]
    goal: tuple[float, float]
    flow_rad: float
    anchor_id: int
    meet_s: float

    def signature(self) -> tuple:
        """What makes two placements the same episode: start time, start and goal (to 1 cm)."""
        return (round(self.start_s, 3), *np.round(self.start[:2], 2), *np.round(self.goal, 2))


class PlacementWarning(UserWarning):
    """A slot that could not be placed (skipped; the run goes on and the report counts it)."""


def dominant_flow(velocities: np.ndarray) -> float:
    """Axis (radians, mod π) of the principal eigenvector of Σ v vᵀ over moving agents: the main walking direction."""
    v = velocities[np.linalg.norm(velocities, axis=1) > MOVING_SPEED_MPS]
    if len(v) < 2:
        return 0.0
    w, vec = np.linalg.eigh(v.T @ v)
    axis = vec[:, np.argmax(w)]
    return float(np.arctan2(axis[1], axis[0]))


def _clear(scene: Scene, p: np.ndarray, radius_m: float) -> bool:
    """p and a ring of points at ``radius_m`` around it are walkable."""
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = p + radius_m * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return bool(scene.is_walkable(p[None]).all() and scene.is_walkable(ring).all())


def fit_duration(scene_id: str, agents: LoggedAgents, duration_s: float, min_duration_s: float) -> float:
    """``duration_s``, or the whole annotated span when the recording is shorter (quad_*: 17 s)."""
    span = agents.last_s - agents.first_s
    if span < duration_s:
        duration_s = float(np.floor((span - 0.1) * 10) / 10)
    if duration_s < min_duration_s:
        raise ValueError(f"scene {scene_id}: the recording spans {agents.first_s:.1f}-{agents.last_s:.1f} s, shorter "
                         f"than the shortest episode ({min_duration_s} s): no episode can be placed")
    return duration_s


def place_episodes(scene: Scene, agents: LoggedAgents, n: int, duration_s: float, families: tuple[str, ...] = ("crossing",),
                   fallback: tuple[str, ...] = ("counter", "along"), seed: int = 0,
                   config: PlacementConfig = PlacementConfig()) -> list[Placement]:
    """``n`` slots of interaction-rich episodes on any scene with logged agents, seeded per slot (slot j is the
    same whatever ``n``, so a run can be extended and resumes).

    Each slot is anchored on a logged agent that moves at some time of the recording (so start times fall where
    agents are): the robot's nominal path (straight, at ``CRUISE_SPEED_MPS``; testbed/runs/encounters.py) is
    placed to reach that agent's position at that time, after 30-60 % of its length, in the slot's family:

    * ``crossing``: perpendicular to the local dominant flow (agents within 6 m and 4 s of the meeting);
    * ``counter``: against the anchor's heading (head-on, counter-flow along a corridor);
    * ``along``: with the anchor's heading (along-flow: overtaking or being overtaken).

    Slot j tries ``families[j % len(families)]`` first, then the others and ``fallback`` (their order rotating
    with j, so fallbacks take turns). A placement needs a
    walkable start and goal with clearance, a clear straight line between them (``length_m``, or shorter down to
    ``min_length_m``: corridors), the window inside the annotated span and no agent near the start. A slot that
    fits nowhere is skipped with one ``PlacementWarning``; a scene where no slot fits raises ValueError naming it.
    """
    unknown = sorted(set(families + fallback) - set(FAMILIES))
    if unknown or not families:
        raise ValueError(f"place_episodes: families must be among {FAMILIES}, got {families} + fallback {fallback}")
    duration_s = fit_duration(scene.scene_id, agents, duration_s, config.min_duration_s)
    ctx = _Context(scene, agents, duration_s, config)
    if len(ctx.samples) == 0:
        raise ValueError(f"scene {scene.scene_id}: no agent moves faster than {config.anchor_speed_mps} m/s early enough "
                         f"in the recording ({agents.first_s:.1f}-{agents.last_s:.1f} s): no episode can be placed")
    out, skipped, taken = [], Counter(), set()
    for j in range(n):
        rng = np.random.default_rng([seed, j])
        first = families[j % len(families)]
        rest = [f for f in dict.fromkeys(families + fallback) if f != first]
        order = [first] + rest[j % len(rest):] + rest[:j % len(rest)] if rest else [first]  # fallbacks take turns
        reasons: Counter = Counter()
        placed = next((p for fam in order if (p := ctx.place(j, fam, rng, reasons, taken)) is not None), None)
        if placed is None:
            skipped.update(reasons)
            warnings.warn(PlacementWarning(f"scene {scene.scene_id}: slot {j} skipped: no {'/'.join(order)} episode in "
                                           f"{config.tries} tries each (mostly: {reasons.most_common(1)[0][0]})"), stacklevel=2)
            continue
        out.append(placed)
        taken.add(placed.signature())
    if not out:
        raise ValueError(f"scene {scene.scene_id}: no episode could be placed in any of {n} slots "
                         f"(reasons: {dict(skipped.most_common(3))})")
    return out


class _Context:
    """Per-scene precomputation for ``place_episodes`` (clearance map, velocities, anchor samples)."""

    def __init__(self, scene: Scene, agents: LoggedAgents, duration_s: float, config: PlacementConfig) -> None:
        self.scene, self.agents, self.duration_s, self.c = scene, agents, duration_s, config
        self.clear = clearance_map(scene)
        dt = agents.dt_s
        pos = agents.positions_m
        vel = np.full_like(pos, np.nan)
        if pos.shape[1] > 2:
            vel[:, 1:-1] = (pos[:, 2:] - pos[:, :-2]) / (2 * dt)
        self.pos, self.vel = pos, vel
        speed = np.linalg.norm(vel, axis=2)
        t = agents.times_s[None, :]
        feasible = (t >= agents.first_s + 0.1 * config.min_length_m / CRUISE_SPEED_MPS)
        feasible &= t <= agents.last_s - duration_s + 0.9 * config.length_m / CRUISE_SPEED_MPS
        self.samples = np.argwhere((speed >= config.anchor_speed_mps) & feasible & np.isfinite(speed))

    def place(self, slot: int, family: str, rng: np.random.Generator, reasons: Counter,
              taken: set = frozenset()) -> Placement | None:
        """The slot's first admissible placement that is not an earlier slot's episode again: anchors are
        drawn at random and start times snap to the 0.4 s grid, so two slots can land on the same episode
        (10 % of 125 slots per scene did), which would count one outcome twice in the paired statistics."""
        for _ in range(self.c.tries):
            i, k = self.samples[rng.integers(len(self.samples))]
            d, flow = self._direction(family, int(i), int(k), rng)
            for length in np.linspace(self.c.length_m, self.c.min_length_m, 3):
                p = self._try(slot, family, int(i), int(k), d, flow, float(length), rng, reasons)
                if p is not None and p.signature() in taken:
                    reasons["the same episode as an earlier slot"] += 1
                elif p is not None:
                    return p
        return None

    def _direction(self, family: str, i: int, k: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        v = self.vel[i, k]
        heading = v / np.linalg.norm(v)
        if family == "counter":
            return -heading, float(np.arctan2(v[1], v[0]))
        if family == "along":
            return heading, float(np.arctan2(v[1], v[0]))
        w = int(round(self.c.flow_window_s / self.agents.dt_s))
        pos, vel = self.pos[:, max(k - w, 0):k + w + 1], self.vel[:, max(k - w, 0):k + w + 1]
        near = np.linalg.norm(pos - self.pos[i, k], axis=2) <= self.c.flow_radius_m
        local = vel[near & np.isfinite(vel).all(axis=2)]
        flow = dominant_flow(local) if len(local) >= 3 else float(np.arctan2(v[1], v[0]))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        return sign * np.array([-np.sin(flow), np.cos(flow)]), flow

    def _try(self, slot: int, family: str, i: int, k: int, d: np.ndarray, flow: float, length: float,
             rng: np.random.Generator, reasons: Counter) -> Placement | None:
        a_ = self.agents
        t_abs = float(a_.times_s[k])
        lead = rng.uniform(*self.c.meet_fraction) * length / CRUISE_SPEED_MPS
        t0 = float(np.clip(np.floor((t_abs - lead) / 0.4 + 1e-9) * 0.4, a_.first_s, a_.last_s - self.duration_s))
        t0 = float(np.round(t0, 6))
        lead = t_abs - t0
        if not 0.1 * length <= lead * CRUISE_SPEED_MPS <= 0.9 * length:
            reasons["the meeting falls outside the time window"] += 1
            return None
        a = self.pos[i, k] - d * CRUISE_SPEED_MPS * lead
        b = a + d * length
        if not (_clear(self.scene, a, self.c.clearance_m) and _clear(self.scene, b, self.c.clearance_m)):
            reasons["start or goal not walkable with clearance"] += 1
            return None
        line = a + np.linspace(0.0, 1.0, int(length / 0.2) + 1)[:, None] * (b - a)
        px = np.floor(self.scene.to_pixels(line)).astype(int)
        if np.min(self.clear[px[:, 1], px[:, 0]]) < self.c.line_clearance_m:
            reasons["the straight line hits an obstacle"] += 1
            return None
        k0 = int(round((t0 - a_.times_s[0]) / a_.dt_s))
        now = self.pos[:, k0]
        ok = np.isfinite(now).all(axis=1)
        gap = np.linalg.norm(now[ok] - a, axis=1) - a_.radius_m[ok] - 0.3
        if len(gap) and gap.min() < self.c.start_gap_m:
            reasons["an agent stands at the start"] += 1
            return None
        heading = float(np.arctan2(d[1], d[0]))
        return Placement(slot, family, t0, self.duration_s, (float(a[0]), float(a[1]), heading), (float(b[0]), float(b[1])),
                         flow, int(a_.ids[i]), float(lead))


def placed_scenarios(scene_id: str, data, episodes: int, duration_s: float, families: tuple[str, ...],
                     fallback: tuple[str, ...], seed: int = 0, crowd_mode: str = "replay") -> list[Scenario]:
    """``place_episodes`` on one SDD video as Scenarios named ``<scene>_<slot>_<family>`` (raw annotations)."""
    from testbed.world.scene import load_scene

    scene = load_scene(scene_id, data)
    out = []
    for p in place_episodes(scene, logged_agents(scene_id, data, scene), episodes, duration_s, families, fallback, seed):
        out.append(Scenario(name=f"{scene_id}_{p.slot:03d}_{p.family}", scene_id=scene_id, agent_source="annotations",
                            start_s=p.start_s, duration_s=p.duration_s, robot_start=p.start, goal=p.goal,
                            crowd_mode=crowd_mode, seed=seed + p.slot))
    return out


def circle_crossing(name: str = "circle_crossing", seed: int = 0, duration_s: float = 20.0, crowd_mode: str = "reactive",
                    num_agents: int = 6, plaza_size_m: float = 14.0, controller: str = "mpc") -> Scenario:
    """CrowdNav-style circle crossing on the empty synthetic plaza (the embedded default, no data).

    ``num_agents`` social-force pedestrians start on a 4 m circle and walk to the opposite side
    (the seed changes their angles and speeds); the robot crosses the circle through its centre,
    from 4.5 m below it to 4.5 m above (image rows), so it starts and ends outside the circle.
    """
    c = plaza_size_m / 2.0
    return Scenario(name=name, scene_id="synthetic", agent_source="synthetic", duration_s=duration_s,
                    robot_start=(c, c + 4.5, -math.pi / 2), goal=(c, c - 4.5), crowd_mode=crowd_mode, seed=seed,
                    synthetic=SyntheticCrowd(layout="circle", num_agents=num_agents, radius_m=4.0, plaza_size_m=plaza_size_m),
                    controller=controller)


def standing_point(scene: Scene, tracks: AgentTracks, clearance_m: float = 1.0) -> tuple[float, float]:
    """A walkable point at least ``clearance_m`` from obstacles and 1 m clear of every agent at the start."""
    pts = free_points(scene, clearance_m)
    at0 = tracks.positions_m[:, tracks.history_steps]
    at0 = at0[np.isfinite(at0[:, 0])]
    if len(at0):
        gap = np.linalg.norm(pts[:, None] - at0[None], axis=2).min(axis=1)
        pts = pts[gap > 1.0 + tracks.radius_m.max(initial=0.3)]
    if len(pts) == 0:
        raise ValueError(f"scene {scene.scene_id!r}: no walkable point {clearance_m} m clear of obstacles and agents")
    return float(pts[0, 0]), float(pts[0, 1])


def busiest_line(scene_id: str = "little_0", data: str | Path | None = None, duration_s: float = 20.0,
                 start_s: float | None = None, crowd_mode: str = "replay", controller: str = "straight") -> Scenario:
    """A ready episode on any scene: a clear start and a goal 8-14 m away along a clear straight line,
    the pair chosen (deterministically) where the most moving logged agents pass near the line.
    ``start_s`` None starts at the first annotated frame; ``scene_id='synthetic'`` is the circle crossing."""
    if scene_id == "synthetic":
        return circle_crossing(duration_s=duration_s, crowd_mode=crowd_mode, controller=controller)
    from forecaster.data.root import resolve_data_root
    from testbed.world.scene import load_scene
    from testbed.world.sources import cached_annotations

    root = resolve_data_root(data)
    scene = load_scene(scene_id, root)
    ann = cached_annotations(scene_id, root)
    start_s = float(ann.frame.min()) / RAW_FPS if start_s is None else float(start_s)
    tracks = tracks_from_annotations(ann, scene.meters_per_pixel, start_s, duration_s, 0.4)
    at0 = tracks.positions_m[:, tracks.history_steps]
    at0 = at0[np.isfinite(at0[:, 0])]
    window = tracks.positions_m[:, tracks.history_steps:]
    moving = np.linalg.norm(np.diff(window, axis=1), axis=2) > 0.3 * 0.4  # parked cars are not traffic
    traffic = window[:, 1:][moving]
    clear = clearance_map(scene)
    pts = free_points(scene, 1.0, max_points=300)
    pts = pts[np.random.default_rng(0).permutation(len(pts))]  # candidates spread over the scene, not row by row
    best, best_score = None, -1
    for s in pts[:60]:
        if len(at0) and np.min(np.linalg.norm(at0 - s, axis=1)) < 2.5:
            continue
        d = np.linalg.norm(pts - s, axis=1)
        for g in pts[(d > 8.0) & (d < 14.0)][:40]:
            line = s + np.linspace(0, 1, 60)[:, None] * (g - s)
            px = np.floor(scene.to_pixels(line)).astype(int)
            if np.min(clear[px[:, 1], px[:, 0]]) < 0.6:
                continue
            score = int(np.sum(segment_distance(traffic, s, g) < 2.0)) if len(traffic) else 0
            if score > best_score:
                best, best_score = (s, g), score
    if best is None:
        raise ValueError(f"busiest_line: no clear start/goal pair found in scene {scene_id!r}")
    s, g = best
    heading = float(np.arctan2(g[1] - s[1], g[0] - s[0]))
    return Scenario(name=f"{scene_id}_default", scene_id=scene_id, start_s=start_s, duration_s=duration_s,
                    robot_start=(float(s[0]), float(s[1]), heading), goal=(float(g[0]), float(g[1])),
                    crowd_mode=crowd_mode, controller=controller)
