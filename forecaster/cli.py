"""`forecaster` command line: list, eval, fit, bench."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _cmd_list(args: argparse.Namespace) -> int:
    from forecaster.api import available_forecasters

    for name, desc in available_forecasters().items():
        print(f"{name:<10} {desc}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from forecaster.data import load_samples
    from forecaster.evaluate import build_forecaster, evaluate, format_table

    samples = load_samples(args.split, args.csv, args.data)
    source = f"csv:{args.csv}" if args.csv else args.split
    results = []
    for name in args.model:
        forecaster = build_forecaster(name, k=args.k, seed=args.seed)
        res, traj_px, prob = evaluate(forecaster, samples, args.data, source)
        results.append(res)
        if args.save_predictions:
            path = Path(args.save_predictions)
            if len(args.model) > 1:
                path = path.with_name(f"{path.stem}_{name.replace(':', '_').replace('/', '_')}{path.suffix}")
            np.savez_compressed(path, metaId=samples.meta_id, trajectories=traj_px, probabilities=prob)
            print(f"predictions written to {path}", file=sys.stderr)
    print(format_table(results))
    if args.json:
        Path(args.json).write_text(json.dumps([r.as_dict() for r in results], indent=2) + "\n")
    return 0


def _cmd_fit(args: argparse.Namespace) -> int:
    from forecaster.fit import fit_cv_noise

    if args.what != "cv-noise":
        raise SystemExit(f"forecaster fit: unknown target {args.what!r}; expected cv-noise")
    print(json.dumps(fit_cv_noise(args.data, k=args.k, seed=args.seed)))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from forecaster.bench import run_bench

    print(json.dumps(run_bench(args.data, tuple(args.model), args.repeats)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="forecaster", description="Open-loop evaluation of trajectory forecasters on SDD TrajNet.")
    sub = p.add_subparsers(dest="cmd", required=True)

    def data_arg(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--data", default=None, help="SDD root (default: $LOOPCAST_SDD)")

    sp = sub.add_parser("list", help="registered forecasters")
    sp.set_defaults(fn=_cmd_list)

    sp = sub.add_parser("eval", help="minADE/minFDE on a split or any TrajNet-format CSV")
    sp.add_argument("--model", nargs="+", required=True, help="registered name or package.module:ClassName")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--split", choices=("train", "val", "test", "train-full"), default="test")
    g.add_argument("--csv", default=None, help="a CSV with columns metaId,sceneId,trackId,frame,x,y (pixels)")
    sp.add_argument("--k", type=int, default=20, help="modes for multimodal forecasters (K)")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--json", default=None, help="write the results as JSON")
    sp.add_argument("--save-predictions", default=None, help="write metaId, trajectories [N,K,12,2] px, probabilities [N,K] to an NPZ")
    data_arg(sp)
    sp.set_defaults(fn=_cmd_eval)

    sp = sub.add_parser("fit", help="fit a baseline's parameters on the validation split")
    sp.add_argument("what", choices=("cv-noise",))
    sp.add_argument("--k", type=int, default=20)
    sp.add_argument("--seed", type=int, default=0)
    data_arg(sp)
    sp.set_defaults(fn=_cmd_fit)

    sp = sub.add_parser("bench", help="samples/s per model and data-loading times, one JSON line")
    sp.add_argument("--model", nargs="+", default=["static", "cv", "cv-noise"])
    sp.add_argument("--repeats", type=int, default=5)
    data_arg(sp)
    sp.set_defaults(fn=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"forecaster {args.cmd}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
