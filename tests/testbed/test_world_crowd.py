"""The crowd: replay fidelity, histories and logged futures, reactive avoidance, synthetic crowd, determinism."""

from __future__ import annotations

import json

import numpy as np
import pytest

from testbed.bench import simulate_only
from testbed.runs.episode import Episode
from testbed.world.crowd import CrowdParams
from testbed.world.sources import make_world
from testbed.placement import circle_crossing
from testbed.world.social_force import SocialForceParams, interaction


def drive(world, v: float = 1.0, omega: float = 0.0) -> np.ndarray:
    d = []
    while not world.done:
        d.append(world.step(v, omega).min_dist_agents_m)
    return np.array(d)


def test_histories_and_logged_future_on_the_grid(scripted_world, walker):
    ws = [walker((10.0, 2.0), (0.5, 0.0)), walker((3.0, 3.0), (0.0, 1.0), t_on=-1.0, t_off=2.0)]
    world = scripted_world(ws, robot_start=(10.0, 15.0, 0.0), duration_s=4.0)
    h = world.histories([100, 101])
    assert h.shape == (2, 8, 2)
    t_hist = (np.arange(8) - 7) * 0.4  # -2.8 .. 0: the log before the start
    assert np.allclose(h[0], np.stack([10.0 + 0.5 * t_hist, np.full(8, 2.0)], axis=1))
    present = t_hist >= -1.0 - 1e-9
    assert np.isnan(h[1, ~present]).all() and np.allclose(h[1, present, 1], 3.0 + t_hist[present])
    f = world.logged_future([100, 101])
    t_fut = np.arange(1, 13) * 0.4
    assert np.allclose(f[0, :, 0], 10.0 + 0.5 * t_fut)
    assert np.isfinite(f[1, :5, 0]).all() and np.isnan(f[1, 5:]).all()  # its log ends at 2.0 s
    for _ in range(10):
        world.step(0.0, 0.0)
    assert np.allclose(world.histories([100])[0, -1], [10.5, 2.0])
    with pytest.raises(KeyError, match="agent id 7"):
        world.histories([7])


@pytest.mark.parametrize("dt", [0.15, 0.4, 0.05])
def test_histories_interpolate_when_the_step_does_not_divide_0_4(scripted_world, walker, dt):
    world = scripted_world([walker((10.0, 2.0), (0.5, 0.25))], robot_start=(10.0, 15.0, 0.0), duration_s=3.0, dt_s=dt)
    for _ in range(7):
        world.step(0.0, 0.0)
    now = world.time_s
    t = now + (np.arange(8) - 7) * 0.4
    assert np.allclose(world.histories([100])[0], np.stack([10.0 + 0.5 * t, 2.0 + 0.25 * t], axis=1))
    tf = now + np.arange(1, 13) * 0.4
    assert np.allclose(world.logged_future([100])[0], np.stack([10.0 + 0.5 * tf, 2.0 + 0.25 * tf], axis=1))


def test_histories_follow_what_was_simulated(scripted_world, walker):
    """Reactive deviations show in the histories; the log stays in logged_future."""
    world = scripted_world([walker((9.0, 10.2))], robot_start=(5.0, 10.0, 0.0), duration_s=5.0, mode="reactive")
    for _ in range(world.num_steps):
        world.step(1.0, 0.0)
    h = world.histories([100])[0]
    assert np.max(np.linalg.norm(h - [9.0, 10.2], axis=1)) > 0.2  # it stepped aside
    assert np.allclose(world.logged_future([100])[0, :3], [9.0, 10.2])


def test_snapshot_and_control_observation(scripted_world, walker):
    ws = [walker((8.0, 10.0), cls="Car"), walker((6.0, 12.0)), walker((14.0, 10.0), cls="Biker")]
    world = scripted_world(ws, robot_start=(5.0, 10.0, 0.0), duration_s=2.0)
    snap = world.agents_now()
    assert list(snap.ids) == [100, 101, 102] and list(snap.classes) == ["Car", "Pedestrian", "Biker"]
    assert np.allclose(snap.radii, [1.2, 0.3, 0.5])
    obs = world.control_observation()
    m = world.scenario.max_observed_agents
    assert obs.agent_positions.shape == (m, 2) and obs.agent_radius_m.shape == (m,)
    # nearest by surface distance: the car (3 - 1.2 = 1.8) before the pedestrian (2.24 - 0.3 = 1.94)
    assert np.allclose(obs.agent_positions[:3], [[8.0, 10.0], [6.0, 12.0], [14.0, 10.0]])
    assert np.isnan(obs.agent_positions[3:]).all() and (obs.agent_radius_m[3:] == 0).all()
    assert list(world.observation_slots()[:4]) == [100, 101, 102, -1]


def test_reactive_agents_keep_more_distance_than_replayed(scripted_world, walker):
    # The robot drives straight at 1 m/s through pedestrians walking head-on, and past a standing one.
    ws = [walker((14.0, 10.0), (-1.2, 0.0)), walker((16.0, 10.3), (-1.2, 0.0)), walker((18.0, 9.8), (-1.1, 0.0)),
          walker((12.0, 9.6), (-1.0, 0.05))]
    from testbed.world.robot import RobotLimits

    kw = dict(robot_start=(2.0, 10.0, 0.0), goal=(18.0, 10.0), duration_s=14.0, robot=RobotLimits())
    replay = drive(scripted_world(ws, mode="replay", **kw))
    reactive = drive(scripted_world(ws, mode="reactive", **kw))
    assert replay.min() < -0.5
    assert reactive.min() > replay.min() + 0.3
    standing = [walker((10.0, 10.2))]
    assert drive(scripted_world(standing, mode="reactive", **kw)).min() > drive(scripted_world(standing, mode="replay", **kw)).min() + 0.3


def test_reactive_agent_rejoins_its_log_when_clear(scripted_world, walker):
    world = scripted_world([walker((14.0, 10.3), (-1.2, 0.0))], robot_start=(2.0, 10.0, 0.0), goal=(18.0, 10.0),
                           duration_s=14.0, mode="reactive")
    deviated = False
    while not world.done:
        world.step(1.0, 0.0)
        deviated |= bool(world.crowd.reacting.any())
    assert deviated
    assert not world.crowd.reacting.any()
    assert np.allclose(world.agents_now().positions[0], world.crowd.tracks.positions_m[0, world.crowd.history_steps + world.num_steps])


def test_interaction_is_vectorised_and_repulsive():
    rng = np.random.default_rng(3)
    pos, vel, rad = rng.uniform(0, 6, (7, 2)), rng.normal(0, 1, (7, 2)), rng.uniform(0.3, 1.0, 7)
    p = SocialForceParams()
    all_pairs = interaction(pos, vel, rad, pos, vel, rad, p.strength_mps2, p)
    loop = np.zeros_like(all_pairs)
    for i in range(7):
        for j in range(7):
            if i != j:
                loop[i] += interaction(pos[i:i + 1], vel[i:i + 1], rad[i:i + 1], pos[j:j + 1], vel[j:j + 1], rad[j:j + 1], p.strength_mps2, p)[0]
    assert np.allclose(all_pairs, loop)
    # an agent walking at another one is slowed and turned away from it
    f = interaction(np.zeros((1, 2)), np.array([[1.2, 0.0]]), np.array([0.3]), np.array([[2.0, 0.2]]),
                    np.zeros((1, 2)), np.array([0.3]), p.strength_mps2, p)[0]
    assert f[0] < 0 and f[1] < 0


def test_synthetic_circle_crossing_is_seeded_and_deterministic():
    sc = circle_crossing(duration_s=6.0, crowd_mode="reactive", seed=4)
    runs = []
    for _ in range(2):
        w = make_world(sc)
        assert len(w.agents_now()) == 6
        start = w.agents_now().positions
        centre = np.array([7.0, 7.0])
        assert np.allclose(np.linalg.norm(start - centre, axis=1), 4.0, atol=0.75)  # on the circle (+- jitter)
        drive(w, 0.8, 0.1)
        runs.append(json.dumps(record_json(w), allow_nan=False))
        assert np.isnan(w.logged_future(w.agents_now().ids)).all()  # social-force futures are unknown
    assert runs[0] == runs[1]
    other = make_world(sc.with_(seed=5))
    assert not np.allclose(other.agents_now().positions, make_world(sc).agents_now().positions)


def test_synthetic_agents_cross_the_plaza():
    w = make_world(circle_crossing(crowd_mode="replay", duration_s=25.0))
    start = w.agents_now().positions.copy()
    far = np.zeros(len(start), bool)
    while not w.done:
        w.step(0.0, 0.0)
        far |= np.linalg.norm(w.agents_now().positions - start, axis=1) > 6.0
    assert far.all()  # each one got most of the way across (8 m) at some point


def test_square_crossing_and_overfull_circle():
    from testbed.scenario.spec import SyntheticCrowd

    sq = circle_crossing(crowd_mode="replay").with_(synthetic=SyntheticCrowd(layout="square", num_agents=8))
    assert len(make_world(sq).agents_now()) == 8
    with pytest.raises(ValueError, match="cannot place agent"):
        make_world(circle_crossing(crowd_mode="replay").with_(synthetic=SyntheticCrowd(num_agents=200)))


def record_json(world) -> dict:
    """The world's recorder as the JSON line of an EpisodeRecord."""
    return Episode(world.scenario, None, None, world=world).record("k").to_json()


def test_record_is_json_and_round_trips(scripted_world, walker):
    from testbed.runs.record import EpisodeRecord

    world = scripted_world([walker((8.0, 10.0), (-0.5, 0.0))], robot_start=(5.0, 10.0, 0.0), duration_s=4.0)
    drive(world, 0.5)
    d = json.loads(json.dumps(record_json(world), allow_nan=False))
    n = world.num_steps
    assert len(d["times_s"]) == n + 1 and len(d["robot"]) == n + 1 and len(d["commands"]) == n
    assert len(d["contacts"]) == 1 and d["contacts"][0]["end_s"] > d["contacts"][0]["time_s"]
    back = EpisodeRecord.from_json(d)
    assert len(back.min_dist_agents_m) == n + 1 and back.robot_array().shape == (n + 1, 5)
    assert world.clipped_count == sum(d["clipped"])
    arr = world.recorder.arrays()
    assert arr["agent_xy"].shape == (n + 1, 1, 2) and arr["agent_xy"].dtype == np.float32
    np.testing.assert_allclose(arr["agent_xy"][0, 0], [8.0, 10.0], atol=1e-6)


def test_replayed_agents_match_the_raw_annotations(sdd_root):
    from forecaster.data.annotations import load_annotations
    from testbed.placement import busiest_line

    sc = busiest_line("quad_1", sdd_root, duration_s=12.0, start_s=2.0)
    world = make_world(sc, sdd_root)
    ann = load_annotations("quad_1", sdd_root)
    mpp = world.scene.meters_per_pixel
    checked = 0
    while not world.done:
        world.step(0.0, 0.0)
        snap = world.agents_now()
        t = sc.start_s + world.time_s
        bodies = world.body_positions()
        for tid, xy in zip(snap.ids, snap.positions):
            frames, centres, _ = ann.track(int(tid))
            expected = np.array([np.interp(t, frames / 30.0, centres[:, k]) for k in range(2)]) * mpp
            assert np.linalg.norm(xy - expected) < 0.01
            assert np.linalg.norm(bodies[int(tid)] - expected) < 0.01
            checked += 1
    assert checked > 500


@pytest.mark.sdd
def test_sim_only_speed(sdd_root):
    out = simulate_only("little_0", 0.0, None, sdd_root)
    assert out["steps"] >= 500 and out["agents_max"] >= 10
    assert out["wall_s_per_60s_episode"] < 1.0, out


@pytest.mark.sdd
def test_sdd_reactive_run_is_deterministic(sdd_root):
    from testbed.placement import busiest_line

    sc = busiest_line("little_0", sdd_root, duration_s=10.0, crowd_mode="reactive")
    logs = []
    for _ in range(2):
        w = make_world(sc, sdd_root, CrowdParams())
        drive(w, 1.0, 0.05)
        logs.append(json.dumps(record_json(w), allow_nan=False))
    assert logs[0] == logs[1]


@pytest.mark.sdd
def test_trajnet_agent_source(sdd_root):
    from testbed.placement import busiest_line

    sc = busiest_line("little_0", sdd_root, duration_s=8.0).with_(agent_source="trajnet")
    world = make_world(sc, sdd_root)
    seen = set()
    while not world.done:
        world.step(0.0, 0.0)
        snap = world.agents_now()
        seen |= set(snap.ids.tolist())
        assert set(snap.classes) <= {"Pedestrian"}
    assert len(seen) >= 3


def test_a_lost_box_moved_across_the_image_is_not_replayed_as_a_phantom(sdd_root):
    # gates_4's biker 34 is lost for frames 510-530 (0.7 s) while the annotation tool moves its box ~44 m, and its
    # track ends one frame later; bridging that gap would sweep a biker across the plaza at 60 m/s through the
    # world and the oracle's future (dev crossing gates_4_007, where the oracle's robot backed off from it)
    from forecaster.data.annotations import load_annotations
    from forecaster.data.scales import load_scales
    from testbed.world.crowd import tracks_from_annotations

    ann = load_annotations("gates_4", sdd_root)
    mpp = load_scales(sdd_root)["gates_4"]
    frames, centres, label = ann.track(34)
    before, after = frames[frames <= 509].max(), frames[frames >= 531].min()
    assert after - before == 22 and after == frames.max()
    assert np.linalg.norm(centres[frames == after] - centres[frames == before]) * mpp > 40
    tracks = tracks_from_annotations(ann, mpp, start_s=15.0, duration_s=4.0, dt_s=0.1)
    row = int(np.flatnonzero(tracks.ids == 34)[0])
    t = (np.arange(tracks.positions_m.shape[1]) - tracks.history_steps) * 0.1 + 15.0
    present = np.isfinite(tracks.positions_m[row, :, 0])
    assert present[t < before / 30.0 - 1e-6].all()
    assert not present[(t > before / 30.0 + 0.05) & (t < after / 30.0 - 0.05)].any()
    steps = np.linalg.norm(np.diff(tracks.positions_m[row], axis=0), axis=1)
    assert np.nanmax(steps) / 0.1 < 15.0  # what is replayed moves like a biker
    bridged = tracks_from_annotations(ann, mpp, 15.0, 4.0, 0.1, CrowdParams(max_gap_speed_mps=float("inf")))
    assert np.nanmax(np.linalg.norm(np.diff(bridged.positions_m[row], axis=0), axis=1)) / 0.1 > 50.0  # the phantom
