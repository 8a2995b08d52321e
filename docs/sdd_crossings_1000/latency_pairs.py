"""Latency measured vs none on the same episode keys (two run folders): at-fault and success, exact McNemar."""
import sys, json, warnings
warnings.simplefilter("ignore")
import numpy as np
from scipy import stats
from testbed.runs.results import read_records
from testbed.runs.metrics import at_fault, success, episode_metrics
meas = {r.key: r for r in read_records(sys.argv[1]) if r.ok}
none = {r.key: r for r in read_records(sys.argv[2]) if r.ok}
for fc in ("cv-noise", "p2t"):
    keys = sorted(k for k in meas if f"/{fc}/" in k and k in none)
    a0 = np.array([at_fault(none[k]) for k in keys]); a1 = np.array([at_fault(meas[k]) for k in keys])
    s0 = np.array([success(none[k]) for k in keys]); s1 = np.array([success(meas[k]) for k in keys])
    b, c = int(((a1 > 0) & (a0 == 0)).sum()), int(((a1 == 0) & (a0 > 0)).sum())
    p = stats.binomtest(b, b + c, 0.5).pvalue if b + c else 1.0
    fcms = np.median([episode_metrics(meas[k])["forecaster_p50_ms"] for k in keys])
    print(json.dumps({"forecaster": fc, "n": len(keys), "fc_p50_ms": round(float(fcms), 1), "at_fault_none": a0.mean(), "at_fault_measured": a1.mean(),
                      "worse": b, "better": c, "mcnemar_p": p, "success_none": s0.mean(), "success_measured": s1.mean()}))
