"""`forecaster bench`: throughput and loading figures as one JSON line (medians of repeats)."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Callable

from forecaster.data.annotations import annotations_path, read_annotations
from forecaster.data.trajnet import load_split, read_trajnet_csv
from forecaster.data.root import resolve_data_root
from forecaster.evaluate import build_forecaster, predict_samples

BENCH_ANNOTATIONS = "gates_5"  # 41,072 lines: the "one 40k-line annotations file" figure


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run_bench(data: str | Path | None = None, models: tuple[str, ...] = ("static", "cv", "cv-noise"), repeats: int = 5) -> dict:
    root = resolve_data_root(data)
    test = load_split("test", root)
    ann_file = annotations_path(BENCH_ANNOTATIONS, root)
    out: dict = {
        "load_train_npz_s": median_time(lambda: load_split("train-full", root), repeats),
        "load_train_csv_s": median_time(lambda: read_trajnet_csv(root / "trajnet" / "train_trajnet.csv", root), max(1, repeats // 2)),
        "parse_annotations_s": median_time(lambda: read_annotations(ann_file), repeats),
        "parse_annotations_lines": sum(1 for _ in open(ann_file)),
        "parse_annotations_file": BENCH_ANNOTATIONS,
        "samples_per_s": {},
        "test_samples": len(test),
    }
    for name in models:
        f = build_forecaster(name, k=20)
        wall = median_time(lambda: predict_samples(f, test, root), repeats)
        out["samples_per_s"][name] = len(test) / wall
    return out
