"""Batched weighted k-means over decoded trajectories (torch, deterministic, no Python loop over agents).

Initialisation is weighted farthest-point sampling (the first centre is the candidate with the
largest weight, ties to the lowest index), so the result is a pure function of the input: no
random state. Lloyd iterations then move each centre to the weighted mean of its members; a
centre left without members keeps its position and gets probability 0. Probabilities are the
clusters' share of the total weight (roll-out mass).
"""

from __future__ import annotations

import torch


def farthest_point_init(x: torch.Tensor, w: torch.Tensor, k: int) -> torch.Tensor:
    """Indices [A, k] of initial centres among candidates x [A, M, D] with weights w [A, M] (0 = absent)."""
    a, m, _ = x.shape
    rows = torch.arange(a)
    first = torch.argmax(w, dim=1)
    idx = [first]
    d = ((x - x[rows, first][:, None]) ** 2).sum(-1)
    d = torch.where(w > 0, d, torch.full_like(d, -1.0))
    for _ in range(1, k):
        nxt = torch.argmax(d, dim=1)
        idx.append(nxt)
        dn = ((x - x[rows, nxt][:, None]) ** 2).sum(-1)
        d = torch.where(w > 0, torch.minimum(d, dn), d)
    return torch.stack(idx, 1)


def kmeans(x: torch.Tensor, w: torch.Tensor, k: int, iters: int = 5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Cluster candidates x [A, M, D] (weights w [A, M] >= 0, at least one > 0 per row) into k centres.

    Returns (centres [A, k, D], probabilities [A, k] summing to 1, assignment [A, M]).
    With fewer distinct candidates than k some centres coincide; they split the mass.
    """
    a, m, dim = x.shape
    if k < 1:
        raise ValueError(f"kmeans: k must be >= 1, got {k}")
    w = w.to(x.dtype)
    rows = torch.arange(a)
    c = x[rows[:, None], farthest_point_init(x, w, k)]  # [A, k, D]
    assign = torch.zeros((a, m), dtype=torch.long)
    for it in range(iters + 1):
        d = torch.cdist(x, c)  # [A, M, k]
        assign = torch.argmin(d, dim=2)
        if it == iters:
            break
        onehot = torch.nn.functional.one_hot(assign, k).to(x.dtype) * w[..., None]  # [A, M, k]
        mass = onehot.sum(1)  # [A, k]
        sums = torch.einsum("amk,amd->akd", onehot, x)
        c = torch.where(mass[..., None] > 0, sums / mass.clamp(min=1e-12)[..., None], c)
    onehot = torch.nn.functional.one_hot(assign, k).to(x.dtype) * w[..., None]
    mass = onehot.sum(1)
    # identical centres (duplicates when there are fewer distinct candidates than k) share the mass
    same = (torch.cdist(c, c) < 1e-9).to(x.dtype)  # [A, k, k]
    shared = torch.einsum("aij,aj->ai", same, mass) / same.sum(-1)
    prob = shared / shared.sum(1, keepdim=True).clamp(min=1e-12)
    return c, prob, assign
