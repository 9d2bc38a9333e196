"""Pixel environments: dm-control tasks, a linear point mass, and the paper's perturbations."""

from sb3_robokoop.envs.dmc import PAPER_TASKS, DMCPixels, make_dmc
from sb3_robokoop.envs.linear import LinearPointMass
from sb3_robokoop.envs.perturbations import CameraJerk, ExternalForce, GaussianPixelNoise, Rain
from sb3_robokoop.envs.registration import register_envs

__all__ = [
    "PAPER_TASKS",
    "CameraJerk",
    "DMCPixels",
    "ExternalForce",
    "GaussianPixelNoise",
    "LinearPointMass",
    "Rain",
    "make_dmc",
    "register_envs",
]
