"""Scenes: obstacle polygons from masks, the synthetic plaza, SDD loading and caching."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from testbed.world.scene import MIN_OBSTACLE_AREA_M2, free_points, load_scene, obstacles_from_mask, synthetic_scene


def _inside(poly: np.ndarray, xy) -> bool:
    return cv2.pointPolygonTest(poly.astype(np.float32), (float(xy[0]), float(xy[1])), False) >= 0


def test_obstacles_land_where_the_mask_says():
    mpp = 0.05
    walkable = np.ones((200, 300), bool)
    walkable[40:80, 100:160] = False  # a 3 m x 2 m block: x in [5, 8), y in [2, 4)
    walkable[150, 20] = False  # a speck, 0.0025 m² < MIN_OBSTACLE_AREA_M2
    polys, mask = obstacles_from_mask(walkable, mpp)
    assert len(polys) == 1
    p = polys[0]
    # vertices at the centres of the block's boundary pixels, within one pixel of its edges
    assert p[:, 0].min() == pytest.approx(5.0, abs=mpp) and p[:, 0].max() == pytest.approx(8.0, abs=mpp)
    assert p[:, 1].min() == pytest.approx(2.0, abs=mpp) and p[:, 1].max() == pytest.approx(4.0, abs=mpp)
    assert _inside(p, (6.5, 3.0)) and not _inside(p, (4.5, 3.0)) and not _inside(p, (1.0, 7.5))
    # the scene mask is the polygons rasterised: speck gone, block kept exactly
    expected = walkable.copy()
    expected[150, 20] = True
    assert np.array_equal(mask, expected)
    assert 0.00249 < MIN_OBSTACLE_AREA_M2


def test_walkable_pocket_inside_a_ring_stays_walkable():
    walkable = np.ones((200, 200), bool)
    walkable[20:180, 20:180] = False
    walkable[60:140, 60:140] = True  # a 4 m x 4 m courtyard
    polys, mask = obstacles_from_mask(walkable, 0.05)
    assert len(polys) == 2  # outer boundary and the courtyard's, even-odd
    assert mask[62:138, 62:138].all() and mask[:19].all() and not mask[22:58, 22:178].any()
    assert np.mean(mask != walkable) < 0.005  # at most a pixel along the courtyard's edge


def test_synthetic_scene_plaza_and_walls():
    s = synthetic_scene(14.0)
    assert s.image is None and s.obstacles == () and s.walkable.all()
    assert s.width_m == pytest.approx(14.0) and s.height_m == pytest.approx(14.0)
    assert synthetic_scene(14.0) is s  # cached
    w = synthetic_scene(10.0, wall_m=0.5)
    assert len(w.obstacles) == 2 and bool(w.is_walkable(np.array([5.0, 5.0])))
    assert not bool(w.is_walkable(np.array([0.2, 5.0])))
    with pytest.raises(ValueError, match="plaza_size_m"):
        synthetic_scene(-1.0)


def test_free_points_keep_clearance():
    walkable = np.ones((200, 200), bool)
    walkable[:, 100:] = False
    polys, mask = obstacles_from_mask(walkable, 0.05)
    from testbed.world.scene import Scene

    pts = free_points(Scene("half", 0.05, mask, polys), 1.0)
    assert len(pts) and np.all(pts[:, 0] <= 5.0 - 1.0 + 0.05) and np.all(pts[:, 0] >= 1.0 - 0.05)


@pytest.mark.sdd
def test_sdd_scene_obstacles_match_the_luna_mask(sdd_root):
    from forecaster.data.scenes import load_scene_assets

    scene = load_scene("little_0", sdd_root)
    assert load_scene("little_0", sdd_root) is scene  # cached
    assets = load_scene_assets("little_0", sdd_root)
    assert scene.walkable.shape == assets.walkable.shape and scene.image is not None
    assert len(scene.obstacles) >= 3
    # the derived mask differs from the thresholded segmentation only by dropped specks and simplification
    assert np.mean(scene.walkable != assets.walkable) < 0.01
    # every polygon vertex sits on (within 2 px of) non-walkable ground of the original mask
    blocked = ~assets.walkable
    grown = cv2.dilate(blocked.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    for poly in scene.obstacles:
        px = np.floor(poly / scene.meters_per_pixel).astype(int)
        assert grown[np.clip(px[:, 1], 0, blocked.shape[0] - 1), np.clip(px[:, 0], 0, blocked.shape[1] - 1)].all()


@pytest.mark.sdd
def test_unknown_scene_lists_known_ones(sdd_root):
    with pytest.raises(ValueError, match=r"unknown scene 'nowhere_7'.*known scenes: synthetic, .*little_0"):
        load_scene("nowhere_7", sdd_root)


def test_scene_context_reads_the_root_the_scene_came_from(sdd_root, monkeypatch):
    """``--data DIR`` without LOOPCAST_SDD: the forecaster context comes from the same root as the scene."""
    from testbed.world.scene import load_scene

    scene = load_scene("little_0", sdd_root)
    monkeypatch.delenv("LOOPCAST_SDD", raising=False)
    ctx = scene.context()
    assert ctx.semantic is not None and ctx.image.shape[:2] == scene.walkable.shape
