"""Closed-loop metrics on hand-built episode records with known answers, and the run folder's durability."""

import dataclasses
import json
import math

import numpy as np
import pytest

from testbed.runs.metrics import aggregate, bootstrap_ci, episode_metrics, spearman
from testbed.runs.record import EpisodeRecord
from testbed.world.contacts import Contact
from testbed.runs.results import append_record, finished_keys, read_records


def straight_record(key="k", speed=1.0, steps=50, dt=0.1, goal=(4.0, 0.0), contacts=(), dist=None):
    """Robot drives along +x at `speed` from the origin; stops at x=goal once reached."""
    xs = np.minimum(np.arange(steps + 1) * speed * dt, goal[0])
    v = np.where(np.arange(steps + 1) * speed * dt <= goal[0], speed, 0.0)
    v[0] = 0.0
    robot = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs), v, np.zeros_like(xs)], axis=1)
    d = np.full(steps + 1, 2.0) if dist is None else np.asarray(dist)
    return EpisodeRecord(key=key, meta={"forecaster": "cv"}, status="ok", dt_s=dt, goal=goal, duration_s=steps * dt,
                         times_s=(np.arange(steps + 1) * dt).tolist(), robot=robot.tolist(),
                         commands=[[speed, 0.0]] * steps, clipped=[False] * steps, min_dist_agents_m=d.tolist(),
                         min_dist_obstacles_m=[5.0] * (steps + 1), contacts=list(contacts),
                         controller_ms=[1.0, 2.0, 3.0, 4.0], forecaster_ms=[0.5, 0.5],
                         forecast_min_ade_m=[0.2, 0.4], forecast_min_fde_m=[0.5, 1.5])


def test_straight_run_to_goal():
    m = episode_metrics(straight_record())
    # goal at 4 m, tolerance 0.5 m: reached at x = 3.5 m -> t = 3.5 s
    assert m["success"] == 1 and m["timeout"] == 0 and m["collision"] == 0
    assert m["time_to_goal_s"] == pytest.approx(3.5)
    assert m["path_ratio"] == pytest.approx(1.0)  # 3.5 m driven, 3.5 m to the tolerance circle
    assert m["min_distance_m"] == pytest.approx(2.0) and m["intrusion_time"] == 0
    assert m["episode_min_ade_m"] == pytest.approx(0.3) and m["episode_min_fde_m"] == pytest.approx(1.0)
    assert m["controller_p50_ms"] == pytest.approx(2.5)
    assert m["mean_speed_mps"] == pytest.approx(1.0)  # 1 m/s on every step until inside the tolerance circle
    assert episode_metrics(straight_record(speed=0.5, steps=100))["mean_speed_mps"] == pytest.approx(0.5)
    assert m["detour_m"] == pytest.approx(0.0, abs=1e-12)


def test_detour_counts_the_metres_that_gained_nothing_even_without_arriving():
    """3 m away from the goal and back, then 1 m towards it, never arriving: 7 m driven, 1 m gained, 6 m of detour;
    ``path_ratio`` has nothing to say about it (NaN)."""
    rec = straight_record(steps=70, goal=(10.0, 0.0))
    xs = np.r_[np.linspace(0.0, -3.0, 31), np.linspace(-3.0, 0.0, 31)[1:], np.linspace(0.0, 1.0, 11)[1:]]
    robot = np.asarray(rec.robot)
    robot[:, 0] = xs
    m = episode_metrics(dataclasses.replace(rec, robot=robot.tolist()))
    assert m["success"] == 0 and math.isnan(m["path_ratio"])
    assert m["detour_m"] == pytest.approx(6.0)


def test_at_fault_contact_fails_success_and_counts_once_per_onset():
    c = [Contact(1.0, "agent", 3, "Pedestrian", 1.0, 0.0, True, 1.3),
         Contact(2.0, "agent", 3, "Pedestrian", 0.0, 0.0, False, 2.5)]
    m = episode_metrics(straight_record(contacts=c))
    assert m["agent_collisions"] == 2 and m["at_fault_collisions"] == 1
    assert m["collision"] == 1 and m["at_fault"] == 1 and m["success"] == 0
    not_fault = episode_metrics(straight_record(contacts=c[1:]))
    assert not_fault["collision"] == 1 and not_fault["at_fault"] == 0 and not_fault["success"] == 1


def test_timeout_freeze_and_intrusion():
    rec = straight_record(speed=0.0, steps=20, dist=np.r_[np.full(11, 0.3), np.full(10, 1.0)])
    m = episode_metrics(rec)
    assert m["timeout"] == 1 and m["success"] == 0 and math.isnan(m["time_to_goal_s"])
    assert m["freeze_time_s"] == pytest.approx(2.0)
    assert m["intrusion_time"] == pytest.approx(11 / 21)


def test_jerk_of_constant_acceleration_is_zero():
    rec = straight_record(steps=10)
    robot = np.array(rec.robot)
    robot[:, 3] = 0.2 * np.arange(11)
    rec = EpisodeRecord(**{**rec.__dict__, "robot": robot.tolist()})
    assert episode_metrics(rec)["mean_abs_jerk"] == pytest.approx(0.0, abs=1e-9)


def test_bootstrap_ci_brackets_mean_and_drops_nan():
    a = bootstrap_ci(np.r_[np.zeros(50), np.ones(50), np.nan])
    assert a.n == 100 and a.mean == pytest.approx(0.5) and a.lo < 0.5 < a.hi
    assert 0.35 < a.lo and a.hi < 0.65
    assert bootstrap_ci(np.array([np.nan])).n == 0


def test_aggregate_ignores_failed_episodes():
    ok = straight_record("a")
    bad = EpisodeRecord(key="b", meta={}, status="failed", reason="forecaster 'x' raised")
    agg = aggregate([ok, bad])
    assert agg["success"].n == 1


def test_spearman():
    assert spearman(np.array([1, 2, 3, 4]), np.array([10, 20, 30, 40])) == pytest.approx(1.0)
    assert spearman(np.array([1, 2, 3, 4]), np.array([4, 3, 2, 1])) == pytest.approx(-1.0)
    assert math.isnan(spearman(np.array([1, 2]), np.array([1, 2])))


def test_records_roundtrip_resume_and_corrupt_last_line(tmp_path):
    r1, r2 = straight_record("a"), straight_record("b")
    append_record(tmp_path, r1)
    append_record(tmp_path, r2)
    with open(tmp_path / "episodes.jsonl", "a") as fh:
        fh.write('{"key": "c", "meta": {}, "sta')  # a writer killed mid-line
    with pytest.warns(UserWarning, match=r"episodes.jsonl:3: skipping corrupt"):
        recs = read_records(tmp_path)
    assert [r.key for r in recs] == ["a", "b"]
    assert episode_metrics(recs[0]) == pytest.approx(episode_metrics(r1), nan_ok=True)
    append_record(tmp_path, straight_record("c"))  # starts on a fresh line
    with pytest.warns(UserWarning):
        assert set(finished_keys(tmp_path)) == {"a", "b", "c"}
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["key"] == "c"
