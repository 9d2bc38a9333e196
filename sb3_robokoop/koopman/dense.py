"""Dense real Koopman dynamics ``z' = A z + B u`` (the To-KPM model), for the paper's comparison.

Same interface as :class:`~sb3_robokoop.koopman.spectral.SpectralKoopman`, so one
parameter of the policy switches between them with everything else equal. Its rollout
has no shortcut: tau matrix-vector products, O(tau n^2).
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn


class DenseOperator:
    """A dense matrix behind the same interface as ``BlockDiagonalOperator``.

    :param matrix: the (d, d) matrix.
    """

    def __init__(self, matrix: th.Tensor) -> None:
        self.matrix = matrix

    def t_matmul(self, m: th.Tensor) -> th.Tensor:
        """``A^T M`` for M of shape (d, k).

        :param m: the (d, k) matrix.
        """
        return self.matrix.transpose(0, 1) @ m

    def matmul(self, m: th.Tensor) -> th.Tensor:
        """``A M`` for M of shape (d, k).

        :param m: the (d, k) matrix.
        """
        return self.matrix @ m

    def dense(self) -> th.Tensor:
        """The matrix itself."""
        return self.matrix


class DenseKoopman(nn.Module):
    """Learnable dense ``A`` (2n x 2n) and ``B`` (2n x m) acting on the real latent.

    ``A`` starts as ``a_scale * I`` plus small noise (a stable, nearly-identity operator).

    :param n_modes: n: the latent holds 2n reals.
    :param action_dim: m, the action's dimension.
    :param a_scale: A starts as this multiple of the identity (its eigenvalues inside the unit circle).
    :param noise: the standard deviation of A's and B's initial random entries.
    """

    def __init__(self, n_modes: int, action_dim: int, a_scale: float = 0.95, noise: float = 0.01) -> None:
        super().__init__()
        dim = 2 * n_modes
        self.n_modes, self.action_dim = n_modes, action_dim
        self.A = nn.Parameter(a_scale * th.eye(dim) + noise * th.randn(dim, dim) / dim**0.5)
        self.B = nn.Parameter(th.empty(dim, action_dim).uniform_(-1 / action_dim**0.5, 1 / action_dim**0.5))

    def linear_system(self) -> tuple[DenseOperator, th.Tensor]:
        """``(A, B)`` of the latent system, A as a ``DenseOperator``."""
        return DenseOperator(self.A), self.B

    def discrete_eigenvalues(self) -> np.ndarray:
        """The eigenvalues of A (complex, 2n)."""
        with th.no_grad():
            return np.linalg.eigvals(self.A.double().cpu().numpy())

    def step(self, z: th.Tensor, u: th.Tensor) -> th.Tensor:
        """One step ``z' = A z + B u``.

        :param z: the latents (B, 2n).
        :param u: the actions (B, m).
        """
        return z.float() @ self.A.transpose(0, 1) + u.float() @ self.B.transpose(0, 1)

    def rollout(self, z0: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """(B, 2n), (B, tau, m) -> (B, tau, 2n), one step at a time.

        :param z0: the start latents (B, 2n).
        :param actions: the actions (B, tau, m).
        """
        return stepwise_rollout(self.step, z0, actions)


def stepwise_rollout(step, z0: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """``z_1 .. z_tau`` (B, tau, d) of ``z_{k+1} = step(z_k, u_k)`` from z0 (B, d) under actions (B, tau, m): the rollout of
    a model with no closed form for its powers.

    :param step: the one-step model ``(z, u) -> z'``.
    :param z0: the start latents (B, d).
    :param actions: the actions (B, tau, m).
    """
    z, out = z0.float(), []
    for k in range(actions.shape[1]):
        z = step(z, actions[:, k])
        out.append(z)
    return th.stack(out, dim=1)
