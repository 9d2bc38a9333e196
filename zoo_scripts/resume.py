"""Resume a RoboKoop run from its newest checkpoint until ``--total-timesteps``.

    python zoo_scripts/resume.py --checkpoint-dir CKPT --env RoboKoop/cartpole-swingup-v0 --total-timesteps 12500 \
        [--env-kwargs '{"height": 72, "width": 72}'] [--frame-stack 3] [--save-freq 2500]

Starts a fresh run when the folder holds no checkpoint yet, so the same command both starts
and resumes (run it again after a crash). Checkpoints keep being written every ``--save-freq`` steps
and at the end. The resume is exact: the run continues as if it had never stopped (see
``sb3_robokoop.training_state``). The zoo route is ``zoo_scripts/train.py ... --checkpoint-dir DIR``.
"""

import argparse
import json

from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecFrameStack

from sb3_robokoop import RoboKoop
from sb3_robokoop.callbacks import AtomicCheckpointCallback, load_latest_checkpoint


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint-dir", required=True)
    parser.add_argument("--env", required=True)
    parser.add_argument("--env-kwargs", default="{}", type=json.loads)
    parser.add_argument("--frame-stack", default=3, type=int)
    parser.add_argument("--total-timesteps", required=True, type=int)
    parser.add_argument("--save-freq", default=2500, type=int)
    parser.add_argument("--seed", default=0, type=int)
    parser.add_argument("--model-kwargs", default="{}", type=json.loads, help="RoboKoop arguments for a fresh run (JSON)")
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args(argv)

    env = make_vec_env(args.env, n_envs=1, seed=args.seed, env_kwargs=args.env_kwargs)
    if args.frame_stack > 1:
        env = VecFrameStack(env, args.frame_stack)
    try:
        model = load_latest_checkpoint(args.checkpoint_dir, RoboKoop, env=env)
        print(f"Resuming from {model.num_timesteps} steps")
    except FileNotFoundError:
        policy = "CnnPolicy" if len(env.observation_space.shape) == 3 else "MlpPolicy"
        model = RoboKoop(policy, env, seed=args.seed, **args.model_kwargs)
    remaining = args.total_timesteps - model.num_timesteps
    if remaining > 0:  # the callback also checkpoints at the end
        model.learn(remaining, callback=AtomicCheckpointCallback(args.save_freq, args.checkpoint_dir),
                    reset_num_timesteps=False, progress_bar=args.progress)
    print(f"Finished at {model.num_timesteps} steps")


if __name__ == "__main__":
    main()
