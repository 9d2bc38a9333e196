"""The paper's experiments, each one command, built on the zoo's train command.

    python zoo_scripts/experiments.py sample-efficiency --env cartpole-swingup --seeds 0 1 2
    python zoo_scripts/experiments.py eigenspectrum
    python zoo_scripts/experiments.py init-ablation --seeds 0 1   # one arm: --variants init-learnable-random
    python zoo_scripts/experiments.py robustness --episodes 10
    python zoo_scripts/experiments.py retargeting --env reacher-easy --seeds 0 1   # goal frames for trained models
    python zoo_scripts/experiments.py ladder --seeds 0 1 2 --threads 1   # states: minutes, the loop to iterate on
    python zoo_scripts/experiments.py long-budget --seeds 0 --threads 1  # the default to 500k env steps, resumable
    python zoo_scripts/experiments.py summary     # publish the runs finished so far (also after each run)
    python zoo_scripts/experiments.py report

Each writes JSON and PNG under benchmarks/ and ``report`` rebuilds BENCHMARKS.md from them.
Runs go to benchmarks/runs/<experiment>/<variant>/seed<k>/ (another task than cartpole-swingup or the paper
profile: <experiment>_<task>/ or <experiment>_paper/ in place of <experiment>/; the zoo's log folders, with
evaluations.npz); a finished run is reused, never retrained, so a command can be re-run
after an interruption and only missing runs train; a run interrupted part-way resumes exactly
from its last checkpoint (``<run>/checkpoints``, written at every evaluation and at least every
10k environment steps). The ablation's ``init-constant-increasing`` is RoboKoop's default
configuration: the sample-efficiency ``robokoop`` run of the same seed stands for it. On a
2-core machine, two commands with ``--threads 1`` side by side (e.g. ``--variants robokoop``
and ``--variants sac``) finish sooner than one after the other.

Variants (all on the same frames, budget and evaluation): ``robokoop`` (spectral Koopman +
LQR), ``dense`` (To-KPM-like dense Koopman, everything else equal), ``contrastive``
(CURL-like: SAC on the same encoder, MLP actor, no prediction loss), ``sac`` (SB3 SAC
CnnPolicy on the crop-sized frames), and for the ablation ``init-<mu>-<omega>``.

The ladder (``ladder``) is the fast rung: RoboKoop ``MlpPolicy`` against SB3 SAC ``MlpPolicy``
on the state ids (``RoboKoop/<task>-state-v0``, ``sb3_robokoop/hyperparams/robokoop_state.yml``), with the
actor's diagnostics (LQR gain norm, |B|, dt, the pre-tanh mean's spread against the
exploration std, each loss's gradient norm at the encoder's last layer) read from each run's
TensorBoard log. Its ``LADDER_VARIANTS`` are one change each from the default.

The long budget (``long-budget``) trains the default arm to 500k environment steps, evaluated every 50k, in
benchmarks/runs/long_budget/. Where the sample-efficiency run of the same arm and seed has its final checkpoint
on disk, the long run starts from a copy of it (``continued_from.json`` says which) instead of training its first
100k again: a run resumes exactly, so it is the same run trained on, and its curve starts with that run's
evaluations. Without that checkpoint (a fresh clone) it trains from the start.

``robustness`` evaluates the final models of the sample-efficiency runs (``--models-from long-budget``: of the
long budget) under each perturbation level; a model no longer on disk keeps the scores it was measured at.

Every table and plot carries the task's random-action return (uniform actions, the same
number of evaluation episodes): the level at which nothing was learned.
"""


from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a script: the repository's packages first

from zoo_scripts import model_evaluation, reacher_retargeting, runner
from zoo_scripts.registry import (
    ACTION_REPEAT,
    COMPARED,
    CURRENT_ARMS,
    INIT_VARIANTS,
    LADDER_VARIANTS,
    LONG_BUDGET_DEFAULTS,
    SHARED_ABLATIONS,
)
from zoo_scripts.run_results import experiment_runs, summarise


def cmd_sample_efficiency(args, experiment="sample_efficiency", planned=None) -> None:
    """Train the runs of ``args.variants`` x ``args.seeds``, ``--jobs`` at a time or on the Ray cluster at
    ``--ray-address``; publish ``planned`` (default: the same variants) after every finished run."""
    several = args.jobs > 1 or args.ray_address is not None
    threads = args.threads if args.threads is not None else (1 if several else -1)
    runs = runner.planned_runs(experiment, args.variants, args.seeds, task=args.env, env_steps=args.env_steps,
                               profile=args.profile, eval_every_env_steps=args.eval_every,
                               eval_episodes=args.eval_episodes, threads=threads)
    runner.train_runs(runs, jobs=args.jobs, ray_address=args.ray_address,
                      on_finished=lambda run: summarise(experiment, planned or args.variants, args))


def cmd_long_budget(args) -> None:
    """The default arm to the long budget (``--env-steps``, 500k), evaluated every ``--eval-every`` (50k)."""
    cmd_sample_efficiency(args, experiment="long_budget")


def cmd_ladder(args) -> None:
    """The state ladder: RoboKoop MlpPolicy variants against SB3 SAC MlpPolicy on ``<task>-state-v0``."""
    args.profile = "state"
    cmd_sample_efficiency(args, experiment="ladder", planned=list(args.variants))


def cmd_init_ablation(args) -> None:
    cmd_sample_efficiency(args, experiment="init_ablation", planned=list(INIT_VARIANTS))


def cmd_summary(args) -> None:
    summarise("sample_efficiency", args.variants, args)
    if experiment_runs("init_ablation", args.env, args.profile).exists():
        summarise("init_ablation", list(INIT_VARIANTS), args)
    if experiment_runs("long_budget", args.env, args.profile).exists():
        summarise("long_budget", CURRENT_ARMS["long_budget"], argparse.Namespace(**{**vars(args), **LONG_BUDGET_DEFAULTS}))
    if experiment_runs("ladder", args.env, "state").exists():
        summarise("ladder", ["sac", *LADDER_VARIANTS], argparse.Namespace(**{**vars(args), "profile": "state"}))


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def cmd_retargeting(args) -> None:
    """Goal frames of fingertip positions for the trained reacher models of ``args.seeds`` (``reacher_retargeting``)."""
    if args.threads is not None and args.threads > 0:
        import torch as th

        th.set_num_threads(args.threads)
    reacher_retargeting.retargeting(args.env, args.seeds, args.episodes)


def cmd_report(args) -> None:
    from zoo_scripts.benchmarks_md import write_benchmarks_md

    write_benchmarks_md()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("sample-efficiency", "long-budget", "init-ablation", "ladder", "eigenspectrum", "robustness", "retargeting",
                 "report", "summary"):
        p = sub.add_parser(name)
        p.add_argument("--env", default="cartpole-swingup", choices=sorted(ACTION_REPEAT))
        p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
        arms = {"init-ablation": list(INIT_VARIANTS), "ladder": ["sac", *LADDER_VARIANTS, *SHARED_ABLATIONS]}.get(name, COMPARED)
        p.add_argument("--variants", nargs="+", default=arms, choices=arms,
                       help="the runs to train or read (default: all of them)")
        p.add_argument("--profile", default="cpu", choices=["cpu", "paper"])
        p.add_argument("--env-steps", type=int, default=100_000, help="budget in environment steps (after action repeat)")
        p.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
        p.add_argument("--eval-episodes", type=int, default=10)
        p.add_argument("--episodes", type=int, default=4 if name == "retargeting" else 10,
                       help="robustness: episodes per perturbation level; retargeting: episodes per goal and arm")
        p.add_argument("--models-from", default="sample-efficiency", choices=["sample-efficiency", "long-budget"],
                       help="robustness: the experiment whose final models are evaluated")
        p.add_argument("--threads", type=int, default=None,
                       help="torch threads per training run (-1: torch's default, the default for one run at a time; 1 "
                            "with --jobs above 1 or --ray-address). On a 2-core machine two runs at 1 thread each finish "
                            "sooner than the same two runs one after the other at 2 threads")
        p.add_argument("--jobs", type=_positive, default=1, help="runs trained at a time on this machine")
        p.add_argument("--ray-address", default=None,
                       help="train each run as a task of the Ray cluster at this address ('auto': the one this machine "
                            "belongs to); needs the 'ray' extra")
        if name == "long-budget":
            p.set_defaults(**LONG_BUDGET_DEFAULTS)
    args = parser.parse_args(argv)
    {"sample-efficiency": cmd_sample_efficiency, "long-budget": cmd_long_budget, "init-ablation": cmd_init_ablation, "ladder": cmd_ladder,
     "eigenspectrum": lambda args: model_evaluation.eigenspectrum(args.seeds),
     "robustness": lambda args: model_evaluation.robustness(args.env, args.variants, args.seeds, args.episodes,
                                                           args.models_from.replace("-", "_"), args.profile),
     "retargeting": cmd_retargeting,
     "report": cmd_report,
     "summary": cmd_summary}[args.command](args)


if __name__ == "__main__":
    main()
