"""Step by step through one headline crossing: the robot's speed and command, whether the safety filter overrode it,
the distance to one agent (by default the partner of the first at-fault contact), and how far the forecast's modes
for that agent are from where it really was 1.2 s after the forecast was issued (the 3 most probable modes, and the
nearest of all with its probability).

    python docs/controllers/trace_partner.py nexus_5_085_crossing p2t [--from 13.5] [--agent 36]

Re-simulates the episode with today's default MPC (scenarios/sdd_crossings.py); needs LOOPCAST_SDD. Session 15 used it
on nexus_5_085 (README, "Result: SDD crossings", the at-fault gap scene by scene).
"""

from __future__ import annotations

import argparse

import numpy as np

from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.runs.episode import run_episode
from testbed.scenario.loader import placed_scenario

LOOKAHEAD_S = 1.2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("episode", help="e.g. nexus_5_085_crossing")
    parser.add_argument("forecaster")
    parser.add_argument("--from", dest="from_s", type=float, default=0.0, help="print from this time on (s)")
    parser.add_argument("--agent", type=int, default=None, help="track id (default: the first at-fault partner)")
    args = parser.parse_args()
    data = str(resolve_data_root(None))
    scenario = placed_scenario("scenarios/sdd_crossings.py", args.episode, data)
    controller = plugins.controller("mpc", scenario.controller_options)
    steps = []
    act = controller.act

    def logged_act(observation, forecast):
        overrides = controller.stats["safety_overrides"]
        command = act(observation, forecast)
        steps.append((observation, forecast, command, controller.stats["safety_overrides"] - overrides))
        return command

    controller.act = logged_act
    record = run_episode(scenario, plugins.forecaster(args.forecaster), controller, data=data)
    print("contacts (t, agent, class, robot m/s, at fault):",
          [(c.time_s, c.agent_id, c.agent_class, round(c.robot_speed_mps, 2), c.at_fault) for c in record.contacts])
    agent = args.agent if args.agent is not None else next((c.agent_id for c in record.contacts if c.at_fault), None)
    if agent is None:
        raise SystemExit(f"{args.episode} / {args.forecaster}: no at-fault contact; name the agent with --agent")
    logged = {round(o.time_s, 1): o.agent_positions[list(o.agent_ids).index(agent)]
              for o, *_ in steps if o.agent_ids is not None and agent in o.agent_ids}
    for observation, forecast, command, override in steps:
        t = round(observation.time_s, 1)
        if t < args.from_s or t not in logged:
            continue
        print(_line(t, observation, forecast, command, override, agent, logged))


def _line(t: float, observation, forecast, command, override: int, agent: int, logged: dict) -> str:
    i = list(observation.agent_ids).index(agent)
    robot = observation.robot
    line = (f"t {t:5.1f}  v {robot[3]:4.2f}  cmd {command[0]:5.2f}  override {override}  "
            f"distance {np.linalg.norm(logged[t] - robot[:2]):5.2f} m  agent {np.linalg.norm(observation.agent_velocities[i]):4.2f} m/s")
    later = round(t + LOOKAHEAD_S - forecast.age_s, 1)
    if forecast.valid[i] and later in logged:
        step = int(round(LOOKAHEAD_S / forecast.dt_s))
        error = np.linalg.norm(forecast.trajectories[i, :, step] - logged[later], axis=1)
        top = np.argsort(-forecast.probabilities[i])[:3]
        line += (f"  age {forecast.age_s:.1f}  top-3 p {forecast.probabilities[i][top].round(2)} error {error[top].round(2)} m"
                 f"  nearest {error.min():.2f} m (p {forecast.probabilities[i][error.argmin()]:.2f})")
    return line


if __name__ == "__main__":
    main()
