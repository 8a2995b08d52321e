"""How good were both forecasters' forecasts of the agents a robot was at fault with? Paired on the same inputs.

For each at-fault episode of one forecaster (read from a run folder's records), the episode is simulated again with
that forecaster driving and the other as the loop's shadow forecaster (``EpisodeConfig.shadow_forecaster``: asked
at every forecast with the very same histories, scene and classes, never seen by the controller; replayed agents do
not react to the robot, so the inputs are the same for both).
For the at-fault partner, over the forecasts issued from its first sight to the contact, each forecast is scored
1.2 s ahead against the partner's logged position:

* ``nearest_m``: distance from the truth to the nearest of all K modes;
* ``top3_m``: the same over the 3 most probable modes, the ones the MPC's slots hold;
* ``spread_m``: probability-weighted RMS distance of the K modes from their weighted mean, how wide the forecast is.

    python docs/p2t_classes/partner_forecasts.py RUN_DIR --driver p2t --other cv-noise --only-driver [--out FILE]

``--only-driver`` keeps the episodes where only the driver's robot is at fault (the discordant ones against
``--other`` in the same run folder). Prints one JSON line per episode and a summary line (medians over episodes of
the per-episode medians, and how often the driver's forecast was the farther one). Needs LOOPCAST_SDD; a test-video
run folder is looked at, never tuned on.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.runs.episode import Episode
from testbed.runs.record import load_arrays
from testbed.runs.results import read_records
from testbed.scenario.loader import placed_scenario

LOOKAHEAD_STEPS = 3  # forecast steps of 0.4 s: 1.2 s ahead
SIM_STEPS_PER_FORECAST_STEP = 4


def at_fault_episodes(run_dir: str, forecaster: str) -> dict[str, int]:
    """Scenario name -> the track id of its first at-fault partner, for one forecaster's records."""
    out = {}
    for rec in read_records(Path(run_dir)):
        if rec.meta.get("forecaster") == forecaster and rec.ok:
            partner = next((c.agent_id for c in rec.contacts if c.at_fault and c.kind == "agent"), None)
            if partner is not None:
                out[rec.meta["scenario"]["name"]] = int(partner)
    return out


def paired_forecasts(name: str, driver: str, other: str, data: str, scenario_file: str) -> tuple[list, dict]:
    """Simulate ``name`` with ``driver`` and ``other`` as the episode's shadow forecaster (the loop's own paired
    comparison: the same rows, histories, scene and classes); return every issued forecast with the shadow's, and the
    record's arrays (the agents' logged positions near the robot)."""
    scenario = placed_scenario(scenario_file, name, data)
    episode = Episode(scenario, plugins.forecaster(driver), plugins.controller("mpc", scenario.controller_options), data,
                      shadow=plugins.forecaster(other))
    calls: list[dict] = []
    while not episode.done:
        due = episode.schedule.due(episode.world.step_index)
        episode.prepare()
        issued = episode.schedule.current
        if due and issued is not None and abs(issued.issued_s - episode.world.time_s) < 1e-9:  # no latency: just issued
            calls.append({"t": issued.issued_s, "ids": issued.ids, "driver": (issued.trajectories, issued.probabilities),
                          "other": (issued.shadow_trajectories, issued.shadow_probabilities)})
        episode.step()
    rec = episode.record()
    return calls, {"record": rec, "arrays": load_arrays(rec)}


def score(traj: np.ndarray, prob: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """(nearest, top-3 nearest, spread) in metres of one agent's [K, 12, 2] forecast against ``truth`` [2]."""
    at = traj[:, LOOKAHEAD_STEPS - 1]
    err = np.linalg.norm(at - truth, axis=1)
    top = np.argsort(-prob, kind="stable")[:3]
    p = prob / prob.sum()
    mean = (p[:, None] * at).sum(axis=0)
    spread = float(np.sqrt((p * ((at - mean) ** 2).sum(axis=1)).sum()))
    return float(err.min()), float(err[top].min()), spread


def episode_scores(calls: list, arrays: dict, partner: int, contact_s: float, dt_s: float) -> dict[str, list]:
    ids = list(arrays["agent_ids"])
    if partner not in ids:
        return {}
    xy = arrays["agent_xy"][:, ids.index(partner)]
    out: dict[str, list] = {k: [] for k in ("driver", "other")}
    for call in calls:
        if call["t"] > contact_s + 1e-9 or partner not in list(call["ids"]):
            continue
        k = int(round(call["t"] / dt_s)) + LOOKAHEAD_STEPS * SIM_STEPS_PER_FORECAST_STEP
        if k >= len(xy) or not np.isfinite(xy[k]).all():
            continue
        row = list(call["ids"]).index(partner)
        for who in out:
            traj, prob = call[who]
            out[who].append(score(traj[row], prob[row], xy[k]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--driver", required=True)
    parser.add_argument("--other", required=True)
    parser.add_argument("--only-driver", action="store_true", help="only episodes where the other's robot is not at fault")
    parser.add_argument("--scenario-file", default="scenarios/sdd_crossings.py")
    parser.add_argument("--out", default=None, help="also write the JSON lines here")
    parser.add_argument("--episode", action="append", default=None, help="only these scenario names (repeatable)")
    args = parser.parse_args()
    data = str(resolve_data_root(None))
    episodes = at_fault_episodes(args.run_dir, args.driver)
    if args.only_driver:
        others = at_fault_episodes(args.run_dir, args.other)
        episodes = {k: v for k, v in episodes.items() if k not in others}
    if args.episode:
        episodes = {k: v for k, v in episodes.items() if k in args.episode}
    lines = []
    for name, partner in sorted(episodes.items()):
        calls, out = paired_forecasts(name, args.driver, args.other, data, args.scenario_file)
        rec = out["record"]
        contact = next((c for c in rec.contacts if c.at_fault and c.agent_id == partner), None)
        if contact is None:  # the re-run did not reproduce the contact
            lines.append({"episode": name, "reproduced": False})
        else:
            s = episode_scores(calls, out["arrays"], partner, contact.time_s, rec.dt_s)
            line = {"episode": name, "reproduced": True, "partner": partner, "class": contact.agent_class,
                    "forecasts": len(s.get("driver", []))}
            for who in ("driver", "other"):
                a = np.asarray(s.get(who, []), dtype=float).reshape(-1, 3)
                line |= {f"{who}_{m}": (float(np.median(a[:, j])) if len(a) else None)
                         for j, m in enumerate(("nearest_m", "top3_m", "spread_m"))}
            lines.append(line)
        print(json.dumps(lines[-1]), flush=True)
    print(json.dumps(summary(lines, args.driver, args.other)), flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            fh.writelines(json.dumps(x) + "\n" for x in lines + [summary(lines, args.driver, args.other)])


def summary(lines: list[dict], driver: str, other: str) -> dict:
    ok = [x for x in lines if x.get("reproduced") and x.get("driver_nearest_m") is not None]
    med = {f"{who}_{m}": round(float(np.median([x[f"{who}_{m}"] for x in ok])), 3) if ok else None
           for who in ("driver", "other") for m in ("nearest_m", "top3_m", "spread_m")}
    return {"driver": driver, "other": other, "episodes": len(lines), "reproduced": len(ok), **med,
            "driver_farther_nearest": sum(x["driver_nearest_m"] > x["other_nearest_m"] for x in ok),
            "driver_farther_top3": sum(x["driver_top3_m"] > x["other_top3_m"] for x in ok),
            "driver_narrower": sum(x["driver_spread_m"] < x["other_spread_m"] for x in ok)}


if __name__ == "__main__":
    main()
