"""``forecaster train p2t --out DIR``: every stage of ``p2t`` from scratch, from one committed config.

Stages (in order; each writes ``DIR/<stage file>`` and skips itself when that file already holds
the same training config and a finished history, so an interrupted run goes on where it stopped):

1. ``goal``: goal model (cross-entropy to the goal cell), :func:`forecaster.models.p2t.train.train`.
2. ``reward``: reward model (max-ent deep IRL), same function.
3. ``generator_stage12``: generator pre-training on expert plans + best-of-K fine-tuning on
   sampled plans of the planner made of 1 and 2.
4. ``generator_stage3``: clustered best-of-K fine-tuning, initialised from stage 3's file.
5. ``generator_classes``: the same fine-tuning with the agent class as an input, on TrajNet
   pedestrians plus the other classes' windows of the annotated train videos, initialised from
   stage 4's file (:mod:`forecaster.models.p2t.class_data`).

The config is ``forecaster/models/p2t/train_p2t.json`` (``--config`` for another one); its
``file`` entries name the outputs inside ``DIR`` and its ``init`` entry names an earlier stage's
file. Stage 4's file (``p2t_generator.pt``) is the ``p2t`` forecaster's checkpoint; stage 5's
(``p2t_generator_classes.pt``) is kept for the record, not used by default (MODEL_CARD.md, "Agent classes").
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import torch

from forecaster.models.p2t.generator import GeneratorConfig
from forecaster.models.p2t.grid import GridSpec
from forecaster.models.p2t.plans import PlannerModels
from forecaster.models.p2t.train import TrainConfig, train
from forecaster.models.p2t.train_generator import GenTrainConfig, normalised_train_config, train_generator

DEFAULT_CONFIG = Path(__file__).with_name("train_p2t.json")
STAGES = ("goal", "reward", "generator_stage12", "generator_stage3", "generator_classes")


def load_pipeline_config(path: str | Path = DEFAULT_CONFIG) -> dict:
    cfg = json.loads(Path(path).read_text())
    missing = [s for s in STAGES if s not in cfg]
    if missing:
        raise ValueError(f"{path}: missing stage(s) {missing}; expected {list(STAGES)}")
    return cfg


def stage_config(name: str, entry: dict, out_dir: Path) -> TrainConfig | GenTrainConfig:
    """The dataclass config of one stage from its JSON entry (``file`` removed). ``init`` / ``scene_init``
    stay as written (a file name): the trainers resolve them next to their output (:func:`beside`)."""
    d = {k: v for k, v in entry.items() if k != "file"}
    if name in ("goal", "reward"):
        grid = d.pop("grid", {})
        return TrainConfig(kind=name, grid=GridSpec(**grid), **d)
    model = GeneratorConfig(**d.pop("model", {}))
    return GenTrainConfig(model=model, **d)


def _finished(path: Path, cfg, epochs: int) -> bool:
    if not path.is_file():
        return False
    ck = torch.load(path, map_location="cpu", weights_only=False)
    saved = ck.get("train_config")
    if isinstance(cfg, GenTrainConfig) and saved is not None:
        saved = normalised_train_config(saved)
    return saved == cfg.as_dict() and len(ck.get("history", [])) >= epochs


def run_pipeline(out_dir: str | Path, config: str | Path = DEFAULT_CONFIG, data=None, only: tuple[str, ...] = STAGES,
                 log=sys.stderr) -> list[dict]:
    """Run the stages in ``only`` (in pipeline order); returns one summary per stage (file, best, wall time)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = load_pipeline_config(config)
    files = {s: out_dir / cfg[s]["file"] for s in STAGES}
    summaries = []
    for name in STAGES:
        if name not in only:
            continue
        sc = stage_config(name, cfg[name], out_dir)
        t0 = time.perf_counter()
        if isinstance(sc, TrainConfig):
            epochs = sc.epochs
            done = _finished(files[name], sc, epochs)
            res = None if done else train(sc, files[name], data, log=log)
        else:
            epochs = sc.ft_epochs if sc.init else sc.pre_epochs + sc.ft_epochs
            done = _finished(files[name], sc, epochs)
            planner = PlannerModels.from_files(files["goal"], files["reward"])
            res = None if done else train_generator(sc, files[name], data, planner=planner, log=log)
        wall = time.perf_counter() - t0
        print(f"p2t pipeline: {name} {'already done' if done else 'trained'} -> {files[name]} ({wall:.0f} s)",
              file=log, flush=True)
        summaries.append({"stage": name, "file": str(files[name]), "skipped": done, "wall_s": wall,
                          "best": None if res is None else res["best"]})
    return summaries
