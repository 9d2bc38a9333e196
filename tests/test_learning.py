"""Learning checks: does RoboKoop learn a task, by a bar that an agent without skill cannot pass.

The default run has one (under three minutes): the state ladder's first rung, cartpole-swingup
from states with the shipped state profile. The pixel point-mass checks are slow (`make test-slow`).
"""

import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_robokoop import RoboKoop
from sb3_robokoop.envs import LinearPointMass
from tests.helpers import ROOT, episode_returns, pixel_env, small_model

#: Agent steps the pixel learning checks train for; the README and the issue note quote it.
LEARNING_STEPS = 6000
#: The state check: 3750 agent steps = 30k environment steps of cartpole-swingup (action repeat 8), and its bar.
#: Measured with this test's code on 5 seeds (AMD EPYC, AVX2, torch 2.13.0, one thread), mean of the 10 episodes:
#:   20k env steps: 233.7, 798.3, 546.9, 591.4, 351.3 (seeds 0-4; the lowest is below any useful bar)
#:   30k env steps: 585.2, 852.0, 828.8, 712.0, 628.7 (the lowest clears 400 by 185)
#:   40k env steps: 854.8, 797.3, 857.8, 831.8, 828.2 (longer than the 3 minutes this check may take)
#: No skill on the same episodes: uniform actions 121.0, the zero action 0.0, constant +1 74.8, constant -1 75.2;
#: the bar is 3.3x the best of them.
STATE_STEPS, STATE_BAR = 3750, 400.0
#: Constant actions of no skill, measured beside the trained policy.
NO_SKILL_CONSTANTS = {"zero": 0.0, "plus one": 1.0, "minus one": -1.0}


def test_robokoop_learns_cartpole_swingup_from_states_in_30k_env_steps():
    threads = th.get_num_threads()
    th.set_num_threads(1)  # the same arithmetic on every machine of this kind, whatever else runs
    try:
        trained, no_skill = _train_and_evaluate_state_cartpole()
    finally:
        th.set_num_threads(threads)
    summary = f"trained {trained.mean():.1f}; " + ", ".join(f"{name} {r.mean():.1f}" for name, r in no_skill.items())
    assert max(r.mean() for r in no_skill.values()) <= 0.5 * STATE_BAR, summary  # the bar is far above no skill
    assert trained.mean() >= STATE_BAR, summary


def _train_and_evaluate_state_cartpole():
    import gymnasium as gym

    entry = yaml.safe_load((ROOT / "sb3_robokoop" / "hyperparams" / "robokoop_state.yml").read_text())["RoboKoop/cartpole-swingup-state-v0"]
    hyper = {k: v for k, v in entry.items() if k not in ("policy", "n_timesteps", "policy_kwargs")}
    env = make_vec_env("RoboKoop/cartpole-swingup-state-v0", n_envs=1, seed=0)
    model = RoboKoop(entry["policy"], env, seed=0, device="cpu", policy_kwargs=eval(entry["policy_kwargs"], {"dict": dict}),
                     **hyper)
    model.learn(STATE_STEPS)
    eval_env = gym.make("RoboKoop/cartpole-swingup-state-v0")
    seeds = range(1000, 1010)
    trained = episode_returns(lambda obs: model.predict(obs, deterministic=True)[0], eval_env, seeds)
    eval_env.action_space.seed(0)
    no_skill = {"uniform": episode_returns(lambda obs: eval_env.action_space.sample(), eval_env, seeds)}
    for name, value in NO_SKILL_CONSTANTS.items():
        no_skill[name] = episode_returns(lambda obs, value=value: np.full(1, value, dtype=np.float32), eval_env, seeds)
    return trained, no_skill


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
    options = dict(buffer_size=LEARNING_STEPS, learning_starts=500, batch_size=64, seed=0,
                   policy_kwargs=dict(net_arch=[256, 256], features_extractor_kwargs=dict(crop_size=28, features_dim=64,
                                                                                          num_filters=16)))
    model = small_model(**{**options, **kwargs})
    model.learn(LEARNING_STEPS)
    mean, _ = evaluate_policy(model, pixel_env(seed=10_000), n_eval_episodes=20, deterministic=True)
    return mean


# On the point mass the zero action already scores 33.7 of the LQR's 48.3 and a position-only proportional
# controller 45.0: only a bar of 95% of the LQR return (45.9) is above both.
@pytest.mark.slow
def test_robokoop_reaches_95_percent_of_the_true_state_lqr():
    target = lqr_return()
    assert _learn(prediction_batch_fraction=1.0) >= 0.95 * target



#: The CPU profile's own settings (hyperparams/robokoop_cpu.yml: the SPR-form loss, the 3-step target, a second
#: stride-2 convolution, channels_last, fp32, a quarter of the batch predicted) at the point mass's 32 px frames.
CPU_DEFAULT_POINT_MASS = dict(n_step=3, prediction_batch_fraction=0.25, bf16=False, policy_kwargs=dict(
    net_arch=[256, 256], self_predictive=True,
    features_extractor_kwargs=dict(crop_size=28, features_dim=64, num_filters=16, channels_last=True, conv_strides=(2, 2, 1, 1))))
#: Its bar, measured with this test's code on 5 seeds (AMD EPYC Zen 3, one thread, LEARNING_STEPS agent steps, 20
#: deterministic episodes) against the true-state LQR's 48.3: 47.63, 45.40, 47.62, 47.53, 46.63 (seeds 0-4; 95% of
#: the LQR, 45.9, fails seed 1). The bar is 90% of the LQR's return, 43.5: the lowest seed clears it by 1.9, the
#: zero action (33.7) and uniform actions stay far below it; a position-only proportional controller (45.0) passes
#: it too, so it catches a collapsed or broken default, not whether the latent holds the velocity.
PIXEL_DEFAULT_BAR_OF_LQR = 0.90


@pytest.mark.slow
def test_the_cpu_profile_learns_the_pixel_point_mass_to_90_percent_of_the_lqr():
    """The pixel default users get (the CPU profile's settings, fp32) beside the optimal LQR and two no-skill policies on
    the same starts: the trained policy clears the bar, and no policy without skill does."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        trained = _learn(**CPU_DEFAULT_POINT_MASS)
    finally:
        th.set_num_threads(threads)
    target = lqr_return()
    env, rng = LinearPointMass(), np.random.default_rng(0)
    seeds = range(10_000, 10_020)
    no_skill = {"zero": episode_returns(lambda obs: np.zeros(2, dtype=np.float32), env, seeds).mean(),
                "uniform": episode_returns(lambda obs: rng.uniform(-1, 1, 2).astype(np.float32), env, seeds).mean()}
    summary = f"trained {trained:.1f}, LQR {target:.1f}; " + ", ".join(f"{k} {v:.1f}" for k, v in no_skill.items())
    assert max(no_skill.values()) < PIXEL_DEFAULT_BAR_OF_LQR * target, summary
    assert trained >= PIXEL_DEFAULT_BAR_OF_LQR * target, summary
