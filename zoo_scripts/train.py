"""``rl_zoo3 train`` with RoboKoop registered; same arguments (``-conf`` defaults to the bundled profile, see sb3_robokoop.zoo).

One flag more: ``--checkpoint-dir DIR [--checkpoint-freq N]`` checkpoints atomically to DIR
every N agent steps (default 2500; an agent step is ``action_repeat`` environment steps) and, when DIR
already holds a checkpoint, resumes from it exactly, so the same command starts a run and continues it
after a crash. A run that finished resumes with nothing left to train.

It keeps the memory a gradient step frees for the next one (``sb3_robokoop.allocator``).
"""

import argparse
import sys

from sb3_robokoop.allocator import retain_freed_memory
from sb3_robokoop.zoo import register_with_zoo, use_atomic_checkpoints


def main() -> None:
    retain_freed_memory()  # docs/performance.md: the memory a step frees is kept for the next
    register_with_zoo()
    from rl_zoo3.train import train

    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--checkpoint-dir")
    parser.add_argument("--checkpoint-freq", type=int, default=2500)
    ours, sys.argv[1:] = parser.parse_known_args(sys.argv[1:])
    if ours.checkpoint_dir:
        use_atomic_checkpoints(ours.checkpoint_dir, ours.checkpoint_freq)
    train()


if __name__ == "__main__":
    main()
