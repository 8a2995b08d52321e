"""Sweeps: identical metrics across engines and worker counts, SIGKILL of the parent then resume."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from testbed.runs.metrics import episode_metrics
from testbed.runs.results import read_records
from testbed.scenario.loader import file_hash, load_scenarios
from testbed.runs.sweep import expand, run_sweep

ROOT = Path(__file__).resolve().parents[2]
CIRCLE = ROOT / "scenarios" / "circle_crossing.py"


def _tasks(episodes=4, controller="straight", forecasters=("cv", "cv-noise")):
    scen = load_scenarios(CIRCLE, episodes=episodes)
    return expand(str(CIRCLE), file_hash(CIRCLE), scen, list(forecasters), controller)


def _metrics(run_dir):
    return {r.key: {k: v for k, v in episode_metrics(r).items() if not k.endswith("_ms")} for r in read_records(run_dir)}


def _same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        for m, v in a[key].items():
            w = b[key][m]
            assert (math.isnan(v) and math.isnan(w)) or v == w, (key, m, v, w)


def test_one_and_two_local_workers_give_identical_metrics(tmp_path):
    tasks = _tasks()
    run_sweep(tasks, tmp_path / "one", workers=1, progress=False)
    run_sweep(tasks, tmp_path / "two", workers=2, progress=False)
    _same(_metrics(tmp_path / "one"), _metrics(tmp_path / "two"))
    assert len(read_records(tmp_path / "two")) == len(tasks)


def test_mpc_results_do_not_depend_on_episode_order(tmp_path):
    """A worker reuses its controller: reset() must clear every warm start so the order does not matter."""
    tasks = _tasks(episodes=2, controller="mpc", forecasters=("cv",))
    run_sweep(tasks, tmp_path / "fwd", progress=False)
    run_sweep(tasks[::-1], tmp_path / "rev", progress=False)
    _same(_metrics(tmp_path / "fwd"), _metrics(tmp_path / "rev"))


def test_ray_engine_matches_local(tmp_path):
    pytest.importorskip("ray")
    tasks = _tasks(episodes=2)
    run_sweep(tasks, tmp_path / "local", workers=1, progress=False)
    run_sweep(tasks, tmp_path / "ray", workers=2, engine="ray", progress=False)
    _same(_metrics(tmp_path / "local"), _metrics(tmp_path / "ray"))


def test_sigkill_of_parent_then_rerun_finishes_each_episode_once(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "testbed.cli", "run", str(CIRCLE), "--episodes", "12", "--controller", "straight",
           "--forecaster", "cv", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    lines = out / "episodes.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and (not lines.exists() or len(lines.read_text().splitlines()) < 3):
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    n_before = len(lines.read_text().splitlines())
    assert 3 <= n_before < 12, "the sweep should have been killed midway"
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    keys, torn = [], []
    for i, x in enumerate(lines.read_text().splitlines(), 1):
        try:
            keys.append(json.loads(x)["key"])
        except json.JSONDecodeError:
            torn.append(i)  # the kill may land mid-write: that line stays, the reader skips it, its episode reruns
    assert len(keys) == 12 and len(set(keys)) == 12
    assert torn in ([], [n_before])
    assert len(read_records(out)) == 12


def test_bad_engine_and_duplicate_keys(tmp_path):
    tasks = _tasks(episodes=1)
    with pytest.raises(ValueError, match="unknown engine 'spark'"):
        run_sweep(tasks, tmp_path, engine="spark")
    with pytest.raises(ValueError, match="not unique"):
        run_sweep(tasks + tasks, tmp_path)


def test_a_second_run_cannot_share_a_live_run_folder(tmp_path):
    import subprocess
    import sys

    from testbed.runs.results import LOCK_FILE, RunFolderBusy, run_lock

    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (tmp_path / LOCK_FILE).write_text(str(live.pid))
        with pytest.raises(RunFolderBusy, match=rf"in use by another run \(pid {live.pid}"):
            with run_lock(tmp_path):
                pass
    finally:
        live.kill()
        live.wait()
    with pytest.warns(UserWarning, match="no longer running"):  # the holder died (SIGKILL): its lock is taken over
        with run_lock(tmp_path) as lock:
            assert lock.read_text() == str(__import__("os").getpid())
    assert not (tmp_path / LOCK_FILE).exists()


def test_bench_finds_the_scenario_files():
    """``testbed bench`` loads scenarios/ from the repository (it moved into testbed/bench/)."""
    from testbed.bench import _bench_scenarios

    assert len(_bench_scenarios(None, quick=True)) >= 2
