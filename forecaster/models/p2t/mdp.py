"""Goal-conditioned grid MDP: batched soft value iteration, policies, visitation frequencies, roll-outs.

States: the ``H x W`` path layer plus an absorbing goal layer. Actions: 4 moves (up, down,
left, right; moves off the grid are not allowed) and ``end``, which is only allowed in the
goal cell and enters the absorbing goal state. The reward ``r(s)`` is received in state ``s``
whatever the action. Soft value iteration (Ziebart; Wulfmeier's max-ent deep IRL)::

    Q(s, a) = r(s) + gamma * V(s'(s, a)),   Q(g, end) = r(g) + gamma * 0,   V(s) = logsumexp_a Q(s, a)

run for ``steps`` iterations from V = -inf; the soft-optimal policy is ``pi(a|s) = exp(Q - V)``.
Everything is batched over a leading dimension B (agents x goals) in torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

NEG = -1e6  # stands for -inf (keeps logsumexp and Q - V finite)
N_ACTIONS = 5
END = 4
VI_STEPS = 40
GAMMA = 0.99


@dataclass
class Policy:
    """Soft-optimal goal-conditioned policy.

    Attributes:
        log_pi: float [B, 5, H, W] log action probabilities (up, down, left, right, end).
        value: float [B, H, W] soft value V.
        goal: long [B] flat goal cell.
    """

    log_pi: torch.Tensor
    value: torch.Tensor
    goal: torch.Tensor

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.value.shape[1]), int(self.value.shape[2])


def _end_term(shape: torch.Size, goal: torch.Tensor, dtype: torch.dtype, device) -> torch.Tensor:
    b, h, w = shape
    e = torch.full((b, h * w), NEG, dtype=dtype, device=device)
    e[torch.arange(b, device=device), goal] = 0.0
    return e.view(b, 1, h, w)


def _lse4(buf: torch.Tensor) -> torch.Tensor:
    """logsumexp over the 4 successors of every cell, from a NEG-padded [B, H+2, W+2] buffer of gamma * V."""
    a, b = buf[:, :-2, 1:-1], buf[:, 2:, 1:-1]
    c, d = buf[:, 1:-1, :-2], buf[:, 1:-1, 2:]
    m = torch.maximum(torch.maximum(a, b), torch.maximum(c, d))
    acc = torch.exp(a - m)
    acc += torch.exp(b - m)
    acc += torch.exp(c - m)
    acc += torch.exp(d - m)
    return acc.log_().add_(m)


def soft_value_iteration(reward: torch.Tensor, goal: torch.Tensor, steps: int = VI_STEPS, gamma: float = GAMMA,
                         tol: float | None = None) -> Policy:
    """Soft VI for rewards [B, H, W] (<= 0 recommended) and flat goal cells [B]; no gradient.

    The 5-way logsumexp is split into the 4 moves (shifted views of one padded buffer) and the
    ``end`` term, which only exists in the goal cell: ``V(g) = r(g) + logaddexp(LSE_moves(g), 0)``.

    ``tol`` (early stop, per row): a row stops iterating once every cell is reachable (finite V)
    and ``max_s |V_t(s) - V_{t-1}(s)| < tol``; its policy is then built from ``V_t``. Converged
    rows are dropped from the batch, so the work shrinks as rows converge. V_t grows
    monotonically in t, so a stopped row's values are below the ``steps``-iteration ones by at
    most ``(steps - t) * tol`` (less where the increments still shrink). ``tol=None`` runs all
    ``steps`` iterations (training, and the reference the early stop is tested against).
    """
    with torch.no_grad():
        r = reward.detach()
        b, h, w = r.shape
        goal = goal.to(r.device)
        rows = torch.arange(b, device=r.device)
        buf = torch.full((b, h + 2, w + 2), NEG, dtype=r.dtype, device=r.device)
        inner = buf[:, 1:-1, 1:-1]
        v = torch.full_like(r, NEG)
        if tol is None:
            for _ in range(steps):
                inner.copy_(v).mul_(gamma)
                lse = _lse4(buf).view(b, h * w)
                lse[rows, goal] = torch.logaddexp(lse[rows, goal], torch.zeros((), dtype=r.dtype))
                v = lse.view(b, h, w).add_(r)
                v.masked_fill_(v < NEG / 2, NEG)  # still unreachable: keep -inf
        else:
            v = _early_stopped_values(r, goal, steps, gamma, tol)
        inner.copy_(v).mul_(gamma)
        q = r[:, None] + torch.cat((torch.stack((buf[:, :-2, 1:-1], buf[:, 2:, 1:-1], buf[:, 1:-1, :-2], buf[:, 1:-1, 2:]), 1),
                                    _end_term(r.shape, goal, r.dtype, r.device)), dim=1)
        log_pi = q - v[:, None]
        # unreachable cells (value ~ NEG) get a uniform policy over allowed moves
        log_pi = torch.where(q <= NEG / 2, torch.full_like(q, NEG), log_pi)
        log_pi = log_pi - torch.logsumexp(log_pi, dim=1, keepdim=True)
    return Policy(log_pi, v, goal)


def _early_stopped_values(r: torch.Tensor, goal: torch.Tensor, steps: int, gamma: float, tol: float) -> torch.Tensor:
    """Soft values [B, H, W] with the per-row early stop of :func:`soft_value_iteration` (``tol``)."""
    b, h, w = r.shape
    out = torch.full_like(r, NEG)
    active = torch.arange(b, device=r.device)
    ra, ga = r, goal
    buf = torch.full((b, h + 2, w + 2), NEG, dtype=r.dtype, device=r.device)
    v = torch.full_like(r, NEG)
    zero = torch.zeros((), dtype=r.dtype)
    first_check, t = (h - 1) // 2 + (w - 1) // 2 + 1, 0
    for _ in range(steps):
        n = len(active)
        inner = buf[:, 1:-1, 1:-1]
        inner.copy_(v).mul_(gamma)
        lse = _lse4(buf).view(n, h * w)
        rows = torch.arange(n, device=r.device)
        lse[rows, ga] = torch.logaddexp(lse[rows, ga], zero)
        v_new = lse.view(n, h, w).add_(ra)
        v_new.masked_fill_(v_new < NEG / 2, NEG)
        t += 1
        # every cell is reachable only after >= (h-1)/2 + (w-1)/2 + 1 iterations; then check every other one
        if t < first_check or (t - first_check) % 2:
            v = v_new
            continue
        done = (v_new > NEG / 2).flatten(1).all(1) & ((v_new - v).flatten(1).abs().amax(1) < tol)
        v = v_new
        if bool(done.any()):
            out[active[done]] = v[done]
            keep = ~done
            active, ra, ga, v, buf = active[keep], ra[keep], ga[keep], v[keep], buf[keep]
            if len(active) == 0:
                return out
    out[active] = v
    return out


def log_partition_from(reward: torch.Tensor, start: int, steps: int = VI_STEPS) -> torch.Tensor:
    """log Z [B, H*W]: for every cell g, log of the sum over 4-connected paths from ``start`` to g (at most
    ``steps`` moves, the start included) of exp(sum of the rewards of the path's cells).

    This is the max-ent path model's goal marginal: under P(path, g) ~ exp(R(path) + r_goal(g)) the
    goals are distributed as exp(r_goal(g)) Z(start -> g), P2T's planner that also chooses where to go
    (the goal-conditioned policy then draws the path given g exactly). A forward recursion,
    F_0 = r(start) at the start, F_t(s') = r(s') + logsumexp over the neighbours s of F_{t-1}(s),
    log Z = logsumexp_t F_t; no gradient."""
    with torch.no_grad():
        r = reward.detach()
        b, h, w = r.shape
        f = torch.full((b, h * w), NEG, dtype=r.dtype, device=r.device)
        f[:, start] = r.view(b, -1)[:, start]
        total = f.clone()
        buf = torch.full((b, h + 2, w + 2), NEG, dtype=r.dtype, device=r.device)
        for _ in range(steps):
            buf[:, 1:-1, 1:-1] = f.view(b, h, w)
            f = (_lse4(buf) + r).view(b, h * w)
            f.masked_fill_(f < NEG / 2, NEG)
            total = torch.logaddexp(total, f)
    return total


def _propagate(d: torch.Tensor, pi: torch.Tensor) -> torch.Tensor:
    """One step of state-distribution flow along the 4 moves: d [B,H,W], pi [B,5,H,W] -> [B,H,W]."""
    flow = d[:, None] * pi[:, :4]
    nxt = torch.zeros_like(d)
    nxt[:, :-1, :] += flow[:, 0, 1:, :]   # up: row r -> r-1
    nxt[:, 1:, :] += flow[:, 1, :-1, :]   # down: r -> r+1
    nxt[:, :, :-1] += flow[:, 2, :, 1:]   # left: c -> c-1
    nxt[:, :, 1:] += flow[:, 3, :, :-1]   # right: c -> c+1
    return nxt


def visitation_frequencies(policy: Policy, start: torch.Tensor, horizon: int = VI_STEPS) -> tuple[torch.Tensor, torch.Tensor]:
    """Expected state-visitation frequencies over ``horizon`` steps from flat start cells [B].

    Returns (svf [B, H, W] of the path layer, absorbed [B]: summed per-step mass in the
    absorbing goal state). ``svf.sum() + absorbed`` equals the horizon for every row.
    """
    with torch.no_grad():
        pi = policy.log_pi.exp()
        b = pi.shape[0]
        h, w = policy.shape
        d = torch.zeros((b, h * w), dtype=pi.dtype, device=pi.device)
        d[torch.arange(b), start] = 1.0
        d = d.view(b, h, w)
        svf = torch.zeros_like(d)
        absorbed = torch.zeros(b, dtype=pi.dtype, device=pi.device)
        done = torch.zeros(b, dtype=pi.dtype, device=pi.device)
        for _ in range(horizon):
            svf += d
            absorbed += done
            done = done + (d * pi[:, END]).flatten(1).sum(1)
            d = _propagate(d, pi)
    return svf, absorbed


def expert_visitation(paths: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Visitation counts [B, H, W] of expert paths [B, L] (flat cells, -1 padding)."""
    b = paths.shape[0]
    svf = torch.zeros((b, h * w + 1), dtype=torch.float32, device=paths.device)
    idx = torch.where(paths >= 0, paths, torch.full_like(paths, h * w))
    svf.scatter_add_(1, idx, torch.ones_like(idx, dtype=torch.float32))
    return svf[:, :-1].view(b, h, w)


def path_actions(paths: torch.Tensor, w: int) -> torch.Tensor:
    """Actions [B, L] taken along flat-cell paths [B, L] (-1 padded): moves, then END at the last cell, -1 after."""
    nxt = torch.cat((paths[:, 1:], torch.full_like(paths[:, :1], -1)), dim=1)
    d = nxt - paths
    a = torch.full_like(paths, -1)
    a[d == -w] = 0
    a[d == w] = 1
    a[d == -1] = 2
    a[d == 1] = 3
    a[(paths >= 0) & (nxt < 0)] = END
    a[paths < 0] = -1
    return a


def path_log_likelihood(policy: Policy, paths: torch.Tensor) -> torch.Tensor:
    """Sum over each path [B, L] of log pi(a_t | s_t), the final END included: [B]."""
    h, w = policy.shape
    acts = path_actions(paths, w)
    ok = acts >= 0
    flat = policy.log_pi.flatten(2)  # [B, 5, HW]
    s = torch.where(ok, paths, torch.zeros_like(paths))
    a = torch.where(ok, acts, torch.zeros_like(acts))
    lp = flat[torch.arange(flat.shape[0])[:, None], a, s]
    return torch.where(ok, lp, torch.zeros_like(lp)).sum(1)


def rollout(policy: Policy, start: torch.Tensor, samples: int, max_len: int = VI_STEPS,
            generator: torch.Generator | None = None) -> torch.Tensor:
    """Sample ``samples`` paths per row: long [B, samples, max_len] flat cells, -1 after END.

    A path that has not ended after ``max_len`` cells is cut there.
    """
    with torch.no_grad():
        b = policy.log_pi.shape[0]
        h, w = policy.shape
        pi = policy.log_pi.exp().flatten(2).transpose(1, 2)  # [B, HW, 5]
        cur = start.view(b, 1).expand(b, samples).clone()
        alive = torch.ones((b, samples), dtype=torch.bool)
        out = torch.full((b, samples, max_len), -1, dtype=torch.long)
        rows = torch.arange(b)[:, None].expand(b, samples)
        step = torch.tensor([-w, w, -1, 1, 0])
        for t in range(max_len):
            out[:, :, t] = torch.where(alive, cur, torch.full_like(cur, -1))
            probs = pi[rows, cur].reshape(-1, N_ACTIONS)
            a = torch.multinomial(probs, 1, generator=generator).view(b, samples)
            alive = alive & (a != END)
            cur = torch.where(alive, cur + step[a], cur)
    return out


