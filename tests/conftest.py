"""Shared fixtures. Data tests use ``sdd_root``: they skip without SDD, or fail when
LOOPCAST_REQUIRE_DATA=1 (set by .ci/run) so CI can never pass by skipping them."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The MPC compiles its NLP to C by default (MPCOptions.jit), ~25-35 s per shape on a fresh machine; the suite builds
# dozens of shapes, and the compiled solver's solutions are the same bit for bit (tests/testbed/test_mpc.py checks it
# with jit=True). So the suite's default is the uncompiled build; an explicit LOOPCAST_MPC_JIT=1 still wins.
os.environ.setdefault("LOOPCAST_MPC_JIT", "0")


def _sdd_root() -> Path | None:
    value = os.environ.get("LOOPCAST_SDD")
    if value and (Path(value) / "trajnet").is_dir():
        return Path(value).resolve()
    return None


@pytest.fixture(scope="session")
def sdd_root() -> Path:
    root = _sdd_root()
    if root is None:
        msg = f"SDD data not found (LOOPCAST_SDD={os.environ.get('LOOPCAST_SDD')!r}); expected trajnet/, scenes/, annotations/, scales/"
        if os.environ.get("LOOPCAST_REQUIRE_DATA") == "1":
            pytest.fail(msg + " and LOOPCAST_REQUIRE_DATA=1 requires it")
        pytest.skip(msg)
    return root
