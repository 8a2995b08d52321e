"""`testbed` command line: run a scenario file, rebuild a report, benchmarks, example renders."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

DEFAULT_FORECASTERS = ("static", "cv", "cv-noise", "oracle")


def run_scenario_file(path: str, forecasters: list[str] | None = None, controller: str | None = None,
                      out: str | None = None, workers: int = 1, data: str | None = None, episodes: int | None = None,
                      scene: list[str] | None = None, seed: int | None = None, video: bool = False,
                      latency: str = "none", progress: bool = True, print_table: bool = True) -> dict:
    """The main job: every forecaster on the scenario file's identical episodes, then the side-by-side table."""
    from testbed.episode import EpisodeConfig
    from testbed.report import markdown_table, summarize_run
    from testbed.scenario_file import file_hash, load_scenarios
    from testbed.sweep import expand, run_sweep

    scenarios = load_scenarios(path, data=data, scenes=scene, episodes=episodes, seed=seed)
    names = list(forecasters or DEFAULT_FORECASTERS)
    _validate_names(names, controller)
    out_dir = Path(out or Path("runs") / Path(path).stem)
    config = EpisodeConfig(latency=latency)
    tasks = expand(str(path), file_hash(path), scenarios, names, controller, config)
    t0 = time.perf_counter()
    ran = run_sweep(tasks, out_dir, workers=workers, data=data, progress=progress)
    wall = time.perf_counter() - t0
    summary = summarize_run(out_dir, data)
    if video:
        _videos(tasks, out_dir, data)
    if print_table:
        print(markdown_table(summary))
        print(f"\n{len(tasks)} episodes ({ran} run now, {len(tasks) - ran} resumed) in {wall:.1f} s -> {out_dir}/summary.md",
              file=sys.stderr)
    return summary


def _validate_names(forecasters: list[str], controller: str | None) -> None:
    """Unknown names fail before anything runs, listing the valid ones."""
    from forecaster.api import available_forecasters

    known = available_forecasters()
    for n in forecasters:
        if n not in known and ":" not in n:
            raise ValueError(f"unknown forecaster {n!r}; registered: {', '.join(known)} (or package.module:ClassName)")
    if controller is not None:
        from testbed.control import CONTROLLERS

        valid = sorted(CONTROLLERS)
        if controller not in valid and ":" not in controller:
            raise ValueError(f"unknown controller {controller!r}; registered: {', '.join(valid)} (or package.module:ClassName)")


def _videos(tasks, out_dir: Path, data) -> None:
    """One MP4 per forecaster of the first scenario (re-run with rendering; same seed, same episode)."""
    from dataclasses import replace

    from testbed.sweep import run_task

    seen = set()
    for t in tasks:
        if t.forecaster in seen:
            continue
        seen.add(t.forecaster)
        vid = out_dir / f"video_{t.forecaster.replace(':', '_')}_{t.scenario.name}.mp4"
        run_task(replace(t, config=replace(t.config, video_path=str(vid))), data)


def _cmd_run(args: argparse.Namespace) -> int:
    run_scenario_file(args.scenario_file, args.forecaster, args.controller, args.out, args.workers, args.data,
                      args.episodes, args.scene, args.seed, args.video, args.latency, not args.no_progress)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from testbed.report import markdown_table, summarize_run

    print(markdown_table(summarize_run(args.run_dir, args.data, trajnet=not args.no_trajnet)))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from testbed.bench import run_bench

    parts = [p for p in ("sim_only", "mpc", "episodes", "sweep") if getattr(args, p)] or ["sim_only", "mpc", "episodes", "sweep"]
    print(json.dumps(run_bench(parts, args.data, quick=args.quick)))
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from testbed.render import render_example

    render_example(args.scene, args.png, args.mp4, args.data)
    print(f"wrote {args.png}" + (f" and {args.mp4}" if args.mp4 else ""))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="testbed", description="Closed-loop robot navigation among SDD crowds.")
    sub = p.add_subparsers(dest="cmd", required=True)

    sp = sub.add_parser("run", help="run a scenario file for several forecasters and print the side-by-side table")
    sp.add_argument("scenario_file")
    sp.add_argument("--forecaster", nargs="+", default=None, help=f"names or package.module:ClassName (default: {' '.join(DEFAULT_FORECASTERS)})")
    sp.add_argument("--controller", default=None, help="mpc (default: the scenario's), straight, or package.module:ClassName")
    sp.add_argument("--scene", nargs="+", default=None, help="SDD videos (scenario files that accept scenes)")
    sp.add_argument("--episodes", type=int, default=None, help="episodes per scene (scenario files that accept it)")
    sp.add_argument("--seed", type=int, default=None)
    sp.add_argument("--workers", type=int, default=1)
    sp.add_argument("--out", default=None, help="run folder (default runs/<scenario file stem>)")
    sp.add_argument("--latency", choices=("none", "measured", "fixed"), default="none", help="forecaster latency in the loop")
    sp.add_argument("--video", action="store_true", help="also write one MP4 per forecaster")
    sp.add_argument("--no-progress", action="store_true")
    sp.add_argument("--data", default=None, help="SDD root (default: $LOOPCAST_SDD)")
    sp.set_defaults(fn=_cmd_run)

    sp = sub.add_parser("report", help="rebuild tables and plots of a run folder from episodes.jsonl")
    sp.add_argument("run_dir")
    sp.add_argument("--no-trajnet", action="store_true", help="skip the TrajNet test columns")
    sp.add_argument("--data", default=None)
    sp.set_defaults(fn=_cmd_report)

    sp = sub.add_parser("bench", help="performance figures as one JSON line")
    for part in ("sim-only", "mpc", "episodes", "sweep"):
        sp.add_argument(f"--{part}", action="store_true", help=f"only the {part} part (several may be given)")
    sp.add_argument("--quick", action="store_true", help="fewer repeats")
    sp.add_argument("--data", default=None)
    sp.set_defaults(fn=_cmd_bench)

    sp = sub.add_parser("render", help="a PNG frame (and optionally a short MP4) of one SDD scene")
    sp.add_argument("--scene", default="little_0")
    sp.add_argument("--png", default="docs/frame.png")
    sp.add_argument("--mp4", default=None)
    sp.add_argument("--data", default=None)
    sp.set_defaults(fn=_cmd_render)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"testbed {args.cmd}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
