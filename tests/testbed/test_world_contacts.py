"""Contacts through pymunk's begin/separate handlers: timing against analytic times, at-fault attribution."""

from __future__ import annotations

import math

import numpy as np
import pytest


def run(world, v: float, omega: float = 0.0, steps: int | None = None):
    onsets, ends, results = [], [], []
    for _ in range(steps if steps is not None else world.num_steps):
        res = world.step(v, omega)
        onsets += res.contact_onsets
        ends += res.contact_ends
        results.append(res)
    return onsets, ends, results


@pytest.mark.parametrize("v_robot,v_agent,dt", [(0.8, 0.6, 0.1), (1.3, 0.0, 0.1), (0.0, 1.1, 0.1), (0.5, 1.7, 0.05), (1.0, 0.4, 0.25)])
def test_head_on_onset_and_end_within_one_step(scripted_world, walker, v_robot, v_agent, dt):
    x_r, x_a = 5.0, 8.13
    world = scripted_world([walker((x_a, 10.0), (-v_agent, 0.0))], robot_start=(x_r, 10.0, 0.0), duration_s=8.0, dt_s=dt)
    onsets, ends, _ = run(world, v_robot)
    closing = v_robot + v_agent
    t_on = (x_a - x_r - 0.6) / closing  # centres 0.6 m apart (0.3 + 0.3)
    t_off = (x_a - x_r + 0.6) / closing
    assert len(onsets) == 1 and onsets[0].kind == "agent" and onsets[0].agent_id == 100
    assert t_on - 1e-9 <= onsets[0].time_s <= t_on + dt + 1e-9
    assert len(ends) == 1 and t_off - 1e-9 <= ends[0].end_s <= t_off + dt + 1e-9
    assert ends[0].time_s == onsets[0].time_s and ends[0].end_s is not None
    assert onsets[0].robot_speed_mps == pytest.approx(v_robot)
    assert onsets[0].agent_class == "Pedestrian"
    if v_robot > 0.1:
        assert abs(onsets[0].relative_bearing_rad) < 1e-6  # dead ahead
    assert onsets[0].at_fault == (v_robot > 0.1)


def test_crossing_approach_and_bearing(scripted_world, walker):
    # Robot drives along +x at 1 m/s; a biker (radius 0.5) crosses its path along +y at 1 m/s so that
    # both would reach (9, 10) at t = 4 s: relative position (4 - t, t - 4), contact when sqrt(2)(4 - t) < 0.8.
    world = scripted_world([walker((9.0, 6.0), (0.0, 1.0), cls="Biker")], robot_start=(5.0, 10.0, 0.0), duration_s=8.0)
    onsets, _, _ = run(world, 1.0)
    t_exact = 4.0 - 0.8 / math.sqrt(2.0)
    assert len(onsets) == 1
    ev = onsets[0]
    assert t_exact <= ev.time_s <= t_exact + 0.1 + 1e-9
    assert ev.agent_class == "Biker"
    # image frame, y down: the biker is ahead and on the robot's negative-bearing side, at exactly -45°
    assert ev.relative_bearing_rad == pytest.approx(-math.pi / 4)
    assert ev.at_fault


def test_side_swipe_from_behind_is_not_at_fault(scripted_world, walker):
    # The biker reaches the robot's path after the robot has passed: it hits the robot from behind-left.
    world = scripted_world([walker((9.0, 5.0), (0.0, 1.0), cls="Biker")], robot_start=(5.0, 10.0, 0.0), duration_s=8.0)
    onsets, _, _ = run(world, 1.0)
    assert len(onsets) == 1 and not onsets[0].at_fault
    assert -math.pi < onsets[0].relative_bearing_rad < -math.pi / 2


def test_agent_walks_into_stopped_robot_is_not_at_fault(scripted_world, walker):
    world = scripted_world([walker((10.0, 10.0), (-1.0, 0.0))], robot_start=(5.0, 10.0, 0.0), duration_s=8.0)
    onsets, _, _ = run(world, 0.0)
    assert len(onsets) == 1 and onsets[0].robot_speed_mps == 0.0 and not onsets[0].at_fault
    assert abs(onsets[0].relative_bearing_rad) < 1e-6


def test_robot_moves_into_standing_agent_is_at_fault(scripted_world, walker):
    world = scripted_world([walker((8.0, 10.0))], robot_start=(5.0, 10.0, 0.0), duration_s=5.0)
    onsets, _, _ = run(world, 0.7)
    assert len(onsets) == 1 and onsets[0].at_fault and onsets[0].robot_speed_mps == pytest.approx(0.7)
    t_on = (3.0 - 0.6) / 0.7
    assert t_on <= onsets[0].time_s <= t_on + 0.1 + 1e-9


def test_agent_catching_up_from_behind_is_not_at_fault(scripted_world, walker):
    # Robot drives away at 0.5 m/s, a skater from behind at 1.5 m/s: the robot moves faster than 0.1 m/s
    # but has no velocity component towards the skater.
    world = scripted_world([walker((2.0, 10.0), (1.5, 0.0), cls="Skater")], robot_start=(5.0, 10.0, 0.0), duration_s=6.0)
    onsets, _, _ = run(world, 0.5)
    assert len(onsets) == 1 and not onsets[0].at_fault
    assert abs(abs(onsets[0].relative_bearing_rad) - math.pi) < 1e-6


def test_agent_leaving_while_touching_ends_the_contact(scripted_world, walker):
    world = scripted_world([walker((5.2, 10.0), (0.0, 0.0), t_on=0.5, t_off=1.0)], robot_start=(5.0, 10.0, 0.0), duration_s=3.0)
    onsets, ends, _ = run(world, 0.0)
    assert [e.time_s for e in onsets] == pytest.approx([0.5])  # appears on top of the robot
    assert [e.end_s for e in ends] == pytest.approx([1.1])  # absent from the first step after t_off
    assert not onsets[0].at_fault


def test_bodies_follow_the_crowd_exactly(scripted_world, walker):
    ws = [walker((8.0, 10.0 + i), (-0.7, 0.2 * i), cls=c) for i, c in enumerate(["Pedestrian", "Car", "Bus"])]
    world = scripted_world(ws, robot_start=(2.0, 2.0, 0.0), duration_s=4.0)
    for _ in range(world.num_steps):
        world.step(0.5, 0.2)
        bodies = world.body_positions()
        snap = world.agents_now()
        for i, xy in zip(snap.ids, snap.positions):
            assert np.allclose(bodies[int(i)], xy, atol=1e-9)
        assert np.allclose(np.array(world._robot_body.position), world.robot.position, atol=1e-9)


def test_obstacle_contact_from_a_mask(scripted_world, make_mask_scene):
    # 20 m plaza at 0.05 m/px with a block of columns 200..259 (x in [10, 13) m) not walkable.
    walkable = np.ones((400, 400), bool)
    walkable[100:300, 200:260] = False
    scene = make_mask_scene(walkable)
    world = scripted_world([], robot_start=(5.0, 10.0, 0.0), goal=(8.0, 10.0), duration_s=8.0, scene=scene)
    onsets, ends, results = run(world, 1.0)
    # the polygon edge runs through the centres of the block's first pixel column: x = 200.5 px = 10.025 m
    t_on = (10.025 - 0.3 - 5.0) / 1.0
    assert len(onsets) == 1 and onsets[0].kind == "obstacle" and onsets[0].agent_id == -1
    assert onsets[0].agent_class == "obstacle" and onsets[0].obstacle_index == 0
    assert t_on - 1e-9 <= onsets[0].time_s <= t_on + 0.1 + 1e-9
    assert onsets[0].at_fault and abs(onsets[0].relative_bearing_rad) < 1e-6
    # the robot drives on into the block (its centre inside): the contact does not end there
    assert ends == [] and results[-1].in_contact
    d = np.array([r.min_dist_obstacles_m for r in results])
    x = 5.0 + np.arange(1, len(d) + 1) * 0.1
    inside = (x > 10.1) & (x < 12.9)
    assert np.all(d[inside] < -0.3)
    before = x < 9.5
    assert np.allclose(d[before], 10.025 - x[before] - 0.3, atol=1e-6)


def test_obstacle_contact_ends_when_backing_out(scripted_world, make_mask_scene):
    from testbed.world.robot import RobotLimits

    walkable = np.ones((400, 400), bool)
    walkable[100:300, 200:260] = False
    limits = RobotLimits(accel_max_mps2=100.0, alpha_max_radps2=100.0, v_min_mps=-1.0)
    world = scripted_world([], robot_start=(9.0, 10.0, 0.0), goal=(8.0, 10.0), duration_s=4.0,
                           scene=make_mask_scene(walkable), robot=limits)
    on1, end1, _ = run(world, 1.0, steps=10)
    on2, end2, _ = run(world, -1.0, steps=20)
    assert len(on1) == 1 and end1 == [] and on2 == [] and len(end2) == 1
    assert end2[0].kind == "obstacle" and end2[0].at_fault


@pytest.mark.parametrize("side", [-1.0, 1.0])
@pytest.mark.parametrize("off_square_rad", [-0.05, 0.05])
def test_the_filters_at_fault_test_agrees_with_the_world_on_a_turning_first_step(scripted_world, walker, snappy, side, off_square_rad):
    # From rest, turning at 2 rad/s: the step's chord points 0.1 rad left, its end heading 0.2 rad. A standing
    # walker nearly square to the chord is towards the robot by one and away by the other for half of these
    # bearings; the world takes the chord (the step's displacement), so must the safety filter's roll-out.
    from testbed.control.rollout import at_fault_onsets, rollout

    dt, v, w = 0.1, 2.0, 2.0
    start = np.array([5.0, 10.0, 0.0, 0.0, 0.0])
    path = rollout(start, [[v]], [[w]], snappy, dt)[:, 1:]
    bearing = w * dt / 2 + side * (math.pi / 2 + off_square_rad)
    spot = path[0, 0, :2] + 0.58 * np.array([math.cos(bearing), math.sin(bearing)])
    assert np.linalg.norm(spot - start[:2]) > 0.6  # no overlap before the step
    world = scripted_world([walker(tuple(spot))], robot_start=tuple(start[:3]), duration_s=1.0, robot=snappy)
    onsets, _, _ = run(world, v, w, steps=1)
    assert len(onsets) == 1
    filt = at_fault_onsets(path, spot[None, None], np.array([0.6]), dt, while_overlapping=True, start=start)
    assert onsets[0].at_fault == (off_square_rad < 0)  # cos(±(π/2 + off)) > 0
    assert filt[0] == onsets[0].at_fault
