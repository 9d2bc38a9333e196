"""``rl_zoo3 train`` with RoboKoop registered; same arguments. Defaults ``-conf`` to hyperparams/robokoop.yml for robokoop."""

import sys
from pathlib import Path

from sb3_robokoop.zoo import register_with_zoo


def main() -> None:
    register_with_zoo()
    from rl_zoo3.train import train

    args = sys.argv[1:]
    if "robokoop" in args and not {"-conf", "--conf-file"} & set(args):
        sys.argv += ["-conf", str(Path(__file__).resolve().parent.parent / "hyperparams" / "robokoop.yml")]
    train()


if __name__ == "__main__":
    main()
