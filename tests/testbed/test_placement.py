"""Episode placement on any scene: crossings of the local flow, counter-/along-flow runs in a corridor,
skipped slots (a warning and a count, never an error), a clear error for a scene with no episode, and
every annotated video of the data root."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from testbed.placement import LoggedAgents, PlacementConfig, PlacementWarning, dominant_flow, place_episodes
from testbed.runs.encounters import CRUISE_SPEED_MPS, find_encounters
from testbed.world.scene import Scene, obstacles_from_mask

MPP = 0.1
BAND = (5.0, 12.0)  # the corridor: walkable for 5 <= y < 12 m (7 m wide), 40 m long


def corridor() -> Scene:
    walkable = np.zeros((170, 400), bool)
    walkable[int(BAND[0] / MPP):int(BAND[1] / MPP)] = True
    polys, mask = obstacles_from_mask(walkable, MPP)
    return Scene("corridor", MPP, mask, polys, None)


def corridor_agents(lanes=((7.0, 1.2), (10.0, -1.2)), duration_s: float = 60.0, every_s: float = 3.0) -> LoggedAgents:
    """Pedestrians walking along the corridor in lanes (y, vx), one entering every ``every_s`` per lane."""
    t = np.round(np.arange(0.0, duration_s + 1e-9, 0.4), 6)
    tracks = []
    for y, vx in lanes:
        for t_on in np.arange(-30.0, duration_s, every_s):
            x = (0.5 if vx > 0 else 39.5) + vx * (t - t_on)
            pos = np.where(((x > 0.5) & (x < 39.5))[:, None], np.c_[x, np.full_like(t, y)], np.nan)
            tracks.append(pos)
    n = len(tracks)
    return LoggedAgents(np.stack(tracks), t, np.arange(n), np.array(["Pedestrian"] * n), np.full(n, 0.3), 0.0, float(t[-1]))


def _encounters_of(p, agents: LoggedAgents) -> list:
    k0 = int(round(p.start_s / 0.4))
    k1 = k0 + int(round(p.duration_s / 0.4))
    xy = np.transpose(agents.positions_m[:, k0:k1 + 1], (1, 0, 2))
    times = agents.times_s[k0:k1 + 1] - p.start_s
    return find_encounters(times, np.array(p.start[:2]), np.array(p.goal), CRUISE_SPEED_MPS, 0.3, agents.ids,
                           agents.classes, agents.radius_m, xy)


def test_dominant_flow_axis():
    rng = np.random.default_rng(0)
    v = np.c_[rng.choice([-1.2, 1.2], 200), rng.normal(0, 0.1, 200)]  # people walk both ways along x
    assert abs(np.sin(dominant_flow(v))) < 0.1
    v = v[:, ::-1]
    assert abs(np.cos(dominant_flow(v))) < 0.1


def test_corridor_yields_counter_and_along_flow_runs_with_encounters():
    """A 7 m corridor has no room for a crossing (>= 8 m plus clearance): every slot falls back to a
    counter-flow or along-flow run along the corridor, each meeting its anchor agent."""
    scene, agents = corridor(), corridor_agents()
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlacementWarning)  # no slot may be skipped here
        placed = place_episodes(scene, agents, 12, 18.0, families=("crossing",), fallback=("counter", "along"), seed=0)
    assert len(placed) == 12
    assert {p.family for p in placed} == {"counter", "along"}
    for p in placed:
        a, b = np.array(p.start[:2]), np.array(p.goal)
        assert scene.is_walkable(np.stack([a, b])).all()
        assert BAND[0] < a[1] < BAND[1] and BAND[0] < b[1] < BAND[1]
        assert abs(np.cos(p.start[2])) > 0.99  # along the corridor
        assert 0.0 <= p.start_s and p.start_s + p.duration_s <= agents.last_s
        assert any(e.agent_id == p.anchor_id for e in _encounters_of(p, agents))
    again = place_episodes(scene, agents, 12, 18.0, families=("crossing",), fallback=("counter", "along"), seed=0)
    assert again == placed  # seeded
    assert place_episodes(scene, agents, 5, 18.0, families=("crossing",), seed=0) == placed[:5]  # slot j is slot j


def test_crossings_on_a_plaza_are_perpendicular_to_the_flow():
    walkable = np.ones((300, 400), bool)
    polys, mask = obstacles_from_mask(walkable, MPP)
    scene = Scene("plaza", MPP, mask, polys, None)
    agents = corridor_agents(lanes=((12.0, 1.2), (16.0, -1.2)))
    placed = place_episodes(scene, agents, 8, 18.0, families=("crossing",), fallback=(), seed=1)
    assert len(placed) == 8 and {p.family for p in placed} == {"crossing"}
    lengths = [np.linalg.norm(np.array(p.goal) - p.start[:2]) for p in placed]
    for p in placed:
        assert abs(np.sin(p.start[2])) > 0.98  # flow along x: the robot crosses along y
    assert all(8.0 - 1e-9 <= x <= 12.0 + 1e-9 for x in lengths) and sum(abs(x - 12.0) < 1e-9 for x in lengths) >= 4


def test_a_slot_that_cannot_be_placed_is_a_warning_and_a_count():
    """Agents in a lane 0.3 m from the wall cannot anchor a run (no clearance at start or goal): with one try
    per slot, slots drawing such an anchor are skipped with one warning each; the others are placed."""
    scene = corridor()
    agents = corridor_agents(lanes=((8.5, 1.2), (5.3, 1.2)))
    cfg = PlacementConfig(tries=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PlacementWarning)
        placed = place_episodes(scene, agents, 16, 18.0, families=("counter",), fallback=(), seed=0, config=cfg)
    skipped = [w for w in caught if issubclass(w.category, PlacementWarning)]
    assert 0 < len(skipped) < 16 and len(placed) + len(skipped) == 16
    assert all("corridor: slot" in str(w.message) and "skipped" in str(w.message) for w in skipped)
    assert {p.slot for p in placed}.isdisjoint({int(str(w.message).split("slot ")[1].split()[0]) for w in skipped})


def test_a_scene_with_no_episode_is_one_clear_error():
    with pytest.raises(ValueError, match="scene corridor: no episode could be placed in any of 4 slots"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PlacementWarning)
            place_episodes(corridor(), corridor_agents(), 4, 18.0, families=("crossing",), fallback=(), seed=0)
    still = corridor_agents(lanes=((8.0, 0.0),))
    with pytest.raises(ValueError, match="scene corridor: no agent moves"):
        place_episodes(corridor(), still, 4, 18.0)
    short = LoggedAgents(*[getattr(corridor_agents(duration_s=8.0), f) for f in
                           ("positions_m", "times_s", "ids", "classes", "radius_m", "first_s", "last_s")])
    with pytest.raises(ValueError, match="shorter than the shortest episode"):
        place_episodes(corridor(), short, 4, 18.0)


def test_no_two_slots_are_the_same_episode():
    """Start times snap to 0.4 s and anchors are drawn at random: on a short corridor recording with few anchors
    many slots would repeat an earlier slot's episode (and count one outcome twice); each slot is unique."""
    from testbed import placement

    scene, agents = corridor(), corridor_agents(duration_s=20.0, every_s=10.0)
    placed = place_episodes(scene, agents, 40, 18.0, families=("counter",), fallback=("along",), seed=0)
    signatures = [p.signature() for p in placed]
    assert len(set(signatures)) == len(signatures) == 40
    # without the check the same draws repeat episodes: the test's scene is one where that happens
    orig = placement._Context.place
    placement._Context.place = lambda self, slot, family, rng, reasons, taken=frozenset(): orig(self, slot, family, rng, reasons)
    try:
        unchecked = [p.signature() for p in place_episodes(scene, agents, 40, 18.0, families=("counter",),
                                                           fallback=("along",), seed=0)]
    finally:
        placement._Context.place = orig
    assert len(set(unchecked)) < len(unchecked)
