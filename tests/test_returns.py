"""n-step returns through the replay buffer, against a walk over the recorded history."""

import numpy as np
import pytest
import torch as th

from sb3_robokoop.buffers import SequenceReplayBuffer
from sb3_robokoop.returns import n_step_returns
from tests.helpers import CountingTerminatingEnv, fill_from_terminating_env, pixel_env, small_model


def _buffer(n_steps=400, size=1000):
    env = CountingTerminatingEnv()
    buffer = SequenceReplayBuffer(size, env.observation_space, env.action_space, device="cpu")
    return buffer, fill_from_terminating_env(buffer, n_steps)


def _walk(history, start, n, gamma):
    """The n-step return from observation ``start`` by following the history one transition at a time."""
    total, step, index = 0.0, 0, start
    while step < n and index in history:  # the newest observation has no transition yet: bootstrap from it
        reward, terminated, truncated, index = history[index]
        total += gamma**step * reward
        step += 1
        if terminated or truncated:
            return total, gamma**step * (0.0 if terminated else 1.0), step, index
    return total, gamma**step, step, index


def test_buffer_stores_terminations_and_not_timeouts():
    buffer, history = _buffer()
    terminated = [t for (_, t, _, _) in history.values()]
    truncated = [t for (_, _, t, _) in history.values()]
    assert 0 < sum(terminated) and 0 < sum(truncated)  # the env really does both
    starts = np.flatnonzero(buffer.has_transition)
    stored = {int(buffer.frames[s, 0]): buffer.dones[s] for s in starts}
    for obs, (_, term, _, _) in history.items():
        assert stored[obs] == float(term)


@pytest.mark.parametrize("n_step", [1, 3, 5])
def test_n_step_returns_match_a_walk_over_the_history(n_step):
    """Sums stop at terminations (no bootstrap) and at timeouts (bootstrap from the last observation)."""
    buffer, history = _buffer()
    np.random.seed(1)
    batch = buffer.sample_sequences(512, 5)
    returns = n_step_returns(batch.step_rewards, batch.step_dones, batch.mask, 0.9, n_step)
    observations = batch.observations[..., 0].long()
    ended_early = 0
    for b in range(512):
        total, discount, steps, last = _walk(history, int(observations[b, 0]), n_step, 0.9)
        assert returns.returns[b, 0].item() == pytest.approx(total, rel=1e-5, abs=1e-5)
        assert returns.discounts[b, 0].item() == pytest.approx(discount, rel=1e-6)
        assert int(returns.bootstrap_index[b]) == steps
        assert int(observations[b, steps]) == last  # o_{t+n'} is the observation the walk ended on
        ended_early += steps < n_step
    assert (ended_early > 0) == (n_step > 1)
    # the mask stops at a termination: nothing after a terminal transition is a target
    after = batch.mask[:, 1:] * batch.step_dones[:, :-1]
    assert float(after.sum()) == 0.0


def test_n_step_is_validated_where_it_enters():
    with pytest.raises(ValueError, match="n_step must be in \\[1, koopman_horizon=5\\]"):
        small_model(n_step=6)
    with pytest.raises(ValueError, match="n_step must be a positive integer"):
        small_model(n_step=0)
    batch_rewards = th.zeros(4, 3)
    with pytest.raises(ValueError, match="n_step must be in \\[1, 3\\]"):
        n_step_returns(batch_rewards, batch_rewards, th.ones(4, 3), 0.99, 4)


def test_the_critic_bootstraps_from_the_key_encoding_of_o_t_plus_n():
    """With the crop as large as the frame (no random shift), z_{t+n'} is the key encoder's encoding of o_{t+n'}."""
    env = pixel_env(max_steps=9)  # short episodes: some sequences end before n
    model = small_model(env, n_step=3, policy_kwargs=dict(features_extractor_kwargs=dict(crop_size=32, features_dim=32,
                                                                                         num_filters=8), net_arch=[64, 64]))
    model.learn(80)
    batch = model.replay_buffer.sample_sequences(32, model.koopman_horizon)
    returns = n_step_returns(batch.step_rewards, batch.step_dones, batch.mask, model.gamma, 3)
    assert 1 < int(returns.bootstrap_index.max()) and int(returns.bootstrap_index.min()) < 3
    encodings = model._encode(batch, returns.bootstrap_index)
    with th.no_grad():
        chosen = batch.observations[th.arange(32), returns.bootstrap_index].float() / 255.0
        expected = model.policy.key_encoder(chosen)
        first_targets = model.policy.actor.koopman_head(model.policy.key_encoder.trunk(batch.observations[:, 1].float() / 255.0))
    th.testing.assert_close(encodings.next_latents, expected, rtol=1e-5, atol=1e-5)
    n_pred = model.prediction_batch_size(32)
    assert encodings.targets.shape[:2] == (n_pred, model.koopman_horizon)
    th.testing.assert_close(encodings.targets[:, 0], first_targets[:n_pred], rtol=1e-5, atol=1e-5)
