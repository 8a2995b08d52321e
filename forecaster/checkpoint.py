"""Loading model checkpoints with errors that name the offending tensor."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch


class CheckpointMismatchError(ValueError):
    """A checkpoint does not fit its model; the message names the file and the tensor."""


def check_state_dict(model: torch.nn.Module, state: dict[str, Any], path: str | Path) -> None:
    """Raise naming the first missing, unexpected or wrongly-shaped tensor."""
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    if missing:
        raise CheckpointMismatchError(f"{path}: checkpoint lacks tensor {missing[0]!r} of {type(model).__name__} "
                                      f"({len(missing)} missing in all)")
    if unexpected:
        raise CheckpointMismatchError(f"{path}: checkpoint has tensor {unexpected[0]!r} that {type(model).__name__} "
                                      f"does not ({len(unexpected)} unexpected in all)")
    for k, v in expected.items():
        got = tuple(getattr(state[k], "shape", ()))
        if got != tuple(v.shape):
            raise CheckpointMismatchError(f"{path}: tensor {k!r} has shape {list(got)} in the checkpoint, "
                                          f"{type(model).__name__} expects {list(v.shape)}")


def load_checked(model: torch.nn.Module, state: dict[str, Any], path: str | Path) -> torch.nn.Module:
    check_state_dict(model, state, path)
    model.load_state_dict(state)
    return model
