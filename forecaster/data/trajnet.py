"""TrajNet SDD split reader: 20-step pedestrian windows (8 observed + 12 future, 0.4 s).

Accepts the shipped split (``trajnet/{train,test}_trajnet.{npz,csv}``) or any CSV with
columns ``metaId,sceneId,trackId,frame,x,y`` (pixels of the scene's reference image,
raw 30 fps frame numbers), so new evaluation sets can be plugged in. An optional 7th column
``label`` gives each window's agent class (an SDD label, e.g. ``Biker``; the same on every row of a
window); without it every window is a pedestrian, as in TrajNet.
"""

from __future__ import annotations

import csv
import warnings
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forecaster.constants import HISTORY_STEPS, HORIZON_STEPS
from forecaster.data.root import DataRootError, require_file, resolve_data_root
from forecaster.data.scales import load_scales

WINDOW = HISTORY_STEPS + HORIZON_STEPS
FRAME_STEP = 12
CSV_COLUMNS = ("metaId", "sceneId", "trackId", "frame", "x", "y")
LABEL_COLUMN = "label"  # optional 7th column: the window's agent class

# Validation split: whole train videos (~15% of train), so it measures generalisation to
# unseen scenes as test does. Every model/hyper-parameter choice is made on it.
VAL_VIDEOS = ("bookstore_3", "gates_1", "hyang_6", "nexus_0", "gates_8")
SPLITS = ("train", "val", "test", "train-full")


class TrajnetFormatError(ValueError):
    """A TrajNet file violates the format; the message names the file and the metaId or line."""


class TrajnetWarning(UserWarning):
    """A TrajNet file was passed over for another (a stale or unreadable NPZ); the message names both."""


@dataclass(frozen=True)
class TrajnetSamples:
    """N trajectory windows.

    Attributes:
        meta_id: int [N] trajectory ids.
        scene_id: str [N] ``<scene>_<video>``.
        track_id: int [N].
        frames: int [N, 20] raw 30 fps frame numbers.
        xy_px: float [N, 20, 2] pixels of the reference image.
        meters_per_pixel: float [N] per-scene scale.
        source: where the samples came from (file path).
        agent_class: str [N] SDD label of each window, or None: all pedestrians (TrajNet).
    """

    meta_id: np.ndarray
    scene_id: np.ndarray
    track_id: np.ndarray
    frames: np.ndarray
    xy_px: np.ndarray
    meters_per_pixel: np.ndarray
    source: str
    agent_class: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.meta_id.shape[0])

    @property
    def xy_m(self) -> np.ndarray:
        return self.xy_px * self.meters_per_pixel[:, None, None]

    @property
    def history_px(self) -> np.ndarray:
        return self.xy_px[:, :HISTORY_STEPS]

    @property
    def future_px(self) -> np.ndarray:
        return self.xy_px[:, HISTORY_STEPS:]

    @property
    def history_m(self) -> np.ndarray:
        return self.xy_m[:, :HISTORY_STEPS]

    @property
    def future_m(self) -> np.ndarray:
        return self.xy_m[:, HISTORY_STEPS:]

    @property
    def scenes(self) -> list[str]:
        return sorted(set(self.scene_id.tolist()))

    def select(self, mask: np.ndarray) -> "TrajnetSamples":
        """A subset by boolean mask or index array."""
        return TrajnetSamples(
            self.meta_id[mask], self.scene_id[mask], self.track_id[mask], self.frames[mask],
            self.xy_px[mask], self.meters_per_pixel[mask], self.source,
            None if self.agent_class is None else self.agent_class[mask],
        )

    @property
    def classes(self) -> np.ndarray:
        """str [N] agent class of each window (``Pedestrian`` where the file gave none)."""
        return np.full(len(self), "Pedestrian") if self.agent_class is None else self.agent_class


def _check_windows(path: str, meta: np.ndarray, frames: np.ndarray) -> None:
    steps = np.diff(frames, axis=1)
    bad = np.nonzero(np.any(steps != FRAME_STEP, axis=1))[0]
    if bad.size:
        i = int(bad[0])
        raise TrajnetFormatError(
            f"{path}: metaId {int(meta[i])} has frames {frames[i].tolist()}; expected {WINDOW} frames with step {FRAME_STEP}"
        )


def _assemble(path: str, meta_rows, scene_rows, track_rows, frame_rows, xy_rows, root: Path | None, scales=None,
              label_rows=None) -> TrajnetSamples:
    order = np.lexsort((frame_rows, meta_rows))
    meta_rows, frame_rows = meta_rows[order], frame_rows[order]
    scene_rows, track_rows, xy_rows = scene_rows[order], track_rows[order], xy_rows[order]
    uniq, start, counts = np.unique(meta_rows, return_index=True, return_counts=True)
    bad = np.nonzero(counts != WINDOW)[0]
    if bad.size:
        i = int(bad[0])
        raise TrajnetFormatError(f"{path}: metaId {int(uniq[i])} has {int(counts[i])} rows; expected {WINDOW} (8 observed + 12 future)")
    n = uniq.size
    frames = frame_rows.reshape(n, WINDOW)
    _check_windows(path, uniq, frames)
    scene_w = scene_rows.reshape(n, WINDOW)
    if np.any(scene_w != scene_w[:, :1]):
        i = int(np.nonzero(np.any(scene_w != scene_w[:, :1], axis=1))[0][0])
        raise TrajnetFormatError(f"{path}: metaId {int(uniq[i])} spans several sceneIds {sorted(set(scene_w[i]))}")
    scene_id = scene_w[:, 0]
    if scales is None:
        scales = load_scales(resolve_data_root(root) if root is not None else resolve_data_root())
    missing = sorted(set(scene_id.tolist()) - set(scales))
    if missing:
        raise TrajnetFormatError(f"{path}: sceneId(s) {missing} have no pixel-to-metre scale in scales/estimated_scales.yaml")
    mpp = np.array([scales[s] for s in scene_id], dtype=np.float64)
    return TrajnetSamples(
        meta_id=uniq.astype(np.int64), scene_id=scene_id.astype(str), track_id=track_rows.reshape(n, WINDOW)[:, 0].astype(np.int64),
        frames=frames.astype(np.int64), xy_px=xy_rows.reshape(n, WINDOW, 2).astype(np.float64), meters_per_pixel=mpp, source=path,
        agent_class=None if label_rows is None else _window_labels(path, uniq, label_rows[order].reshape(n, WINDOW)),
    )


def _window_labels(path: str, meta: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """str [N] one SDD label per window; a window with two labels or an unknown one raises, naming it."""
    from forecaster.data.annotations import LABELS

    odd = np.nonzero(np.any(labels != labels[:, :1], axis=1))[0]
    if odd.size:
        i = int(odd[0])
        raise TrajnetFormatError(f"{path}: metaId {int(meta[i])} has several labels {sorted(set(labels[i]))}; expected one per window")
    unknown = sorted(set(labels[:, 0].tolist()) - set(LABELS))
    if unknown:
        i = int(np.nonzero(labels[:, 0] == unknown[0])[0][0])
        raise TrajnetFormatError(f"{path}: label(s) {unknown} are not SDD classes (first at metaId {int(meta[i])}); "
                                 f"expected one of {', '.join(LABELS)}")
    return labels[:, 0].astype(str)


def read_trajnet_csv(path: str | Path, root: Path | None = None) -> TrajnetSamples:
    """Read a TrajNet-format CSV (header ``metaId,sceneId,trackId,frame,x,y``, optionally ``,label``: the
    window's agent class). Whitespace around a field
    and blank lines are ignored; every error names the file and, where it applies, the line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"TrajNet CSV {path} does not exist")
    rows, lines = _csv_rows(path)
    cols = list(zip(*rows))
    meta, track, frame = (_int_column(path, rows, lines, cols, j) for j in (0, 2, 3))
    xy = np.stack([_float_column(path, rows, lines, cols, j) for j in (4, 5)], axis=1)
    if not np.all(np.isfinite(xy)):
        i = int(np.nonzero(~np.isfinite(xy).all(axis=1))[0][0])
        raise TrajnetFormatError(f"{path}: line {lines[i]}: x,y must be finite, got {rows[i][4:]}")
    scene = np.array([s.strip() for s in cols[1]], dtype=object)
    label = np.array([s.strip() for s in cols[6]], dtype=object) if len(cols) > len(CSV_COLUMNS) else None
    return _assemble(str(path), meta, scene, track, frame, xy, root, label_rows=label)


def _csv_rows(path: Path) -> tuple[list[list[str]], list[int]]:
    """The data rows (header checked, blank lines dropped) and each row's line number in the file."""
    rows: list[list[str]] = []
    lines: list[int] = []
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader, None)
            names = None if header is None else tuple(h.strip() for h in header)
            if names not in (CSV_COLUMNS, (*CSV_COLUMNS, LABEL_COLUMN)):
                raise TrajnetFormatError(f"{path}: line 1: header {header}, expected {','.join(CSV_COLUMNS)}"
                                         f" (and optionally ,{LABEL_COLUMN})")
            for r in reader:
                if any(f.strip() for f in r):
                    rows.append(r)
                    lines.append(reader.line_num)
        except (UnicodeDecodeError, csv.Error) as exc:
            raise TrajnetFormatError(f"{path}: line {reader.line_num + 1}: not a text CSV ({exc})") from None
    if not rows:
        raise TrajnetFormatError(f"{path}: no data rows after the header")
    bad = [i for i, r in enumerate(rows) if len(r) != len(names)]
    if bad:
        raise TrajnetFormatError(f"{path}: line {lines[bad[0]]}: {len(rows[bad[0]])} fields, expected {len(names)} ({','.join(names)})")
    return rows, lines


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _float_column(path: Path, rows: list[list[str]], lines: list[int], cols: list[tuple[str, ...]], j: int) -> np.ndarray:
    """Column ``j`` as float64; an error names the line and the row when a field is not a number."""
    try:
        return np.array(cols[j], dtype=np.float64)
    except ValueError:
        i = next(i for i, r in enumerate(rows) if not _is_float(r[j]))
        raise TrajnetFormatError(f"{path}: line {lines[i]}: non-numeric field in {rows[i]}") from None


def _int_column(path: Path, rows: list[list[str]], lines: list[int], cols: list[tuple[str, ...]], j: int) -> np.ndarray:
    """Column ``j`` as int64; an error names the line, the column and the value when one is not an integer."""
    v = _float_column(path, rows, lines, cols, j)
    bad = np.nonzero(~np.isfinite(v) | (v != np.round(v)))[0]
    if bad.size:
        i = int(bad[0])
        raise TrajnetFormatError(f"{path}: line {lines[i]}: {CSV_COLUMNS[j]} must be an integer, got {rows[i][j].strip()!r}")
    return v.astype(np.int64)


NPZ_ARRAYS = ("traj", "frames", "sceneId", "trackId", "metaId")


def read_trajnet_npz(path: str | Path, root: Path | None = None) -> TrajnetSamples:
    """Read the NPZ form (``traj`` [N,20,2], ``frames`` [N,20], ``sceneId``, ``trackId``, ``metaId`` [N]);
    a truncated or garbage file is a TrajnetFormatError naming it."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = set(NPZ_ARRAYS) - set(z.files)
            if missing:
                raise TrajnetFormatError(f"{path}: missing arrays {sorted(missing)}; expected {', '.join(NPZ_ARRAYS)}")
            traj, frames, scene, track, meta = (z[k] for k in NPZ_ARRAYS)
    except (OSError, ValueError, EOFError, TypeError, zipfile.BadZipFile, zlib.error) as exc:
        if isinstance(exc, TrajnetFormatError):
            raise
        raise TrajnetFormatError(f"{path}: not a readable NPZ archive ({type(exc).__name__}: {exc})") from None
    n = traj.shape[0] if traj.ndim else -1
    if traj.shape[1:] != (WINDOW, 2) or frames.shape != (n, WINDOW):
        raise TrajnetFormatError(f"{path}: traj has shape {traj.shape}, frames {frames.shape}; expected [N, {WINDOW}, 2] and [N, {WINDOW}]")
    odd = [f"{k} {a.shape}" for k, a in (("sceneId", scene), ("trackId", track), ("metaId", meta)) if a.shape != (n,)]
    if odd:
        raise TrajnetFormatError(f"{path}: {', '.join(odd)}; expected shape ({n},) like traj's first axis")
    return _assemble(
        str(path), np.repeat(meta, WINDOW), np.repeat(np.char.strip(scene.astype(str)), WINDOW).astype(object),
        np.repeat(track, WINDOW), frames.reshape(-1), traj.reshape(-1, 2), root,
    )


def load_split(split: str, data: str | Path | None = None) -> TrajnetSamples:
    """``train`` (train minus the validation videos), ``val``, ``test`` or ``train-full``."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    root = resolve_data_root(data)
    samples = read_split_file(root, "test" if split == "test" else "train")
    if split in ("test", "train-full"):
        return samples
    in_val = np.isin(samples.scene_id, VAL_VIDEOS)
    if split == "val" and not in_val.any():
        raise DataRootError(f"{samples.source}: none of the validation videos {VAL_VIDEOS} present")
    return samples.select(in_val if split == "val" else ~in_val)


def read_split_file(root: Path, file_split: str) -> TrajnetSamples:
    """``trajnet/<file_split>_trajnet.npz`` (fast), unless its CSV is newer (the CSV wins: the NPZ is a stale
    copy) or the NPZ cannot be read (the CSV is read instead); both cases warn, naming both files."""
    npz = root / "trajnet" / f"{file_split}_trajnet.npz"
    csv_path = root / "trajnet" / f"{file_split}_trajnet.csv"
    if not npz.is_file():
        return read_trajnet_csv(require_file(csv_path, f"TrajNet {file_split} split"), root)
    if csv_path.is_file() and csv_path.stat().st_mtime > npz.stat().st_mtime:
        warnings.warn(TrajnetWarning(f"{csv_path} is newer than {npz}: reading the CSV (delete or rebuild the stale NPZ "
                                     "to load faster)"), stacklevel=3)
        return read_trajnet_csv(csv_path, root)
    try:
        return read_trajnet_npz(npz, root)
    except TrajnetFormatError as exc:
        if not csv_path.is_file():
            raise
        warnings.warn(TrajnetWarning(f"{exc}; reading {csv_path} instead"), stacklevel=3)
        return read_trajnet_csv(csv_path, root)


def load_samples(split: str | None = None, csv_path: str | Path | None = None, data: str | Path | None = None) -> TrajnetSamples:
    """One entry point for the CLI: a named split or any TrajNet-format CSV."""
    if csv_path is not None:
        return read_trajnet_csv(csv_path, resolve_data_root(data))
    return load_split(split or "test", data)
