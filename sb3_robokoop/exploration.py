"""Temporally correlated exploration noise for the actor's rollouts: colored Gaussian noise.

SAC explores with white noise: each rollout action is ``tanh(mu(o_t) + sigma * eps_t)`` with ``eps_t`` drawn
independently at every step. Over an action repeat of 4 or 8 that averages out much of the motion a sparse task
needs to find its first reward (ball_in_cup's swing). Eberhard et al. (2023, "Pink noise is all you need")
draw ``eps_1..eps_T`` instead from a Gaussian process whose power spectrum falls as ``1 / f^beta``: beta = 0
is white noise, beta = 2 red (Brownian), and pink (beta = 1) explored best across their tasks. Each
``eps_t`` is still a standard normal, so the policy's distribution at every step, its log-probability and the
SAC losses are unchanged; only the order of the samples in time is. The sequences come from the authors'
library (``pink.ColoredNoiseProcess``), one of the episode's length per episode.
"""

from __future__ import annotations

import numpy as np
from pink import ColoredNoiseProcess


class ColoredExplorationNoise:
    """Standard-normal noise for one environment's rollout actions, colored with exponent ``beta``.

    A new sequence of ``episode_steps`` samples starts with each episode (``reset``); a longer episode continues
    with a fresh sequence, as the library's process does.

    :param beta: exponent of the power spectrum ``1 / f^beta`` (0 white, 1 pink, 2 red).
    :param action_dim: the number of action dimensions, each with its own independent sequence.
    :param episode_steps: the sequence length: the episode's length in agent steps.
    :param seed: seed of the noise's own generator.
    """

    def __init__(self, beta: float, action_dim: int, episode_steps: int, seed: int) -> None:
        self.episode_steps, self.seed = int(episode_steps), seed
        self.process = ColoredNoiseProcess(beta=float(beta), size=(int(action_dim), self.episode_steps),
                                           rng=np.random.default_rng(seed))

    def sample(self) -> np.ndarray:
        """The next step's noise, shape ``(action_dim,)``."""
        return np.asarray(self.process.sample(), dtype=np.float32)

    def reset(self) -> None:
        """Start a new sequence: call when an episode ends."""
        self.process.reset()


def episode_steps_of(env) -> int | None:
    """The episode length in agent steps of a vectorised env's first environment, or None where it is not known.

    Read from ``TimeLimit`` (the env's ``spec.max_episode_steps``), else from an ``episode_steps`` attribute of the
    environment (``DMCPixels``: dm-control's time limit over the control step and the action repeat).

    :param env: the vectorised environment.
    """
    spec = env.get_attr("spec")[0]
    if spec is not None and spec.max_episode_steps:
        return int(spec.max_episode_steps)
    try:
        steps = env.get_attr("episode_steps")[0]
    except AttributeError:
        return None
    return int(steps) if steps else None
