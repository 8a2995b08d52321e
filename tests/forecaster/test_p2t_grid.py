"""Grid geometry: world <-> local <-> cell transforms, crops, expert paths, polar-to-grid mapping."""

import math

import numpy as np
import pytest

from forecaster.models.p2t.dataset import build_grid_data, extract_crops, scene_rasters
from forecaster.models.p2t.grid import (
    GridSpec, cells_to_world, connect_cells, expert_path, heading_from_history, local_to_cell, local_to_world,
    polar_to_grid_matrix, world_to_local,
)


def test_world_local_round_trip_and_axes():
    rng = np.random.default_rng(0)
    origin = rng.uniform(0, 500, (5, 2))
    heading = rng.uniform(-np.pi, np.pi, 5)
    pts = rng.uniform(-100, 600, (5, 7, 2))
    np.testing.assert_allclose(local_to_world(world_to_local(pts, origin, heading), origin, heading), pts, atol=1e-9)
    # heading north in image axes (-y): a point 80 px further north is 2 cells ahead (40 px cells)
    o, h = np.array([[100.0, 100.0]]), np.array([-np.pi / 2])
    loc = world_to_local(np.array([[[100.0, 20.0], [140.0, 100.0]]]), o, h)
    row, col = local_to_cell(loc, 25, 40.0)
    assert (row[0, 0], col[0, 0]) == (12, 14)  # ahead: +col
    assert (row[0, 1], col[0, 1]) == (13, 12)  # +x of the image is the agent's right when facing north: +row


def test_cells_to_world_inverts_local_to_cell():
    o, h = np.array([[300.0, 200.0]]), np.array([0.7])
    flat = np.array([[12 * 25 + 12, 3 * 25 + 20, -1]])
    w = cells_to_world(flat, 25, np.array([40.0]), o, h)
    np.testing.assert_allclose(w[0, 0], o[0])
    row, col = local_to_cell(world_to_local(w[:, :2], o, h), 25, 40.0)
    assert (row[0, 1], col[0, 1]) == (3, 20)
    assert np.isnan(w[0, 2]).all()


def test_heading_from_history():
    t = np.arange(8.0)
    hist = np.stack([np.stack([10 + 0 * t, 50 - 5 * t], -1), np.full((8, 2), 3.0)])
    hd = heading_from_history(hist)
    assert hd[0] == pytest.approx(-np.pi / 2) and hd[1] == 0.0  # moving up the image; stationary -> 0
    nan_hist = hist.copy()
    nan_hist[0, :5] = np.nan  # seen for 3 steps only
    assert heading_from_history(nan_hist)[0] == pytest.approx(-np.pi / 2)


def test_crop_lands_world_point_in_expected_cell():
    grid = GridSpec(size=9, cell_px=20.0, crop_per_cell=4)
    img = np.zeros((400, 500, 3), np.uint8)
    origin = np.array([[250.0, 200.0]])
    heading = np.array([math.radians(60.0)])
    # a bright 10x10 px dot 2 cells ahead and 1 cell to the agent's right, in world pixels
    target_local = np.array([[[2 * 20.0, 1 * 20.0]]])
    tw = local_to_world(target_local, origin, heading)[0, 0]
    img[int(tw[1]) - 5:int(tw[1]) + 5, int(tw[0]) - 5:int(tw[0]) + 5] = 255
    crops = extract_crops(scene_rasters(img, None, None, grid.cell_px / grid.crop_per_cell), origin, heading, grid.crop_size)
    bright = crops[0, 0].astype(float)
    v, u = np.unravel_index(np.argmax(bright), bright.shape)
    c = grid.crop_per_cell
    assert (v // c, u // c) == (grid.centre + 1, grid.centre + 2)
    assert crops[0, 5].min() == 255  # the crop is inside the image everywhere


def test_build_grid_data_targets_and_off_image_border():
    grid = GridSpec(size=9, cell_px=20.0, crop_per_cell=2, orientations=8, distances=7)
    t = np.arange(20.0)
    xy = np.stack([30 + 10 * t, 40 + 0 * t], -1)[None]  # moving right, 10 px per step, near the image corner
    img = np.full((100, 300, 3), 128, np.uint8)
    gd = build_grid_data(xy[:, :8], xy[:, 8:], np.array([0.05]), np.array(["s"]), np.array([7]),
                         {"s": (img, np.ones((100, 300), bool), np.ones((100, 300), np.uint8))}, grid)
    # heading +x; the last future point is 120 px = 6 cells ahead -> clipped to the border column 8
    assert gd.goal[0] == grid.centre * 9 + 8 and gd.left_grid[0]
    assert gd.paths[0, 0] == grid.centre_index and gd.path_len[0] == 5  # columns 4..8, then it leaves
    np.testing.assert_allclose(gd.hist[0, -1], 0.0)
    np.testing.assert_allclose(gd.fut[0, -1], [6.0, 0.0], atol=1e-9)
    assert gd.crops[0, 5].min() == 0 and gd.crops[0, 5].max() == 255  # the crop reaches past the image edge
    assert set(np.unique(gd.crops[0, 4])) <= {0, 1}


def test_connect_cells_is_four_connected():
    path = connect_cells([(5, 5), (2, 9), (2, 9), (6, 6)])
    assert path[0] == (5, 5) and path[-1] == (6, 6) and (2, 9) in path
    steps = np.abs(np.diff(np.array(path), axis=0)).sum(1)
    assert np.all(steps == 1)
    p, left = expert_path(np.array([[1.0, 0.0], [30.0, 0.0]]), 25, 1.0)
    assert left and p[0] == 12 * 25 + 12 and p[-1] == 12 * 25 + 24 and len(p) == 13


def test_polar_to_grid_bilinear_mapping():
    size, o, d = 25, 32, 19
    m = polar_to_grid_matrix(size, o, d)
    np.testing.assert_allclose(m.sum(1), 1.0)
    c = size // 2

    def cell(row, col):
        return row * size + col

    # straight ahead, 3 cells: exactly orientation bin 0, distance bin 3
    assert m[cell(c, c + 3), 0 * d + 3] == pytest.approx(1.0)
    # 90 degrees (local +y = +row), 5 cells: orientation bin 8
    assert m[cell(c + 5, c), 8 * d + 5] == pytest.approx(1.0)
    # 45 degrees, radius 2*sqrt(2) = 2.83 cells: bin 4, distances 2 and 3 weighted 0.17 / 0.83
    r = 2 * math.sqrt(2)
    assert m[cell(c + 2, c + 2), 4 * d + 2] == pytest.approx(3 - r)
    assert m[cell(c + 2, c + 2), 4 * d + 3] == pytest.approx(r - 2)
    # an angle between two orientation bins: atan2(1, 3) = 18.43 deg lies between bins 1 (11.25) and 2 (22.5)
    phi = math.degrees(math.atan2(1, 3)) / 11.25
    rad = math.hypot(1, 3)
    w = m[cell(c + 1, c + 3)].reshape(o, d)
    assert w[1, 3] == pytest.approx((2 - phi) * (4 - rad)) and w[2, 3] == pytest.approx((phi - 1) * (4 - rad))
    assert w.sum() == pytest.approx(1.0) and np.count_nonzero(w) == 4
    # the centre cell maps to distance bin 0 only; the corner is clamped to the last distance bin
    assert m[cell(c, c)].reshape(o, d)[:, 0].sum() == pytest.approx(1.0)
    assert m[cell(0, 0)].reshape(o, d)[:, 16:18].sum() == pytest.approx(1.0)  # radius 12*sqrt(2) = 16.97
    short = polar_to_grid_matrix(size, o, 10)
    assert short[cell(0, 0)].reshape(o, 10)[:, 9].sum() == pytest.approx(1.0)


def test_grid_data_from_context_handles_short_histories():
    from forecaster.api import SceneContext
    from forecaster.models.p2t.dataset import grid_data_from_context

    h = np.cumsum(np.full((2, 8, 2), 0.3), axis=1)
    h[0, :3] = np.nan  # seen for 5 steps only
    gd = grid_data_from_context(h, SceneContext("x", np.zeros((200, 300, 3), np.uint8), 0.05), GridSpec())
    assert gd.crops.shape == (2, 6, 100, 100) and np.isfinite(gd.hist).all()
    np.testing.assert_allclose(gd.hist[:, -1], 0.0, atol=1e-12)
    assert gd.heading[0] == pytest.approx(np.pi / 4) and np.all(gd.goal == -1)
