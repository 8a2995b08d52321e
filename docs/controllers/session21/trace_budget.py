"""One crossing step by step under the converged MPC (``iteration_budget`` 0) and the default real-time one (15), in
one process: per step the robot's speed, the command sent, what happened (C capped, F finished, I braked for a plan
that cuts in, S safety override, B the braking guess won, b brake fallback) and the solver iterations of the step.
Session 21 used it on nexus_5_121, one of the oracle's two arrivals the budget loses on the headline (a test video:
looked at, not tuned on).

    python docs/controllers/session21/trace_budget.py nexus_5_121_crossing oracle
"""
import sys
import numpy as np
from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.runs.episode import run_episode
from testbed.scenario.loader import placed_scenario
data = str(resolve_data_root(None))
name, fc = sys.argv[1], sys.argv[2]
sc = placed_scenario("scenarios/sdd_crossings.py", name, data)
logs = {}
for b in (0, 15):
    opts = dict(sc.controller_options) | {"iteration_budget": b}
    ctrl = plugins.controller("mpc", tuple(opts.items()))
    rows = []
    act = ctrl.act
    def logged(obs, f, ctrl=ctrl, rows=rows, act=act):
        before = {k: ctrl.stats[k] for k in ("capped", "finished", "infeasible", "safety_overrides", "brake_starts", "fallbacks")}
        cmd = act(obs, f)
        after = ctrl.stats
        rows.append((obs.time_s, float(np.asarray(obs.robot)[3]), cmd[0], "".join(c for k, c in zip(before, "CFISBb") if after[k] > before[k]), after["iterations"][-1]))
        return cmd
    ctrl.act = logged
    rec = run_episode(sc, plugins.forecaster(fc), ctrl, data=data)
    logs[b] = rows
    print(b, "terminated", rec.terminated, "steps", len(rows), {k: ctrl.stats[k] for k in ("capped", "finished", "infeasible", "safety_overrides", "brake_starts", "fallbacks")})
n = min(len(logs[0]), len(logs[15]))
first = next((i for i in range(n) if abs(logs[0][i][2] - logs[15][i][2]) > 0.05), None)
print("first command differing by >0.05 m/s at step", first)
for i in range(n):
    a, c = logs[0][i], logs[15][i]
    if i % 5 == 0 or a[3] or c[3]:
        print("t %5.1f | conv v %.2f cmd %.2f %-4s it %3d | budget v %.2f cmd %.2f %-4s it %3d" % (a[0], a[1], a[2], a[3], a[4], c[1], c[2], c[3], c[4]))
