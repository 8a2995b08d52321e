"""Throw-away trace (session 16): what the safety filter decided about one agent, step by step.

    python docs/controllers/session16/trace_filter_step.py gates_2_120_crossing oracle-dense 56 6.0 6.3

Simulates the crossing again (scenarios/sdd_crossings.py) and, at every step from T0 to T1, prints for agent ID:
its observation slot and whether the forecast holds it, the command and the filter's answer, and for the command's
first step: the centre distance to the agent's forecast position against the filter's reach, and the sign of
velocity · (agent − robot) two ways, from the heading at the step's end (what the safety filter's ``at_fault_onsets``
took at the first step until session 17) and from the step's displacement (what the world's contact rule takes).
"""

from __future__ import annotations

import sys

import numpy as np

import testbed.control.safety as safety
from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.control.rollout import rollout
from testbed.runs.episode import run_episode
from testbed.scenario.loader import placed_scenario


def first_step_report(f: safety.SafetyFilter, command, observation, forecast, limits, dt_s, first_sight, jitter_m,
                      agent: int) -> str:
    ids = list(np.asarray(observation.agent_ids))
    if agent not in ids:
        return f"agent {agent} is not in the {len(ids)} observation slots"
    slot = ids.index(agent)
    if not forecast.valid[slot]:
        return f"slot {slot}: no forecast holds agent {agent}"
    robot = np.asarray(observation.robot, float)
    pos, reach, _ = f.partners(observation, forecast, dt_s, limits.radius_m, first_sight, jitter_m)
    path = rollout(robot, np.array([[command[0]]]), np.array([[command[1]]]), limits, dt_s)[0]
    ahead = forecast.positions_at(np.array([dt_s]))[slot, 0, 0]
    rel = ahead - path[1, :2]
    row = int(np.argmin(np.linalg.norm(pos[:, 1] - ahead, axis=1)))  # the partner row of this agent's likeliest mode
    end_heading = path[1, 3] * np.array([np.cos(path[1, 2]), np.sin(path[1, 2])])
    displacement = (path[1, :2] - path[0, :2]) / dt_s
    return (f"slot {slot}: distance {np.linalg.norm(rel):.2f} m, reach {reach[row, 1]:.2f} m, speed {path[1, 3]:.2f} m/s; "
            f"velocity·rel from the end heading {end_heading @ rel:+.4f}, from the displacement {displacement @ rel:+.4f}")


def main(name: str, forecaster: str, agent: int, t0: float, t1: float) -> None:
    data = str(resolve_data_root(None))
    scenario = placed_scenario("scenarios/sdd_crossings.py", name, data)
    original = safety.SafetyFilter.filter

    def traced(self, command, observation, forecast, limits, dt_s, first_sight=None, jitter_m=None):
        out = original(self, command, observation, forecast, limits, dt_s, first_sight, jitter_m)
        if t0 - 1e-9 <= observation.time_s <= t1 + 1e-9:
            why = first_step_report(self, command, observation, forecast, limits, dt_s, first_sight, jitter_m, agent)
            print(f"t {observation.time_s:.1f} v {observation.robot[3]:.2f} command ({command[0]:.2f}, {command[1]:+.2f}) "
                  f"-> {out[1] or 'passed'}; {why}")
        return out

    safety.SafetyFilter.filter = traced
    rec = run_episode(scenario, plugins.forecaster(forecaster), plugins.controller("mpc", scenario.controller_options), data=data)
    print("contacts:", [(c.time_s, c.agent_id, round(c.robot_speed_mps, 2), c.at_fault) for c in rec.contacts])


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]))
