"""Small configurations shared by the tests."""

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

from sb3_robokoop import RoboKoop

ROOT = Path(__file__).resolve().parent.parent

def skip_unless_ci(reason: str) -> None:
    """Skip a test whose precondition this machine lacks, except under CI (``CI=true``), where that is a failure: CI
    installs every precondition, so a missing one there is a broken set-up, not a reason to go green."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI=true: the set-up must provide it)")
    pytest.skip(reason)


#: How far the same model's deterministic actions for the same observations may differ between two processes. On a
#: CPU without AVX-512 (AMD EPYC, AVX2) oneDNN's float32 convolutions depend on the buffers' memory alignment: the
#: same model and frames gave actions 1.2e-7 to 2.4e-7 apart (1-2 float32 ulp) across processes and even for a copy of
#: the frames; on the Intel Xeon with AMX they were bit-identical.
ACTION_ROUNDING = 1e-6

SMALL_POLICY = dict(features_extractor_kwargs=dict(crop_size=28, features_dim=32, num_filters=8), net_arch=[64, 64])


def pixel_env(seed=0, env_id="RoboKoop/LinearPointMass-v0", **env_kwargs):
    return VecFrameStack(make_vec_env(env_id, n_envs=1, seed=seed, env_kwargs=env_kwargs), 3)


def small_model(env=None, seed=0, **kwargs):
    options = dict(learning_starts=50, batch_size=16, buffer_size=1000, policy_kwargs=SMALL_POLICY, seed=seed, device="cpu")
    options.update(kwargs)
    return RoboKoop("CnnPolicy", env if env is not None else pixel_env(seed), **options)


def target_and_soft_values(model, encodings, returns, seed: int = 3):
    """The model's critic target for ``returns`` and, by hand with the same sampled u' (the same seed), each row's
    soft value min(Q1', Q2') - alpha log pi(u') of ``encodings.next_latents`` (NumPy)."""
    th.manual_seed(seed)
    target = model._critic_target(encodings, returns)
    th.manual_seed(seed)
    with th.no_grad():
        actor = model.policy.actor
        u, logp = actor.action_log_prob_from_features(encodings.next_koopman, actor.lqr_gains())
        q1, q2 = (q.squeeze(1).numpy() for q in model.policy.critic_target.q_values(encodings.next_latents, u))
    alpha = float(th.exp(model.log_ent_coef.detach()))
    return target, np.minimum(q1, q2) - alpha * logp.numpy().ravel()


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


class CountingTerminatingEnv(gym.Env):
    """A state env that terminates at random (probability ``p_terminate`` per step) and is truncated after ``max_steps``.

    Its observation is the number of observations it has emitted so far (over all episodes), so every observation
    in a replay buffer names the step of the recorded history it came from; rewards are seeded normal draws.
    """

    def __init__(self, p_terminate: float = 0.15, max_steps: int = 6, seed: int = 0) -> None:
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.p_terminate, self.max_steps = p_terminate, max_steps
        self._rng = np.random.default_rng(seed)
        self._emitted = -1
        self._steps = 0

    def _observe(self) -> np.ndarray:
        self._emitted += 1
        return np.array([self._emitted], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._steps = 0
        return self._observe(), {}

    def step(self, action):
        self._steps += 1
        terminated = bool(self._rng.random() < self.p_terminate)
        truncated = self._steps >= self.max_steps and not terminated
        return self._observe(), float(self._rng.normal()), terminated, truncated, {}


def fill_from_terminating_env(buffer, n_steps, seed=0):
    """Record ``n_steps`` random transitions of ``CountingTerminatingEnv`` (through SB3's DummyVecEnv) in ``buffer``.

    Returns the history: for each observation index, ``(reward, terminated, truncated, next observation index)``.
    """
    env = DummyVecEnv([lambda: CountingTerminatingEnv(seed=seed)])
    obs = env.reset()
    history = {}
    for _ in range(n_steps):
        action = np.random.uniform(-1, 1, (1, 1)).astype(np.float32)
        new_obs, reward, done, infos = env.step(action)
        next_obs = infos[0]["terminal_observation"][None] if done[0] else new_obs
        truncated = bool(infos[0].get("TimeLimit.truncated", False))
        buffer.add(obs, next_obs, action, reward, done, infos)
        history[int(obs[0, 0])] = (float(reward[0]), bool(done[0]) and not truncated, truncated, int(next_obs[0, 0]))
        obs = new_obs
    return history
