"""Crossing placement: perpendicular to the dominant flow, on walkable ground, with a path between."""

import numpy as np
import pytest

from testbed.control.global_path import GlobalPlanner, build_cost_grid
from testbed.placement import crossings, dominant_flow
from testbed.world.scene import load_scene


def test_dominant_flow_axis():
    rng = np.random.default_rng(0)
    v = np.c_[rng.choice([-1.2, 1.2], 200), rng.normal(0, 0.1, 200)]  # people walk both ways along x
    assert abs(np.sin(dominant_flow(v))) < 0.1
    v = v[:, ::-1]
    assert abs(np.cos(dominant_flow(v))) < 0.1


@pytest.mark.sdd
@pytest.mark.parametrize("scene_id", ["hyang_8", "quad_1"])
def test_crossings_on_walkable_ground_with_a_path(sdd_root, scene_id):
    scene = load_scene(scene_id, sdd_root)
    cs = crossings(scene, scene_id, sdd_root, n=6, duration_s=18.0, seed=0)
    assert len(cs) == 6
    grid = build_cost_grid(scene, 0.2, 0.4)
    for c in cs:
        a, b = np.array(c.start[:2]), np.array(c.goal)
        assert scene.is_walkable(np.stack([a, b])).all()
        assert np.linalg.norm(b - a) == pytest.approx(12.0)
        direction = (b - a) / np.linalg.norm(b - a)
        assert abs(direction @ np.array([np.cos(c.flow_rad), np.sin(c.flow_rad)])) < 1e-9  # perpendicular to the flow
        assert GlobalPlanner(grid, b).path_from(a).found
    assert crossings(scene, scene_id, sdd_root, n=6, duration_s=18.0, seed=0) == cs  # seeded
