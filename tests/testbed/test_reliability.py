"""Runs you can trust (issue 17): signals, dead workers, retries, options that change a result, locks.

The signal tests run ``testbed run`` in a subprocess, signal it once a known number of episodes is
saved, and compare every saved episode with an uninterrupted run of the same keys: a saved episode
is a whole episode, and the same key gives the same metrics.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from testbed.cli import build_parser, main
from testbed.runs.episode import EpisodeConfig
from testbed.runs.metrics import episode_metrics
from testbed.runs.results import LOCK_FILE, read_records
from testbed.runs.sweep import expand, pending_tasks, run_sweep
from testbed.scenario.loader import file_hash, load_scenarios

ROOT = Path(__file__).resolve().parents[2]
CIRCLE = ROOT / "scenarios" / "circle_crossing.py"
EPISODES = 4


def _tasks(episodes=EPISODES, controller="mpc", forecasters=("cv",), config=EpisodeConfig(), data_digest=None):
    scen = load_scenarios(CIRCLE, episodes=episodes)
    return expand(str(CIRCLE), file_hash(CIRCLE), scen, list(forecasters), controller, config, data_digest)


def _metrics(run_dir):
    return {r.key: {k: v for k, v in episode_metrics(r).items() if not k.endswith("_ms")}
            for r in read_records(run_dir) if r.ok}


def _assert_same(saved, reference):
    for key, ms in saved.items():
        for m, v in ms.items():
            w = reference[key][m]
            assert (math.isnan(v) and math.isnan(w)) or v == w, (key, m, v, w)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run every interrupted one is compared with (MPC: the signal must not reach the solver)."""
    out = tmp_path_factory.mktemp("reference")
    run_sweep(_tasks(), out, workers=1, progress=False)
    return _metrics(out)


def _cmd(out, workers, episodes=EPISODES, extra=()):
    return [sys.executable, "-m", "testbed.cli", "run", str(CIRCLE), "--episodes", str(episodes), "--controller", "mpc",
            "--forecaster", "cv", "--out", str(out), "--no-progress", "--no-html", "--workers", str(workers), *extra]


def _lines(out):
    """The complete records so far: the run may be writing the last line while we read (a line is
    complete once its newline is written)."""
    path = out / "episodes.jsonl"
    if not path.exists():
        return []
    text = path.read_text()
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    return [json.loads(x) for x in complete.splitlines() if x.strip()]


def _wait_for(out, n, proc, timeout=240):
    deadline = time.time() + timeout
    while time.time() < deadline and len(_lines(out)) < n and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, f"the run ended before {n} episodes were saved"


def _start_and_wait_for_one(out, workers):
    """``testbed run`` in its own process group, returned once its first episode is saved."""
    proc = subprocess.Popen(_cmd(out, workers), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    _wait_for(out, 1, proc)
    return proc


def _children(pid):
    """Worker processes of ``pid`` (Linux /proc), without multiprocessing's resource tracker."""
    kids = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        for c in Path(f"/proc/{pid}/task/{tid}/children").read_text().split():
            cmd = Path(f"/proc/{c}/cmdline").read_bytes().decode(errors="replace")
            if "resource_tracker" not in cmd:
                kids.append(int(c))
    return kids


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_saves_whole_episodes_then_resume_matches_an_uninterrupted_run(tmp_path, reference, workers):
    out = tmp_path / "run"
    proc = _start_and_wait_for_one(out, workers)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole process group
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err
    assert "Resume with the same command" in err and "not run" in err
    saved = _lines(out)
    assert 1 <= len(saved) < EPISODES and all(r["status"] == "ok" for r in saved), err
    _assert_same(_metrics(out), reference)
    assert not (out / LOCK_FILE).exists()
    done = subprocess.run(_cmd(out, workers), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert len({r["key"] for r in _lines(out)}) == len(_lines(out)) == EPISODES
    _assert_same(_metrics(out), reference)


def test_second_ctrl_c_stops_at_once_and_records_nothing_half_run(tmp_path, reference):
    out = tmp_path / "run"
    proc = _start_and_wait_for_one(out, 1)
    time.sleep(0.3)  # into the next episode (an MPC episode here takes seconds)
    n = len(_lines(out))
    os.killpg(proc.pid, signal.SIGTERM)
    time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    t0 = time.time()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and time.time() - t0 < 10, err
    assert "stopped at once" in err
    assert len(_lines(out)) in (n, n + 1)  # the episode that finished between the two signals, at most
    _assert_same(_metrics(out), reference)


def test_a_killed_worker_fails_only_its_episode_and_retry_failed_reruns_it(tmp_path, reference):
    out = tmp_path / "run"
    proc = _start_and_wait_for_one(out, 2)
    workers = _children(proc.pid)
    assert len(workers) == 2, workers
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    recs = _lines(out)
    failed = [r for r in recs if r["status"] == "failed"]
    assert len(recs) == EPISODES and len(failed) <= 1, [r["reason"] for r in failed]
    if failed:  # (the kill can land between two episodes: then nothing failed, and that is right too)
        assert "worker died: killed by SIGKILL" in failed[0]["reason"]
    again = subprocess.run(_cmd(out, 2), capture_output=True, text=True, timeout=300)
    assert "(0 run now" in again.stderr  # failed episodes are kept until asked
    retry = subprocess.run(_cmd(out, 2, extra=("--retry-failed",)), capture_output=True, text=True, timeout=300)
    assert f"({len(failed)} run now" in retry.stderr, retry.stderr
    assert all(r.ok for r in read_records(out)) and len(read_records(out)) == EPISODES
    _assert_same(_metrics(out), reference)


def test_settings_that_change_an_outcome_rerun_the_episode(tmp_path, monkeypatch):
    """Latency mode and delay, timeout, forecaster checkpoint and data root are compared on a rerun."""
    from testbed import plugins

    tasks = _tasks(episodes=1, controller="straight", data_digest="data-a")
    run_sweep(tasks, tmp_path, progress=False)
    assert pending_tasks(tasks, tmp_path) == []
    for config in (EpisodeConfig(latency="measured"), EpisodeConfig(latency="fixed", fixed_latency_s=0.4),
                   EpisodeConfig(timeout_s=30.0)):
        assert len(pending_tasks(_tasks(1, "straight", config=config, data_digest="data-a"), tmp_path)) == 1, config
    # a synthetic crowd reads no data: the data root does not matter to it
    assert pending_tasks(_tasks(1, "straight", data_digest="data-b"), tmp_path) == []
    assert all(t.data_digest is None for t in tasks)
    monkeypatch.setattr(plugins, "forecaster_checkpoint", lambda name: "retrained")
    assert len(pending_tasks(tasks, tmp_path)) == 1


def test_a_change_to_the_simulation_code_reruns_the_episode(tmp_path, monkeypatch):
    """The controller / world / loop code is part of what a kept episode must match."""
    from testbed import plugins

    tasks = _tasks(episodes=1, controller="straight")
    run_sweep(tasks, tmp_path, progress=False)
    rec = read_records(tmp_path)[0]
    assert rec.meta["simulation_code"] == plugins.simulation_code_digest("straight") and len(rec.meta["simulation_code"]) == 16
    assert pending_tasks(tasks, tmp_path) == []
    monkeypatch.setattr(plugins, "simulation_code_digest", lambda spec: "edited-controller")
    assert len(pending_tasks(tasks, tmp_path)) == 1
    monkeypatch.undo()
    # a plug-in controller's own source counts too
    assert plugins.simulation_code_digest("testbed.control.straight:StraightController") != plugins.simulation_code_digest("straight")


def test_sdd_tasks_carry_the_data_root_digest(sdd_root):
    from testbed.runs.provenance import data_digest

    scen = load_scenarios(ROOT / "scenarios" / "sdd_crossings.py", data=str(sdd_root), episodes=1, scenes=["little_0"])
    tasks = expand("sdd_crossings.py", "h", scen, ["cv"], None, EpisodeConfig(), data_digest(sdd_root))
    assert tasks[0].data_digest == data_digest(sdd_root) is not None


def test_repeated_forecaster_flags_add_up_and_numeric_flags_are_checked(capsys):
    from testbed.cli import _options

    args = build_parser().parse_args(["run", str(CIRCLE), "--forecaster", "cv", "--forecaster", "cv-noise", "static"])
    assert _options(args).forecasters == ("cv", "cv-noise", "static")
    for flag, value in (("--timeout-s", "nan"), ("--timeout-s", "0"), ("--seed", "-5"), ("--workers", "0"),
                        ("--episodes", "two"), ("--latency-s", "inf"), ("--videos", "-1")):
        with pytest.raises(SystemExit) as exc:
            build_parser().parse_args(["run", str(CIRCLE), flag, value])
        assert exc.value.code == 2
        assert f"argument {flag}" in capsys.readouterr().err, (flag, value)


def test_latency_fixed_needs_its_delay_and_the_delay_reaches_the_loop(tmp_path, capsys):
    assert main(["run", str(CIRCLE), "--latency", "fixed", "--out", str(tmp_path)]) == 2
    assert "--latency fixed needs --latency-s" in capsys.readouterr().err
    assert main(["run", str(CIRCLE), "--latency-s", "0.2", "--out", str(tmp_path)]) == 2
    assert "only applies to --latency fixed" in capsys.readouterr().err
    from testbed.cli import RunOptions, _loop_config

    assert _loop_config(RunOptions(latency="fixed", latency_s=0.4)).fixed_latency_s == 0.4
    # and the loop uses it: each forecast reaches the controller 4 steps (0.4 s) after it was issued
    from testbed.runs.record import load_arrays

    run_sweep(_tasks(1, "straight", config=_loop_config(RunOptions(latency="fixed", latency_s=0.4))), tmp_path / "fixed",
              progress=False)
    arrays = load_arrays(read_records(tmp_path / "fixed")[0])
    assert len(arrays["fc_step"]) > 5 and set(arrays["fc_available_step"] - arrays["fc_step"]) == {4}


def test_too_many_workers_are_capped_with_a_warning(tmp_path):
    from testbed.runs.sweep import usable_cpus

    with pytest.warns(UserWarning, match=rf"--workers 1000 is more than the {usable_cpus()} usable cores"):
        assert run_sweep(_tasks(1, "straight"), tmp_path, workers=1000, progress=False) == 1


def test_a_second_run_on_a_live_folder_stops_unless_forced(tmp_path, capsys):
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / LOCK_FILE).write_text(str(live.pid))
        base = ["run", str(CIRCLE), "--episodes", "1", "--controller", "straight", "--forecaster", "cv",
                "--out", str(tmp_path), "--no-progress", "--no-html", "--workers", "1"]
        assert main(base) == 2
        assert f"in use by another run (pid {live.pid}" in capsys.readouterr().err
        with pytest.warns(UserWarning, match="the live run pid"):
            assert main(base + ["--force"]) == 0
        assert len(read_records(tmp_path)) == 1
    finally:
        live.kill()
        live.wait()


def test_common_options_work_with_every_scenario_file_or_are_named_once(tmp_path, capsys, sdd_root):
    """--data is the SDD root for the world whether or not scenarios() takes it; an option a file cannot use
    (--episodes for the one-episode tutorial, --scene for a synthetic plaza) is one note, not an error."""
    common = ["--data", str(sdd_root), "--controller", "straight", "--forecaster", "cv", "--no-progress", "--no-html",
              "--workers", "1", "--seed", "3", "--timeout-s", "600"]
    for script, extra, note in (("circle_crossing.py", ["--episodes", "1", "--scene", "a", "b"], "ignores --scene"),
                                ("my_first_scenario.py", ["--episodes", "2"], "ignores --episodes")):
        code = main(["run", str(ROOT / "scenarios" / script), "--out", str(tmp_path / script), *common, *extra])
        err = capsys.readouterr().err
        assert code == 0, err
        assert err.count(note) == 1 and "--data" not in err, err


def test_valid_json_that_is_not_a_record_is_skipped_with_file_and_line(tmp_path):
    from testbed.runs.report import summarize_run

    run_sweep(_tasks(1, "straight"), tmp_path, progress=False)
    path = tmp_path / "episodes.jsonl"
    with open(path, "a") as fh:
        fh.write('"hello"\n{"meta": null}\n{"key": "k", "meta": {}, "status": "done"}\n')
    with pytest.warns(UserWarning) as caught:
        recs = read_records(tmp_path)
    assert len(recs) == 1
    msgs = [str(w.message) for w in caught]
    assert any(f"{path}:2:" in m and "expected a JSON object" in m for m in msgs), msgs
    assert any(f"{path}:3:" in m and "field 'key'" in m for m in msgs), msgs
    assert any(f"{path}:4:" in m and "field 'status'" in m for m in msgs), msgs
    with pytest.warns(UserWarning):
        assert summarize_run(tmp_path, trajnet=False)["rows"]["cv"]["ok"] == 1


def test_the_report_counts_failures_by_reason(tmp_path):
    from testbed.runs.report import markdown_table, summarize_run
    from testbed.runs.results import append_record
    from testbed.runs.sweep import _failed

    tasks = _tasks(3, "straight")
    run_sweep(tasks[:1], tmp_path, progress=False)
    append_record(tmp_path, _failed(tasks[1], "worker died: killed by SIGKILL"))
    append_record(tmp_path, _failed(tasks[2], "worker died: killed by SIGSEGV"))
    summary = summarize_run(tmp_path, trajnet=False)
    assert summary["rows"]["cv"]["failure_reasons"] == {"worker died": 2}
    assert "Failures by reason: cv: worker died ×2" in markdown_table(summary)
    assert len(pending_tasks(tasks, tmp_path)) == 0 and len(pending_tasks(tasks, tmp_path, retry_failed=True)) == 2
