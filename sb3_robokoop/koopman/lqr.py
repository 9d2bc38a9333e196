"""Finite-horizon LQR with goal tracking, by a differentiable Riccati recursion.

Problem (paper eq. 8, DESIGN.md)::

    min_u  sum_{k=1..T} (z_k - g)^T Q (z_k - g) + sum_{k=0..T-1} u_k^T R u_k,   z_{k+1} = A z_k + B u_k

Backward recursion from ``V_T = Q``, ``v_T = Q g``; for i = T-1 .. 0::

    S   = B^T V B + R
    K_i = S^-1 B^T V A,            k_i = S^-1 B^T v
    V   = A^T V (A - B K_i) + Q,   v   = (A - B K_i)^T v + Q g

and the control is the first step, ``u = -K_0 z + k_0`` (MPC style). The gains do not
depend on the state, so they are solved once per forward pass and applied to the whole
batch. ``A`` is given as an operator: with the spectral model's block-diagonal ``A`` every
product with ``A`` is O(n k), so a step costs O(n^2 m) instead of O(n^3).
"""

from __future__ import annotations

import math

import torch as th
from torch import nn

from sb3_robokoop.validation import check_int

LOG_COST_BOUNDS = (math.log(1e-6), math.log(1e6))


def riccati_gains(a_op, b: th.Tensor, q: th.Tensor, r: th.Tensor, goal: th.Tensor, horizon: int) -> tuple[th.Tensor, th.Tensor]:
    """First-step gains ``(K_0 (m, 2n), k_0 (m,))`` of the goal-tracking LQR.

    :param a_op: ``BlockDiagonalOperator`` or ``DenseOperator`` for A (2n x 2n).
    :param b: B (2n, m).
    :param q: diagonal of Q (2n,), positive.
    :param r: diagonal of R (m,), positive.
    :param goal: g (2n,).
    :param horizon: T >= 1.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    value = th.diag(q)
    q_goal = q * goal
    linear = q_goal
    r_mat = th.diag(r)
    for _ in range(horizon):
        vb = value @ b  # (2n, m)
        s = b.transpose(0, 1) @ vb + r_mat
        at_vb = a_op.t_matmul(vb)  # A^T V B (2n, m)
        bt_v = b.transpose(0, 1) @ linear  # B^T v (m,)
        gain = th.linalg.solve(s, at_vb.transpose(0, 1))  # S^-1 B^T V A (m, 2n)
        offset = th.linalg.solve(s, bt_v.unsqueeze(-1)).squeeze(-1)
        at_v_a = a_op.t_matmul(a_op.t_matmul(value).transpose(0, 1))  # A^T V A (V symmetric)
        value = at_v_a - at_vb @ gain + th.diag(q)
        value = 0.5 * (value + value.transpose(0, 1))
        linear = a_op.t_matmul(linear.unsqueeze(-1)).squeeze(-1) - gain.transpose(0, 1) @ bt_v + q_goal
    return gain, offset


class LQRCost(nn.Module):
    """Learnable positive diagonal Q (2n) and R (m), as ``exp`` of clamped logs.

    The logs are clamped to [log 1e-6, log 1e6] so extreme costs stay finite.

    :param state_dim: the dimension of the latent state (2n).
    :param action_dim: m, the action's dimension.
    :param q_init: the initial diagonal of Q.
    :param r_init: the initial diagonal of R.
    :param horizon: the LQR's horizon T (the Riccati recursion's steps).
    """

    def __init__(self, state_dim: int, action_dim: int, q_init: float = 1.0, r_init: float = 1.0, horizon: int = 5) -> None:
        super().__init__()
        if not (q_init > 0 and r_init > 0):
            raise ValueError(f"q_init and r_init must be positive, got {q_init!r}, {r_init!r}")
        self.horizon = check_int("lqr_horizon", horizon)
        self.log_q = nn.Parameter(th.full((state_dim,), math.log(q_init)))
        self.log_r = nn.Parameter(th.full((action_dim,), math.log(r_init)))

    @property
    def q(self) -> th.Tensor:
        return self.log_q.clamp(*LOG_COST_BOUNDS).exp()

    @property
    def r(self) -> th.Tensor:
        return self.log_r.clamp(*LOG_COST_BOUNDS).exp()

    def gains(self, a_op, b: th.Tensor, goal: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``(K_0, k_0)`` of the finite-horizon LQR that drives the latent to ``goal``: ``u = -K_0 z + k_0``.

        :param a_op: A, as a ``BlockDiagonalOperator`` or ``DenseOperator``.
        :param b: B (2n, m).
        :param goal: the goal latent (2n,).
        """
        return riccati_gains(a_op, b, self.q, self.r, goal, self.horizon)
