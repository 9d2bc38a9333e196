"""The RoboKoop algorithm and its policies."""

from sb3_robokoop.robokoop.policies import CnnPolicy, MlpPolicy, RoboKoopPolicy
from sb3_robokoop.robokoop.robokoop import RoboKoop

__all__ = ["CnnPolicy", "MlpPolicy", "RoboKoop", "RoboKoopPolicy"]
