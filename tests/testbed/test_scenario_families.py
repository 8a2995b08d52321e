"""The SDD scenario files place episodes on every annotated video of the data root (seeded, 20 per video),
and every placed scenario builds its world; one video through the CLI end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
# The five CI always runs: a roundabout, a campus lane, a narrow path, the late-annotated nexus_5 and a 17 s quad.
CI_VIDEOS = ("deathCircle_2", "gates_2", "hyang_7", "nexus_5", "quad_0")
ALL_VIDEOS = ("deathCircle_2", "deathCircle_4", "gates_2", "gates_4", "gates_5", "gates_6", "gates_7", "gates_8", "hyang_7",
              "hyang_8", "hyang_9", "little_0", "nexus_3", "nexus_4", "nexus_5", "quad_0", "quad_1", "quad_2", "quad_3")


VIDEOS = [pytest.param(v, marks=() if v in CI_VIDEOS else pytest.mark.slow) for v in ALL_VIDEOS]


@pytest.mark.parametrize("video", VIDEOS)
@pytest.mark.parametrize("script", ["sdd_crossings.py", "sdd_flows.py"])
def test_scenario_file_places_20_episodes_on_every_annotated_video(sdd_root, video, script):
    """What ``testbed run scenarios/<script> --scene V --episodes 20`` does before its first episode:
    scenario generation and world building (validate_tasks), without running MPC episodes."""
    from forecaster.data.annotations import annotated_scenes
    from testbed.scenario.loader import load_scenarios
    from testbed.world.sources import make_world

    assert video in annotated_scenes(sdd_root)
    scenarios = load_scenarios(SCENARIOS / script, data=str(sdd_root), scenes=[video], episodes=20, seed=0)
    assert 18 <= len(scenarios) <= 20  # at most a few slots skipped (warned), never an exception
    for s in scenarios:
        world = make_world(s, sdd_root)  # start/goal free, window inside the annotated span
        assert world.scene.scene_id == video


def test_all_annotated_videos_are_listed(sdd_root):
    from forecaster.data.annotations import annotated_scenes

    assert set(annotated_scenes(sdd_root)) <= set(ALL_VIDEOS)


def test_cli_run_on_one_video_writes_paired_and_encounter_summary(sdd_root, tmp_path):
    from testbed.cli import main

    out = tmp_path / "run"
    assert main(["run", str(SCENARIOS / "sdd_crossings.py"), "--scene", "hyang_8", "--episodes", "2", "--forecaster",
                 "static", "cv", "--controller", "straight", "--out", str(out), "--no-progress", "--data", str(sdd_root),
                 "--reference", "static"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["paired"]["reference"] == "static"
    assert [p["forecaster"] for p in summary["paired"]["pairs"]] == ["cv"] and summary["paired"]["pairs"][0]["n"] == 2
    assert summary["encounters"]["episodes"] == 4 and summary["encounters"]["share_with_encounter"] == 1.0
    assert summary["placement"] == {"placed": 2, "skipped_slots": 0, "skipped": []}
    md = (out / "summary.md").read_text()
    assert "Paired comparison against `static`" in md and "cv vs static:" in md and "### Encounters" in md
    assert (out / "paired.csv").is_file() and (out / "paired_differences.png").stat().st_size > 1000
