"""Foreseen or not, judged on every forecast mode instead of the 3 the record keeps.

The contact forensics' rule 5 (``testbed/runs/forensics.py``) reads the record's 3 most probable modes per forecast,
the ones the MPC's slots hold, so for a 20-mode forecaster "foreseen" is a lower bound: the safety filter checks all
20. This script simulates each at-fault crossing of one forecaster in a run folder again, recording every mode
(``RecorderConfig.keep_modes=-1``), checks that the re-run ends with the same contacts, and classifies its contacts
with all modes. Replayed crowds and seeded forecasters make the re-run the same episode.

    python docs/controllers/foreseen_all_modes.py RUN_DIR --forecaster p2t [--out FILE]

Prints one JSON line per at-fault crossing (avoidable, foreseen with the 3 recorded modes and with all of them) and a
summary line. Needs LOOPCAST_SDD for SDD scenarios.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from forecaster.data.root import resolve_data_root
from testbed import plugins
from testbed.runs.episode import EpisodeConfig, run_episode
from testbed.runs.forensics import classify_contacts
from testbed.runs.results import read_records
from testbed.scenario.loader import placed_scenario
from testbed.world.recorder import RecorderConfig


def rerun_all_modes(rec, data: str):
    """The record's episode simulated again with every forecast mode recorded."""
    meta = rec.meta
    scenario = placed_scenario(meta["scenario_file"], meta["scenario"]["name"], data)
    config = EpisodeConfig(recorder=RecorderConfig(keep_modes=-1))
    controller = plugins.controller(meta["controller"], scenario.controller_options)
    return run_episode(scenario, plugins.forecaster(meta["forecaster"]), controller, rec.key, data=data, config=config)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--forecaster", required=True)
    parser.add_argument("--out", default=None)
    parser.add_argument("--slice", default=None, help="START:STOP of the crossings sorted by key (to split a run)")
    args = parser.parse_args()
    data = str(resolve_data_root(None))
    recs = [r for r in read_records(Path(args.run_dir)) if r.ok and r.meta.get("forecaster") == args.forecaster
            and any(c.kind == "agent" and c.at_fault for c in r.contacts)]
    recs = sorted(recs, key=lambda r: r.key)
    if args.slice:
        start, stop = (int(x) if x else None for x in args.slice.split(":"))
        recs = recs[start:stop]
    lines = []
    for rec in recs:
        again = rerun_all_modes(rec, data)
        same = [c.to_dict() for c in again.contacts] == [c.to_dict() for c in rec.contacts]
        top3, every = classify_contacts(rec), classify_contacts(again) if same else []
        lines.append({"episode": rec.meta["scenario"]["name"], "reproduced": same,
                      "avoidable": any(f.avoidable for f in top3), "foreseen_top3": any(f.foreseen for f in top3),
                      "foreseen_all": any(f.foreseen for f in every) if same else None})
        print(json.dumps(lines[-1]), flush=True)
    ok = [x for x in lines if x["reproduced"]]
    summary = {"forecaster": args.forecaster, "at_fault_episodes": len(lines), "reproduced": len(ok),
               "avoidable": sum(x["avoidable"] for x in ok), "foreseen_top3": sum(x["foreseen_top3"] for x in ok),
               "foreseen_all": sum(bool(x["foreseen_all"]) for x in ok)}
    print(json.dumps(summary), flush=True)
    if args.out:
        Path(args.out).write_text("".join(json.dumps(x) + "\n" for x in lines + [summary]))


if __name__ == "__main__":
    main()
