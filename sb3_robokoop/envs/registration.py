"""Gymnasium ids for the paper's six tasks and the linear point mass.

``RoboKoop/<domain>-<task>-v0`` builds ``DMCPixels`` with the benchmark's action repeat
(cartpole 8, walker 2, the rest 4) and 100 x 100 frames; ``RoboKoop/<domain>-<task>-state-v0``
is the same task observed through its flattened state vector (``observation="state"``),
for ``MlpPolicy``. Every constructor argument can be overridden through
``gym.make(id, **kwargs)`` or the zoo's ``env_kwargs``.
"""

import gymnasium as gym

from sb3_robokoop.envs.dmc import PAPER_TASKS


def register_envs() -> None:
    """Register the ids (idempotent)."""
    for name, repeat in PAPER_TASKS.items():
        domain, task = name.split("-", 1)
        for suffix, observation in (("", "pixels"), ("-state", "state")):
            env_id = f"RoboKoop/{name}{suffix}-v0"
            if env_id in gym.registry:
                continue
            gym.register(
                env_id,
                entry_point="sb3_robokoop.envs.dmc:DMCPixels",
                kwargs={"domain": domain, "task": task, "action_repeat": repeat, "observation": observation},
                # dm-control's 1000 physics steps end the episode (truncation) inside the env.
                max_episode_steps=None,
            )
    if "RoboKoop/LinearPointMass-v0" not in gym.registry:
        gym.register("RoboKoop/LinearPointMass-v0", entry_point="sb3_robokoop.envs.linear:LinearPointMass")
