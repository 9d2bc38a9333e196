"""The frame-once sequence replay buffer against SB3's stock buffer and VecFrameStack."""

import pickle

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecTransposeImage

from sb3_robokoop.buffers import SequenceReplayBuffer
from tests.helpers import pixel_env


def _fill(buffer, n_steps, seed=0, reference=None, max_steps=7):
    env = VecTransposeImage(pixel_env(seed, max_steps=max_steps))
    obs = env.reset()
    history = []
    for _ in range(n_steps):
        action = np.random.uniform(-1, 1, (1, 2)).astype(np.float32)
        new_obs, reward, done, infos = env.step(action)
        next_obs = infos[0]["terminal_observation"][None] if done[0] else new_obs
        buffer.add(obs, next_obs, action, reward, done, infos)
        if reference is not None:
            reference.add(obs, next_obs, action, reward, done, infos)
        history.append((obs[0].copy(), next_obs[0].copy(), action[0].copy(), float(reward[0]), bool(done[0])))
        obs = new_obs
    return env, history


def test_rebuilt_stacks_equal_the_frame_stacked_observations():
    env = VecTransposeImage(pixel_env())
    buffer = SequenceReplayBuffer(500, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    _, history = _fill(buffer, 40)
    # Every recorded transition: its observation and next observation are rebuilt exactly.
    starts = np.flatnonzero(buffer.has_transition)
    assert len(starts) == 40
    for slot, (obs, next_obs, action, reward, _) in zip(starts, history):
        np.testing.assert_array_equal(buffer._stacked(np.array([slot]))[0], obs)
        np.testing.assert_array_equal(buffer._stacked(np.array([slot + 1]))[0], next_obs)
        np.testing.assert_allclose(buffer.actions[slot], action)
        assert buffer.rewards[slot] == pytest.approx(reward)


def test_sequences_stay_within_an_episode_and_timeouts_are_not_terminal():
    env = VecTransposeImage(pixel_env())
    buffer = SequenceReplayBuffer(500, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    _fill(buffer, 60, max_steps=7)
    batch = buffer.sample_sequences(256, 5)
    assert batch.observations.shape == (256, 6, 9, 32, 32)
    assert batch.actions.shape == (256, 5, 2) and batch.mask.shape == (256, 5)
    assert float(batch.dones.sum()) == 0.0  # episodes end by truncation only
    assert float(batch.mask[:, 0].min()) == 1.0  # the next observation always exists
    assert 0.0 < float(batch.mask[:, -1].mean()) < 1.0  # late starts in an episode lose their far targets
    # masks are monotone: once a step leaves the episode, later ones do too
    assert bool(((batch.mask[:, 1:] - batch.mask[:, :-1]) <= 0).all())


def test_wraparound_never_mixes_old_and_new_data():
    env = VecTransposeImage(pixel_env())
    buffer = SequenceReplayBuffer(30, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    _fill(buffer, 100, max_steps=50)
    np.random.seed(0)
    batch = buffer.sample_sequences(512, 5)
    obs = batch.observations.numpy()
    for b in range(512):
        for k in range(1, 6):
            if batch.mask[b, k - 1]:
                # consecutive stacks share frames: the older frames of o_{t+k} are the newer ones of o_{t+k-1}
                np.testing.assert_array_equal(obs[b, k, :6], obs[b, k - 1, 3:])


def test_memory_per_transition_is_a_sixth_of_sb3():
    env = VecTransposeImage(pixel_env())
    ours = SequenceReplayBuffer(200, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    stock = ReplayBuffer(200, env.observation_space, env.action_space, device="cpu")
    stock_bytes = (stock.observations.nbytes + stock.next_observations.nbytes + stock.actions.nbytes) / 200
    assert ours.nbytes_per_transition() < stock_bytes / 5


def test_unstacked_observations_are_refused():
    env = VecTransposeImage(pixel_env())
    buffer = SequenceReplayBuffer(50, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    obs = np.random.randint(0, 255, (1, 9, 32, 32), dtype=np.uint8)
    with pytest.raises(ValueError, match="VecFrameStack"):
        buffer.add(obs, obs, np.zeros((1, 2)), np.zeros(1), np.zeros(1), [{}])


def test_bad_frame_stack_is_refused():
    env = VecTransposeImage(pixel_env())
    with pytest.raises(ValueError, match="frame_stack"):
        SequenceReplayBuffer(50, env.observation_space, env.action_space, frame_stack=4)


def test_replay_buffer_samples_view_matches_the_sequences():
    env = VecTransposeImage(pixel_env())
    buffer = SequenceReplayBuffer(200, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    _, history = _fill(buffer, 30, max_steps=50)
    np.random.seed(1)
    samples = buffer.sample(64)
    pairs = {(obs.tobytes(), next_obs.tobytes()) for obs, next_obs, *_ in history}
    for obs, next_obs in zip(samples.observations.numpy(), samples.next_observations.numpy()):
        assert (obs.astype(np.uint8).tobytes(), next_obs.astype(np.uint8).tobytes()) in pairs


@pytest.mark.parametrize("n_steps", [40, 700])  # part-filled, and wrapped around
def test_pickle_keeps_every_slot_and_only_the_written_ones(n_steps):
    env = VecTransposeImage(pixel_env())
    buffer = SequenceReplayBuffer(500, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    _fill(buffer, n_steps)
    data = pickle.dumps(buffer)
    restored = pickle.loads(data)
    for name in SequenceReplayBuffer._SLOT_ARRAYS:
        original = getattr(buffer, name)
        assert getattr(restored, name).shape == original.shape and np.array_equal(getattr(restored, name), original), name
    assert (restored.pos, restored.full, restored.size(), restored._current) == (buffer.pos, buffer.full, buffer.size(), buffer._current)
    np.random.seed(1)
    expected = buffer.sample_sequences(8, 3)
    np.random.seed(1)
    got = restored.sample_sequences(8, 3)
    assert all(th.equal(a, b) for a, b in zip(expected, got))
    written = 500 if buffer.full else buffer.pos
    assert len(data) < 1.1 * buffer.nbytes_per_transition() * written + 100_000  # the written slots, not the capacity
