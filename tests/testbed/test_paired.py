"""Paired comparison: McNemar p and paired bootstrap CI against scipy and exact values on a hand-made table,
Holm's adjustment, the Connor (1987) detectable difference, and ``compare`` on records built by hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from testbed.runs.paired import compare, holm, mcnemar_exact, mcnemar_power, min_detectable_difference, pair_key, paired_bootstrap
from testbed.runs.record import EpisodeRecord
from testbed.world.contacts import Contact

# 40 paired episodes: (forecaster at fault, reference at fault) = (1, 1) x3, (1, 0) x2, (0, 1) x9, (0, 0) x26
TABLE = [(1, 1)] * 3 + [(1, 0)] * 2 + [(0, 1)] * 9 + [(0, 0)] * 26


def _outcomes() -> tuple[np.ndarray, np.ndarray]:
    x, y = np.array(TABLE, float).T
    return x, y


def test_mcnemar_exact_matches_the_binomial_by_hand_and_scipy():
    x, y = _outcomes()
    p, b, c = mcnemar_exact(x, y)
    assert (b, c) == (2, 9)
    by_hand = 2 * sum(__import__("math").comb(11, k) for k in range(3)) / 2**11  # two-sided, p = 0.5
    assert p == pytest.approx(by_hand, rel=1e-12) and p == pytest.approx(134 / 2048)
    assert p == pytest.approx(stats.binomtest(2, 11, 0.5).pvalue)
    assert mcnemar_exact(y, y)[0] == 1.0  # no discordant pair


def test_paired_bootstrap_matches_scipy_and_the_mean_difference():
    x, y = _outcomes()
    diff, lo, hi = paired_bootstrap(x, y, seed=3)
    assert diff == pytest.approx((2 - 9) / 40)
    ref = stats.bootstrap((x - y,), np.mean, n_resamples=20000, method="percentile", random_state=np.random.default_rng(1))
    assert lo == pytest.approx(ref.confidence_interval.low, abs=0.02)
    assert hi == pytest.approx(ref.confidence_interval.high, abs=0.02)
    assert lo < diff < hi < 0  # 2 vs 9: the interval lies below zero
    assert paired_bootstrap(y, y) == (0.0, 0.0, 0.0)


def test_holm_step_down():
    assert holm([0.01, 0.04, 0.03, None]) == pytest.approx([0.03, 0.06, 0.06, None])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


def test_min_detectable_difference_inverts_connor_power():
    n, discordant = 400, 40
    d = min_detectable_difference(n, discordant)
    assert mcnemar_power(d, discordant / n, n) == pytest.approx(0.8, abs=1e-4)
    z_a, z_b = stats.norm.ppf(0.975), stats.norm.ppf(0.8)
    psi = discordant / n
    n_needed = (z_a * np.sqrt(psi) + z_b * np.sqrt(psi - d**2)) ** 2 / d**2  # Connor (1987), solved for n
    assert n_needed == pytest.approx(n, rel=1e-3)
    assert min_detectable_difference(n, 0) is None and min_detectable_difference(10, 1) is None


def _record(scenario: int, fc: str, at_fault: bool) -> EpisodeRecord:
    contacts = [Contact(1.0, "agent", 7, "Pedestrian", 1.0, 0.0, True)] if at_fault else []
    return EpisodeRecord(key=f"sdd/s{scenario:02d}/{fc}/mpc/seed{scenario}", meta={"forecaster": fc}, status="ok",
                         goal=(1.0, 0.0), times_s=[0.0, 0.1], robot=[[0, 0, 0, 1, 0], [1, 0, 0, 1, 0]],
                         min_dist_agents_m=[1.0, 1.0], contacts=contacts)


def test_compare_pairs_by_key_and_reports_the_schema():
    recs = [_record(i, "cv", bool(ref)) for i, (_, ref) in enumerate(TABLE)]
    recs += [_record(i, "oracle", bool(mine)) for i, (mine, _) in enumerate(TABLE)]
    recs += [_record(i, "static", True) for i in range(30)]  # only 30 of the 40 episodes finished
    assert pair_key(recs[0]) == "sdd/s00/mpc/seed0"
    out = compare(recs, "cv")
    assert out["reference"] == "cv"
    pairs = {p["forecaster"]: p for p in out["pairs"]}
    o = pairs["oracle"]
    assert o["n"] == 40 and o["metrics"]["at_fault"]["discordant"] == [2, 9]
    assert o["metrics"]["at_fault"]["p"] == pytest.approx(134 / 2048)
    assert o["metrics"]["at_fault"]["kind"] == "rate" and o["metrics"]["min_distance_m"]["kind"] == "mean"
    assert o["metrics"]["min_distance_m"]["p"] is None
    s = pairs["static"]
    assert s["n"] == 30 and s["separated"] and "separated" in s["verdict"]
    ps = [o["metrics"]["at_fault"]["p"], s["metrics"]["at_fault"]["p"]]
    assert [o["metrics"]["at_fault"]["p_holm"], s["metrics"]["at_fault"]["p_holm"]] == pytest.approx(holm(ps))
    assert not o["separated"] and "not separated" in o["verdict"]  # Holm p = 0.065 * 1 or 2 > 0.05
    assert set(o) >= {"forecaster", "reference", "n", "metrics", "separated", "verdict", "mdd_at_fault"}
    assert compare(recs, "p2t")["pairs"] == []  # the reference is not in the run


def test_by_scene_counts_windows_and_the_sign_test_matches_scipy():
    """Three scenes: oracle lower in two, equal in one; the sign test is binomtest(2, 2) over the two."""
    def rec(i, fc, fault, scene, start):
        r = _record(i, fc, fault)
        return EpisodeRecord(**{**r.__dict__, "meta": {"forecaster": fc, "scene_id": scene, "scenario": {"start_s": start}}})
    recs = []
    for i in range(12):
        scene = ("a", "b", "c")[i % 3]
        start = 0.0 if scene != "c" else float(i)  # a and b: one start window each; c: four
        recs += [rec(i, "cv", scene != "c", scene, start), rec(i, "oracle", False, scene, start)]
    out = {p["forecaster"]: p for p in compare(recs, "cv")["pairs"]}["oracle"]["by_scene"]
    assert out["scenes"]["a"] == {"n": 4, "diff": -1.0, "discordant": [0, 4], "start_windows": 1}
    assert out["scenes"]["c"]["diff"] == 0.0 and out["scenes"]["c"]["start_windows"] == 4
    assert (out["lower"], out["higher"]) == (2, 0)
    assert out["sign_p"] == pytest.approx(stats.binomtest(2, 2, 0.5).pvalue) == pytest.approx(0.5)
