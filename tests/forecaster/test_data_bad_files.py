"""Damaged, stale or sloppy data files (issue 17): every reader either reads what the file means or fails
naming the file (and line). A synthetic data root in tmp_path: a scales file and tiny TrajNet files, no SDD."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from forecaster.data import load_split, read_annotations, read_trajnet_csv
from forecaster.data.annotations import MIN_TRACK_FRAMES, AnnotationFormatError
from forecaster.data.scales import load_scales
from forecaster.data.trajnet import TrajnetFormatError, TrajnetWarning, read_trajnet_npz

MPP = 0.05


@pytest.fixture
def root(tmp_path):
    """A data root with one scale (quad_0) and an empty trajnet/ folder."""
    (tmp_path / "scales").mkdir()
    (tmp_path / "scales" / "estimated_scales.yaml").write_text(f"quad:\n  video0:\n    certainty: 1.0\n    scale: {MPP}\n")
    (tmp_path / "trajnet").mkdir()
    return tmp_path


def _window(x0: float) -> list[tuple]:
    return [(7, "quad_0", 1, 12 * i, x0 + i, 20.0) for i in range(20)]


def _write_csv(path, rows, sep=","):
    path.write_text(sep.join(("metaId", "sceneId", "trackId", "frame", "x", "y")) + "\n"
                    + "".join(sep.join(map(str, r)) + "\n" for r in rows))
    return path


def _write_npz(path, x0: float):
    rows = _window(x0)
    np.savez(path, traj=np.array([[(r[4], r[5]) for r in rows]]), frames=np.array([[r[3] for r in rows]]),
             sceneId=np.array(["quad_0"]), trackId=np.array([1]), metaId=np.array([7]))
    return path


def _age(path, seconds: float) -> None:
    t = path.stat().st_mtime - seconds
    os.utime(path, (t, t))


def test_csv_newer_than_npz_wins_with_a_warning_naming_both(root):
    npz = _write_npz(root / "trajnet" / "test_trajnet.npz", 100.0)
    csv_path = _write_csv(root / "trajnet" / "test_trajnet.csv", _window(500.0))
    _age(npz, 60)
    with pytest.warns(TrajnetWarning) as caught:
        s = load_split("test", root)
    msg = str(caught[0].message)
    assert str(csv_path) in msg and str(npz) in msg and "newer" in msg
    assert s.source == str(csv_path) and s.xy_px[0, 0, 0] == 500.0


def test_npz_newer_than_csv_is_read_silently(root, recwarn):
    csv_path = _write_csv(root / "trajnet" / "test_trajnet.csv", _window(500.0))
    npz = _write_npz(root / "trajnet" / "test_trajnet.npz", 100.0)
    _age(csv_path, 60)
    s = load_split("test", root)
    assert s.source == str(npz) and s.xy_px[0, 0, 0] == 100.0
    assert not [w for w in recwarn if issubclass(w.category, TrajnetWarning)]


def test_truncated_npz_falls_back_to_the_csv_with_a_warning(root):
    csv_path = _write_csv(root / "trajnet" / "test_trajnet.csv", _window(500.0))
    npz = _write_npz(root / "trajnet" / "test_trajnet.npz", 100.0)
    _age(csv_path, 60)
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    with pytest.warns(TrajnetWarning, match=rf"{re.escape(str(npz))}: not a readable NPZ archive .*reading {re.escape(str(csv_path))} instead"):
        s = load_split("test", root)
    assert s.source == str(csv_path) and s.xy_px[0, 0, 0] == 500.0


def test_truncated_npz_without_csv_is_an_error_naming_it(root):
    npz = _write_npz(root / "trajnet" / "test_trajnet.npz", 100.0)
    npz.write_bytes(npz.read_bytes()[:300])
    with pytest.raises(TrajnetFormatError, match=rf"{re.escape(str(npz))}: not a readable NPZ archive"):
        load_split("test", root)


def test_garbage_npz_is_an_error_naming_it(root):
    npz = root / "trajnet" / "test_trajnet.npz"
    npz.write_bytes(b"this is not an archive\x00\x01" * 20)
    with pytest.raises(TrajnetFormatError, match=rf"{re.escape(str(npz))}: not a readable NPZ archive"):
        read_trajnet_npz(npz, root)
    np.save(root / "one.npy", np.zeros(3))  # a lone array renamed to .npz
    (root / "one.npy").rename(npz)
    with pytest.raises(TrajnetFormatError, match=rf"{re.escape(str(npz))}: not a readable NPZ archive"):
        read_trajnet_npz(npz, root)


def test_npz_with_inconsistent_arrays_names_them(root):
    npz = root / "trajnet" / "test_trajnet.npz"
    np.savez(npz, traj=np.zeros((2, 20, 2)), frames=np.zeros((2, 20), int), sceneId=np.array(["quad_0"]),
             trackId=np.array([1, 2]), metaId=np.array([1, 2]))
    with pytest.raises(TrajnetFormatError, match=rf"{re.escape(str(npz))}: sceneId \(1,\); expected shape \(2,\)"):
        read_trajnet_npz(npz, root)


def test_csv_fields_with_surrounding_whitespace_are_read(root):
    p = _write_csv(root / "spaced.csv", [(f" {a} ", f"  {b}", f"{c} ", f" {d}", f" {x} ", f"{y}  ") for a, b, c, d, x, y in _window(3.0)],
                   sep=", ")
    s = read_trajnet_csv(p, root)
    assert s.scene_id.tolist() == ["quad_0"] and s.meta_id.tolist() == [7]
    assert s.meters_per_pixel[0] == MPP and s.xy_px[0, 19, 0] == 22.0


def test_csv_blank_lines_are_skipped_and_line_numbers_stay_the_file_lines(root):
    p = root / "blank.csv"
    rows = _window(3.0)
    body = "".join(",".join(map(str, r)) + "\n" for r in rows[:5]) + "\n   \n"
    body += ",".join(map(str, (7, "quad_0", 1, "60.5", 8.0, 20.0))) + "\n"
    p.write_text("metaId,sceneId,trackId,frame,x,y\n" + body)
    with pytest.raises(TrajnetFormatError, match=r"blank.csv: line 9: frame must be an integer, got '60.5'"):
        read_trajnet_csv(p, root)


def test_binary_csv_is_an_error_naming_the_file(root):
    p = root / "binary.csv"
    p.write_bytes(b"metaId,sceneId,trackId,frame,x,y\n\xff\xfe\x00garbage\n")
    with pytest.raises(TrajnetFormatError, match=r"binary.csv: line \d+: not a text CSV"):
        read_trajnet_csv(p, root)


def test_damaged_csv_newer_than_npz_is_reported_not_hidden(root):
    """The issue's case: the CSV was damaged after the NPZ was built; the stale NPZ is no longer used."""
    npz = _write_npz(root / "trajnet" / "test_trajnet.npz", 100.0)
    csv_path = _write_csv(root / "trajnet" / "test_trajnet.csv", _window(500.0)[:-1] + [(7, "quad_0", 1, 228, "oops", 20.0)])
    _age(npz, 60)
    with pytest.warns(TrajnetWarning), pytest.raises(TrajnetFormatError, match=rf"{re.escape(str(csv_path))}: line 21: non-numeric"):
        load_split("test", root)


@pytest.mark.parametrize("text", ["", "\n  \n"], ids=["empty", "blank-lines"])
def test_empty_annotations_is_an_error_naming_the_file(tmp_path, text):
    p = tmp_path / "annotations.txt"
    p.write_text(text)
    with pytest.raises(AnnotationFormatError, match=rf"{re.escape(str(p))}: no boxes \(empty file\)"):
        read_annotations(p)


def _boxes(n: int, frame_step: int = 1, lost: int = 0) -> str:
    return "".join(f'0 10 20 30 40 {i * frame_step} {lost} 0 0 "Pedestrian"\n' for i in range(n))


def test_ten_line_annotations_are_too_short_for_one_track(tmp_path):
    p = tmp_path / "annotations.txt"
    p.write_text(_boxes(10))
    with pytest.raises(AnnotationFormatError, match=rf"{re.escape(str(p))}: too short to hold one track: 10 boxes, .* spans 9 frames"):
        read_annotations(p)
    p.write_text(_boxes(10, lost=1))
    with pytest.raises(AnnotationFormatError, match=rf"{re.escape(str(p))}: all 10 boxes are marked lost"):
        read_annotations(p)
    p.write_text(_boxes(2, frame_step=MIN_TRACK_FRAMES))  # exactly one window: readable
    assert len(read_annotations(p)) == 2


def test_annotations_with_extra_whitespace_are_read(tmp_path):
    p = tmp_path / "annotations.txt"
    p.write_text("".join(f'  0  10 20\t30 40 {i * 12} 0 0 0   "Biker"  \n' for i in range(20)))
    ann = read_annotations(p)
    assert len(ann) == 20 and ann.label[0] == "Biker" and ann.center_px[0].tolist() == [20.0, 30.0]


def test_binary_annotations_is_an_error_naming_the_file(tmp_path):
    p = tmp_path / "annotations.txt"
    p.write_bytes(b"\xff\xfe\x00\x01garbage")
    with pytest.raises(AnnotationFormatError, match=rf"{re.escape(str(p))}: not a text file"):
        read_annotations(p)


def test_bad_scales_file_is_an_error_naming_it(tmp_path):
    (tmp_path / "scales").mkdir()
    path = tmp_path / "scales" / "estimated_scales.yaml"
    path.write_text("quad:\n  video0:\n    scale: big\n")
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))}: entry quad/video0: scale 'big' is not a number"):
        load_scales(tmp_path)
    other = tmp_path / "b"
    (other / "scales").mkdir(parents=True)
    (other / "scales" / "estimated_scales.yaml").write_text("[unclosed: {\n")
    with pytest.raises(ValueError, match=rf"{re.escape(str(other))}/scales/estimated_scales.yaml: not readable YAML"):
        load_scales(other)
