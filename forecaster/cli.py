"""`forecaster` command line: list, eval, fit, bench, train, show."""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

import numpy as np


def _cmd_list(args: argparse.Namespace) -> int:
    from forecaster.registry import available_forecasters

    for name, desc in available_forecasters().items():
        print(f"{name:<10} {desc}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    """Every model on the same samples; one that fails is reported with its reason and the others are still
    printed and written (exit code 1 when any failed)."""
    from forecaster.data import load_samples
    from forecaster.evaluate import format_table
    from forecaster.registry import check_spec

    for name in args.model:
        check_spec(name)  # a misspelt name is a usage error (exit 2) before anything runs
    samples = load_samples(args.split, args.csv, args.data)
    source = f"csv:{args.csv}" if args.csv else args.split
    results, failed = [], {}
    for name in args.model:
        try:
            results.append(_eval_one(name, samples, source, args))
        except Exception as exc:  # noqa: BLE001 - one model's failure must not lose the others' results
            failed[name] = f"{type(exc).__name__}: {exc}"
            _report_failure(f"forecaster eval: model {name!r} failed: {failed[name]}", args)
    if results:
        print(format_table(results))
    if args.json:
        Path(args.json).write_text(json.dumps([r.as_dict() for r in results], indent=2) + "\n")
        print(f"{len(results)} result(s) written to {args.json}", file=sys.stderr)
    if failed:
        print(f"forecaster eval: {len(failed)} of {len(args.model)} model(s) failed: {', '.join(failed)}"
              + ("" if args.debug else " (--debug shows the tracebacks)"), file=sys.stderr)
        return 1
    return 0


def _eval_one(name: str, samples, source: str, args: argparse.Namespace):
    from forecaster.evaluate import build_forecaster, evaluate

    forecaster = build_forecaster(name, k=args.k, seed=args.seed)
    res, traj_px, prob = evaluate(forecaster, samples, args.data, source)
    if args.save_predictions:
        path = Path(args.save_predictions)
        if len(args.model) > 1:
            path = path.with_name(f"{path.stem}_{name.replace(':', '_').replace('/', '_')}{path.suffix}")
        np.savez_compressed(path, metaId=samples.meta_id, trajectories=traj_px, probabilities=prob)
        print(f"predictions written to {path}", file=sys.stderr)
    return res


def _report_failure(line: str, args: argparse.Namespace) -> None:
    """One line on stderr; with ``--debug`` the traceback of the exception being handled first."""
    if getattr(args, "debug", False):
        traceback.print_exc(file=sys.stderr)
    print(line, file=sys.stderr)


def _cmd_fit(args: argparse.Namespace) -> int:
    from forecaster.fit import fit_cv_noise

    if args.what != "cv-noise":
        raise SystemExit(f"forecaster fit: unknown target {args.what!r}; expected cv-noise")
    print(json.dumps(fit_cv_noise(args.data, k=args.k, seed=args.seed)))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.p2t:
        import torch

        from forecaster.models.p2t.bench import run_p2t_bench

        from forecaster.models.p2t.bench_forecaster import bench_p2t

        torch.set_num_threads(args.threads)
        out = {"planner": run_p2t_bench(args.repeats, threads=args.threads),
               "forecaster": bench_p2t(args.data, threads=args.threads)}
        print(json.dumps(out))
        return 0
    from forecaster.bench import run_bench

    print(json.dumps(run_bench(args.data, tuple(args.model), args.repeats)))
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from forecaster.models.p2t.grid import GridSpec
    from forecaster.models.p2t.train import TrainConfig, default_weights, train

    torch.set_num_threads(args.threads)
    if args.target == "p2t":
        return _train_pipeline(args)
    if args.target == "p2t-generator":
        return _train_generator(args)
    kind = args.target.removeprefix("p2t-")
    grid = GridSpec(cell_px=args.cell_px, cell_m=None) if args.cell_px else GridSpec(cell_m=args.cell_m)
    cfg = TrainConfig(kind=kind, grid=grid, features=args.features, epochs=args.epochs, batch=args.batch, lr=args.lr,
                      augment=not args.no_augment, seed=args.seed, max_train=args.max_train,
                      padding=args.padding, motion=args.motion, prior_weight=args.prior_weight,
                      prior_reward=args.prior_reward, scene_init=args.scene_init or "")
    summary = train(cfg, args.out or default_weights(kind), args.data, resume=not args.no_resume)
    print(json.dumps({k: summary[k] for k in ("kind", "out", "best", "train_agents", "wall_s")}))
    return 0


def _train_pipeline(args: argparse.Namespace) -> int:
    from forecaster.models.p2t.pipeline import DEFAULT_CONFIG, STAGES, run_pipeline

    if not args.out:
        raise ValueError("forecaster train p2t: --out DIR is required (the folder for every stage's weights)")
    stages = tuple(args.stages or STAGES)
    print(json.dumps(run_pipeline(args.out, args.config or DEFAULT_CONFIG, args.data, stages)))
    return 0


def _train_generator(args: argparse.Namespace) -> int:
    from forecaster.models.p2t.train_generator import GenTrainConfig, train_generator

    cfg = GenTrainConfig(pre_epochs=args.pre_epochs, ft_epochs=args.ft_epochs, batch=args.batch,
                         lr_pre=args.lr, lr_ft=args.lr_ft, k=args.k_train, augment=not args.no_augment, seed=args.seed,
                         max_train=args.max_train, cluster_m=args.cluster_m, init=args.init or "")
    summary = train_generator(cfg, args.out, args.data, resume=not args.no_resume)
    print(json.dumps({k: summary[k] for k in ("out", "best", "train_agents", "wall_s")}))
    return 0


def _cmd_ablate(args: argparse.Namespace) -> int:
    import torch

    from forecaster.data import load_samples
    from forecaster.evaluate import format_table
    from forecaster.models.p2t.ablate import default_variants, run_ablation, seeded_subset, unseen_scenes

    torch.set_num_threads(args.threads)
    samples = load_samples(args.split, args.csv, args.data)
    if args.unseen_scenes:
        samples = unseen_scenes(samples, args.data)
    samples = seeded_subset(samples, args.n, args.seed)
    results = run_ablation(samples, args.data, k=args.k, seed=args.seed, weights=args.weights,
                           variants=tuple(args.variants or default_variants(samples)))
    print(format_table(results))
    if args.json:
        Path(args.json).write_text(json.dumps([r.as_dict() for r in results], indent=2) + "\n")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    import torch

    from forecaster.models.p2t.show import show_figure

    torch.set_num_threads(args.threads)
    print(show_figure(args.scene, args.sample, args.out, split=args.split, goal_weights=args.goal_weights,
                      reward_weights=args.reward_weights, data=args.data, seed=args.seed))
    return 0


def _data_arg(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--data", default=None, help="SDD root (default: $LOOPCAST_SDD)")


def _add_list(sub) -> None:
    sp = sub.add_parser("list", help="registered forecasters")
    sp.set_defaults(fn=_cmd_list)


def _add_eval(sub) -> None:
    sp = sub.add_parser("eval", help="minADE/minFDE on a split or any TrajNet-format CSV")
    sp.add_argument("--model", nargs="+", required=True, help="registered name or package.module:ClassName")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--split", choices=("train", "val", "test", "train-full"), default="test")
    g.add_argument("--csv", default=None, help="a CSV with columns metaId,sceneId,trackId,frame,x,y (pixels)")
    sp.add_argument("--k", type=int, default=20, help="modes for multimodal forecasters (K)")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--json", default=None, help="write the results as JSON")
    sp.add_argument("--save-predictions", default=None, help="write metaId, trajectories [N,K,12,2] px, probabilities [N,K] to an NPZ")
    sp.add_argument("--debug", action="store_true", help="print the traceback of an error (a failed model, a bad input)")
    _data_arg(sp)
    sp.set_defaults(fn=_cmd_eval)


def _add_fit(sub) -> None:
    sp = sub.add_parser("fit", help="fit a baseline's parameters on the validation split")
    sp.add_argument("what", choices=("cv-noise",))
    sp.add_argument("--k", type=int, default=20)
    sp.add_argument("--seed", type=int, default=0)
    _data_arg(sp)
    sp.set_defaults(fn=_cmd_fit)


def _add_bench(sub) -> None:
    sp = sub.add_parser("bench", help="samples/s per model and data-loading times, one JSON line")
    sp.add_argument("--model", nargs="+", default=["static", "cv", "cv-noise"])
    sp.add_argument("--repeats", type=int, default=5)
    sp.add_argument("--p2t", action="store_true", help="p2t planner timings instead (value iteration, 256 agents x 20 goals, CPU)")
    sp.add_argument("--threads", type=int, default=1, help="torch threads for --p2t")
    _data_arg(sp)
    sp.set_defaults(fn=_cmd_bench)


def _add_train(sub) -> None:
    sp = sub.add_parser("train", help="train a p2t part (goal model, reward model); best epoch on val is kept")
    sp.add_argument("target", choices=("p2t", "p2t-goal", "p2t-reward", "p2t-generator"),
                    help="p2t: every stage from scratch with the committed config (forecaster/models/p2t/train_p2t.json)")
    sp.add_argument("--config", default=None, help="p2t: pipeline config (default forecaster/models/p2t/train_p2t.json)")
    sp.add_argument("--stages", nargs="+", default=None, choices=("goal", "reward", "generator_stage12", "generator_stage3", "generator_classes"),
                    help="p2t: run only these stages (default: all, in order; finished ones are skipped)")
    sp.add_argument("--epochs", type=int, default=8)
    sp.add_argument("--out", default=None, help="weights file (default forecaster/weights/p2t_<goal|reward|generator>.pt)")
    sp.add_argument("--features", choices=("rgb", "seg", "both"), default="both",
                    help="scene encoder input: image, segmentation maps, or both (default, chosen on val)")
    sp.add_argument("--cell-m", type=float, default=1.5, help="metric 25x25 grid: cell side in metres (default, chosen on val)")
    sp.add_argument("--cell-px", type=float, default=None, help="pixel grid instead: cell side in pixels (P2T: 40)")
    sp.add_argument("--padding", choices=("zeros", "replicate"), default="zeros",
                    help="scene FCN padding (replicate: no position from the border; issue 14 reward)")
    sp.add_argument("--motion", choices=("map", "bias"), default="map",
                    help="motion branch: polar map, or one value per agent (issue 14 reward)")
    sp.add_argument("--prior-weight", type=float, default=0.0,
                    help="p2t-reward: weight of the L2 pull of every cell's reward towards --prior-reward (issue 14)")
    sp.add_argument("--prior-reward", type=float, default=-4.0)
    sp.add_argument("--scene-init", default=None,
                    help="p2t-reward: start the scene FCN from this goal checkpoint's (same --features; issue 14)")
    sp.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (P2T used 1e-4; 1e-3 was better on val here)")
    sp.add_argument("--batch", type=int, default=32)
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--max-train", type=int, default=0, help="cap on training agents (smoke runs)")
    sp.add_argument("--no-augment", action="store_true", help="disable random mirror flips")
    sp.add_argument("--pre-epochs", type=int, default=4, help="p2t-generator: stage 1 epochs (expert plans, regression)")
    sp.add_argument("--ft-epochs", type=int, default=6, help="p2t-generator: stage 2 epochs (sampled plans, best-of-K)")
    sp.add_argument("--lr-ft", type=float, default=3e-4, help="p2t-generator: stage 2 Adam learning rate (stage 1: --lr)")
    sp.add_argument("--k-train", type=int, default=20, help="p2t-generator: sampled plans per agent in the best-of-K loss")
    sp.add_argument("--cluster-m", type=int, default=0,
                    help="p2t-generator: decode this many plans per agent and k-means them to --k-train before the best-of-K loss")
    sp.add_argument("--init", default=None, help="p2t-generator: start stage 2 from these generator weights (skips stage 1)")
    sp.add_argument("--no-resume", action="store_true", help="ignore an existing resumable checkpoint")
    sp.add_argument("--threads", type=int, default=1, help="torch threads")
    _data_arg(sp)
    sp.set_defaults(fn=_cmd_train)


def _add_ablate(sub) -> None:
    sp = sub.add_parser("ablate", help="p2t with one piece swapped per variant, on the same seeded samples: one table")
    sp.add_argument("what", choices=("p2t",))
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--split", choices=("train", "val", "test"), default="val")
    g.add_argument("--csv", default=None, help="a TrajNet-format CSV instead of a split")
    sp.add_argument("--n", type=int, default=0, help="seeded subset of N windows (0: all)")
    sp.add_argument("--unseen-scenes", action="store_true",
                    help="only windows of scenes with no video in the training data (train + val)")
    sp.add_argument("--k", type=int, default=20)
    sp.add_argument("--seed", type=int, default=0, help="subset and sampling seed")
    sp.add_argument("--variants", nargs="+", default=None, help="a subset of the variants (default: all)")
    sp.add_argument("--weights", default=None, help="generator checkpoint (default: the committed one)")
    sp.add_argument("--json", default=None, help="write one row per variant (same keys as forecaster eval --json)")
    sp.add_argument("--threads", type=int, default=1)
    _data_arg(sp)
    sp.set_defaults(fn=_cmd_ablate)


def _add_show(sub) -> None:
    sp = sub.add_parser("show", help="figure of one agent: the seed paper's Figure 2 row")
    sp.add_argument("what", choices=("p2t",))
    sp.add_argument("--scene", required=True, help="scene id, e.g. quad_0")
    sp.add_argument("--sample", type=int, default=0, help="index of the agent among that scene's windows")
    sp.add_argument("--split", choices=("train", "val", "test"), default="test")
    sp.add_argument("--out", required=True, help="PNG file")
    sp.add_argument("--goal-weights", default=None)
    sp.add_argument("--reward-weights", default=None)
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--threads", type=int, default=1)
    _data_arg(sp)
    sp.set_defaults(fn=_cmd_show)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="forecaster", description="Open-loop evaluation of trajectory forecasters on SDD TrajNet.")
    sub = p.add_subparsers(dest="cmd", required=True)
    for add in (_add_list, _add_eval, _add_fit, _add_bench, _add_train, _add_ablate, _add_show):
        add(sub)
    return p


def run_command(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse and run a subcommand; a user error becomes one line on stderr and exit code 2 (with ``--debug``,
    where the subcommand has it, after its traceback)."""
    args = parser.parse_args(argv)
    try:
        return args.fn(args)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        _report_failure(f"{parser.prog} {args.cmd}: error: {msg}", args)
        return 2


def main(argv: list[str] | None = None) -> int:
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
