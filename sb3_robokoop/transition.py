"""A nonlinear latent transition, SPR's kind of model, for the baseline without Koopman dynamics.

RoboKoop's latent prediction rolls the latent forward with the spectral Koopman operator,
``y_{k+1} = lambda_bar y_k + L_bar u_k`` (paper, "Proposed Model" b), and its LQR needs that linear form.
SPR (Schwarzer et al., 2021) rolls its latent forward with a learned nonlinear transition instead. With
``dynamics="mlp"`` (and the MLP actor, since there is no linear system to solve an LQR on) the same
self-prediction loss runs through this model, everything else unchanged: the comparison that says what
the spectral dynamics and the LQR add beyond self-prediction itself.

The step is residual, ``y_{k+1} = y_k + W_2 relu(W_1 [y_k; u_k] + b_1) + b_2``, with ``W_2`` starting at
zero: it starts as the identity map, as the Koopman operator starts close to one, and each step learns
a correction.
"""

from __future__ import annotations

import torch as th
from torch import nn

from sb3_robokoop.koopman.dense import stepwise_rollout


class MlpTransition(nn.Module):
    """``y' = y + MLP([y, u])`` on the real latent of ``2 * n_modes`` numbers.

    :param n_modes: the latent holds 2 x ``n_modes`` reals (the Koopman latent's size, for a like-for-like swap).
    :param action_dim: size of u.
    :param hidden_dim: width of the hidden ReLU layer.
    """

    def __init__(self, n_modes: int, action_dim: int, hidden_dim: int = 256) -> None:
        super().__init__()
        dim = 2 * n_modes
        self.n_modes, self.action_dim = n_modes, action_dim
        self.net = nn.Sequential(nn.Linear(dim + action_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, dim))
        nn.init.zeros_(self.net[2].weight)
        nn.init.zeros_(self.net[2].bias)

    def step(self, y: th.Tensor, u: th.Tensor) -> th.Tensor:
        """One step ``y' = y + f([y, u])``.

        :param y: the latents (B, 2n).
        :param u: the actions (B, m).
        """
        y = y.float()
        return y + self.net(th.cat([y, u.float()], dim=-1))

    def rollout(self, y0: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """(B, 2n), (B, tau, m) -> (B, tau, 2n): y_1 .. y_tau, one step at a time.

        :param y0: the start latents (B, 2n).
        :param actions: the actions (B, tau, m).
        """
        return stepwise_rollout(self.step, y0, actions)
