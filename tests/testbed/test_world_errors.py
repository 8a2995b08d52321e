"""Bad input fails before anything runs, with a ValueError naming the scenario, the field, the value and what was expected."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.world.sources import make_world
from testbed.placement import circle_crossing
from testbed.scenario.spec import RobotLimits
from testbed.scenario.spec import Scenario


def test_robot_start_inside_an_obstacle(scripted_world, make_mask_scene):
    walkable = np.ones((400, 400), bool)
    walkable[100:300, 200:260] = False  # x in [10, 13) m, y in [5, 15) m
    scene = make_mask_scene(walkable)
    with pytest.raises(ValueError, match=r"Scenario 'scripted': robot_start \(11\.0, 10\.0, 0\.0\) is inside an obstacle.*expected a walkable point"):
        scripted_world([], robot_start=(11.0, 10.0, 0.0), scene=scene)
    # centre on walkable ground, disc overlapping the block
    with pytest.raises(ValueError, match=r"robot_start \(9\.85, 10\.0, 0\.0\) puts the robot disc .* inside an obstacle"):
        scripted_world([], robot_start=(9.85, 10.0, 0.0), scene=scene)


def test_robot_start_inside_an_agent(scripted_world, walker):
    with pytest.raises(ValueError, match=r"Scenario 'scripted': robot_start \(5\.0, 10\.0, 0\.0\) overlaps agent 100 \(Car\)"):
        scripted_world([walker((6.0, 10.0), cls="Car")], robot_start=(5.0, 10.0, 0.0))


def test_goal_off_the_walkable_area(scripted_world, make_mask_scene):
    walkable = np.ones((400, 400), bool)
    walkable[100:300, 200:260] = False
    with pytest.raises(ValueError, match=r"Scenario 'scripted': goal \(11\.0, 8\.0\) is off the walkable area"):
        scripted_world([], goal=(11.0, 8.0), scene=make_mask_scene(walkable))
    with pytest.raises(ValueError, match=r"goal \(25\.0, 8\.0\) is off the walkable area of scene 'synthetic' \(20\.0 x 20\.0 m\)"):
        scripted_world([], goal=(25.0, 8.0))


def test_synthetic_scene_and_source_must_match():
    with pytest.raises(ValueError, match=r"agent_source 'synthetic' needs scene_id 'synthetic', got 'little_0'"):
        make_world(circle_crossing(crowd_mode="replay").with_(scene_id="little_0"))
    with pytest.raises(ValueError, match=r"robot_start \(-1\.0, 3\.0, 0\.0\) is inside an obstacle or off the walkable area"):
        make_world(circle_crossing(crowd_mode="replay").with_(robot_start=(-1.0, 3.0, 0.0)))


def test_stepping_past_the_time_limit(scripted_world):
    world = scripted_world([], duration_s=0.3)
    for _ in range(3):
        world.step(0.0, 0.0)
    with pytest.raises(RuntimeError, match="episode is over after 3 steps"):
        world.step(0.0, 0.0)


def test_robot_limits_allow_reversing_and_reject_inverted_speeds():
    assert RobotLimits(v_min_mps=-0.5).v_min_mps == -0.5
    with pytest.raises(ValueError, match="v_min_mps must be <= v_max_mps"):
        RobotLimits(v_min_mps=2.0, v_max_mps=1.0)


@pytest.mark.sdd
def test_unknown_scene_id(sdd_root):
    with pytest.raises(ValueError, match=r"Scenario 'x': scene_id 'nowhere_3' has no raw annotations.*expected one of: .*little_0.*synthetic"):
        make_world(Scenario(name="x", scene_id="nowhere_3"), sdd_root)


@pytest.mark.sdd
def test_time_window_outside_the_video(sdd_root):
    from testbed.placement import busiest_line

    sc = busiest_line("quad_0", sdd_root, duration_s=5.0)
    with pytest.raises(ValueError, match=r"Scenario 'quad_0_default': start_s \+ duration_s = 15\.0 \+ 5\.0 = 20\.00 s is beyond "
                                         r"the last annotated frame of quad_0 \(\d+\.\d\d s\); expected start_s \+ duration_s <= "):
        make_world(sc.with_(start_s=15.0), sdd_root)


@pytest.mark.sdd
def test_sdd_start_and_goal_checked_against_the_scene(sdd_root):
    from testbed.placement import busiest_line
    from testbed.world.scene import load_scene

    sc = busiest_line("little_0", sdd_root, duration_s=5.0)
    scene = load_scene("little_0", sdd_root)
    rows, cols = np.nonzero(~scene.walkable)
    blocked = ((cols[len(cols) // 2] + 0.5) * scene.meters_per_pixel, (rows[len(rows) // 2] + 0.5) * scene.meters_per_pixel)
    with pytest.raises(ValueError, match="robot_start .* inside an obstacle"):
        make_world(sc.with_(robot_start=(*blocked, 0.0)), sdd_root)
    with pytest.raises(ValueError, match="goal .* is off the walkable area of scene 'little_0'"):
        make_world(sc.with_(goal=blocked), sdd_root)


@pytest.mark.sdd
def test_time_window_before_the_annotations(sdd_root):
    from testbed.placement import busiest_line

    sc = busiest_line("nexus_5", sdd_root, duration_s=5.0)
    assert sc.start_s == pytest.approx(16.7, abs=0.05)  # nexus_5 is annotated from 16.7 s
    with pytest.raises(ValueError, match=r"Scenario 'nexus_5_default': start_s = 0\.0 s is before the first annotated frame "
                                         r"of nexus_5 \(16\.\d\d s\); expected 16\.\d\d <= start_s"):
        make_world(sc.with_(start_s=0.0), sdd_root)
