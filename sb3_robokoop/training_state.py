"""What a model's zip and replay buffer leave out, so that a resumed run continues exactly.

SB3's ``save`` keeps parameters, optimiser states, the entropy coefficient and the step
counters; ``save_replay_buffer`` keeps the experience. A run resumed from those two alone
starts a new episode and draws new random numbers, so it drifts away from the run it
replaces. :func:`capture_training_state` adds the rest:

- the random generators: torch, NumPy's global one (replay sampling), Python's
  ``random`` and the action space's (random exploration before ``learning_starts``);
- the rollout position: ``_last_obs``, ``_last_original_obs``, ``_last_episode_starts``,
  the episode-statistics buffers and RoboKoop's colored exploration noise mid-sequence;
- the environment mid-episode: every ``VecEnvWrapper`` layer (e.g. ``VecFrameStack``'s
  stacked frames, ``VecNormalize``'s statistics), ``DummyVecEnv``'s buffers, every
  Gymnasium wrapper (``Monitor``'s running episode, ``TimeLimit``'s counter, a
  perturbation's generator) and the base environment through its ``get_state`` /
  ``set_state`` (``DMCPixels``: MuJoCo's full integration state and the task's generator).

The environment part is exact when the vectorised env is a ``DummyVecEnv`` whose base
environments have ``get_state``/``set_state`` (all of sb3_robokoop's do). Otherwise it is
left out and the resumed run starts a fresh episode; everything else is still restored.
"""

from __future__ import annotations

import copy
import pickle
import random
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

_ROLLOUT_ATTRIBUTES = ("_last_obs", "_last_original_obs", "_last_episode_starts", "ep_info_buffer", "ep_success_buffer",
                       "_exploration_noise")


def _picklable_attributes(layer: Any, skip: tuple[str, ...]) -> dict[str, Any]:
    """Copies (by a pickle round trip) of a wrapper's own attributes, minus the wrapped object and anything unpicklable."""
    state = {}
    for name, value in vars(layer).items():
        if name in skip:
            continue
        try:
            state[name] = pickle.loads(pickle.dumps(value))
        except Exception:  # an open results file (Monitor), a process handle: not state to restore
            continue
    return state


def _vec_layers(venv: VecEnv) -> list[VecEnv]:
    """A VecEnv's wrapper chain, outermost first, base VecEnv last."""
    layers = [venv]
    while isinstance(layers[-1], VecEnvWrapper):
        layers.append(layers[-1].venv)
    return layers


def _env_layers(env: Any) -> list[Any]:
    """A Gymnasium env's wrapper chain, outermost first, base env last."""
    layers = [env]
    while hasattr(layers[-1], "env") and layers[-1].env is not layers[-1]:
        layers.append(layers[-1].env)
    return layers


def _single_env_state(env: Any) -> list[dict[str, Any]] | None:
    *wrappers, base = _env_layers(env)
    if not (callable(getattr(base, "get_state", None)) and callable(getattr(base, "set_state", None))):
        return None
    return [_picklable_attributes(layer, ("env",)) for layer in wrappers] + [copy.deepcopy(base.get_state())]


def capture_env_state(venv: VecEnv) -> dict[str, Any] | None:
    """A picklable snapshot of a vectorised environment mid-episode, or None where that is not possible.

    :param venv: the vectorised environment.
    """
    *wrappers, base = _vec_layers(venv)
    if not isinstance(base, DummyVecEnv):
        return None
    envs = [_single_env_state(env) for env in base.envs]
    if any(state is None for state in envs):
        return None
    return {"vec_wrappers": [_picklable_attributes(layer, ("venv",)) for layer in wrappers],
            "dummy": _picklable_attributes(base, ("envs",)), "envs": envs}


def restore_env_state(venv: VecEnv, state: dict[str, Any]) -> None:
    """Put a snapshot from :func:`capture_env_state` back into an environment built the same way.

    :param venv: the vectorised environment, built as the captured one was.
    :param state: the snapshot.
    """
    *wrappers, base = _vec_layers(venv)
    if len(wrappers) != len(state["vec_wrappers"]) or not isinstance(base, DummyVecEnv) or len(base.envs) != len(state["envs"]):
        raise ValueError("env: the environment to resume in is not built like the checkpointed one "
                         f"(VecEnv wrappers {[type(w).__name__ for w in wrappers]}, {type(base).__name__})")
    for layer, attributes in zip(wrappers, state["vec_wrappers"]):
        layer.__dict__.update(copy.deepcopy(attributes))
    base.__dict__.update(copy.deepcopy(state["dummy"]))
    for env, env_state in zip(base.envs, state["envs"]):
        *env_wrappers, env_base = _env_layers(env)
        if len(env_wrappers) != len(env_state) - 1:
            raise ValueError(f"env: the Gymnasium wrappers {[type(w).__name__ for w in env_wrappers]} differ from the checkpoint's")
        for layer, attributes in zip(env_wrappers, env_state[:-1]):
            layer.__dict__.update(copy.deepcopy(attributes))
        env_base.set_state(copy.deepcopy(env_state[-1]))


def capture_training_state(model: BaseAlgorithm) -> dict[str, Any]:
    """Random generators, rollout position and (where possible) environment state of ``model``; picklable.

    :param model: the algorithm mid-training.
    """
    env = model.get_env()
    return {
        "rng": {"torch": th.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
                "action_space": copy.deepcopy(model.action_space.np_random)},
        "rollout": {name: copy.deepcopy(getattr(model, name, None)) for name in _ROLLOUT_ATTRIBUTES},
        "env": capture_env_state(env) if env is not None else None,
    }


def restore_training_state(model: BaseAlgorithm, state: dict[str, Any]) -> bool:
    """Restore :func:`capture_training_state` into a loaded model (call after ``load`` and before ``learn``).

    Returns True when the environment was restored too (an exact resume), False when only the
    generators were: then the rollout position is cleared so ``learn`` starts a fresh episode.

    :param model: the loaded algorithm.
    :param state: the snapshot.
    """
    rng = state["rng"]
    th.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])
    model.action_space._np_random = copy.deepcopy(rng["action_space"])
    env = model.get_env()
    exact = env is not None and state["env"] is not None
    if exact:
        restore_env_state(env, state["env"])
        for name, value in state["rollout"].items():
            setattr(model, name, copy.deepcopy(value))
    else:
        model._last_obs = None  # learn() resets the environment
    return exact
