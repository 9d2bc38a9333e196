"""How much each trained model's deterministic action varies over the images of one episode.

    python zoo_scripts/action_spread.py --variants robokoop dense contrastive sac --seed 0

A policy whose action does not change with the image (std 0) has collapsed to an open-loop
controller: the check behind the "Why 800 is missed" notes in BENCHMARKS.md. The episode is
driven by the model's own action on odd steps and a uniform random action on even ones, so
the images cover more than the model's own trajectory.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from zoo_scripts import model_evaluation, registry, run_results


def action_spread(model, task: str, steps: int, seed: int) -> np.ndarray:
    """The deterministic first action dimension at each of ``steps`` agent steps of one episode."""
    env = model_evaluation.perturbed_env(task, "none", None, model.observation_space.shape[-1], seed=seed)
    obs, actions, rng = env.reset(), [], np.random.default_rng(seed)
    for t in range(steps):
        action, _ = model.predict(obs, deterministic=True)
        actions.append(float(action.ravel()[0]))
        explore = rng.uniform(-1, 1, size=action.shape).astype(np.float32)
        obs, *_ = env.step(action if t % 2 else explore)
    env.close()
    return np.array(actions)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="cartpole-swingup", choices=sorted(registry.ACTION_REPEAT))
    parser.add_argument("--variants", nargs="+", default=registry.COMPARED, choices=registry.COMPARED)
    parser.add_argument("--seed", type=int, default=0, help="the training run's seed (its model is read)")
    parser.add_argument("--steps", type=int, default=125, help="agent steps of the episode (cartpole: 125 = one episode)")
    args = parser.parse_args(argv)
    for variant in args.variants:
        path = run_results.final_model("sample_efficiency", variant, args.seed, args.env, "cpu")
        if path is None:
            print(f"{variant:12s} no finished model under {run_results.run_dir('sample_efficiency', variant, args.seed, args.env, 'cpu')}")
            continue
        model = model_evaluation.load_trained(variant, path)
        actions = action_spread(model, args.env, args.steps, seed=5)
        print(f"{variant:12s} action mean {actions.mean():+.3f} std {actions.std():.3f} "
              f"min {actions.min():+.3f} max {actions.max():+.3f}", flush=True)


if __name__ == "__main__":
    main()
