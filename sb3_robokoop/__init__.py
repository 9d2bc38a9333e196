"""sb3-robokoop: RoboKoop (contrastive spectral Koopman encoder + LQR actor) for Stable-Baselines3."""

import os

# Headless rendering on a CPU: EGL through Mesa, unless the user chose a backend.
# This must run before anything imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")

from sb3_robokoop.envs import register_envs
from sb3_robokoop.robokoop import CnnPolicy, MlpPolicy, RoboKoop, RoboKoopPolicy

register_envs()

__version__ = "0.1.0"

__all__ = ["CnnPolicy", "MlpPolicy", "RoboKoop", "RoboKoopPolicy", "register_envs"]
