"""Spectral (diagonal, complex) Koopman dynamics with a zero-order hold.

Continuous latent dynamics ``dz/dt = K z + L u`` with ``K = diag(lambda)``,
``lambda_i = mu_i + j omega_i`` (paper, section "Proposed Model" a-b). The zero-order
hold with a learnable step ``dt`` gives the exact discrete system, elementwise because
``K`` is diagonal::

    lambda_bar = exp(dt * lambda),    L_bar = (exp(dt * lambda) - 1) / lambda * L

and the tau-step prediction (the paper's prediction law)::

    z_hat_{t+k} = lambda_bar^k z_t + sum_{s<k} lambda_bar^(k-1-s) c_{t+s},   c = L_bar u

is computed for all k at once: the powers ``lambda_bar^k = exp(k dt lambda)`` form a
Vandermonde matrix, and the sum is a causal convolution of ``c`` with those powers. Three
exact ways to compute it, none a Python loop over steps:

- ``cumsum`` (default): ``lambda_bar^k (z_t + cumsum_s(lambda_bar^-(s+1) c_s))``, O(n tau); the
  factor ``lambda_bar^-s`` grows like ``exp(-dt mu tau)``, so it runs in float64 when that
  exceeds e^5 and ``auto`` hands over to the FFT past e^30;
- ``vandermonde``: a lower-triangular Toeplitz product, O(n tau^2);
- ``fft``: zero-padded FFT convolution, O(n tau log tau).

The latent is handled in its real view ``[Re z, Im z]`` (2n reals) everywhere outside
this module, so critics and the LQR see ordinary real vectors.
"""

from __future__ import annotations

import math

import numpy as np
import torch as th
from torch import nn

MU_INIT_STRATEGIES = ("constant", "learnable")
OMEGA_INIT_STRATEGIES = ("increasing", "random")
ROLLOUT_METHODS = ("auto", "cumsum", "vandermonde", "fft")
CONTROL_PARAMETRIZATIONS = ("per_step", "continuous")
#: ``cumsum`` rescales by lambda_bar^-s, which grows like exp(-dt*mu*tau); past these exponents
#: it runs in float64, and past the second one ``auto`` falls back to the FFT.
CUMSUM_FLOAT32_GROWTH, CUMSUM_MAX_GROWTH = 5.0, 30.0


def real_to_complex(z: th.Tensor) -> th.Tensor:
    """``[Re, Im]`` (..., 2n) -> complex (..., n).

    :param z: the real latent ``[Re, Im]`` (..., 2n).
    """
    n = z.shape[-1] // 2
    return th.complex(z[..., :n].float(), z[..., n:].float())


def complex_to_real(z: th.Tensor) -> th.Tensor:
    """complex (..., n) -> ``[Re, Im]`` (..., 2n).

    :param z: the complex latent (..., n).
    """
    return th.cat([z.real, z.imag], dim=-1)


class SpectralKoopman(nn.Module):
    """Diagonal complex Koopman operator, ZOH-discretised, with a linear control embedding.

    :param n_modes: number of complex modes n (the latent has 2n reals).
    :param action_dim: dimension m of the control.
    :param mu_init: ``"constant"``: real parts fixed at ``mu_value`` (the paper's baseline);
        ``"learnable"``: real parts trained, starting at ``mu_value``. Either way they stay
        in ``mu_bounds`` (a sigmoid parametrisation, so no optimiser step can leave it).
    :param omega_init: ``"increasing"``: omega_j = j*pi, j = 1..n; ``"random"``: uniform in
        (0, n*pi), drawn from the global torch generator. Frequencies are always trained.
    :param mu_value: initial (or constant) real part, default -0.2.
    :param mu_bounds: interval kept for the real parts, default [-0.5, -0.01].
    :param dt_init: initial zero-order-hold step; ``None`` means 1/n, which spreads the
        discrete angles omega_j*dt evenly over (0, pi] (docs/choices.md).
    :param dt_range: the learnable dt stays within ``[dt_init / dt_range, dt_init * dt_range]``
        (a sigmoid in log space), so that dt cannot collapse and fold every eigenvalue onto 1
        (docs/choices.md); default 2.
    :param control: how the control embedding is parametrised. ``"continuous"``: ``L`` is the
        continuous-time input matrix, ``L_bar = (exp(dt lambda) - 1) / lambda * L`` is about
        ``dt L``, with ``L`` uniform in ``+-1/sqrt(m)`` (CURL's linear init; default). ``"per_step"``:
        the same ZOH family read per step, ``L_bar = (exp(dt lambda) - 1) / (dt lambda) * L``
        (about ``L``), with ``L`` uniform in ``+-1/sqrt(2n)`` so each column of B has norm about
        1/sqrt(3). Both describe every ZOH system; they differ in scale. Under ``"continuous"``
        an Adam step moves B, and so the LQR gain, ``dt`` times less than a step of a linear
        layer, and a shrinking dt shrinks B with it; ``"per_step"`` removes both (docs/choices.md).
    :param control_bound: the half-width of ``L``'s uniform init, or None for the rule above (``1/sqrt(m)`` under
        ``"continuous"``, ``1/sqrt(2n)`` under ``"per_step"``). Under ``"continuous"`` the LQR's gain for each action
        starts about proportional to that action's column of B, so ``1/sqrt(m)`` starts each action of a
        six-action task at 0.41x the gain of a one-action task's; ``1.0`` starts every action where a single
        action starts by default (docs/choices.md).
    :param rollout: ``"cumsum"``, ``"vandermonde"`` (Toeplitz product), ``"fft"``, or ``"auto"``
        (cumsum while its rescaling stays well conditioned, else FFT beyond ``fft_threshold``
        steps and Toeplitz below).

    :param fft_threshold: the rollout length from which ``rollout="auto"`` convolves by FFT instead of directly.
    """

    def __init__(
        self,
        n_modes: int,
        action_dim: int,
        mu_init: str = "constant",
        omega_init: str = "increasing",
        mu_value: float = -0.2,
        mu_bounds: tuple[float, float] = (-0.5, -0.01),
        dt_init: float | None = None,
        dt_range: float = 2.0,
        rollout: str = "auto",
        fft_threshold: int = 32,
        control: str = "continuous",
        control_bound: float | None = None,
    ) -> None:
        super().__init__()
        if mu_init not in MU_INIT_STRATEGIES:
            raise ValueError(f"mu_init must be one of {MU_INIT_STRATEGIES}, got {mu_init!r}")
        if omega_init not in OMEGA_INIT_STRATEGIES:
            raise ValueError(f"omega_init must be one of {OMEGA_INIT_STRATEGIES}, got {omega_init!r}")
        if rollout not in ROLLOUT_METHODS:
            raise ValueError(f"rollout must be one of {ROLLOUT_METHODS}, got {rollout!r}")
        if control not in CONTROL_PARAMETRIZATIONS:
            raise ValueError(f"control must be one of {CONTROL_PARAMETRIZATIONS}, got {control!r}")
        low, high = mu_bounds
        if not low < mu_value < high < 0:
            raise ValueError(f"mu_value must lie strictly inside mu_bounds with mu_bounds < 0, got {mu_value!r}, {mu_bounds!r}")
        if dt_init is not None and not dt_init > 0:
            raise ValueError(f"dt_init must be positive, got {dt_init!r}")
        if not dt_range > 1.0:
            raise ValueError(f"dt_range must be > 1, got {dt_range!r}")
        if control_bound is not None and not control_bound > 0:
            raise ValueError(f"control_bound must be positive or None, got {control_bound!r}")
        self.n_modes, self.action_dim = n_modes, action_dim
        self.mu_init, self.omega_init, self.rollout_method, self.fft_threshold = mu_init, omega_init, rollout, fft_threshold
        self.control, self.control_bound = control, control_bound
        self.mu_bounds = (float(low), float(high))
        raw_mu = th.full((n_modes,), math.log((mu_value - low) / (high - mu_value)))  # logit of the position in the bounds
        if mu_init == "learnable":
            self.raw_mu = nn.Parameter(raw_mu)
        else:
            self.register_buffer("raw_mu", raw_mu)
        if omega_init == "increasing":
            omega = th.arange(1, n_modes + 1, dtype=th.float32) * math.pi
        else:
            omega = th.sort(th.rand(n_modes) * n_modes * math.pi).values
        self.omega = nn.Parameter(omega)
        self.log_dt_init = math.log(dt_init if dt_init is not None else 1.0 / n_modes)
        self.log_dt_range = math.log(dt_range)
        self.raw_dt = nn.Parameter(th.tensor(0.0))  # sigmoid(0) = 1/2: dt starts at dt_init, the centre of its range
        # Control embedding L: R^m -> C^n, as real and imaginary weights (uniform init, see ``control``).
        bound = control_bound or 1.0 / math.sqrt(action_dim if control == "continuous" else 2 * n_modes)
        self.control_real = nn.Parameter(th.empty(n_modes, action_dim).uniform_(-bound, bound))
        self.control_imag = nn.Parameter(th.empty(n_modes, action_dim).uniform_(-bound, bound))

    @property
    def mu(self) -> th.Tensor:
        low, high = self.mu_bounds
        return low + (high - low) * th.sigmoid(self.raw_mu)

    @property
    def dt(self) -> th.Tensor:
        return th.exp(self.log_dt_init + self.log_dt_range * (2 * th.sigmoid(self.raw_dt) - 1))

    def continuous_eigenvalues(self) -> th.Tensor:
        """``mu + j omega`` of each mode (complex, n)."""
        return th.complex(self.mu, self.omega)

    def discretize(self) -> tuple[th.Tensor, th.Tensor]:
        """Zero-order hold: ``(lambda_bar (n,), L_bar (n, m))``, both complex."""
        lam = self.continuous_eigenvalues()
        lam_bar = th.exp(self.dt * lam)
        control = th.complex(self.control_real, self.control_imag)
        hold = (lam_bar - 1) / lam if self.control == "continuous" else (lam_bar - 1) / (self.dt * lam)
        return lam_bar, hold.unsqueeze(-1) * control

    def discrete_eigenvalues(self) -> np.ndarray:
        """``exp((mu + j omega) dt)`` of each mode (complex, n), as a NumPy array."""
        with th.no_grad():
            return self.discretize()[0].cpu().numpy()

    def linear_system(self) -> tuple[BlockDiagonalOperator, th.Tensor]:
        """The discrete system in the real view: ``(A operator, B (2n, m))`` for the LQR."""
        lam_bar, control = self.discretize()
        return BlockDiagonalOperator(lam_bar.real, lam_bar.imag), complex_to_real(control.transpose(0, 1)).transpose(0, 1)

    def step(self, z: th.Tensor, u: th.Tensor) -> th.Tensor:
        """One step ``z' = A z + B u`` in the real view.

        :param z: the latents (B, 2n).
        :param u: the actions (B, m).
        """
        lam_bar, control = self.discretize()
        return complex_to_real(lam_bar * real_to_complex(z) + u.float().to(control.dtype) @ control.transpose(0, 1))

    def _cumsum_growth(self, tau: int) -> float:
        """The exponent of cumsum's largest rescaling factor lambda_bar^-tau, max over modes of -dt mu tau."""
        return float((-self.dt * self.mu).max().detach()) * tau

    def resolved_rollout_method(self, tau: int) -> str:
        """The method ``rollout`` uses for ``tau`` steps: ``rollout_method``, or for ``"auto"`` cumsum while its
        rescaling stays within exp(CUMSUM_MAX_GROWTH), then the FFT past ``fft_threshold`` steps, else Toeplitz.

        :param tau: the number of steps.
        """
        if self.rollout_method != "auto":
            return self.rollout_method
        if self._cumsum_growth(tau) <= CUMSUM_MAX_GROWTH:
            return "cumsum"
        return "fft" if tau > self.fft_threshold else "vandermonde"

    def rollout(self, z0: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Predict ``z_{t+1..t+tau}`` from ``z_t`` (B, 2n) and ``u_{t..t+tau-1}`` (B, tau, m).

        Returns (B, tau, 2n) real. No Python loop over the horizon.

        :param z0: the start latents (B, 2n).
        :param actions: the actions (B, tau, m).
        """
        tau = actions.shape[1]
        lam = self.continuous_eigenvalues()
        _, control = self.discretize()
        # One real matmul whose output, read as interleaved (re, im) pairs, is c = L_bar u without a copy.
        interleaved = th.view_as_real(control).permute(1, 0, 2).reshape(self.action_dim, 2 * self.n_modes)
        c = th.view_as_complex((actions.float() @ interleaved).view(*actions.shape[:2], self.n_modes, 2))  # (B, tau, n)
        z0 = real_to_complex(z0).unsqueeze(1)
        growth = self._cumsum_growth(tau)
        method = self.resolved_rollout_method(tau)
        if method == "cumsum":
            # z_hat_k = lambda_bar^k (z_t + sum_{s<k} lambda_bar^-(s+1) c_s): one rescale, one cumsum, one product.
            high = growth > CUMSUM_FLOAT32_GROWTH
            dtype = th.complex128 if high else th.complex64
            steps = th.arange(1, tau + 1, device=lam.device, dtype=th.float64 if high else th.float32).unsqueeze(-1)
            log_lam = (self.dt * lam).to(dtype)
            inner = th.cumsum(c.to(dtype) * th.exp(-steps * log_lam), dim=1) + z0.to(dtype)
            return complex_to_real((inner * th.exp(steps * log_lam)).to(th.complex64))
        powers = th.exp(self.dt * th.arange(tau + 1, device=lam.device, dtype=th.float32).unsqueeze(-1) * lam)  # Vandermonde
        free = powers[1:] * z0  # lambda_bar^k z_t, k = 1..tau
        if method == "fft":
            forced = causal_convolution_fft(powers[:tau], c)
        else:
            forced = causal_convolution_toeplitz(powers[:tau], c)
        return complex_to_real(free + forced)

    def extra_repr(self) -> str:
        """The modes, action size, initialisations and rollout method, for ``print(model)``."""
        return (f"n_modes={self.n_modes}, action_dim={self.action_dim}, mu_init={self.mu_init}, omega_init={self.omega_init}, "
                f"control={self.control}")


def causal_convolution_toeplitz(kernel: th.Tensor, signal: th.Tensor) -> th.Tensor:
    """``y_k = sum_{s<=k} kernel_{k-s} * signal_s`` per mode, by a lower-triangular Toeplitz product.

    :param kernel: (tau, n) complex, kernel_j = lambda_bar^j.
    :param signal: (B, tau, n) complex.
    """
    tau = signal.shape[1]
    idx = th.arange(tau, device=signal.device)
    lag = idx.unsqueeze(1) - idx.unsqueeze(0)  # k - s
    toeplitz = kernel[lag.clamp(min=0)] * (lag >= 0).unsqueeze(-1)  # (tau, tau, n)
    return th.einsum("ksn,bsn->bkn", toeplitz, signal)


def causal_convolution_fft(kernel: th.Tensor, signal: th.Tensor) -> th.Tensor:
    """The same causal convolution by FFT, zero-padded to avoid wrap-around: O(n tau log tau).

    :param kernel: the per-mode kernel (n, tau).
    :param signal: the input (B, tau, n).
    """
    tau = signal.shape[1]
    size = 2 * tau
    spectrum = th.fft.fft(kernel, n=size, dim=0) * th.fft.fft(signal, n=size, dim=1)
    return th.fft.ifft(spectrum, dim=1)[:, :tau]


class BlockDiagonalOperator:
    """The real view of ``diag(a + j b)``: ``[[diag(a), -diag(b)], [diag(b), diag(a)]]``.

    Products with it cost O(n k) instead of O(n^2 k), which makes each Riccati step O(n^2 m).

    :param real: a, the real parts of the diagonal (n,).
    :param imag: b, the imaginary parts of the diagonal (n,).
    """

    def __init__(self, real: th.Tensor, imag: th.Tensor) -> None:
        self.real, self.imag = real, imag

    def t_matmul(self, m: th.Tensor) -> th.Tensor:
        """``A^T M`` for M of shape (2n, k).

        :param m: the (2n, k) matrix.
        """
        n = self.real.shape[0]
        top, bottom = m[:n], m[n:]
        a, b = self.real.unsqueeze(-1), self.imag.unsqueeze(-1)
        return th.cat([a * top + b * bottom, a * bottom - b * top], dim=0)

    def matmul(self, m: th.Tensor) -> th.Tensor:
        """``A M`` for M of shape (2n, k).

        :param m: the (2n, k) matrix.
        """
        n = self.real.shape[0]
        top, bottom = m[:n], m[n:]
        a, b = self.real.unsqueeze(-1), self.imag.unsqueeze(-1)
        return th.cat([a * top - b * bottom, b * top + a * bottom], dim=0)

    def dense(self) -> th.Tensor:
        """The (2n, 2n) matrix."""
        a, b = th.diag(self.real), th.diag(self.imag)
        return th.cat([th.cat([a, -b], dim=1), th.cat([b, a], dim=1)], dim=0)
