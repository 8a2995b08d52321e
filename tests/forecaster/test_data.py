"""SDD readers on the real shared files, plus every malformed-input error."""

import csv

import numpy as np
import pytest

from forecaster.data import (
    DataRootError, VAL_VIDEOS, load_annotations, load_scene_assets, load_split, read_annotations, read_trajnet_csv,
    resample, resolve_data_root,
)
from forecaster.data.annotations import AnnotationFormatError
from forecaster.data.trajnet import TrajnetFormatError

pytestmark = pytest.mark.sdd


def test_split_sizes_and_scenes(sdd_root):
    full, test = load_split("train-full", sdd_root), load_split("test", sdd_root)
    assert len(full) == 8494 and len(test) == 2829
    assert len(test.scenes) == 17 and len(full.scenes) == 30
    train, val = load_split("train", sdd_root), load_split("val", sdd_root)
    assert len(train) + len(val) == 8494
    assert set(val.scenes) == set(VAL_VIDEOS) and not set(train.scenes) & set(VAL_VIDEOS)
    assert 0.12 < len(val) / len(full) < 0.18
    assert full.xy_px.shape == (8494, 20, 2) and np.all(np.diff(full.frames, axis=1) == 12)


def test_csv_and_npz_agree_and_metres_use_scene_scale(sdd_root):
    npz = load_split("test", sdd_root)
    csvs = read_trajnet_csv(sdd_root / "trajnet" / "test_trajnet.csv", sdd_root)
    np.testing.assert_array_equal(npz.meta_id, csvs.meta_id)
    np.testing.assert_allclose(npz.xy_px, csvs.xy_px)
    i = int(np.nonzero(npz.scene_id == "quad_0")[0][0])
    np.testing.assert_allclose(npz.xy_m[i], npz.xy_px[i] * 0.043606807)


def test_raw_track_matches_trajnet_window(sdd_root):
    test = load_split("test", sdd_root)
    with open(sdd_root / "trajnet" / "raw_track_map.csv") as fh:
        row = next(r for r in csv.DictReader(fh) if r["split"] == "test" and r["sceneId"] == "little_0" and r["matched_points"] == "20")
    i = int(np.nonzero(test.meta_id == int(row["metaId"]))[0][0])
    frames, centres, label = load_annotations("little_0", sdd_root).track(int(row["raw_trackId"]))
    assert label == "Pedestrian"
    pos = {int(f): c for f, c in zip(frames, centres)}
    got = np.array([pos[int(f)] for f in test.frames[i]])
    np.testing.assert_allclose(got, test.xy_px[i], atol=0.01)


def test_annotations_parse_resample_and_drop_lost(sdd_root):
    path = sdd_root / "annotations" / "quad_0" / "annotations.txt"
    ann = read_annotations(path)
    lines = path.read_text().splitlines()
    lost = sum(1 for ln in lines if ln.split()[6] == "1")
    assert len(ann) == len(lines) - lost
    assert set(ann.label.tolist()) <= {"Pedestrian", "Biker"}
    tracks = resample(ann, 0.1)
    tid = int(ann.track_ids[0])
    frames, centres, _ = ann.track(tid)
    a = int(np.nonzero(tracks.track_id == tid)[0][0])
    f = int(frames[len(frames) // 2])
    if f % 3 == 0:  # 0.1 s grid hits every third raw frame exactly
        np.testing.assert_allclose(tracks.positions_px[a, f // 3], centres[len(frames) // 2])
    assert tracks.present[a].sum() > 0


def test_scene_assets(sdd_root):
    a = load_scene_assets("quad_0", sdd_root)
    assert a.image.shape[:2] == a.walkable.shape == a.onroad.shape
    assert a.meters_per_pixel == pytest.approx(0.043606807)
    test = load_split("test", sdd_root)
    xy = test.xy_px[test.scene_id == "quad_0"].reshape(-1, 2).astype(int)
    assert a.walkable[xy[:, 1], xy[:, 0]].mean() > 0.95  # pedestrians walk on walkable ground
    assert load_scene_assets("coupa_2", sdd_root).onroad is None  # no P2T mask outside the test scenes


def test_missing_data_root_names_variable_and_path(monkeypatch, tmp_path):
    monkeypatch.delenv("LOOPCAST_SDD", raising=False)
    with pytest.raises(DataRootError, match="LOOPCAST_SDD"):
        resolve_data_root()
    monkeypatch.setenv("LOOPCAST_SDD", str(tmp_path / "nowhere"))
    with pytest.raises(DataRootError, match="nowhere.*trajnet"):
        resolve_data_root()
    with pytest.raises(DataRootError, match=r"missing TrajNet test split: .*test_trajnet.csv"):
        load_split("test", tmp_path)


def _write_csv(tmp_path, rows):
    p = tmp_path / "bad.csv"
    p.write_text("metaId,sceneId,trackId,frame,x,y\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return p


def test_csv_errors_name_file_and_meta_id(sdd_root, tmp_path):
    good = [(7, "quad_0", 1, 12 * i, 10.0 + i, 20.0) for i in range(20)]
    assert len(read_trajnet_csv(_write_csv(tmp_path, good), sdd_root)) == 1
    with pytest.raises(TrajnetFormatError, match=r"bad.csv: metaId 7 has 19 rows; expected 20"):
        read_trajnet_csv(_write_csv(tmp_path, good[:-1]), sdd_root)
    skip = good[:10] + [(7, "quad_0", 1, 12 * i + 12, 10.0, 20.0) for i in range(10, 20)]
    with pytest.raises(TrajnetFormatError, match=r"metaId 7 has frames .* step 12"):
        read_trajnet_csv(_write_csv(tmp_path, skip), sdd_root)
    with pytest.raises(TrajnetFormatError, match=r"line 3: non-numeric"):
        read_trajnet_csv(_write_csv(tmp_path, [good[0], (7, "quad_0", 1, 12, "abc", 20.0)] + good[2:]), sdd_root)
    with pytest.raises(TrajnetFormatError, match=r"no pixel-to-metre scale"):
        read_trajnet_csv(_write_csv(tmp_path, [(7, "mars_0", 1, 12 * i, 1.0, 1.0) for i in range(20)]), sdd_root)


def test_annotation_errors_name_file_and_line(tmp_path):
    p = tmp_path / "annotations.txt"
    p.write_text('0 1 2 3 4 0 0 0 0 "Pedestrian"\n0 1 2 3 4 1 0 0 "Pedestrian"\n')
    with pytest.raises(AnnotationFormatError, match=r"annotations.txt:2: 9 fields, expected 10"):
        read_annotations(p)
    p.write_text('0 1 2 3 4 0 0 0 0 "Pedestrian"\n0 1 2 x 4 1 0 0 0 "Biker"\n')
    with pytest.raises(AnnotationFormatError, match=r":2: non-integer"):
        read_annotations(p)
    p.write_text('0 1 2 3 4 0 0 0 0 "Dragon"\n')
    with pytest.raises(AnnotationFormatError, match=r":1: unknown label"):
        read_annotations(p)


def test_unknown_scene_lists_known(sdd_root):
    with pytest.raises(KeyError, match="unknown scene 'mars_0'.*quad_0"):
        load_scene_assets("mars_0", sdd_root)


def test_resample_leaves_a_gap_open_where_its_bridge_would_be_too_fast():
    from forecaster.data.annotations import RawAnnotations

    # one track: frames 0, 3 (0.1 s) and then 18 (0.5 s later): 10 px, then 100 px away
    ann = RawAnnotations(np.array([7, 7, 7]), np.array([0, 3, 18]), np.array([[0.0, 0.0], [10.0, 0.0], [110.0, 0.0]]),
                         np.zeros(3, bool), np.zeros(3, bool), np.array(["Biker"] * 3), None)
    slow = resample(ann, 0.1, max_gap_speed_px_s=1000.0)  # 200 px/s across the gap: bridged
    assert np.isfinite(slow.positions_px[0, :, 0]).all()
    np.testing.assert_allclose(slow.positions_px[0, 3, 0], 50.0)  # 0.3 s: 10 + 0.2 s × 200 px/s
    fast = resample(ann, 0.1, max_gap_speed_px_s=150.0)
    assert np.isfinite(fast.positions_px[0, :2, 0]).all() and np.isnan(fast.positions_px[0, 2:6, 0]).all()
