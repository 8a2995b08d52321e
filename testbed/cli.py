"""`testbed` command line: run a scenario file, rebuild a report, benchmarks, example renders."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from testbed.options import flag_float, flag_int


@dataclass(frozen=True)
class RunOptions:
    """Everything ``testbed run`` / ``testbed sweep`` take besides the scenario files.

    Attributes:
        forecasters: names or ``package.module:ClassName`` (None: static, cv, cv-noise, p2t, oracle where possible).
        controllers: controller specs (None: each scenario's own).
        seeds: scenario seeds (None: the file's default).
        out: run folder (None: runs/<first scenario file's stem>).
        workers: parallel episodes (local processes or Ray CPUs).
        data: SDD root (None: $LOOPCAST_SDD).
        episodes: episodes per scene, for scenario files that accept it.
        scenes: SDD videos, for scenario files that accept them.
        html: write index.html (tables, plots, episode browser, videos) at the end.
        videos: worst episodes per forecaster with a video in index.html (0: thumbnails only).
        video_codec: h264 (MP4) or vp9 (WebM). video: same as html (older command lines).
        latency: forecaster latency in the loop (none, measured, fixed); latency_s: the delay for ``fixed``.
        progress: show a progress bar; print_table: print the side-by-side table at the end.
        engine: local or ray; address: a Ray cluster (auto or HOST:PORT).
        timeout_s: wall-clock limit of one episode.
        reference: the forecaster every other one is compared with, episode by episode (testbed/runs/paired.py).
        shadow: a forecaster scored beside each one on its identical forecast requests (EpisodeConfig.shadow_forecaster).
        trajnet_split: the TrajNet split of the report's open-loop column: test (default) or val (while choosing).
        retry_failed: rerun the episodes recorded as failed; force: run even if another live run holds the folder.
    """

    forecasters: tuple[str, ...] | None = None
    controllers: tuple[str, ...] | None = None
    seeds: tuple[int, ...] | None = None
    out: str | None = None
    workers: int = 1
    data: str | None = None
    episodes: int | None = None
    scenes: tuple[str, ...] | None = None
    video: bool = False
    html: bool = True
    videos: int = 5
    video_codec: str = "h264"
    latency: str = "none"
    latency_s: float | None = None
    progress: bool = True
    print_table: bool = True
    engine: str = "local"
    address: str | None = None
    timeout_s: float | None = None
    reference: str = "cv"
    shadow: str | None = None
    trajnet_split: str = "test"
    retry_failed: bool = False
    force: bool = False


def run_scenario_file(path: str, options: RunOptions = RunOptions()) -> dict:
    """The main job: every forecaster on the scenario file's identical episodes, then the side-by-side table."""
    return run_sweep_files([path], replace(options, out=options.out or str(Path("runs") / Path(path).stem)))


def run_sweep_files(paths: list[str], options: RunOptions = RunOptions()) -> dict:
    """A sweep: scenario files × scenes × forecasters × controllers × seeds. Every input is validated
    (names, options, scenes, start/goal, time windows) before the first episode runs."""
    from testbed import plugins
    from testbed.runs.provenance import data_digest, record_run
    from testbed.runs.report import markdown_table, summarize_run
    from testbed.runs.sweep import expand, run_sweep, validate_tasks
    from testbed.scenario.loader import file_hash, load_scenarios

    o = options
    config = _loop_config(o)
    tasks, skipped, digest, said = [], [], data_digest(o.data), set()
    for path in paths:
        for sd in o.seeds or [None]:
            scenarios, warned = _load_counting_skips(load_scenarios, path, said, data=o.data, episodes=o.episodes, seed=sd,
                                                     scenes=list(o.scenes) if o.scenes else None)
            skipped += warned
            names = list(o.forecasters or plugins.default_forecasters(scenarios))
            plugins.check_names(names, list(o.controllers or []))
            for ctrl in o.controllers or [None]:
                tasks.extend(expand(str(path), file_hash(path), scenarios, names, ctrl, config, digest))
    validate_tasks(tasks, o.data)
    out_dir = Path(o.out or Path("runs") / Path(paths[0]).stem)
    record_run(out_dir, [str(p) for p in paths], o.data)
    _write_placement(out_dir, tasks, skipped)
    t0 = time.perf_counter()
    ran = run_sweep(tasks, out_dir, workers=o.workers, data=o.data, progress=o.progress, retry_failed=o.retry_failed,
                    engine=o.engine, address=o.address, force=o.force)
    wall = time.perf_counter() - t0
    summary = summarize_run(out_dir, o.data, reference=o.reference, trajnet_split=o.trajnet_split)
    html = _html(out_dir, summary, o.data, o.videos, o.video_codec) if o.html or o.video else None
    if o.print_table:
        from testbed.runs.report_paired import paired_markdown

        print(markdown_table(summary) + "\n\n" + paired_markdown(summary))
        print(f"\n{len(tasks)} episodes ({ran} run now, {len(tasks) - ran} already in {out_dir}) in {wall:.1f} s "
              f"-> {out_dir}/summary.md" + (f", {html}" if html else ""), file=sys.stderr)
    return summary


def _loop_config(o: RunOptions):
    """The loop settings of a run; ``--latency-s`` belongs to ``--latency fixed`` and nothing else."""
    from testbed.runs.episode import EpisodeConfig

    if o.latency == "fixed" and o.latency_s is None:
        raise ValueError("--latency fixed needs --latency-s SECONDS (the forecast's delay)")
    if o.latency != "fixed" and o.latency_s is not None:
        raise ValueError(f"--latency-s only applies to --latency fixed (got --latency {o.latency})")
    return EpisodeConfig(latency=o.latency, fixed_latency_s=o.latency_s or 0.0, timeout_s=o.timeout_s,
                         shadow_forecaster=o.shadow)


def _load_counting_skips(load, path, said: set[str], **options) -> tuple[list, list[str]]:
    """Load a scenario file; each slot its placement skipped is one PlacementWarning, printed as one line
    and returned (the report counts them), never an error. Options the file ignores are said once per run."""
    import warnings

    from testbed.placement import PlacementWarning
    from testbed.scenario.loader import IgnoredOptionWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PlacementWarning)
        warnings.simplefilter("always", IgnoredOptionWarning)
        scenarios = load(path, **options)
    skipped = []
    for w in caught:
        if issubclass(w.category, PlacementWarning):
            skipped.append(str(w.message))
            print(f"warning: {path}: {w.message}", file=sys.stderr)
        elif issubclass(w.category, IgnoredOptionWarning):
            if str(w.message) not in said:
                said.add(str(w.message))
                print(f"note: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return scenarios, skipped


def _write_placement(out_dir: Path, tasks: list, skipped: list[str]) -> None:
    """placement.json: how many episodes the scenario files placed and which slots they skipped."""
    from testbed.runs.report_paired import PLACEMENT_FILE

    out_dir.mkdir(parents=True, exist_ok=True)
    placed = len({(t.scenario_file, t.scenario.name, t.scenario.seed) for t in tasks})
    (out_dir / PLACEMENT_FILE).write_text(json.dumps({"placed": placed, "skipped_slots": len(skipped),
                                                      "skipped": skipped}, indent=2) + "\n")


def _html(out_dir: Path, summary: dict, data, videos: int, codec: str) -> Path:
    """index.html with videos rendered from the records (no re-simulation; cached by key + record digest)."""
    from testbed.runs.html_report import write_html_report

    return write_html_report(out_dir, summary, data, videos, codec)


def _options(args: argparse.Namespace, **extra) -> RunOptions:
    from testbed.runs.sweep import usable_cpus

    workers = args.workers if args.workers is not None else usable_cpus()
    return RunOptions(forecasters=tuple(args.forecaster) if args.forecaster else None, out=args.out, workers=workers,
                      data=args.data, episodes=args.episodes, scenes=tuple(args.scene) if args.scene else None,
                      video=args.video, html=not args.no_html, videos=args.videos, video_codec=args.video_codec,
                      latency=args.latency, latency_s=args.latency_s, progress=not args.no_progress, engine=args.engine,
                      address=args.address, timeout_s=args.timeout_s, reference=args.reference, shadow=args.shadow,
                      trajnet_split=args.trajnet_split,
                      retry_failed=args.retry_failed, force=args.force, **extra)


def _cmd_run(args: argparse.Namespace) -> int:
    return _interruptible(run_scenario_file, args.scenario_file,
                          _options(args, controllers=(args.controller,) if args.controller else None,
                                   seeds=(args.seed,) if args.seed is not None else None))


def _cmd_sweep(args: argparse.Namespace) -> int:
    return _interruptible(run_sweep_files, args.scenario_files,
                          _options(args, controllers=tuple(args.controller) if args.controller else None,
                                   seeds=tuple(args.seeds) if args.seeds else None))


def _interruptible(fn, *fn_args) -> int:
    """A run stopped by Ctrl-C / SIGTERM: say what was saved and how to resume, exit 130."""
    import shlex

    from testbed.runs.stopping import EXIT_INTERRUPTED, RunInterrupted

    try:
        fn(*fn_args)
    except RunInterrupted as exc:
        print(f"\n{exc}. Resume with the same command (finished episodes are kept):\n  "
              f"{shlex.join(['testbed', *sys.argv[1:]])}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:  # while the report was written: every episode is already saved
        print("\ninterrupted while writing the report; the episodes are saved: rebuild it with "
              "`testbed report RUN_DIR --html`", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from testbed.runs.report import markdown_table, summarize_run
    from testbed.runs.report_paired import paired_markdown

    summary = summarize_run(args.run_dir, args.data, trajnet=not args.no_trajnet, reference=args.reference,
                            trajnet_split=args.trajnet_split)
    print(markdown_table(summary) + "\n\n" + paired_markdown(summary))
    if args.html or args.video:
        print(f"wrote {_html(Path(args.run_dir), summary, args.data, args.videos, args.video_codec)}", file=sys.stderr)
    return 0


def _cmd_audit(args: argparse.Namespace) -> int:
    from testbed.runs.audit import audit_run, audit_timeouts

    out = audit_timeouts(args.run_dir, args.forecaster) if args.timeouts else audit_run(args.run_dir, args.forecaster)
    for c in out.pop("timeouts_list" if args.timeouts else "contacts"):
        print(json.dumps(c))
    print(json.dumps(out))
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


def _video_args(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--videos", type=flag_int(0), default=5, metavar="N",
                    help="index.html: videos of the N worst episodes per forecaster, each beside the same episode under the "
                         "other forecasters (default 5; 0: thumbnails only)")
    sp.add_argument("--video-codec", choices=("h264", "vp9"), default="h264", help="H.264 MP4 (default) or VP9 WebM")


def _trajnet_split_arg(sp: argparse.ArgumentParser) -> None:
    from testbed.runs.openloop import TABLE_SPLITS

    sp.add_argument("--trajnet-split", choices=TABLE_SPLITS, default="test",
                    help="TrajNet split of the open-loop column: test (the paper's protocol) or val (the validation "
                         "videos carved from train: look at these while still choosing models or settings)")


def _reference_arg(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--reference", default="cv", metavar="NAME",
                    help="compare every forecaster with this one on the paired episodes (default: cv)")


def _run_args(sp: argparse.ArgumentParser) -> None:
    """The options ``run`` and ``sweep`` share (RunOptions)."""
    sp.add_argument("--forecaster", nargs="+", action="extend", default=None,
                    help="names or package.module:ClassName; repeated flags add up (default: static cv cv-noise [p2t] [oracle])")
    sp.add_argument("--scene", nargs="+", action="extend", default=None, help="SDD videos (scenario files that accept scenes)")
    sp.add_argument("--episodes", type=flag_int(1), default=None, help="episodes per scene (scenario files that accept it)")
    sp.add_argument("--workers", type=flag_int(1), default=None,
                    help="parallel episodes (default: the usable cores; local runs are capped at them, Ray is not)")
    sp.add_argument("--engine", choices=("local", "ray"), default="local")
    sp.add_argument("--address", default=None, help="Ray cluster: auto or HOST:PORT (default: start a local Ray)")
    sp.add_argument("--timeout-s", type=flag_float(0.0, open_low=True), default=None, help="wall-clock limit of one episode")
    sp.add_argument("--latency", choices=("none", "measured", "fixed"), default="none",
                    help="forecaster latency in the loop: none, measured (its compute time) or fixed (--latency-s)")
    sp.add_argument("--latency-s", type=flag_float(0.0), default=None, help="the forecast delay of --latency fixed, seconds")
    sp.add_argument("--shadow", default=None, metavar="NAME",
                    help="also score forecaster NAME on every forecast's very agents and histories (paired in-episode "
                         "accuracy on the same robot path; the controller never sees it)")
    sp.add_argument("--retry-failed", action="store_true", help="rerun the episodes recorded as failed")
    sp.add_argument("--force", action="store_true", help="run even if another live run holds the run folder's lock")
    sp.add_argument("--video", action="store_true", help="same as the default: index.html with videos")
    sp.add_argument("--no-html", action="store_true", help="do not write index.html at the end")
    _video_args(sp)
    sp.add_argument("--no-progress", action="store_true")
    sp.add_argument("--data", default=None, help="SDD root (default: $LOOPCAST_SDD)")
    _reference_arg(sp)
    _trajnet_split_arg(sp)


def _add_run(sub) -> None:
    sp = sub.add_parser("run", help="run a scenario file for several forecasters and print the side-by-side table")
    sp.add_argument("scenario_file")
    sp.add_argument("--controller", default=None,
                    help="mpc (default: the scenario's), sampling, straight, or package.module:ClassName")
    sp.add_argument("--seed", type=flag_int(0), default=None)
    sp.add_argument("--out", default=None, help="run folder (default runs/<scenario file stem>)")
    _run_args(sp)
    sp.set_defaults(fn=_cmd_run)


def _add_sweep(sub) -> None:
    sp = sub.add_parser("sweep", help="scenario files × scenes × forecasters × controllers × seeds into one run folder")
    sp.add_argument("scenario_files", nargs="+")
    sp.add_argument("--controller", nargs="+", default=None)
    sp.add_argument("--seeds", nargs="+", type=flag_int(0), default=None)
    sp.add_argument("--out", default=None, help="run folder (default runs/<first scenario file stem>)")
    _run_args(sp)
    sp.set_defaults(fn=_cmd_sweep)


def _add_report(sub) -> None:
    sp = sub.add_parser("report", help="rebuild tables and plots of a run folder from episodes.jsonl")
    sp.add_argument("run_dir")
    sp.add_argument("--no-trajnet", action="store_true", help="skip the TrajNet test columns")
    sp.add_argument("--html", action="store_true", help="also write index.html: tables, plots, episode browser, videos")
    sp.add_argument("--video", action="store_true", help="same as --html (videos are rendered from the records)")
    _video_args(sp)
    sp.add_argument("--data", default=None)
    _reference_arg(sp)
    _trajnet_split_arg(sp)
    sp.set_defaults(fn=_cmd_report)


def _add_audit(sub) -> None:
    sp = sub.add_parser("audit", help="every at-fault contact of one forecaster in a run folder, contact by contact "
                                      "(forensics + sub-sample excursion), one JSON line each, then totals")
    sp.add_argument("run_dir")
    sp.add_argument("--forecaster", default="oracle")
    sp.add_argument("--timeouts", action="store_true",
                    help="its timeouts instead: could a wait-and-go robot on the straight line have arrived?")
    sp.set_defaults(fn=_cmd_audit)


def _add_bench(sub) -> None:
    sp = sub.add_parser("bench", help="performance figures as one JSON line")
    for part in ("sim-only", "mpc", "episodes", "sweep"):
        sp.add_argument(f"--{part}", action="store_true", help=f"only the {part} part (several may be given)")
    sp.add_argument("--quick", action="store_true", help="fewer repeats")
    sp.add_argument("--data", default=None)
    sp.set_defaults(fn=_cmd_bench)


def _add_render(sub) -> None:
    sp = sub.add_parser("render", help="a PNG frame (and optionally a short MP4) of one SDD scene")
    sp.add_argument("--scene", default="little_0")
    sp.add_argument("--png", default="docs/frame.png")
    sp.add_argument("--mp4", default=None)
    sp.add_argument("--data", default=None)
    sp.set_defaults(fn=_cmd_render)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="testbed", description="Closed-loop robot navigation among SDD crowds.")
    sub = p.add_subparsers(dest="cmd", required=True)
    for add in (_add_run, _add_sweep, _add_report, _add_audit, _add_bench, _add_render):
        add(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    import warnings

    from forecaster.cli import run_command

    # a user reads "warning: <what and where>", not the line of loopcast that noticed it
    warnings.formatwarning = lambda message, category, *_args, **_kw: f"warning: {message}\n"
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
