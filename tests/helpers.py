"""Small configurations shared by the tests."""

from pathlib import Path

import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecFrameStack

from sb3_robokoop import RoboKoop

ROOT = Path(__file__).resolve().parent.parent

SMALL_POLICY = dict(features_extractor_kwargs=dict(crop_size=28, features_dim=32, num_filters=8), net_arch=[64, 64])


def pixel_env(seed=0, env_id="RoboKoop/LinearPointMass-v0", **env_kwargs):
    return VecFrameStack(make_vec_env(env_id, n_envs=1, seed=seed, env_kwargs=env_kwargs), 3)


def small_model(env=None, seed=0, **kwargs):
    options = dict(learning_starts=50, batch_size=16, buffer_size=1000, policy_kwargs=SMALL_POLICY, seed=seed, device="cpu")
    options.update(kwargs)
    return RoboKoop("CnnPolicy", env if env is not None else pixel_env(seed), **options)


def episode_returns(policy, env, seeds):
    """Returns of one episode per seed of a Gymnasium env under ``policy(obs) -> action``."""
    returns = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total, done = total + reward, terminated or truncated
        returns.append(total)
    return np.array(returns)
