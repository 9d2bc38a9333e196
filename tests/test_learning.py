"""Learning checks on the linear point mass (slow: run with `pytest -m slow`)."""

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_robokoop.envs import LinearPointMass
from tests.helpers import pixel_env, small_model

#: Agent steps the learning check trains for; the README and the issue note quote it.
LEARNING_STEPS = 6000


def lqr_return(episodes=20):
    env = LinearPointMass()
    returns = []
    for seed in range(episodes):
        env.reset(seed=10_000 + seed)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(env.optimal_action())
            total, done = total + r, term or trunc
        returns.append(total)
    return float(np.mean(returns))


def _learn(**kwargs):
    model = small_model(buffer_size=LEARNING_STEPS, learning_starts=500, batch_size=64, seed=0,
                        policy_kwargs=dict(net_arch=[256, 256], features_extractor_kwargs=dict(crop_size=28, features_dim=64,
                                                                                               num_filters=16)), **kwargs)
    model.learn(LEARNING_STEPS)
    mean, _ = evaluate_policy(model, pixel_env(seed=10_000), n_eval_episodes=20, deterministic=True)
    return mean


@pytest.mark.slow
def test_robokoop_reaches_80_percent_of_the_true_state_lqr():
    target = lqr_return()
    assert _learn(prediction_batch_fraction=1.0) >= 0.8 * target


@pytest.mark.slow
def test_cpu_profile_still_learns_the_linear_env():
    target = lqr_return()
    assert _learn(bf16=True) >= 0.8 * target  # the CPU profile: bf16, prediction on a quarter of the batch
