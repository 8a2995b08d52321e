"""Grid planner, reference path, obstacle points and agent slots."""

from __future__ import annotations

import numpy as np

from testbed.control.base import ControlObservation, Forecast
from testbed.runs.cases import plaza_scene
from testbed.control.global_path import GlobalPlanner, ObstacleIndex, ReferencePath, build_cost_grid, obstacle_points
from testbed.control.slots import PARK_OFFSET_M, fill_agent_slots


def test_path_goes_around_block_with_clearance():
    scene = plaza_scene(blocks=((8.0, 2.0, 12.0, 18.0),))  # a wall with gaps of 2 m at the top and bottom
    grid = build_cost_grid(scene, 0.2, 0.4)
    path = GlobalPlanner(grid, np.array([17.0, 10.0])).path_from(np.array([3.0, 10.0]))
    assert path.found
    assert path.length_m > 14.0 + 2 * 4.0  # detour via a gap ~8 m off the straight line
    inside = (path.points[:, 0] > 8.0 - 0.35) & (path.points[:, 0] < 12.0 + 0.35) & (path.points[:, 1] > 2.0 - 0.35) & (path.points[:, 1] < 18.0 + 0.35)
    assert not inside.any()


def test_unreachable_goal_gives_straight_line():
    scene = plaza_scene(blocks=((8.0, 0.0, 12.0, 20.0),))  # wall across the plaza
    path = GlobalPlanner(build_cost_grid(scene, 0.2, 0.4), np.array([17.0, 10.0])).path_from(np.array([3.0, 10.0]))
    assert not path.found
    np.testing.assert_allclose(path.points[[0, -1]], [[3.0, 10.0], [17.0, 10.0]])


def test_reference_path_project_and_sample():
    path = ReferencePath.from_polyline(np.array([[0.0, 0.0], [10.0, 0.0]]), ds_m=0.1)
    s, d = path.project(np.array([3.02, 1.0]), 2.5)
    assert abs(s - 3.0) < 1e-9 and abs(d - np.hypot(0.02, 1.0)) < 1e-9
    np.testing.assert_allclose(path.sample(np.array([-1.0, 5.0, 99.0])), [[0, 0], [5, 0], [10, 0]])


def test_obstacle_points_nearest_to_plan():
    scene = plaza_scene(blocks=((8.0, 5.0, 12.0, 15.0),))
    idx = ObstacleIndex(obstacle_points(scene, 0.2))
    near = idx.nearest_to(np.array([[7.0, 10.0]]), 5, radius_m=3.0)
    assert len(near) == 5
    assert np.all(np.abs(near[:, 0] - 8.0) < 0.3) and np.all(np.abs(near[:, 1] - 10.0) < 0.7)
    assert len(idx.nearest_to(np.array([[10.0, 2.0]]), 5, radius_m=0.5)) == 0  # outside the radius
    # the image border is an obstacle too
    assert len(idx.nearest_to(np.array([[0.5, 10.0]]), 3, radius_m=1.0)) == 3


def test_slots_nearest_first_probable_modes_parked_rest():
    t = 0.3 * np.arange(1, 17)
    traj = np.zeros((3, 3, 13, 2))
    traj[0] += [5.0, 0.0]  # far agent
    traj[1] += [2.0, 0.0]  # near agent
    traj[2] += [1.0, 0.0]  # nearest, but not valid -> observed position, one static slot
    probs = np.array([[0.6, 0.3, 0.1], [0.7, 0.29, 0.01], [1.0, 0.0, 0.0]])
    fc = Forecast(traj, probs, np.full(3, 0.3), np.array([True, True, False]))
    obs = ControlObservation(0.0, np.zeros(5), np.ones(2), np.array([[5.0, 0.0], [2.0, 0.0], [1.0, 0.0]]), np.zeros((3, 2)), np.full(3, 0.3))
    slots = fill_agent_slots(np.zeros(2), obs, fc, t, n_slots=6, max_modes=3, consider_radius_m=10.0, min_probability=0.05, robot_radius_m=0.3, margin_m=0.2)
    assert slots.agent.tolist() == [2, 1, 1, 0, 0, 0]  # nearest first; agent 1's 1 % mode dropped
    assert slots.mode.tolist() == [-1, 0, 1, 0, 1, 2]
    np.testing.assert_allclose(slots.weight, [1.0, 1.0, 0.29 / 0.7, 1.0, 0.5, 0.1 / 0.6])
    np.testing.assert_allclose(slots.clearance_m, 0.8)  # static agents: no discretisation inflation
    few = fill_agent_slots(np.zeros(2), obs, fc, t, n_slots=8, max_modes=1, consider_radius_m=3.0, min_probability=0.05, robot_radius_m=0.3, margin_m=0.2)
    assert few.n_used == 2 and (few.positions[2:] == PARK_OFFSET_M).all() and (few.weight[2:] == 0).all()


def _fan(angles_rad: np.ndarray, steps: int = 16) -> np.ndarray:
    """[K, steps, 2]: straight 1 m/s paths from the origin at the given headings, 0.3 s apart."""
    t = 0.3 * np.arange(1, steps + 1)
    return np.stack([np.stack([np.cos(a) * t, np.sin(a) * t], 1) for a in angles_rad])


def test_covering_modes_span_the_fan_and_carry_the_merged_mass():
    from testbed.control.slots import covering_modes, probable_modes

    # 60 % of the mass bunched at +0.3 rad (modes 0-2), 40 % at -0.3 rad (3, 4), and a 1 % mode at -1 rad
    traj = _fan(np.array([0.30, 0.31, 0.34, -0.30, -0.32, -1.0]))
    p = np.array([0.2, 0.2, 0.2, 0.2, 0.19, 0.01])
    assert [k for k, _ in probable_modes(p, traj, 3, 0.02)] == [0, 1, 2]  # all on one side
    two = covering_modes(p, traj, 2, 0.02)
    # the peak, then the other side; the rare far mode is not chosen (under min_probability) but its mass goes
    # to its nearest chosen mode: 0.60 vs 0.40
    assert [k for k, _ in two] == [0, 3]
    np.testing.assert_allclose([w for _, w in two], [1.0, 0.40 / 0.60])
    three = covering_modes(p, traj, 3, 0.02)  # third: the mode farthest × likeliest from {0, 3}: mode 2
    assert [k for k, _ in three] == [0, 3, 2]
    np.testing.assert_allclose([w for _, w in three], [1.0, 1.0, 0.5])  # masses 0.4 / 0.4 / 0.2
    # unusable modes (negative p) are neither chosen nor counted
    assert [k for k, _ in covering_modes(np.array([0.5, -1, -1, 0.5, -1, -1]), traj, 3, 0.02)] == [0, 3]
    assert covering_modes(np.full(6, -1.0), traj, 3, 0.02) == []
    # a one-mode forecast (oracle, cv, static) gets the same slot either way
    assert covering_modes(np.array([1.0]), traj[:1], 3, 0.02) == probable_modes(np.array([1.0]), traj[:1], 3, 0.02) == [(0, 1.0)]


def test_start_walled_off_from_goal_is_not_found():
    """A start inside a closed pocket: a best-effort path exists but ``found`` is False."""
    from testbed.control.global_path import GlobalPlanner, build_cost_grid
    from testbed.world.scene import Scene

    mpp = 0.05
    walk = np.ones((200, 200), bool)  # 10 m x 10 m
    walk[40:120, 40:44] = walk[40:120, 116:120] = False  # a closed box around (4 m, 4 m)
    walk[40:44, 40:120] = walk[116:120, 40:120] = False
    grid = build_cost_grid(Scene("box", mpp, walk), 0.2, 0.4)
    inside, outside, goal = np.array([4.0, 4.0]), np.array([8.5, 8.5]), np.array([9.0, 1.0])
    planner = GlobalPlanner(grid, goal)
    assert planner.path_from(outside).found
    assert not planner.path_from(inside).found
