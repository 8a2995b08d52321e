"""`testbed` command line: run a scenario file, rebuild a report, benchmarks, example renders."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path



def run_scenario_file(path: str, forecasters: list[str] | None = None, controller: str | None = None,
                      out: str | None = None, workers: int = 1, data: str | None = None, episodes: int | None = None,
                      scene: list[str] | None = None, seed: int | None = None, video: bool = False,
                      latency: str = "none", progress: bool = True, print_table: bool = True,
                      engine: str = "local", address: str | None = None, timeout_s: float | None = None) -> dict:
    """The main job: every forecaster on the scenario file's identical episodes, then the side-by-side table."""
    return run_sweep_files([path], forecasters, [controller] if controller else None,
                           [seed] if seed is not None else None, out or str(Path("runs") / Path(path).stem), workers,
                           data, episodes, scene, video, latency, progress, print_table, engine, address, timeout_s)


def run_sweep_files(paths: list[str], forecasters: list[str] | None = None, controllers: list[str] | None = None,
                    seeds: list[int] | None = None, out: str | None = None, workers: int = 1, data: str | None = None,
                    episodes: int | None = None, scene: list[str] | None = None, video: bool = False,
                    latency: str = "none", progress: bool = True, print_table: bool = True,
                    engine: str = "local", address: str | None = None, timeout_s: float | None = None) -> dict:
    """A sweep: scenario files × scenes × forecasters × controllers × seeds. Every input is validated
    (names, options, scenes, start/goal, time windows) before the first episode runs."""
    from testbed.episode import EpisodeConfig
    from testbed.report import markdown_table, summarize_run
    from testbed.scenario_file import file_hash, load_scenarios
    from testbed.sweep import expand, run_sweep, validate_tasks

    config = EpisodeConfig(latency=latency, timeout_s=timeout_s)
    tasks = []
    all_scenarios = []
    for path in paths:
        for sd in seeds or [None]:
            scenarios = load_scenarios(path, data=data, scenes=scene, episodes=episodes, seed=sd)
            all_scenarios.extend(scenarios)
            names = list(forecasters or default_forecasters(scenarios))
            _validate_names(names, controllers)
            for ctrl in controllers or [None]:
                tasks.extend(expand(str(path), file_hash(path), scenarios, names, ctrl, config))
    validate_tasks(tasks, data)
    out_dir = Path(out or Path("runs") / Path(paths[0]).stem)
    t0 = time.perf_counter()
    ran = run_sweep(tasks, out_dir, workers=workers, data=data, progress=progress, engine=engine, address=address)
    wall = time.perf_counter() - t0
    summary = summarize_run(out_dir, data)
    if video:
        _videos(tasks, out_dir, data)
    if print_table:
        print(markdown_table(summary))
        print(f"\n{len(tasks)} episodes ({ran} run now, {len(tasks) - ran} already in {out_dir}) in {wall:.1f} s "
              f"-> {out_dir}/summary.md", file=sys.stderr)
    return summary


def default_forecasters(scenarios) -> tuple[str, ...]:
    """static, cv, cv-noise, p2t when its weights exist, and oracle where logged futures exist (not synthetic crowds)."""
    from forecaster.api import available_forecasters

    names = [n for n in ("static", "cv", "cv-noise") if n in available_forecasters()]
    if "p2t" in available_forecasters():
        from testbed.sweep import cached_forecaster

        try:
            cached_forecaster("p2t")
            names.append("p2t")
        except Exception as exc:  # noqa: BLE001 - the comparison still runs with the others
            print(f"p2t left out of the default forecasters: {exc}", file=sys.stderr)
    if all(s.agent_source != "synthetic" for s in scenarios):
        names.append("oracle")
    return tuple(names)


def _validate_names(forecasters: list[str], controllers: list[str] | None) -> None:
    """Unknown names fail before anything runs, listing the valid ones."""
    from forecaster.api import available_forecasters

    known = available_forecasters()
    for n in forecasters:
        if n not in known and ":" not in n:
            raise ValueError(f"unknown forecaster {n!r}; registered: {', '.join(known)} (or package.module:ClassName)")
    from testbed.control import CONTROLLERS

    for c in controllers or []:
        if c not in CONTROLLERS and ":" not in c:
            raise ValueError(f"unknown controller {c!r}; registered: {', '.join(sorted(CONTROLLERS))} (or package.module:ClassName)")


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
                      args.episodes, args.scene, args.seed, args.video, args.latency, not args.no_progress,
                      engine=args.engine, address=args.address, timeout_s=args.timeout_s)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    run_sweep_files(args.scenario_files, args.forecaster, args.controller, args.seeds, args.out, args.workers, args.data,
                    args.episodes, args.scene, args.video, args.latency, not args.no_progress, True, args.engine,
                    args.address, args.timeout_s)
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

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--forecaster", nargs="+", default=None,
                        help="names or package.module:ClassName (default: static cv cv-noise [p2t] [oracle])")
        sp.add_argument("--scene", nargs="+", default=None, help="SDD videos (scenario files that accept scenes)")
        sp.add_argument("--episodes", type=int, default=None, help="episodes per scene (scenario files that accept it)")
        sp.add_argument("--workers", type=int, default=1, help="parallel episodes (local processes or Ray CPUs)")
        sp.add_argument("--engine", choices=("local", "ray"), default="local")
        sp.add_argument("--address", default=None, help="Ray cluster: auto or HOST:PORT (default: start a local Ray)")
        sp.add_argument("--timeout-s", type=float, default=None, help="wall-clock limit of one episode")
        sp.add_argument("--latency", choices=("none", "measured", "fixed"), default="none", help="forecaster latency in the loop")
        sp.add_argument("--video", action="store_true", help="also write one MP4 per forecaster")
        sp.add_argument("--no-progress", action="store_true")
        sp.add_argument("--data", default=None, help="SDD root (default: $LOOPCAST_SDD)")

    sp = sub.add_parser("run", help="run a scenario file for several forecasters and print the side-by-side table")
    sp.add_argument("scenario_file")
    sp.add_argument("--controller", default=None, help="mpc (default: the scenario's), straight, or package.module:ClassName")
    sp.add_argument("--seed", type=int, default=None)
    sp.add_argument("--out", default=None, help="run folder (default runs/<scenario file stem>)")
    common(sp)
    sp.set_defaults(fn=_cmd_run)

    sp = sub.add_parser("sweep", help="scenario files × scenes × forecasters × controllers × seeds into one run folder")
    sp.add_argument("scenario_files", nargs="+")
    sp.add_argument("--controller", nargs="+", default=None)
    sp.add_argument("--seeds", nargs="+", type=int, default=None)
    sp.add_argument("--out", default=None, help="run folder (default runs/<first scenario file stem>)")
    common(sp)
    sp.set_defaults(fn=_cmd_sweep)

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
    from forecaster.cli import run_command

    return run_command(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
