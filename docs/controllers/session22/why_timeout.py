"""Where did a timed-out crossing's time go? Runs one crossing with the default MPC and prints, per second of the
episode, the robot's speed, its distance to the goal, the nearest agent's surface distance, and how each step's
command came about: S a safety-filter override, b a brake fallback (I: for a plan that cut in), C a capped plan, F a
capped plan solved on, B the braking guess won. The summary counts the standing time (speed < 0.05 m/s) by what
the steps did. Session 22 used it on the oracle's headline timeouts that a line robot would have turned into arrivals
(test videos: looked at, not tuned on).

    python docs/controllers/session22/why_timeout.py nexus_5_096_crossing oracle [--budget 0]
"""
import argparse
import numpy as np
from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.runs.episode import run_episode
from testbed.scenario.loader import placed_scenario

FLAGS = ("safety_overrides", "fallbacks", "infeasible", "capped", "finished", "brake_starts")
parser = argparse.ArgumentParser()
parser.add_argument("episode")
parser.add_argument("forecaster")
parser.add_argument("--budget", type=int, default=None, help="iteration_budget (default: the scenario's)")
parser.add_argument("--scenario", default="scenarios/sdd_crossings.py")
args = parser.parse_args()
data = str(resolve_data_root(None))
sc = placed_scenario(args.scenario, args.episode, data)
opts = dict(sc.controller_options) | ({} if args.budget is None else {"iteration_budget": args.budget})
ctrl = plugins.controller("mpc", tuple(opts.items()))
rows = []
act = ctrl.act


def logged(obs, fc):
    before = {k: ctrl.stats[k] for k in FLAGS}
    cmd = act(obs, fc)
    after = ctrl.stats
    robot = np.asarray(obs.robot)
    gap = np.linalg.norm(np.asarray(obs.agent_positions) - robot[:2], axis=1) - np.asarray(obs.agent_radius_m)
    near = float(np.nanmin(gap, initial=np.inf)) - ctrl.limits.radius_m
    flags = "".join(c for k, c in zip(FLAGS, "SbICFB") if after[k] > before[k])
    rows.append((obs.time_s, float(robot[3]), cmd[0], float(np.linalg.norm(ctrl.goal - robot[:2])), near, flags))
    return cmd


ctrl.act = logged
rec = run_episode(sc, plugins.forecaster(args.forecaster), ctrl, data=data)
print(args.episode, args.forecaster, "terminated", rec.terminated, "steps", len(rows),
      {k: ctrl.stats[k] for k in FLAGS})
for t, v, c, g, near, flags in rows:
    if round(t * 10) % 10 == 0 or flags.strip("CB") and round(t * 10) % 3 == 0:
        print(f"t {t:5.1f}  v {v:4.2f} cmd {c:5.2f}  goal {g:5.2f} m  nearest {near:5.2f} m  {flags}")
standing = [r for r in rows if r[1] < 0.05]
print(f"standing {0.1 * len(standing):.1f} s of {0.1 * len(rows):.1f} s:",
      {c: round(0.1 * sum(c in r[5] for r in standing), 1) for c in "SbICFB"},
      "plain MPC", round(0.1 * sum(not r[5].strip("CB") for r in standing), 1))
