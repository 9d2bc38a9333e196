"""Small configurations shared by the tests."""

from pathlib import Path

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
