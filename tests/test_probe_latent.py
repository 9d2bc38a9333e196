"""The linear probe's held-out R^2 against NumPy's least squares and the cases whose answer is known."""

import numpy as np

from zoo_scripts.probe_latent import cartpole_state, probe_r2


def test_probe_r2_matches_least_squares_on_held_out_rows():
    rng = np.random.default_rng(0)
    features = rng.normal(size=(400, 6))
    targets = np.column_stack([features @ rng.normal(size=6) + 0.3 * rng.normal(size=400), rng.normal(size=400)])
    train = np.arange(400) < 200
    x = np.hstack([features, np.ones((400, 1))])
    weights, *_ = np.linalg.lstsq(x[train], targets[train], rcond=None)
    residual = targets[~train] - x[~train] @ weights
    expected = 1 - (residual ** 2).sum(0) / ((targets[~train] - targets[~train].mean(0)) ** 2).sum(0)
    np.testing.assert_allclose(probe_r2(features, targets, train), expected, atol=2e-3)  # the ridge is 1e-3 of the scale
    assert expected[0] > 0.9 and expected[1] < 0.05  # a linear target is found, noise is not


def test_cartpole_state_reads_position_angle_and_velocities():
    class Data:
        qpos, qvel = np.array([0.5, np.pi / 6]), np.array([-1.0, 2.0])

    class Physics:
        data = Data()

    np.testing.assert_allclose(cartpole_state(Physics()), [0.5, np.sqrt(3) / 2, 0.5, -1.0, 2.0])


def test_label_names_the_variant_seed_and_budget_of_a_run_model(tmp_path):
    from types import SimpleNamespace

    from zoo_scripts.probe_latent import label

    model = SimpleNamespace(num_timesteps=10_000)  # agent steps; cartpole repeats each action 8 times
    inside = tmp_path / "benchmarks" / "runs" / "sample_efficiency" / "self-predictive" / "seed1" / "checkpoints" / "step.zip"
    assert label(inside, model) == "self-predictive seed 1, 80k env steps"
    assert label(tmp_path / "model.zip", model) == "model.zip, 80k env steps"
