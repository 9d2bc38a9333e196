"""Koopman math against independent truths: SciPy's expm and DARE, least squares, the plain recurrence."""

import numpy as np
import pytest
import scipy.linalg
import torch as th

from sb3_robokoop.koopman import (
    BlockDiagonalOperator,
    DenseKoopman,
    DenseOperator,
    LQRCost,
    SpectralKoopman,
    complex_to_real,
    real_to_complex,
    riccati_gains,
)


def _random_system(n=3, m=2, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(2 * n, 2 * n)) * 0.4
    b = rng.normal(size=(2 * n, m))
    q = rng.uniform(0.5, 2.0, 2 * n)
    r = rng.uniform(0.5, 2.0, m)
    g = rng.normal(size=2 * n)
    return a, b, q, r, g


def _least_squares_first_control(a, b, q, r, g, z0, horizon):
    """Brute force: stack z_1..z_T = F z0 + G U and minimise the quadratic cost over U directly."""
    dim, m = b.shape
    f = np.vstack([np.linalg.matrix_power(a, k) for k in range(1, horizon + 1)])
    big_g = np.zeros((horizon * dim, horizon * m))
    for k in range(1, horizon + 1):
        for s in range(k):
            big_g[(k - 1) * dim : k * dim, s * m : (s + 1) * m] = np.linalg.matrix_power(a, k - 1 - s) @ b
    qb, rb = np.diag(np.tile(q, horizon)), np.diag(np.tile(r, horizon))
    residual = f @ z0 - np.tile(g, horizon)
    u = -np.linalg.solve(big_g.T @ qb @ big_g + rb, big_g.T @ qb @ residual)
    return u[:m]


@pytest.mark.parametrize("horizon", [1, 2, 5, 9])
def test_riccati_equals_least_squares(horizon):
    a, b, q, r, g = _random_system()
    z0 = np.random.default_rng(1).normal(size=a.shape[0])
    gain, offset = riccati_gains(DenseOperator(th.tensor(a)), th.tensor(b), th.tensor(q), th.tensor(r), th.tensor(g), horizon)
    u = -gain.numpy() @ z0 + offset.numpy()
    np.testing.assert_allclose(u, _least_squares_first_control(a, b, q, r, g, z0, horizon), rtol=1e-9, atol=1e-9)


def test_long_horizon_gain_matches_dare():
    a, b, q, r, _ = _random_system(seed=3)
    a = a / max(1.0, np.abs(np.linalg.eigvals(a)).max()) * 1.1  # mildly unstable open loop: the gain matters
    p = scipy.linalg.solve_discrete_are(a, b, np.diag(q), np.diag(r))
    k_dare = np.linalg.solve(np.diag(r) + b.T @ p @ b, b.T @ p @ a)
    gain, _ = riccati_gains(DenseOperator(th.tensor(a)), th.tensor(b), th.tensor(q), th.tensor(r), th.zeros(a.shape[0],
                            dtype=th.float64), 400)
    np.testing.assert_allclose(gain.numpy(), k_dare, rtol=1e-7, atol=1e-9)


def test_block_diagonal_fast_path_equals_dense():
    rng = np.random.default_rng(4)
    n, m = 4, 2
    re, im = th.tensor(rng.uniform(-1, 1, n)), th.tensor(rng.uniform(-1, 1, n))
    op = BlockDiagonalOperator(re, im)
    mat = th.tensor(rng.normal(size=(2 * n, 3)))
    # The operator is the real view of complex multiplication by re + j im.
    z = th.complex(mat[:n, 0], mat[n:, 0])
    np.testing.assert_allclose(op.matmul(mat)[:, 0].numpy(), complex_to_real(th.complex(re, im) * z).numpy(), atol=1e-12)
    np.testing.assert_allclose(op.matmul(mat).numpy(), (op.dense() @ mat).numpy(), atol=1e-12)
    np.testing.assert_allclose(op.t_matmul(mat).numpy(), (op.dense().T @ mat).numpy(), atol=1e-12)
    b, q, r, g = (th.tensor(rng.normal(size=(2 * n, m))), th.tensor(rng.uniform(0.5, 2, 2 * n)),
                  th.tensor(rng.uniform(0.5, 2, m)), th.tensor(rng.normal(size=2 * n)))
    fast = riccati_gains(op, b, q, r, g, 5)
    dense = riccati_gains(DenseOperator(op.dense()), b, q, r, g, 5)
    for x, y in zip(fast, dense):
        np.testing.assert_allclose(x.numpy(), y.numpy(), rtol=1e-10, atol=1e-10)


def test_riccati_gradcheck():
    a, b, q, r, g = _random_system(n=2, m=1, seed=5)
    inputs = [th.tensor(x, requires_grad=True) for x in (a, b, q, r, g)]

    def first_control(a_, b_, q_, r_, g_):
        gain, offset = riccati_gains(DenseOperator(a_), b_, q_, r_, g_, 3)
        return -gain @ th.ones(a_.shape[0], dtype=th.float64) + offset

    assert th.autograd.gradcheck(first_control, inputs)


def _augmented_expm(model):
    """SciPy's matrix exponential of dt [[K, L], [0, 0]]: the exact ZOH of the continuous system, and n."""
    lam = model.continuous_eigenvalues().detach().numpy().astype(np.complex128)
    control = (model.control_real + 1j * model.control_imag).detach().numpy().astype(np.complex128)
    n, m = control.shape
    augmented = np.zeros((n + m, n + m), dtype=np.complex128)
    augmented[:n, :n], augmented[:n, n:] = np.diag(lam), control
    return scipy.linalg.expm(model.dt.item() * augmented), n


def test_zero_order_hold_equals_expm_of_augmented_system():
    th.manual_seed(0)
    model = SpectralKoopman(3, 2, mu_init="learnable", omega_init="random", dt_init=0.3)
    exp, n = _augmented_expm(model)
    lam_bar, l_bar = model.discretize()
    np.testing.assert_allclose(np.diag(lam_bar.detach().numpy()), exp[:n, :n], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(l_bar.detach().numpy(), exp[:n, n:], rtol=1e-4, atol=1e-5)


def test_per_step_control_is_the_zero_order_hold_divided_by_dt():
    """``control="per_step"`` is the same ZOH system with L read per step: L_bar = expm(...)[:n, n:] / dt."""
    th.manual_seed(0)
    model = SpectralKoopman(3, 2, mu_init="learnable", omega_init="random", dt_init=0.3, control="per_step")
    exp, n = _augmented_expm(model)
    _, l_bar = model.discretize()
    np.testing.assert_allclose(l_bar.detach().numpy(), exp[:n, n:] / model.dt.item(), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("n_modes,action_dim", [(128, 1), (32, 6)])
def test_per_step_control_starts_with_unit_scale_columns_of_b(n_modes, action_dim):
    """Each column of B starts near norm 1/sqrt(3) whatever n and m (continuous: dt * sqrt(2n / 3m), ~0.07 at n = 128)."""
    th.manual_seed(0)
    per_step = SpectralKoopman(n_modes, action_dim, control="per_step", omega_init="random").linear_system()[1]
    continuous = SpectralKoopman(n_modes, action_dim, control="continuous", omega_init="random").linear_system()[1]
    assert 0.3 < per_step.norm(dim=0).mean().item() < 0.6
    assert continuous.norm(dim=0).mean().item() < 0.12


def _per_action_gains(action_dim: int, **kwargs) -> th.Tensor:
    """The row norms of the LQR gain K_0 (one per action) of a freshly initialised 32-mode model, Q = R = I, T = 5."""
    th.manual_seed(0)
    a_op, b = SpectralKoopman(32, action_dim, **kwargs).linear_system()
    gain, _ = LQRCost(64, action_dim, horizon=5).gains(a_op, b, th.zeros(64))
    return gain.detach().norm(dim=1)


def test_control_bound_one_starts_every_action_at_a_single_actions_gain():
    """Under the default 1/sqrt(m) init each of six actions starts at about 1/sqrt(6) of a lone action's gain (B is
    small, so K_0 is about linear in B); ``control_bound=1`` starts each at a lone action's, and for one action it is
    the default itself."""
    single = _per_action_gains(1)
    assert th.equal(single, _per_action_gains(1, control_bound=1.0))
    assert abs(_per_action_gains(6).mean().item() / single.item() - 6 ** -0.5) < 0.08
    assert abs(_per_action_gains(6, control_bound=1.0).mean().item() / single.item() - 1) < 0.15
    with pytest.raises(ValueError, match="control_bound"):
        SpectralKoopman(4, 2, control_bound=0.0)


@pytest.mark.parametrize("tau", [1, 5, 200])
@pytest.mark.parametrize("method", ["cumsum", "vandermonde", "fft", "auto"])
def test_parallel_rollout_equals_recurrence(tau, method):
    th.manual_seed(1)
    model = SpectralKoopman(8, 3, rollout=method, dt_init=0.05)
    z0, actions = th.randn(4, 16), th.randn(4, tau, 3)
    parallel = model.rollout(z0, actions)
    z, steps = z0, []
    for k in range(tau):
        z = model.step(z, actions[:, k])
        steps.append(z)
    th.testing.assert_close(parallel, th.stack(steps, 1), rtol=1e-4, atol=1e-4)


def test_cumsum_rollout_stays_exact_for_fast_decay_and_long_horizons():
    th.manual_seed(3)
    model = SpectralKoopman(4, 2, mu_init="learnable", mu_value=-0.45, dt_init=0.5, rollout="cumsum")
    z0, actions = th.randn(3, 8), th.randn(3, 120, 2)  # growth exp(0.45 * 0.5 * 120) = e^27: float64 path
    z, steps = z0, []
    for k in range(120):
        z = model.step(z, actions[:, k])
        steps.append(z)
    th.testing.assert_close(model.rollout(z0, actions), th.stack(steps, 1), rtol=1e-4, atol=1e-4)
    model.rollout_method = "auto"  # beyond e^30 auto switches to the FFT
    long_actions = th.randn(3, 400, 2)
    assert th.isfinite(model.rollout(z0, long_actions)).all()


@pytest.mark.parametrize("tau,fft_threshold,expected", [(100, 32, "cumsum"), (200, 32, "fft"), (200, 500, "vandermonde")])
def test_auto_rollout_picks_cumsum_then_fft_or_toeplitz_and_matches_the_recurrence(tau, fft_threshold, expected):
    """Growth exp(0.45 * 0.5 * tau): e^22.5 at 100 steps (cumsum), e^45 at 200 (past e^30: FFT past the threshold,
    else the Toeplitz product); each choice equals the step-by-step recurrence."""
    th.manual_seed(4)
    model = SpectralKoopman(4, 2, mu_init="learnable", mu_value=-0.45, dt_init=0.5, rollout="auto", fft_threshold=fft_threshold)
    assert model.resolved_rollout_method(tau) == expected
    z0, actions = th.randn(3, 8), th.randn(3, tau, 2) * 0.01
    z, steps = z0 * 0.01, []
    for k in range(tau):
        z = model.step(z, actions[:, k])
        steps.append(z)
    th.testing.assert_close(model.rollout(z0 * 0.01, actions), th.stack(steps, 1), rtol=1e-3, atol=1e-5)
    model.rollout_method = "cumsum"
    assert model.resolved_rollout_method(tau) == "cumsum"  # an explicit method is kept


def test_linear_system_is_the_step():
    model = SpectralKoopman(5, 2)
    a_op, b = model.linear_system()
    z, u = th.randn(5 * 2), th.randn(2)
    th.testing.assert_close(model.step(z.unsqueeze(0), u.unsqueeze(0))[0], a_op.matmul(z.unsqueeze(-1)).squeeze(-1) + b @ u)
    th.testing.assert_close(complex_to_real(real_to_complex(z)), z)


def test_dense_rollout_matches_step():
    model = DenseKoopman(3, 2)
    z0, actions = th.randn(2, 6), th.randn(2, 4, 2)
    out = model.rollout(z0, actions)
    th.testing.assert_close(out[:, 1], model.step(model.step(z0, actions[:, 0]), actions[:, 1]))


@pytest.mark.parametrize("mu_init", ["constant", "learnable"])
def test_eigenvalue_bounds_hold_after_optimizer_steps(mu_init):
    model = SpectralKoopman(6, 2, mu_init=mu_init)
    opt = th.optim.Adam(model.parameters(), lr=1.0)
    for sign in (1.0, -1.0):
        for _ in range(50):
            opt.zero_grad()
            (sign * (model.mu.sum() * 1e3 + model.dt * 1e3) + model.omega.sum()).backward()
            opt.step()
            mu = model.mu.detach()
            assert float(mu.min()) >= -0.5 and float(mu.max()) <= -0.01
            assert 1 / 6 / 2 <= float(model.dt) <= 2 / 6  # dt_init = 1/n with n = 6, range 2
    if mu_init == "constant":
        th.testing.assert_close(model.mu, th.full((6,), -0.2))


@pytest.mark.parametrize("mu_init", ["constant", "learnable"])
@pytest.mark.parametrize("omega_init", ["increasing", "random"])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_riccati_finite_for_every_init_and_extreme_costs(mu_init, omega_init, scale):
    th.manual_seed(2)
    model = SpectralKoopman(16, 2, mu_init=mu_init, omega_init=omega_init)
    a_op, b = model.linear_system()
    for q_scale, r_scale in [(scale, 1.0), (1.0, scale), (scale, scale)]:
        cost = LQRCost(32, 2, q_init=q_scale, r_init=r_scale)
        gain, offset = cost.gains(a_op, b, th.randn(32))
        assert th.isfinite(gain).all() and th.isfinite(offset).all()


def test_bad_inputs_name_the_parameter():
    with pytest.raises(ValueError, match="mu_init"):
        SpectralKoopman(4, 1, mu_init="free")
    with pytest.raises(ValueError, match="dt_range"):
        SpectralKoopman(4, 1, dt_range=1.0)
    with pytest.raises(ValueError, match="omega_init"):
        SpectralKoopman(4, 1, omega_init="sorted")
    with pytest.raises(ValueError, match="lqr_horizon"):
        LQRCost(8, 1, horizon=0)
