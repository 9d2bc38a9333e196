"""A replay buffer that stores each frame once and samples contiguous sequences.

SB3's ``ReplayBuffer`` keeps ``obs`` and ``next_obs`` per transition (twice the frames),
and its memory-saving mode refuses timeout handling, yet dm-control episodes end only by
timeout. Here slots are written in time order: each transition's next observation is the
next slot, a new episode starts in a fresh slot after the terminal observation, and with
``frame_stack > 1`` only the newest frame of each stacked observation is kept; stacks are
rebuilt at sampling time from the preceding slots of the same episode (zeros before its
start, exactly as SB3's ``VecFrameStack`` pads). Memory per transition: one frame instead
of ``2 * frame_stack``.

A slot ``i + k`` belongs to the same trajectory as ``i`` when its write stamp is ``k``
larger and its episode id equal, so wrap-around and episode ends are detected without
scanning.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


class SequenceSamples(NamedTuple):
    """A batch of sequences ``o_t .. o_{t+H}``.

    ``observations`` (B, H+1, ``*obs_shape``) in the stored dtype; ``actions`` (B, H, m);
    ``rewards`` and ``dones`` (B, 1) for the first transition (dones are terminations,
    not timeouts); ``mask`` (B, H): 1 where ``o_{t+k+1}`` follows ``o_t`` in the same episode;
    ``step_rewards`` and ``step_dones`` (B, H): those of every transition t+k, valid where ``mask`` is 1
    (n-step returns, ``sb3_robokoop.returns``).
    """

    observations: th.Tensor
    actions: th.Tensor
    rewards: th.Tensor
    dones: th.Tensor
    mask: th.Tensor
    step_rewards: th.Tensor
    step_dones: th.Tensor


class SequenceReplayBuffer(ReplayBuffer):
    """Frame-once sequence replay (one environment).

    :param buffer_size: number of slots (transitions plus one terminal observation per episode).
    :param frame_stack: stacked frames per observation (channel-first); 1 stores observations whole.
    :param observation_space: the observation space, as in SB3's ``ReplayBuffer``.
    :param action_space: the action space, as in SB3's ``ReplayBuffer``.
    :param device: where sampled batches go, as in SB3's ``ReplayBuffer``.
    :param n_envs: must be 1: the buffer keeps one stream of frames.
    :param optimize_memory_usage: ignored (frames are stored once anyway); accepted for SB3's interface.
    :param handle_timeout_termination: treat a time-limit truncation as no termination, as in SB3's
        ``ReplayBuffer``.
    """

    def __init__(self, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space,
                 device: th.device | str = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, frame_stack: int = 1) -> None:
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        if n_envs != 1:
            raise ValueError(f"SequenceReplayBuffer supports one environment (n_envs=1), got n_envs={n_envs}")
        if buffer_size < 2:
            raise ValueError(f"buffer_size must be at least 2, got {buffer_size}")
        shape = self.obs_shape
        if frame_stack < 1 or shape[0] % frame_stack:
            raise ValueError(f"frame_stack={frame_stack} must divide the observation's first axis ({shape[0]})")
        self.frame_stack = frame_stack
        self.frame_channels = shape[0] // frame_stack
        self.handle_timeout_termination = handle_timeout_termination
        self.optimize_memory_usage = False
        self.frames = np.zeros((buffer_size, self.frame_channels, *shape[1:]), dtype=observation_space.dtype)
        self.actions = np.zeros((buffer_size, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype))
        self.rewards = np.zeros(buffer_size, dtype=np.float32)
        self.dones = np.zeros(buffer_size, dtype=np.float32)
        self.has_transition = np.zeros(buffer_size, dtype=bool)
        self.stamps = np.full(buffer_size, -1, dtype=np.int64)
        self.episodes = np.full(buffer_size, -1, dtype=np.int64)
        self._stamp = 0
        self._episode = -1
        self._current = -1  # slot of the observation the next transition starts from

    #: The per-slot arrays and the value of an unwritten slot.
    _SLOT_ARRAYS = {"frames": 0, "actions": 0, "rewards": 0, "dones": 0, "has_transition": False, "stamps": -1, "episodes": -1}

    def __getstate__(self) -> dict:
        """Pickle only the slots written so far: a checkpoint early in a run is as large as its data, not its capacity."""
        state = self.__dict__.copy()
        if not self.full:
            state.update({name: state[name][: self.pos] for name in self._SLOT_ARRAYS})
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        for name, empty in self._SLOT_ARRAYS.items():
            written = getattr(self, name)
            if len(written) < self.buffer_size:
                array = np.full((self.buffer_size, *written.shape[1:]), empty, dtype=written.dtype)
                array[: len(written)] = written
                setattr(self, name, array)

    def nbytes_per_transition(self) -> float:
        """Bytes of storage per slot (frame, action, reward, flags, stamps)."""
        return sum(getattr(self, name).nbytes for name in self._SLOT_ARRAYS) / self.buffer_size

    def size(self) -> int:
        """The number of slots filled so far (at most ``buffer_size``)."""
        return int(self.has_transition.sum())

    def _write_slot(self, observation: np.ndarray) -> int:
        slot = self.pos
        self.frames[slot] = observation[-self.frame_channels :]
        self.has_transition[slot] = False
        self.stamps[slot] = self._stamp
        self.episodes[slot] = self._episode
        self._stamp += 1
        self.pos = (self.pos + 1) % self.buffer_size
        self.full = self.full or self.pos == 0
        return slot

    def _check_stacking(self, observation: np.ndarray, previous: np.ndarray | None) -> None:
        """With frame_stack > 1 the observation must be a VecFrameStack stack, or the rebuilt one would differ."""
        if self.frame_stack == 1:
            return
        fc = self.frame_channels
        expected_older = np.zeros_like(observation[:-fc]) if previous is None else previous[fc:]
        if not np.array_equal(observation[:-fc], expected_older):
            raise ValueError(
                f"SequenceReplayBuffer(frame_stack={self.frame_stack}) stores one frame per step and needs observations "
                "stacked by SB3's VecFrameStack (oldest frames first, zeros at an episode start); these are not. "
                "Set replay_buffer_kwargs={'frame_stack': 1} to store whole observations."
            )

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: np.ndarray, done: np.ndarray,
            infos: list[dict[str, Any]]) -> None:
        """Store one transition, as SB3's ``ReplayBuffer.add``; only the newest frame of ``next_obs`` is kept.

        :param obs: the stacked observation o_t (1, C, H, W).
        :param next_obs: the stacked observation o_{t+1} (the terminal one where the episode ended).
        :param action: u_t (1, m).
        :param reward: r_t (1,).
        :param done: whether the episode ended at t+1 (1,).
        :param infos: the step's info dicts (``TimeLimit.truncated`` marks a truncation).
        """
        obs, next_obs = np.asarray(obs)[0], np.asarray(next_obs)[0]
        if self._current < 0:
            self._episode += 1
            self._check_stacking(obs, None)
            self._current = self._write_slot(obs)
        slot = self._current
        self._check_stacking(next_obs, obs)
        self.actions[slot] = np.asarray(action).reshape(self.action_dim)
        self.rewards[slot] = float(np.asarray(reward).reshape(-1)[0])
        timeout = bool(infos[0].get("TimeLimit.truncated", False)) if self.handle_timeout_termination else False
        self.dones[slot] = float(bool(np.asarray(done).reshape(-1)[0]) and not timeout)
        self.has_transition[slot] = True
        next_slot = self._write_slot(next_obs)
        self._current = -1 if bool(np.asarray(done).reshape(-1)[0]) else next_slot

    def _follows(self, start: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """Whether slot ``start + offset`` is ``offset`` steps after ``start`` in the same episode."""
        other = (start + offset) % self.buffer_size
        return (self.stamps[other] == self.stamps[start] + offset) & (self.episodes[other] == self.episodes[start])

    def _stacked(self, slots: np.ndarray) -> np.ndarray:
        """Rebuild full observations for an array of slots (any shape)."""
        if self.frame_stack == 1:
            return self.frames[slots]
        lags = np.arange(self.frame_stack - 1, -1, -1)  # oldest frame first
        sources = slots[..., None] - lags
        present = self._follows(sources % self.buffer_size, lags + 0 * sources)
        frames = self.frames[sources % self.buffer_size]
        frames[~present] = 0  # before the episode's start: VecFrameStack's zero padding
        return frames.reshape(*slots.shape, *self.obs_shape)

    def sample_sequences(self, batch_size: int, horizon: int, env: VecNormalize | None = None) -> SequenceSamples:
        """``batch_size`` random transitions, each with the next ``horizon`` observations and actions.

        :param batch_size: the number of sequences.
        :param horizon: H, the observations and actions each carries past o_t.
        :param env: a ``VecNormalize`` to normalise with, as in SB3's ``sample``.
        """
        starts_available = np.flatnonzero(self.has_transition)
        if starts_available.size == 0:
            raise RuntimeError("the replay buffer holds no transition yet")
        starts = starts_available[np.random.randint(0, starts_available.size, size=batch_size)]
        offsets = np.arange(horizon + 1)
        slots = (starts[:, None] + offsets) % self.buffer_size
        follows = self._follows(starts[:, None], offsets[None, :])
        # o_{t+k} is a valid target when every transition t .. t+k-1 was recorded.
        recorded = np.cumprod(self.has_transition[slots[:, :-1]] & follows[:, :-1], axis=1).astype(bool)
        mask = recorded & follows[:, 1:]
        observations = self._stacked(slots)
        if env is not None:
            observations = env.normalize_obs(observations)
        to = self.to_torch
        step_rewards, step_dones = self.rewards[slots[:, :-1]], self.dones[slots[:, :-1]]
        return SequenceSamples(
            observations=th.as_tensor(observations, device=self.device),
            actions=to(self.actions[slots[:, :-1]]),
            rewards=to(step_rewards[:, :1]),
            dones=to(step_dones[:, :1]),
            mask=to(mask.astype(np.float32)),
            step_rewards=to(step_rewards),
            step_dones=to(step_dones),
        )

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """SB3's ``ReplayBufferSamples`` view (horizon 1) for code written against ``ReplayBuffer``.

        :param batch_size: the number of transitions.
        :param env: a ``VecNormalize`` to normalise with, as in SB3's ``sample``.
        """
        batch = self.sample_sequences(batch_size, 1, env)
        obs = batch.observations.float()
        return ReplayBufferSamples(obs[:, 0], batch.actions[:, 0], obs[:, 1], batch.dones, batch.rewards)
