"""Near the goal, step by step: one crossing re-simulated with today's default MPC (scenarios/sdd_crossings.py;
needs LOOPCAST_SDD). Every 0.3 s, the robot and the three agents nearest the goal, in metres from the goal, with the
robot's speed and command. Session 19: gates_5_013, a pedestrian standing 0.24-0.30 m from the goal while the robot
circles 0.8 m from it; little_0_066, bikers crossing 1.1 m before the goal while the robot waits 2.5 m short.

    python docs/controllers/session19/near_goal.py gates_5_013_crossing oracle --from 10 --to 16.5
    python docs/controllers/session19/near_goal.py little_0_066_crossing oracle --from 12 --to 16
"""

from __future__ import annotations

import argparse

import numpy as np

from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.runs.episode import run_episode
from testbed.scenario.loader import placed_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("episode", help="e.g. gates_5_013_crossing")
    parser.add_argument("forecaster")
    parser.add_argument("--from", dest="t0", type=float, default=0.0)
    parser.add_argument("--to", dest="t1", type=float, default=1e9)
    args = parser.parse_args()
    data = str(resolve_data_root(None))
    scenario = placed_scenario("scenarios/sdd_crossings.py", args.episode, data)
    controller = plugins.controller("mpc", scenario.controller_options)
    act, goal = controller.act, np.asarray(scenario.goal, float)

    def rel(p: np.ndarray) -> str:
        return f"({p[0] - goal[0]:+6.2f},{p[1] - goal[1]:+6.2f})"

    def logged_act(observation, forecast):
        command = act(observation, forecast)
        t = observation.time_s
        if not args.t0 <= t <= args.t1:
            return command
        if round(t * 10) % 3 == 0:
            pos = np.asarray(observation.agent_positions).reshape(-1, 2)
            seen = np.flatnonzero(np.isfinite(pos).all(axis=1))
            near = seen[np.argsort(np.linalg.norm(pos[seen] - goal, axis=1))[:3]]
            print(f"t {t:4.1f} robot {rel(observation.robot[:2])} v {observation.robot[3]:.2f} cmd {command[0]:.2f}; "
                  "agents nearest the goal: " + " ".join(f"{rel(pos[i])} r {observation.agent_radius_m[i]:.1f}" for i in near))
        return command

    controller.act = logged_act
    run_episode(scenario, plugins.forecaster(args.forecaster), controller, data=data)


if __name__ == "__main__":
    main()
