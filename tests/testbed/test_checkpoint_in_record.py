"""``forecaster_checkpoint`` is filled in every record, p2t included (it was None for every episode)."""

from __future__ import annotations

from pathlib import Path

from testbed.placement import circle_crossing
from testbed.runs.sweep import EpisodeTask, run_task


def test_p2t_episode_records_its_checkpoint():
    sc = circle_crossing(duration_s=1.0, seed=1)
    rec = run_task(EpisodeTask("t/p2t", sc, "p2t", "straight", "circle_crossing.py", "h"))
    assert rec.ok, rec.reason
    assert rec.meta["forecaster_checkpoint"] is not None and len(rec.meta["forecaster_checkpoint"]) == 16
    assert rec.meta["uses_logged_future"] is False
