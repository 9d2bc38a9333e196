"""Colored exploration noise: each rollout action is the policy's own sample, ``tanh(mu + sigma * eps)``, with
``eps`` the sequence the authors' library draws (``pink.ColoredNoiseProcess``), a new one each episode."""

import numpy as np
import pytest
import torch as th
from pink import ColoredNoiseProcess
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_robokoop import RoboKoop
from sb3_robokoop.envs import DMCPixels

STATE_POLICY = dict(net_arch=[32, 32], features_extractor_kwargs=dict(features_dim=8))
#: cartpole-swingup's agent steps per episode: 1000 control steps at action repeat 8.
EPISODE = 125


class RecordRollout(BaseCallback):
    """The observation each action was taken from, the action as stored, and whether the episode ended there."""

    def __init__(self) -> None:
        super().__init__()
        self.observations, self.actions, self.dones = [], [], []

    def _on_step(self) -> bool:
        self.observations.append(self.model._last_obs.copy())  # not yet replaced by the step's new observation
        self.actions.append(self.locals["buffer_actions"].copy())
        self.dones.append(bool(self.locals["dones"][0]))
        return True


def _rollout_noise(color: float, steps: int | None, episodes: int = 2):
    """Train nothing (no gradient step) for ``episodes`` episodes of cartpole from states and read back each action's
    standard-normal noise, ``(atanh(a) - mu(o)) / sigma(o)`` from the untouched actor: (T, m), the model, the dones."""
    env = make_vec_env("RoboKoop/cartpole-swingup-state-v0", n_envs=1, seed=0)
    model = RoboKoop("MlpPolicy", env, learning_starts=0, gradient_steps=0, batch_size=16, buffer_size=1000, seed=0,
                     device="cpu", exploration_noise_color=color, exploration_noise_steps=steps, policy_kwargs=STATE_POLICY)
    record = RecordRollout()
    model.learn(episodes * EPISODE, callback=record)
    observations = th.as_tensor(np.concatenate(record.observations))
    with th.no_grad():
        latent = model.actor._latent(observations)
        mean = model.actor.mean_from_features(latent).numpy()
        std = model.actor.log_std_from_features(latent).exp().numpy()
    noise = (np.arctanh(np.concatenate(record.actions).astype(np.float64)) - mean) / std
    return noise, model, record.dones


def _lag_one_correlation(noise: np.ndarray) -> float:
    """Mean over action dimensions of the correlation of eps_t with eps_{t+1} within one episode's noise (T, m)."""
    return float(np.mean([np.corrcoef(noise[:-1, j], noise[1:, j])[0, 1] for j in range(noise.shape[1])]))


def test_pink_actions_are_the_policys_samples_with_the_librarys_noise_restarted_each_episode():
    """With a sequence longer than the episode (200 > 125 steps), episode 2 must start a sequence of its own: the
    same generator's second series, not the rest of the first."""
    noise, model, dones = _rollout_noise(1.0, steps=200)
    assert [i for i, done in enumerate(dones) if done] == [EPISODE - 1, 2 * EPISODE - 1]
    reference = ColoredNoiseProcess(beta=1.0, size=(1, 200), rng=np.random.default_rng(model._exploration_noise.seed))
    first = reference.sample(EPISODE)
    reference.reset()
    second = reference.sample(EPISODE)
    np.testing.assert_allclose(noise, np.concatenate([first, second], axis=-1).T, atol=1e-4)


def test_pink_noise_is_correlated_in_time_and_white_noise_is_not():
    """Pink noise's spectrum 1/f puts most of its power in slow changes, so neighbouring steps agree; SAC's white
    noise (the default) has none: over 2 x 125 steps its lag-1 correlation is 0 within about 3 standard errors."""
    pink, _, _ = _rollout_noise(1.0, steps=None)
    white, model, _ = _rollout_noise(0.0, steps=None)
    assert model._exploration_noise is None  # the default draws SAC's own samples
    for noise in (pink, white):
        assert 0.6 < noise.std() < 1.4  # standard normal at every step either way
    assert min(_lag_one_correlation(pink[:EPISODE]), _lag_one_correlation(pink[EPISODE:])) > 0.3
    assert abs(_lag_one_correlation(white)) < 0.2


def test_the_colored_sequence_spans_one_episode_of_the_env():
    """Its length is read from the environment: dm-control's 1000 control steps over the action repeat."""
    _, model, _ = _rollout_noise(1.0, steps=None, episodes=1)
    assert model._exploration_noise.episode_steps == EPISODE
    assert DMCPixels("walker", "walk", action_repeat=2, observation="state").episode_steps == 500


@pytest.mark.parametrize("kwargs,message", [
    (dict(exploration_noise_color=-1.0), "exploration_noise_color must be a finite number >= 0"),
    (dict(exploration_noise_color="pink"), "exploration_noise_color must be a finite number >= 0"),
    (dict(exploration_noise_color=1.0, exploration_noise_steps=0), "exploration_noise_steps must be a positive integer"),
])
def test_bad_exploration_noise_settings_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RoboKoop("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=1), device="cpu", policy_kwargs=STATE_POLICY, **kwargs)


def test_an_env_of_unknown_episode_length_needs_the_sequence_length():
    env = make_vec_env("RoboKoop/cartpole-swingup-state-v0", n_envs=1, seed=0)
    env.envs[0].unwrapped.episode_steps = None
    model = RoboKoop("MlpPolicy", env, learning_starts=0, device="cpu", exploration_noise_color=1.0,
                     policy_kwargs=STATE_POLICY)
    with pytest.raises(ValueError, match="exploration_noise_steps: the env's episode length is unknown"):
        model.learn(1)
