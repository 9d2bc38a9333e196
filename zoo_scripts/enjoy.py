"""``rl_zoo3 enjoy`` with RoboKoop registered; same arguments."""

from sb3_robokoop.zoo import register_with_zoo


def main() -> None:
    register_with_zoo()
    from rl_zoo3.enjoy import enjoy

    enjoy()


if __name__ == "__main__":
    main()
