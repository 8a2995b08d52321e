"""Paired comparison of forecasters: every forecaster drives the *identical* episodes, so compare them
episode by episode against a reference (default ``cv``), not through overlapping marginal intervals.

For each forecaster and the reference, over the episode keys both finished ok (paired by the key with
the forecaster part removed: same scenario file, scenario, controller and seed):

* rate metrics (the registry's ``rate=True``): the difference of rates, a paired bootstrap 95 % CI
  (``scipy.stats.bootstrap``, ``paired=True``, percentile), and the exact McNemar p-value: a two-sided
  binomial test on the discordant episodes (``scipy.stats.binomtest``), Holm-corrected across forecasters;
* continuous metrics (the registry's other metrics with a direction, ``higher_is_better`` set): the mean
  paired difference over the episodes where both are defined, with a paired bootstrap 95 % CI;
* the smallest at-fault difference the run could detect at 80 % power (α = 0.05, two-sided), given the
  observed discordance: Connor's (1987) normal approximation of McNemar's test,
  n = (z_{α/2}·√ψ + z_β·√(ψ − δ²))² / δ² with ψ the discordant share, solved for δ (``scipy.optimize.brentq``);
* ``by_scene``: Δ at-fault per scene, with the number of distinct start windows there, and an exact sign test
  over the scenes whose Δ is not 0. The episode-level tests treat episodes as independent, but episodes of one
  short recording share its crowd (SDD clips of 17-19 s give one or two start windows, so 125 episodes there
  are 125 start/goal pairs in the same crowd); a difference that holds scene by scene does not rest on that.

Differences are forecaster minus reference: a negative Δ at-fault means fewer at-fault collisions.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from testbed.runs.metrics import METRICS, episode_metrics
from testbed.runs.record import EpisodeRecord

DEFAULT_REFERENCE = "cv"
ALPHA = 0.05
POWER = 0.8
RESAMPLES = 2000
HEADLINE = "at_fault"


def pair_key(rec: EpisodeRecord) -> str:
    """The episode key without its forecaster part: ``<file>/<scenario>/<fc>/<controller>/seed<N>`` ->
    ``<file>/<scenario>/<controller>/seed<N>`` (forecaster names hold no '/': names or ``module:Class``)."""
    parts = rec.key.split("/")
    if len(parts) < 5:
        raise ValueError(f"episode key {rec.key!r}: expected <file>/<scenario>/<forecaster>/<controller>/seed<N>")
    return "/".join(parts[:-3] + parts[-2:])


def paired_metrics() -> list[str]:
    """Metrics compared pairwise: the rates, then the continuous metrics with a direction."""
    rates = [n for n, m in METRICS.items() if m.rate]
    means = [n for n, m in METRICS.items() if not m.rate and m.higher_is_better is not None]
    return rates + means


def paired_bootstrap(x: np.ndarray, y: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """Mean of x − y over paired episodes and its 95 % percentile bootstrap CI (episodes resampled in pairs)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    diff = float(np.mean(x - y)) if len(x) else float("nan")
    if len(x) < 2:
        return diff, float("nan"), float("nan")
    if np.all(x - y == (x - y)[0]):  # no variation: every resample gives the same difference
        return diff, diff, diff
    res = stats.bootstrap((x, y), lambda a, b, axis=-1: np.mean(a - b, axis=axis), paired=True, vectorized=True,
                          n_resamples=RESAMPLES, confidence_level=1 - ALPHA, method="percentile",
                          random_state=np.random.default_rng(seed))
    return diff, float(res.confidence_interval.low), float(res.confidence_interval.high)


def mcnemar_exact(x: np.ndarray, y: np.ndarray) -> tuple[float, int, int]:
    """Exact McNemar p-value for paired 0/1 outcomes: binomial test of b = #(x=1, y=0) among the b + c
    discordant pairs (p = 0.5, two-sided); 1.0 without discordant pairs. Returns (p, b, c)."""
    x, y = np.asarray(x) > 0.5, np.asarray(y) > 0.5
    b, c = int(np.sum(x & ~y)), int(np.sum(~x & y))
    p = 1.0 if b + c == 0 else float(stats.binomtest(b, b + c, 0.5).pvalue)
    return p, b, c


def holm(pvalues: list[float | None]) -> list[float | None]:
    """Holm's step-down adjustment (None entries are skipped). scipy has no Holm (``false_discovery_control``
    is Benjamini-Hochberg/Yekutieli) and statsmodels is not a dependency, hence these few lines."""
    idx = [i for i, p in enumerate(pvalues) if p is not None]
    order = sorted(idx, key=lambda i: pvalues[i])
    out: list[float | None] = [None] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(order) - rank) * pvalues[i]))
        out[i] = running
    return out


def mcnemar_power(delta: float, psi: float, n: int, alpha: float = ALPHA) -> float:
    """Connor (1987) approximate power of the two-sided McNemar test for a rate difference ``delta`` when a
    share ``psi`` of the n pairs is discordant."""
    if n <= 0 or psi <= 0 or delta <= 0 or psi - delta**2 <= 0:
        return 0.0
    z = stats.norm.ppf(1 - alpha / 2)
    return float(stats.norm.cdf((np.sqrt(n) * delta - z * np.sqrt(psi)) / np.sqrt(psi - delta**2)))


def min_detectable_difference(n: int, discordant: int, power: float = POWER, alpha: float = ALPHA) -> float | None:
    """Smallest |δ| (rate difference) detectable with ``power`` by McNemar at this n and discordant share
    (Connor 1987), solved numerically; None when even δ = ψ (all discordant pairs one way) is not detectable."""
    if n <= 0 or discordant <= 0:
        return None
    psi = discordant / n
    hi = min(psi, np.sqrt(psi) * (1 - 1e-9))
    if mcnemar_power(hi, psi, n, alpha) < power:
        return None
    return float(optimize.brentq(lambda d: mcnemar_power(d, psi, n, alpha) - power, 1e-9, hi, xtol=1e-6))


@dataclass(frozen=True)
class PairedValues:
    """Per-episode metric values of one forecaster and the reference on their common keys (same order)."""

    forecaster: str
    keys: list[str]
    mine: dict[str, np.ndarray]
    ref: dict[str, np.ndarray]


def paired_values(records: list[EpisodeRecord], reference: str, metrics: list[str] | None = None,
                  cache: dict[str, dict[str, float]] | None = None) -> list[PairedValues]:
    """Every other forecaster against ``reference`` on the keys both finished ok (``cache``: key -> episode_metrics)."""
    metrics = metrics or paired_metrics()
    table: dict[str, dict[str, dict[str, float]]] = defaultdict(dict)
    for r in records:
        if r.ok:
            row = cache[r.key] if cache is not None and r.key in cache else episode_metrics(r)
            table[r.meta.get("forecaster", "?")][pair_key(r)] = {m: row[m] for m in metrics}
    if reference not in table:
        return []
    out = []
    for fc, rows in table.items():
        if fc == reference:
            continue
        keys = sorted(set(rows) & set(table[reference]))
        mine = {m: np.array([rows[k][m] for k in keys], float) for m in metrics}
        ref = {m: np.array([table[reference][k][m] for k in keys], float) for m in metrics}
        out.append(PairedValues(fc, keys, mine, ref))
    return out


def compare(records: list[EpisodeRecord], reference: str = DEFAULT_REFERENCE, seed: int = 0,
            cache: dict[str, dict[str, float]] | None = None) -> dict:
    """The summary.json ``paired`` block: one entry per forecaster (see the module docstring)."""
    rates = [n for n in paired_metrics() if METRICS[n].rate]
    windows = {pair_key(r): (r.meta.get("scene_id", "?"), r.meta.get("scenario", {}).get("start_s")) for r in records}
    pairs = []
    for pv in paired_values(records, reference, cache=cache):
        metrics = {}
        for name in paired_metrics():
            x, y = pv.mine[name], pv.ref[name]
            ok = np.isfinite(x) & np.isfinite(y)
            diff, lo, hi = paired_bootstrap(x[ok], y[ok], seed)
            entry = {"kind": "rate" if name in rates else "mean", "diff": diff, "lo": lo, "hi": hi, "n": int(ok.sum()),
                     "p": None, "p_holm": None, "discordant": None}
            if name in rates:
                p, b, c = mcnemar_exact(x[ok], y[ok])
                entry.update(p=p, discordant=[b, c])
            metrics[name] = entry
        head = metrics[HEADLINE]
        pairs.append({"forecaster": pv.forecaster, "reference": reference, "n": len(pv.keys), "metrics": metrics,
                      "mdd_at_fault": min_detectable_difference(len(pv.keys), sum(head["discordant"])),
                      "by_scene": by_scene(pv, windows)})
    for name in rates:
        adjusted = holm([p["metrics"][name]["p"] for p in pairs])
        for p, a in zip(pairs, adjusted):
            p["metrics"][name]["p_holm"] = a
    for p in pairs:
        p["separated"] = bool(p["metrics"][HEADLINE]["p_holm"] is not None and p["metrics"][HEADLINE]["p_holm"] < ALPHA)
        p["verdict"] = verdict(p)
    return {"reference": reference, "alpha": ALPHA, "power": POWER, "headline": HEADLINE, "pairs": pairs}


def by_scene(pv: PairedValues, windows: dict[str, tuple[str, float | None]]) -> dict:
    """Δ at-fault per scene (n, Δ, discordant b/c, distinct start windows) and the exact sign test over the
    scenes with Δ ≠ 0 (``scipy.stats.binomtest``): ``{"scenes": {...}, "lower": L, "higher": H, "sign_p": p}``."""
    x, y = pv.mine[HEADLINE], pv.ref[HEADLINE]
    groups: dict[str, list[int]] = defaultdict(list)
    for i, k in enumerate(pv.keys):
        if np.isfinite(x[i]) and np.isfinite(y[i]):
            groups[windows.get(k, ("?", None))[0]].append(i)
    scenes = {}
    for scene, idx in sorted(groups.items()):
        xs, ys = x[idx], y[idx]
        starts = {windows[pv.keys[i]][1] for i in idx if pv.keys[i] in windows}
        scenes[scene] = {"n": len(idx), "diff": float(np.mean(xs - ys)), "discordant": [int(((xs > 0) & (ys == 0)).sum()),
                         int(((xs == 0) & (ys > 0)).sum())], "start_windows": len(starts)}
    lower = sum(v["diff"] < 0 for v in scenes.values())
    higher = sum(v["diff"] > 0 for v in scenes.values())
    p = float(stats.binomtest(lower, lower + higher, 0.5).pvalue) if lower + higher else None
    return {"scenes": scenes, "lower": lower, "higher": higher, "sign_p": p}


def verdict(pair: dict) -> str:
    """One plain sentence: does this run separate the pair on at-fault collisions (and on which other rates)."""
    fc, ref, m = pair["forecaster"], pair["reference"], pair["metrics"]
    h = m[HEADLINE]
    b, c = h["discordant"]
    mdd = pair["mdd_at_fault"]
    mdd_s = f"{mdd:.3f}" if mdd is not None else "not estimable (too few discordant episodes)"
    others = [f"{METRICS[n].title} (Δ {m[n]['diff']:+.3f}, Holm p = {m[n]['p_holm']:.3g})" for n in m
              if m[n]["kind"] == "rate" and n != HEADLINE and m[n]["p_holm"] is not None and m[n]["p_holm"] < ALPHA]
    also = f"; it also separates them on {', '.join(others)}" if others else ""
    if pair["separated"]:
        side = "fewer" if h["diff"] < 0 else "more"
        return (f"{fc} vs {ref}: separated on at-fault collisions over {pair['n']} paired episodes — {fc} has {side} "
                f"(Δ {h['diff']:+.3f} [{h['lo']:+.3f}, {h['hi']:+.3f}], {b} vs {c} discordant, Holm p = {h['p_holm']:.3g})"
                f"{also}.")
    return (f"{fc} vs {ref}: not separated on at-fault collisions over {pair['n']} paired episodes "
            f"(Δ {h['diff']:+.3f} [{h['lo']:+.3f}, {h['hi']:+.3f}], {b} vs {c} discordant, Holm p = {h['p_holm']:.3g}); "
            f"the smallest at-fault difference this run could detect at 80 % power is {mdd_s}{also}.")
