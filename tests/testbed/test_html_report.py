"""The HTML report's parts without a browser: frames drawn from a record put the robot and the goal where
the record says, videos decode with the codec and frame count asked for, nothing is rendered twice, the
page renders the optional sections only when summary.json has them, and provenance is written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from testbed.cli import RunOptions, run_sweep_files
from testbed.render import GOAL_BGR, ROBOT_BGR, FrameRenderer, RenderConfig, record_frames, scene_of_record
from testbed.runs import report_media
from testbed.runs.html_report import write_html_report
from testbed.runs.record import load_arrays
from testbed.runs.results import read_records
from testbed.video import probe_video, write_video

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "circle_crossing.py"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("html_run")
    run_sweep_files([str(SCENARIO)], RunOptions(forecasters=("static", "cv"), episodes=2, out=str(out), progress=False,
                                                print_table=False, videos=1))
    return out


def _near(frame: np.ndarray, xy_px: np.ndarray, rgb: tuple[int, int, int], radius: int = 3, tol: int = 40) -> bool:
    x, y = int(round(xy_px[0])), int(round(xy_px[1]))
    patch = frame[max(y - radius, 0): y + radius + 1, max(x - radius, 0): x + radius + 1].reshape(-1, 3).astype(int)
    return bool((np.abs(patch - np.array(rgb)).max(axis=1) <= tol).any())


def test_frame_has_robot_and_goal_where_the_record_says(run_dir):
    rec = sorted(read_records(run_dir), key=lambda r: r.key)[0]
    scene, arrays = scene_of_record(rec), load_arrays(rec)
    config = RenderConfig(hud=False, legend=False)
    t = len(rec.robot) // 2
    frame = next(record_frames(rec, scene, arrays, config, steps=[t]))
    px = FrameRenderer(scene, config).px
    robot_xy = rec.robot_array()[t, :2]
    robot_rgb, goal_rgb = tuple(reversed(ROBOT_BGR)), tuple(reversed(GOAL_BGR))
    assert _near(frame, px(robot_xy), robot_rgb)
    assert _near(frame, px(np.asarray(rec.goal)), goal_rgb)
    # and not where it is not: 2 m away from the robot there is no robot colour
    assert not _near(frame, px(robot_xy + np.array([2.0, 0.0])), robot_rgb, radius=1, tol=10)
    assert config.max_side_px in frame.shape


@pytest.mark.parametrize("codec, suffix, name", [("h264", ".mp4", "h264"), ("vp9", ".webm", "vp9")])
def test_video_codec_and_frame_count_read_back(tmp_path, codec, suffix, name):
    frames = [np.full((101, 151, 3), i * 10, np.uint8) for i in range(17)]
    info = probe_video(write_video(frames, tmp_path / f"v{suffix}", fps=10, codec=codec))
    assert info == {"codec": name, "frames": 17, "width": 152, "height": 102}  # odd sizes padded to even
    with pytest.raises(ValueError, match="unknown video codec"):
        write_video(frames, tmp_path / "v.avi", codec="mp4v")


def test_episode_video_from_record_is_h264_one_frame_per_step_and_cached(run_dir, monkeypatch):
    index = run_dir / "index.html"
    assert index.is_file()
    videos = sorted((run_dir / "videos").glob("*.mp4"))
    # videos=1: the worst episode of each forecaster, each with the same situation under the other one
    groups = report_media.select_videos(read_records(run_dir), 1)
    assert len(videos) == sum(len(g) for g in groups) >= 2
    assert all(len({r.meta["forecaster"] for r in g}) == 2 and len({report_media.situation(r) for r in g}) == 1 for g in groups)
    rec = groups[0][0]
    info = probe_video(report_media.MediaCache(run_dir).video(rec))
    assert info["codec"] == "h264" and info["frames"] == len(rec.robot) - 1
    html = index.read_text()
    assert all(v.name in html for v in videos)

    def no_render(*a, **k):
        raise AssertionError("rendered twice")

    monkeypatch.setattr(report_media, "write_video", no_render)
    monkeypatch.setattr(report_media.cv2, "imwrite", no_render)
    import testbed.world.sources as sources

    monkeypatch.setattr(sources, "make_world", no_render)  # and never re-simulated
    write_html_report(run_dir, videos=1)


def test_page_sections_follow_summary_keys(run_dir):
    summary = {k: v for k, v in json.loads((run_dir / "summary.json").read_text()).items() if k not in ("paired", "encounters")}
    html = write_html_report(run_dir, summary, videos=0).read_text()
    assert "Paired comparison" not in html and "<h2>Encounters</h2>" not in html
    assert "open-loop vs at-fault plot left out" in html and "openloop_vs_atfault.png" not in html
    assert "No videos: --videos 0 was asked" in html
    summary["paired"] = {"reference": "static", "pairs": [{"forecaster": "cv", "reference": "static", "n": 2, "metrics": {
        "at_fault": {"kind": "rate", "diff": -0.5, "lo": -1.0, "hi": 0.0, "p": 1.0, "p_holm": 1.0, "discordant": [1, 0]}},
        "separated": False, "verdict": "not separated", "mdd_at_fault": 0.9}]}
    summary["encounters"] = {"share_with_encounter": 1.0, "episodes": 4,
                             "by_type": {"crossing": {"at_fault": {"mean": 0.5, "lo": 0.0, "hi": 1.0, "n": 4}}}, "by_class": {}}
    html = write_html_report(run_dir, summary, videos=0).read_text()
    assert "Paired comparison (reference: static)" in html and "-0.500 [-1.000, +0.000] p=1 (1/0)" in html
    assert "<h2>Encounters</h2>" in html and "crossing" in html


def test_provenance_in_summaries(run_dir):
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["scenario_files"][0][0].endswith("circle_crossing.py") and prov["loopcast_version"]
    md = (run_dir / "summary.md").read_text()
    assert md.startswith("# loopcast run report") and "- machine: " in md and "circle_crossing.py" in md
    html = (run_dir / "index.html").read_text()
    assert prov["machine"] in html.replace("&middot;", "·")


def test_a_staged_run_folder_names_every_command_that_wrote_it(tmp_path, monkeypatch):
    """The headline runs in stages into one folder (one forecaster set, then another); its reports must name
    every stage's command, not only the last one's."""
    from testbed.runs.provenance import header_md, record_run

    stages = [("static",), ("cv",)]
    for forecasters in stages:
        monkeypatch.setattr("sys.argv", ["testbed", "run", str(SCENARIO), "--forecaster", *forecasters])
        run_sweep_files([str(SCENARIO)], RunOptions(forecasters=forecasters, episodes=1, out=str(tmp_path), progress=False,
                                                    print_table=False, videos=0))
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["command"].endswith("--forecaster cv") and [e["command"] for e in prov["earlier"]] == [
        f"testbed run {SCENARIO} --forecaster static"]
    md = (tmp_path / "summary.md").read_text()
    assert "written by 2 runs, oldest first" in md
    assert md.index("--forecaster static`") < md.index("--forecaster cv` (")
    html = (tmp_path / "index.html").read_text()
    assert "2 runs, oldest first:" in html and html.index("--forecaster static (") < html.index("--forecaster cv (")
    fresh = tmp_path / "fresh"
    record_run(fresh, [str(SCENARIO)])
    assert "written by" not in header_md(fresh, {})  # one run: the run command line says it all


def test_cli_report_html_flags(run_dir):
    from testbed.cli import main

    assert main(["report", str(run_dir), "--html", "--videos", "0", "--no-trajnet"]) == 0
    html = (run_dir / "index.html").read_text()
    assert "<video" not in html and html.count('class="thumb"') == 4
    assert "- this report: `" in (run_dir / "summary.md").read_text()
