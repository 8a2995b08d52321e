"""Does a rerun of the oracle's headline on another machine fail the same crossings as session 21's? Session 21's
failures are in its committed lists: the timeouts (timeouts_head21_oracle.txt) and the at-fault audit
(audit_oracle_1000.jsonl), 53 crossings in all (its success 0.947). Prints the crossings that fail in only one of the
two, with the run's own metric functions.

    python docs/controllers/session22/against_head21.py runs/head_off
"""
import json
import sys
from pathlib import Path

from testbed.runs.metrics import METRICS
from testbed.runs.results import read_records

HERE = Path(__file__).resolve().parent.parent / "session21"
timeouts = {line.split()[1] for line in (HERE / "timeouts_head21_oracle.txt").read_text().splitlines()
            if line.startswith("oracle ")}
audit = (HERE / "audit_oracle_1000.jsonl").read_text().splitlines()
at_fault = {json.loads(line).get("episode") for line in audit} - {None}
failed_21 = timeouts | at_fault
records = [r for r in read_records(sys.argv[1]) if r.ok and r.meta["forecaster"] == "oracle"]
failed = {r.meta["scenario"]["name"] for r in records if not METRICS["success"](r)}
names = {r.meta["scenario"]["name"] for r in records}
print(f"{len(records)} oracle crossings; failed here {len(failed)}, in session 21 {len(failed_21 & names)} "
      f"(of these crossings); both {len(failed & failed_21)}")
print("failed only here:", sorted(failed - failed_21))
print("failed only in session 21:", sorted((failed_21 & names) - failed))
