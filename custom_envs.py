"""RL Zoo hook: rl_zoo3 imports a module named ``custom_envs`` when one is importable.

Importing it registers RoboKoop's Gymnasium ids and adds ``robokoop`` to the zoo's
algorithm table, so ``rl_zoo3 train --algo robokoop`` works without a custom script.
"""

from sb3_robokoop.zoo import register_with_zoo

register_with_zoo()
