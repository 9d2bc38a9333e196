"""The paper's experiments, each one command, built on the zoo's train command.

    python zoo_scripts/experiments.py sample-efficiency --env cartpole-swingup --seeds 0 1 2
    python zoo_scripts/experiments.py eigenspectrum
    python zoo_scripts/experiments.py init-ablation --seeds 0 1   # one arm: --variants init-learnable-random
    python zoo_scripts/experiments.py robustness --episodes 10
    python zoo_scripts/experiments.py ladder --seeds 0 1 2 --threads 1   # states: minutes, the loop to iterate on
    python zoo_scripts/experiments.py long-budget --seeds 0 --threads 1  # the default to 500k env steps, across sessions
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
import copy
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"
RUNS = BENCH / "runs"
#: The task whose runs the benchmark pages read; another task's runs lie under ``runs/<experiment>_<task>/``.
BENCHMARK_TASK = "cartpole-swingup"
#: The profiles the experiments run on unless told otherwise (pixels: ``cpu``; the state ladder: ``state``); another
#: profile's runs and results carry its name.
DEFAULT_PROFILES = ("cpu", "state")
ACTION_REPEAT = {"cartpole-swingup": 8, "reacher-easy": 4, "reacher-hard": 4, "walker-walk": 2, "ball_in_cup-catch": 4,
                 "cheetah-run": 4}
#: The paper's table "Performance comparison at 100K and 500K steps" (environment steps).
PAPER_100K = {
    "cartpole-swingup": {"RoboKoop (paper)": (864, 4.2), "CURL (paper)": (547, 73), "To-KPM (paper)": (797, 35),
                         "SAC state (paper)": (812, 45)},
    "reacher-easy": {"RoboKoop (paper)": (679, 300), "CURL (paper)": (460, 65), "To-KPM (paper)": (238, 352)},
    "walker-walk": {"RoboKoop (paper)": (640, 34), "CURL (paper)": (482, 28), "To-KPM (paper)": (414, 216)},
    "cheetah-run": {"RoboKoop (paper)": (305, 7.3), "CURL (paper)": (266, 27), "To-KPM (paper)": (14, 6)},
    "ball_in_cup-catch": {"RoboKoop (paper)": (940, 36), "CURL (paper)": (741, 102), "To-KPM (paper)": (841, 167)},
}
#: Published 100k-environment-step figures of the peers, from their own papers (84 px); DrQ's also stand in the
#: paper's table.
PUBLISHED_100K = {"cartpole-swingup": {"DrQ (its paper)": (759, 92), "CURL (its paper)": (582, 146)},
                  "reacher-easy": {"DrQ (its paper)": (601, 213)}, "walker-walk": {"DrQ (its paper)": (612, 164)},
                  "cheetah-run": {"DrQ (its paper)": (344, 67)}, "ball_in_cup-catch": {"DrQ (its paper)": (913, 53)}}
#: The same table's 500k column.
PAPER_500K = {"cartpole-swingup": {"RoboKoop (paper)": (874, 1.7)}}
#: Published 500k-environment-step figures of the peers, from their own papers (84 px).
PUBLISHED_500K = {"cartpole-swingup": {"DrQ (its paper)": (868, 10), "CURL (its paper)": (841, 45)}}
#: The paper's initialisation ablation table (return; budget and spread not stated there).
PAPER_INIT_ABLATION = {
    "cartpole-swingup": {"init-constant-increasing (paper)": (874, None), "init-learnable-increasing (paper)": (155, None),
                         "init-constant-random (paper)": (85, None), "init-learnable-random (paper)": (85, None)},
    "cheetah-run": {"init-constant-increasing (paper)": (311.19, None), "init-learnable-increasing (paper)": (285, None),
                    "init-constant-random (paper)": (21.36, None), "init-learnable-random (paper)": (9.04, None)},
}
#: Where each experiment's published reference numbers come from, as the report prints it.
PAPER_REFERENCE = {
    "ladder": ({task: {k: v for k, v in rows.items() if k.startswith("SAC state")} for task, rows in PAPER_100K.items()},
               "the paper's table of returns at 100k environment steps (SAC from states)"),
    "sample_efficiency": (PAPER_100K, "the paper's table of returns at 100k environment steps, 84 px"),
    "long_budget": (PAPER_500K, "the paper's table of returns at 500k environment steps, 84 px"),
    "init_ablation": (PAPER_INIT_ABLATION, "the paper's initialisation ablation table, 84 px (budget not stated)"),
}
VARIANTS = {
    "robokoop": {},
    "dense": {"policy": {"dynamics": "dense"}},
    "contrastive": {"policy": {"controller": "mlp", "self_predictive": False}, "callback": {"prediction_coef": 0.0}},
    # the same SPR-form self-prediction without Koopman dynamics or LQR: an MLP actor and SPR's kind of MLP transition
    "spr-mlp": {"policy": {"controller": "mlp", "dynamics": "mlp"}},
}
#: Runs of the comparison arms made while the CPU profile's latent was 256 reals (see CPU_LATENT_256).
LATENT_256_VARIANTS = {"contrastive-latent-256": VARIANTS["contrastive"]}
#: Runs made before the auxiliary losses had their own Adam (``encoder_updates="joint"``, the default until then):
#: kept under their own names so that every published number keeps the configuration that made it.
JOINT_ENCODER_VARIANTS = {
    "robokoop-joint": {"policy": {"encoder_updates": "joint"}},
    "contrastive-joint": {"policy": {"controller": "mlp", "encoder_updates": "joint"}, "callback": {"prediction_coef": 0.0}},
}
#: Runs made before the actor had its own head (``actor_features="shared"``, the default until then), joint updates too.
SHARED_LATENT_VARIANTS = {
    "robokoop-shared": {"policy": {"actor_features": "shared", "encoder_updates": "joint"}},
    "dense-shared": {"policy": {"dynamics": "dense", "actor_features": "shared", "encoder_updates": "joint"}},
    "contrastive-shared": {"policy": {"controller": "mlp", "actor_features": "shared", "encoder_updates": "joint"},
                           "callback": {"prediction_coef": 0.0}},
}
#: Ablations of the state ladder (``hyper``: algorithm arguments). Each was one change from the default of its time;
#: those run before ``encoder_updates="per_loss"`` became the default pin ``"joint"``, as they were run.
LADDER_VARIANTS = {
    "robokoop": {},
    "shared-latent": {"policy": {"actor_features": "shared", "encoder_updates": "joint"}},
    "own-head": {"policy": {"actor_features": "own_head", "encoder_updates": "joint"}},
    "per-step-control": {"policy": {"actor_features": "shared", "control": "per_step", "encoder_updates": "joint"}},
    "mlp-actor": {"policy": {"actor_features": "shared", "controller": "mlp", "encoder_updates": "joint"}},
}
#: Ablations run on both the state ladder and pixels (``sample-efficiency --variants n-step-3``); ``features``:
#: encoder arguments (``features_extractor_kwargs``).
SHARED_ABLATIONS = {
    "n-step-3": {"hyper": {"n_step": 3}, "policy": {"encoder_updates": "joint"}},
    "latent-head": {"policy": {"actor_features": "latent_head", "encoder_updates": "joint"}},
    "fp32-q-heads": {"hyper": {"fp32_q_heads": True}, "policy": {"encoder_updates": "joint"}},
    "q-init-10": {"policy": {"q_init": 10.0, "encoder_updates": "joint"}},
    "per-loss-encoder": {"policy": {"encoder_updates": "per_loss"}},  # the default since; on the ladder robokoop's runs
    "prediction-to-encoder": {"policy": {"prediction_trains_encoder": True}},
    "latent-std": {"policy": {"exploration_std": "latent"}},
    "orthogonal-init": {"policy": {"weight_init": "orthogonal"}},
    "curl-update-freq": {"hyper": {"actor_update_freq": 2, "target_update_interval": 2}},  # CURL's actor / target cadence
    "dt-range-4": {"policy": {"dt_range": 4.0}},  # dt sits at dt_init / 2 on pixels, near it on 2 of 3 state seeds
    "koopman-lr-1e-4": {"policy": {"koopman_lr": 1e-4}},  # the prediction loss's full Adam step on L, omega and dt
    "latent-64": {"features": {"features_dim": 64}},  # the CPU profile's default since; its runs stand for robokoop's
    "batch-128": {"hyper": {"batch_size": 128}},  # the paper's batch; a gradient step 1.86x the default's
    # latent-64's dt scale without its size: is it dt_init = 1/n (1/32 there) that lets dt off its bound?
    "latent-256-dt-1-32": {"features": {"features_dim": 256}, "policy": {"dt_init": 1 / 32}},
    # SPR's form of the latent prediction: the Koopman rollout trains the encoder against EMA targets, by a cosine
    "self-predictive": {"policy": {"self_predictive": True}},
    # ... stepping the actor's head too: the LQR's latent held the pole's angular velocity with a linear R^2 of 0.12
    # (probe_latent.py, self-predictive seed 0 at 80k; the encoder's latent 0.28, a 5-NN readout of it 0.79)
    "self-predictive-head": {"policy": {"self_predictive": True, "self_predictive_head": True}},
    # DrQ's averaging: the critic target over K = 2 crops of o_{t+1}, and with it the critic loss over M = 2 crops of o_t
    "drq-k2": {"hyper": {"target_augmentations": 2}},
    "drq-k2-m2": {"hyper": {"target_augmentations": 2, "critic_augmentations": 2}},
    # a second stride-2 convolution: the three later convolutions do a quarter of the work (benchmarks/conv_strides.json)
    "strides-2211": {"features": {"conv_strides": (2, 2, 1, 1)}},
    # ... which pays for the paper's batch of 128 at the default's cost per step
    "strides-2211-batch-128": {"hyper": {"batch_size": 128}, "features": {"conv_strides": (2, 2, 1, 1)}},
    # ... with DrQ's averaging over K = M = 2 crops, at batch 64
    "strides-2211-drq-k2-m2": {"hyper": {"target_augmentations": 2, "critic_augmentations": 2},
                               "features": {"conv_strides": (2, 2, 1, 1)}},
    # contrastive-only (MLP actor, no prediction loss) with the second stride-2 convolution: the contrastive arm's runs
    "contrastive-strides-2211": {"policy": {"controller": "mlp"}, "callback": {"prediction_coef": 0.0},
                                 "features": {"conv_strides": (2, 2, 1, 1)}},
    # contrastive-only on the earlier CPU profile (64-dim latent, one stride-2 convolution): latent-64's comparison arm
    "contrastive-latent-64": {"policy": {"controller": "mlp"}, "callback": {"prediction_coef": 0.0},
                              "features": {"features_dim": 64}},
    # ... with 3-step TD targets (DrQ-v2's n), at no cost per step
    "strides-2211-n-step-3": {"hyper": {"n_step": 3}, "features": {"conv_strides": (2, 2, 1, 1)}},
    # ... and its contrastive-only arm (MLP actor, no prediction loss), with the same 3-step targets
    "contrastive-strides-2211-n-step-3": {"hyper": {"n_step": 3}, "policy": {"controller": "mlp", "self_predictive": False},
                                          "callback": {"prediction_coef": 0.0}, "features": {"conv_strides": (2, 2, 1, 1)}},
    # ... with the actor and temperature stepped every second gradient step (CURL's cadence): 0.96x the step
    "strides-2211-n-step-3-actor-every-2": {"hyper": {"n_step": 3, "actor_update_freq": 2},
                                            "features": {"conv_strides": (2, 2, 1, 1)}},
    # ... with DrQ's averaging over K = M = 2 crops: about 1.5x the step (benchmarks/conv_strides.json)
    "strides-2211-n-step-3-drq-k2-m2": {"hyper": {"n_step": 3, "target_augmentations": 2, "critic_augmentations": 2},
                                        "features": {"conv_strides": (2, 2, 1, 1)}},
    # ... at the paper's 84 px crop from 92 px frames (the CPU profile's +-4 px shift) and batch 128: about 3.4x the step
    "strides-2211-n-step-3-84px-batch-128": {
        "hyper": {"n_step": 3, "batch_size": 128, "env_kwargs": {"height": 92, "width": 92}},
        "features": {"conv_strides": (2, 2, 1, 1), "crop_size": 84}},
    # ... with the SPR-form latent loss, in which the Koopman rollout trains the encoder
    "strides-2211-n-step-3-self-predictive": {"hyper": {"n_step": 3}, "policy": {"self_predictive": True},
                                              "features": {"conv_strides": (2, 2, 1, 1)}},
    # ... with a ReLU hidden layer of 1024 in the actor's head: the LQR's mean, linear in the head's latent, acts on a
    # nonlinear lift of the trunk, as the contrastive arm's MLP actor (two hidden layers of 1024) does
    "strides-2211-n-step-3-lifted-head": {"hyper": {"n_step": 3}, "policy": {"actor_head_arch": [1024]},
                                          "features": {"conv_strides": (2, 2, 1, 1)}},
    # bf16 autocast on every CPU: what the CPU profile's earlier bf16="auto" ran on a CPU with native bf16
    "bf16": {"hyper": {"bf16": True}},
}
#: The hyperparameter files of each profile: (RoboKoop, SB3 SAC).
PROFILES = {"cpu": ("robokoop_cpu.yml", "sac.yml"), "paper": ("robokoop.yml", "sac.yml"),
            "state": ("robokoop_state.yml", "sac_state.yml")}
#: The sample-efficiency comparison: the RoboKoop variants above and SB3 SAC.
COMPARED = [*VARIANTS, "sac", *JOINT_ENCODER_VARIANTS, *SHARED_LATENT_VARIANTS, *LATENT_256_VARIANTS, *SHARED_ABLATIONS]
#: The initialisation ablation, run with the shared-latent actor (see SHARED_LATENT_VARIANTS).
INIT_VARIANTS = {f"init-{mu}-{omega}": {"policy": {"mu_init": mu, "omega_init": omega, "actor_features": "shared",
                                                  "encoder_updates": "joint"}}
                 for mu in ("constant", "learnable") for omega in ("increasing", "random")}
#: Every RoboKoop variant by name, across the groups above.
VARIANT_SPECS = {**VARIANTS, **JOINT_ENCODER_VARIANTS, **SHARED_LATENT_VARIANTS, **LATENT_256_VARIANTS, **INIT_VARIANTS,
                 **LADDER_VARIANTS, **SHARED_ABLATIONS}
#: Variants whose CPU-profile runs were made while that profile's latent was the paper's 256 reals (until
#: ``latent-64`` became its default): on the ``cpu`` profile they pin ``features_dim=256``, as they were run.
CPU_LATENT_256 = {*JOINT_ENCODER_VARIANTS, *SHARED_LATENT_VARIANTS, *LATENT_256_VARIANTS, *INIT_VARIANTS,
                  "n-step-3", "latent-head", "fp32-q-heads", "q-init-10", "per-loss-encoder", "prediction-to-encoder",
                  "latent-std", "orthogonal-init", "curl-update-freq", "dt-range-4", "koopman-lr-1e-4"}
#: CURL's encoder strides, the CPU profile's until its second stride-2 convolution (``strides-2211``) became
#: its default.
CURL_CONV_STRIDES = (2, 1, 1, 1)
#: Variants whose CPU-profile runs were made with those strides: on the ``cpu`` profile they pin them, as they were run.
CPU_EARLIER_STRIDES = {*CPU_LATENT_256, "latent-64", "contrastive-latent-64", "batch-128", "latent-256-dt-1-32",
                       "self-predictive", "self-predictive-head"}
#: Variants whose CPU-profile runs were made with one-step TD targets, the CPU profile's until its 3-step targets
#: (``strides-2211-n-step-3``) became its default: on the ``cpu`` profile they pin ``n_step=1``, as they were run.
CPU_ONE_STEP_TARGETS = {*CPU_EARLIER_STRIDES, "strides-2211", "strides-2211-batch-128", "strides-2211-drq-k2-m2",
                        "contrastive-strides-2211"}
#: Variants whose CPU-profile runs were made without the SPR-form latent loss, the CPU profile's until
#: ``strides-2211-n-step-3-self-predictive`` became its default: on the ``cpu`` profile they pin
#: ``self_predictive=False``, as they were run.
CPU_WITHOUT_SELF_PREDICTION = {*CPU_ONE_STEP_TARGETS, "strides-2211-n-step-3", "strides-2211-n-step-3-actor-every-2"}
#: The arms of each experiment that describe the current defaults: its tables and main figure show these first.
CURRENT_ARMS = {"sample_efficiency": ["robokoop", "contrastive", "sac"], "ladder": ["robokoop", "sac"],
                "init_ablation": list(INIT_VARIANTS), "long_budget": ["robokoop"]}
#: ``long-budget``'s defaults: the default arm's seed 0 to 500k environment steps, evaluated every 50k.
LONG_BUDGET_DEFAULTS = {"env_steps": 500_000, "eval_every": 50_000, "seeds": [0], "variants": ["robokoop"]}
#: The most environment steps between two checkpoints of a run, however far apart its evaluations are: an
#: interrupted run loses at most this much training.
CHECKPOINT_EVERY_ENV_STEPS = 10_000
#: The experiment whose final checkpoint of the same arm and seed a long-budget run starts from, where it is on disk.
LONG_BUDGET_SOURCE = "sample_efficiency"
#: The few ablations drawn beside the default in each experiment's second figure.
ABLATION_FIGURES = {"sample_efficiency": ["robokoop", "latent-64", "batch-128", "self-predictive", "strides-2211-batch-128",
                                         "strides-2211-n-step-3", "strides-2211-n-step-3-drq-k2-m2",
                                         "strides-2211-n-step-3-84px-batch-128"],
                    "ladder": ["robokoop", "self-predictive", "self-predictive-head", "drq-k2", "prediction-to-encoder"],
                    "long_budget": ["robokoop", "bf16", "strides-2211-n-step-3"]}
#: Runs that are the same configuration as another (RoboKoop's default initialisation is constant mu,
#: increasing omega): the same seed gives the same run on CPU, so the other one's results are reused.
SAME_RUN = {("init_ablation", "init-constant-increasing"): ("sample_efficiency", "robokoop-shared"),
            ("ladder", "robokoop"): ("ladder", "per-loss-encoder"),
            ("sample_efficiency", "robokoop"): ("sample_efficiency", "strides-2211-n-step-3-self-predictive"),
            ("sample_efficiency", "contrastive"): ("sample_efficiency", "contrastive-strides-2211-n-step-3"),
            ("long_budget", "robokoop"): ("long_budget", "strides-2211-n-step-3-self-predictive")}


def variant_spec(variant: str) -> dict:
    """What a RoboKoop variant changes: ``hyper`` (algorithm), ``policy``, ``features`` (encoder) and ``callback`` arguments."""
    return VARIANT_SPECS.get(variant, {})


def earlier_cpu_profile_pins(variant: str, profile: str) -> dict:
    """The arguments a variant's CPU-profile runs were made with where that profile's default has changed since
    (``CPU_LATENT_256``, ``CPU_EARLIER_STRIDES``, ``CPU_ONE_STEP_TARGETS``, ``CPU_WITHOUT_SELF_PREDICTION``), as a part
    of a spec (``features``, ``hyper``, ``policy``) without the arguments the variant sets itself; empty on the other
    profiles."""
    if profile != "cpu":
        return {}
    spec = variant_spec(variant)
    pins = {"features": {**({"features_dim": 256} if variant in CPU_LATENT_256 else {}),
                         **({"conv_strides": CURL_CONV_STRIDES} if variant in CPU_EARLIER_STRIDES else {})},
            "hyper": {"n_step": 1} if variant in CPU_ONE_STEP_TARGETS else {},
            "policy": {"self_predictive": False} if variant in CPU_WITHOUT_SELF_PREDICTION else {}}
    pins = {part: {key: value for key, value in values.items() if key not in spec.get(part, {})}
            for part, values in pins.items()}
    return {part: values for part, values in pins.items() if values}


#: Runs on disk made before their configuration had a variant's name: what each was, for the report's tables.
UNNAMED_RUNS = {"robokoop_unbounded_dt": "the first run: dt unbounded, features_dim=256"}


def describe_variant(variant: str, profile: str = "cpu", task: str = "cartpole-swingup") -> str:
    """A variant's own change as ``key=value`` pairs, for the report's tables. A variant run on the profile's current
    default (no ``earlier_cpu_profile_pins``) leaves out what it sets to the profile's own value; one run under an
    earlier default lists its spec whole, as that default's values of its keys are not on record."""
    if variant == "sac":
        return "SB3 SAC"
    if variant in UNNAMED_RUNS:
        return UNNAMED_RUNS[variant]
    spec = variant_spec(variant)
    if not earlier_cpu_profile_pins(variant, profile):
        entry = _load_entry(ROOT / "sb3_robokoop" / "hyperparams" / PROFILES[profile][0], task, profile)
        policy = eval(entry["policy_kwargs"], {"dict": dict})  # the profile's string, as the zoo evaluates it
        profile_values = {"hyper": entry, "policy": policy, "features": policy.get("features_extractor_kwargs", {})}
        spec = {**spec, **{part: _changed(spec.get(part, {}), values) for part, values in profile_values.items()}}
    changes = [f"{key}={value!r}" for part in ("hyper", "policy", "features") for key, value in spec.get(part, {}).items()]
    changes += [f"callback {key}={value!r}" for key, value in spec.get("callback", {}).items()]
    return ", ".join(changes) or "(default)"


def _changed(arguments: dict, profile_arguments: dict) -> dict:
    """The ``arguments`` whose values differ from ``profile_arguments``."""
    return {key: value for key, value in arguments.items() if value != profile_arguments.get(key)}


def describe_pins(variant: str, profile: str = "cpu") -> str:
    """The earlier defaults a variant's runs on ``profile`` keep (``earlier_cpu_profile_pins``) as ``key=value``
    pairs; empty where it was run on the current default."""
    return ", ".join(f"{key}={value!r}" for values in earlier_cpu_profile_pins(variant, profile).values()
                     for key, value in values.items())


def report_commands() -> dict[str, str]:
    """The command that trains and publishes each experiment's runs, as the report names it."""
    return {"sample_efficiency": "python zoo_scripts/experiments.py sample-efficiency --seeds 0 1 2 --threads 1",
            "ladder": "python zoo_scripts/experiments.py ladder --seeds 0 1 2 --threads 1",
            "init_ablation": "python zoo_scripts/experiments.py init-ablation --seeds 0",
            "long_budget": "python zoo_scripts/experiments.py long-budget --seeds 0 --threads 1"}


def env_id(task: str, profile: str = "cpu") -> str:
    """The Gymnasium id of a task: pixels, or the state vector for the ``state`` profile."""
    return f"RoboKoop/{task}{'-state' if profile == 'state' else ''}-v0"


def _load_entry(config: Path, task: str, profile: str = "cpu") -> dict:
    with open(config) as f:
        return copy.deepcopy(yaml.safe_load(f)[env_id(task, profile)])


def _dict_expression(kwargs: dict) -> str:
    """``kwargs`` as the ``dict(...)`` expression the zoo's YAML holds (nested dicts as ``dict(...)`` too)."""
    return "dict(" + ", ".join(f"{k}={_dict_expression(v) if isinstance(v, dict) else repr(v)}" for k, v in kwargs.items()) + ")"


def variant_config(variant: str, task: str, profile: str, out_dir: Path) -> tuple[str, Path]:
    """Write the YAML of one variant (derived from sb3_robokoop/hyperparams/) and return (algo, path)."""
    robokoop_file, sac_file = PROFILES[profile]
    entry = _load_entry(ROOT / "sb3_robokoop" / "hyperparams" / robokoop_file, task, profile)
    if variant == "sac":
        algo, sac = "sac", _load_entry(ROOT / "sb3_robokoop" / "hyperparams" / sac_file, task, profile)
        if profile != "state":  # the crop-sized frames and RoboKoop's batch; the state baseline keeps SB3's defaults
            crop = 64 if profile == "cpu" else 84
            sac.update(env_kwargs={**entry.get("env_kwargs", {}), "height": crop, "width": crop}, batch_size=entry["batch_size"])
        entry = sac
    else:
        algo = "robokoop"
        spec = variant_spec(variant)
        spec = {**spec, **{part: {**pins, **spec.get(part, {})}
                           for part, pins in earlier_cpu_profile_pins(variant, profile).items()}}
        for key, value in spec.get("hyper", {}).items():  # env_kwargs: the variant's keys over the profile's
            entry[key] = {**entry.get(key, {}), **value} if isinstance(value, dict) else value
        if spec.get("policy") or spec.get("features"):
            policy_kwargs = eval(entry["policy_kwargs"], {"dict": dict})  # the profile's string, as the zoo evaluates it
            policy_kwargs.update(spec.get("policy", {}))
            if spec.get("features"):
                policy_kwargs["features_extractor_kwargs"] = {**policy_kwargs.get("features_extractor_kwargs", {}),
                                                              **spec["features"]}
            entry["policy_kwargs"] = _dict_expression(policy_kwargs)
        if spec.get("callback"):
            entry["callback"] = [{"sb3_robokoop.callbacks.AuxiliaryLossCallback": spec["callback"]}]
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{variant}_{task}_{profile}.yml"
    path.write_text(yaml.safe_dump({env_id(task, profile): entry}, sort_keys=True))
    return algo, path


def experiment_runs(experiment: str, task: str, profile: str) -> Path:
    """The folder of an experiment's runs on ``task`` and ``profile``: ``runs/<experiment>/`` for the benchmark task on
    a default profile, else with the task and the profile appended (``runs/<experiment>_<task>/``,
    ``runs/<experiment>_paper/``), so that runs of two tasks or profiles never read as each other's."""
    return RUNS / (experiment + ("" if task == BENCHMARK_TASK else f"_{task}") + profile_suffix(profile))


def profile_suffix(profile: str) -> str:
    """What the names of an experiment's runs and results add for a profile other than the defaults."""
    return "" if profile in DEFAULT_PROFILES else f"_{profile}"


def run_dir(experiment: str, variant: str, seed: int, task: str, profile: str) -> Path:
    return experiment_runs(experiment, task, profile) / variant / f"seed{seed}"


def _zoo_folders(experiment: str, variant: str, seed: int, task: str, profile: str) -> list[Path]:
    """The zoo log folders of one run (``<algo>/<env>_<k>``), in the order the zoo numbered them."""
    folders = [p for p in run_dir(experiment, variant, seed, task, profile).glob("*/*_*")
               if p.is_dir() and p.name.rsplit("_", 1)[1].isdigit()]
    return sorted(folders, key=lambda p: int(p.name.rsplit("_", 1)[1]))


def evaluations(experiment: str, variant: str, seed: int, task: str, profile: str) -> dict[str, np.ndarray] | None:
    """The run's evaluations ``{"timesteps": (E,), "results": (E, episodes)}``, or None before the first.

    A run resumed from its checkpoints (see ``train``) has one zoo folder per part; their
    evaluations are joined, a later part's evaluation replacing an earlier one at the same step.
    """
    by_step: dict[int, np.ndarray] = {}
    source = continued_from(experiment, variant, seed, task, profile)
    if source is not None:  # the run this one continues, up to the checkpoint it started from
        earlier = evaluations(source["experiment"], source["variant"], source["seed"], task, profile)
        if earlier is not None:
            by_step.update({int(t): r for t, r in zip(earlier["timesteps"], earlier["results"]) if t <= source["agent_steps"]})
    for folder in _zoo_folders(experiment, variant, seed, task, profile):
        if (folder / "evaluations.npz").exists():
            data = np.load(folder / "evaluations.npz")
            by_step.update({int(t): r for t, r in zip(data["timesteps"], data["results"])})
    if not by_step:
        return evaluations(*SAME_RUN[experiment, variant], seed, task, profile) if (experiment, variant) in SAME_RUN else None
    steps = sorted(by_step)
    return {"timesteps": np.array(steps), "results": np.stack([by_step[t] for t in steps])}


def continued_from(experiment: str, variant: str, seed: int, task: str, profile: str) -> dict | None:
    """The run this one started from (``experiment``, ``variant``, ``seed`` and its ``agent_steps``), or None."""
    path = run_dir(experiment, variant, seed, task, profile) / "continued_from.json"
    return json.loads(path.read_text()) if path.exists() else None


def start_from_source_checkpoint(experiment: str, variant: str, seed: int, task: str, profile: str, agent_steps: int) -> bool:
    """Copy the final checkpoint of ``LONG_BUDGET_SOURCE``'s run of the same variant and seed into this run's checkpoint
    folder, for the zoo to resume from, if that run finished within ``agent_steps`` and this run has no checkpoint yet.

    Records the source in ``continued_from.json``; returns whether the run starts from it.
    """
    log = run_dir(experiment, variant, seed, task, profile)
    source_log = run_dir(LONG_BUDGET_SOURCE, variant, seed, task, profile)
    manifest_path = source_log / "checkpoints" / "latest.json"
    if (log / "checkpoints" / "latest.json").exists() or not manifest_path.exists():
        return False
    manifest = json.loads(manifest_path.read_text())
    done = evaluations(LONG_BUDGET_SOURCE, variant, seed, task, profile)
    if manifest["num_timesteps"] > agent_steps or done is None or done["timesteps"].max() < manifest["num_timesteps"]:
        return False
    (log / "checkpoints").mkdir(parents=True, exist_ok=True)
    for key in ("model", "replay_buffer", "training_state"):
        shutil.copy2(source_log / "checkpoints" / manifest[key], log / "checkpoints" / manifest[key])
    (log / "continued_from.json").write_text(json.dumps({"experiment": LONG_BUDGET_SOURCE, "variant": variant, "seed": seed,
                                                          "agent_steps": manifest["num_timesteps"]}, indent=1))
    shutil.copy2(manifest_path, log / "checkpoints" / "latest.json")  # last: a copy cut short leaves no manifest
    return True


def train(experiment: str, variant: str, task: str, seed: int, env_steps: int, profile: str, eval_every_env_steps: int,
          eval_episodes: int, threads: int = -1) -> None:
    """Train one run through the zoo unless it already finished; an arm that another run stands for (``SAME_RUN``)
    trains (or resumes) that run."""
    if (experiment, variant) in SAME_RUN:
        print(f"[same run] {experiment}/{variant} is {'/'.join(SAME_RUN[experiment, variant])}")
        return train(*SAME_RUN[experiment, variant], task, seed, env_steps, profile, eval_every_env_steps, eval_episodes, threads)
    repeat = ACTION_REPEAT[task]
    agent_steps = env_steps // repeat
    done = evaluations(experiment, variant, seed, task, profile)
    if done is not None and done["timesteps"].max() >= agent_steps:
        print(f"[skip] {experiment}/{variant}/seed{seed}: finished")
        return
    algo, config = variant_config(variant, task, profile, experiment_runs(experiment, task, profile) / "configs")
    log = run_dir(experiment, variant, seed, task, profile)
    log.mkdir(parents=True, exist_ok=True)
    if experiment == "long_budget" and start_from_source_checkpoint(experiment, variant, seed, task, profile, agent_steps):
        print(f"[continue] {experiment}/{variant}/seed{seed} from {LONG_BUDGET_SOURCE}'s final checkpoint", flush=True)
    # run from the repository root with relative paths, so the logs and configs the zoo writes name no machine's folders
    # (a run outside the repository, as in the tests, keeps its absolute paths)
    cmd = ["python", "zoo_scripts/train.py", "--algo", algo, "--env", env_id(task, profile), "-conf", _shown(config),
           "-n", str(agent_steps), "--seed", str(seed), "-f", _shown(log), "--eval-freq", str(eval_every_env_steps // repeat),
           "--eval-episodes", str(eval_episodes), "-tb", _shown(log / "tb"), "--num-threads", str(threads),
           "--checkpoint-dir", _shown(log / "checkpoints"),
           "--checkpoint-freq", str(min(eval_every_env_steps, CHECKPOINT_EVERY_ENV_STEPS) // repeat)]
    print("[train]", " ".join(cmd), flush=True)
    record_provenance(log, threads, _load_entry(config, task, profile).get("bf16", False))
    with open(log / "train.log", "a") as out:  # an interrupted run resumes exactly from its last checkpoint
        # this Python, relative where it lies inside the repository: the zoo writes its command line into command.txt
        subprocess.run([_shown(Path(sys.executable)), *cmd[1:]], check=True, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)


def current_commit(repository: Path = ROOT) -> str | None:
    """The short hash of ``repository``'s HEAD, None outside a git checkout."""
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repository, capture_output=True, text=True)
    return out.stdout.strip() or None


def record_provenance(log: Path, threads: int, bf16: bool | str = False) -> None:
    """Append to ``<run>/provenance.json`` where this part of the run is trained: commit, CPU, whether it has native
    bf16, the precision the run's ``bf16`` setting gives on it, torch, threads and the machine's load when it starts
    (a resumed run adds one entry per part)."""
    import os

    import torch as th

    from sb3_robokoop.precision import cpu_has_native_bf16, cpu_model_name, resolve_bf16

    path = log / "provenance.json"
    parts = json.loads(path.read_text()) if path.exists() else []
    parts.append({"commit": current_commit(), "cpu": cpu_model_name(), "native_bf16": cpu_has_native_bf16()[0],
                  "bf16": resolve_bf16(bf16, th.device("cpu"))[0],
                  "torch": th.__version__, "threads": threads, "load_1min": round(os.getloadavg()[0], 1)})
    path.write_text(json.dumps(parts, indent=1))


def random_action_return(task: str, episodes: int) -> dict:
    """Mean and std of the return of uniformly random actions over ``episodes`` episodes (seeds 0..episodes-1).

    Measured on the state id: the physics, start states and rewards are the pixel task's, without rendering.
    Cached in benchmarks/random_returns.json.
    """
    import gymnasium as gym

    from sb3_robokoop.envs import register_envs

    cache_path = BENCH / "random_returns.json"
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    key = f"{task}/{episodes}"
    if key not in cache:
        register_envs()
        env = gym.make(env_id(task, "state"))
        env.action_space.seed(0)
        returns = []
        for episode in range(episodes):
            env.reset(seed=episode)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
                total, done = total + reward, terminated or truncated
            returns.append(total)
        cache[key] = {"mean": float(np.mean(returns)), "std": float(np.std(returns)), "episodes": episodes}
        cache_path.write_text(json.dumps(cache, indent=1, sort_keys=True))
    return cache[key]


#: What the ladder reads from each run's TensorBoard log (the mean over the last tenth of the run).
DIAGNOSTICS = ("diagnostics/gain_norm", "diagnostics/b_norm", "koopman/dt", "diagnostics/mean_spread",
               "diagnostics/exploration_std", "koopman/closed_loop_spectral_radius", "koopman/q_mean", "koopman/r_mean",
               "diagnostics/encoder_grad_critic_loss", "diagnostics/encoder_grad_contrastive_loss",
               "diagnostics/encoder_grad_prediction_loss", "diagnostics/trunk_grad_prediction_loss",
               "diagnostics/trunk_grad_contrastive_loss", "diagnostics/trunk_grad_self_predictive_loss",
               "train/self_predictive_loss",
               "diagnostics/actor_latent_spread",
               "diagnostics/critic_latent_spread")


def run_diagnostics(experiment: str, variant: str, seed: int, task: str, profile: str) -> dict[str, float]:
    """The run's diagnostics at the end of training, from its TensorBoard events (empty for SB3 SAC)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values: dict[str, dict[int, float]] = {}
    for events in sorted(run_dir(experiment, variant, seed, task, profile).glob("tb/**/events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in set(DIAGNOSTICS) & set(accumulator.Tags()["scalars"]):
            values.setdefault(tag, {}).update({e.step: e.value for e in accumulator.Scalars(tag)})
    out = {}
    for tag, by_step in values.items():
        steps = sorted(by_step)
        last = steps[int(0.9 * len(steps)):]
        out[tag] = float(np.mean([by_step[t] for t in last]))
    return out


def iqm_with_interval(run_scores, reps: int = 2000, seed: int = 0) -> tuple[float, float | None, float | None]:
    """rliable's interquartile mean of the runs' scores and its 95% stratified-bootstrap interval over runs.

    One score per run (seed): the interval says how much the aggregate could move with other seeds,
    so with one run it is None; with few it is wide, as it should be.
    """
    from rliable import library, metrics

    scores = np.asarray(run_scores, dtype=np.float64).reshape(-1, 1)  # (runs, tasks = 1)
    point = float(metrics.aggregate_iqm(scores))
    if len(scores) < 2:
        return point, None, None
    np.random.seed(seed)  # arch's bootstrap draws from NumPy's global generator: a fixed seed, a fixed table
    _, intervals = library.get_interval_estimates({"run": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
    low, high = intervals["run"][:, 0]
    return point, float(low), float(high)


def paired_curve_mean_difference(first: dict, second: dict, budget: int) -> tuple[list[int], float, float | None]:
    """The seeds that both arms ran to ``budget``, the mean over them of the first arm's curve mean minus the
    second's (each curve's mean over its evaluations: the area under it), and the standard error of that mean
    difference (the sample std of the per-seed differences over sqrt(n); None below two seeds)."""
    def curve_means(row: dict) -> dict[int, float]:
        return {seed: float(np.mean(curve["mean_return"])) for seed, curve in zip(row["seeds"], row["curves"])
                if curve["env_steps"][-1] >= budget}

    a, b = curve_means(first), curve_means(second)
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return [], float("nan"), None
    differences = np.array([a[seed] - b[seed] for seed in seeds])
    error = float(differences.std(ddof=1) / np.sqrt(len(seeds))) if len(seeds) > 1 else None
    return seeds, float(differences.mean()), error


def collect(experiment: str, variants: list[str], seeds: list[int], task: str, profile: str) -> dict:
    """Learning curves and final scores of every finished (or partial) run."""
    repeat, out = ACTION_REPEAT[task], {}
    for variant in variants:
        curves, finals, seeds_found, episode_stds = [], [], [], []
        for seed in seeds:
            data = evaluations(experiment, variant, seed, task, profile)
            if data is None:
                continue
            curve = {"env_steps": (data["timesteps"] * repeat).tolist(), "mean_return": data["results"].mean(1).tolist()}
            source = continued_from(*SAME_RUN.get((experiment, variant), (experiment, variant)), seed, task, profile)
            if source is not None:  # its points up to there are the run it continues
                curve["continues_from_env_steps"] = source["agent_steps"] * repeat
            curves.append(curve)
            finals.append(float(data["results"][-1].mean()))
            episode_stds.append(float(data["results"][-1].std()))
            seeds_found.append(seed)
        if seeds_found:
            if experiment == "ladder":
                diagnostics = [run_diagnostics(experiment, variant, seed, task, profile) for seed in seeds_found]
                tags = sorted(set.intersection(*(set(d) for d in diagnostics)))
                extra = {"diagnostics": {tag: float(np.mean([d[tag] for d in diagnostics])) for tag in tags}}
            else:
                extra = {}
            point, low, high = iqm_with_interval(finals)
            curve_mean = float(np.mean([np.mean(c["mean_return"]) for c in curves]))  # the area under the learning curve
            out[variant] = {**extra, "seeds": seeds_found, "curves": curves, "final_mean": float(np.mean(finals)),
                            "curve_mean": curve_mean,
                            "final_std": float(np.std(finals)), "final_iqm": point, "final_iqm_ci95": [low, high],
                            "final_episode_std": float(np.mean(episode_stds)),
                            "final_env_steps": [c["env_steps"][-1] for c in curves]}
    return out


def plot_curves(results: dict, reference: dict[str, float], path: Path, title: str) -> None:
    """Mean learning curve of each variant with its spread over seeds; the paper's returns as horizontal lines."""
    from sb3_robokoop.plots import curves_figure

    curves = {}
    for variant, row in results.items():  # seeds still training end early: NaN past their last evaluation
        x = np.array(sorted(set().union(*(c["env_steps"] for c in row["curves"]))))
        y = np.full((len(row["curves"]), len(x)), np.nan)
        for seed_row, c in zip(y, row["curves"]):
            seed_row[np.searchsorted(x, c["env_steps"])] = c["mean_return"]
        curves[variant] = (x, y)
    fig = curves_figure(curves, "environment steps", "evaluation return (10 episodes)", title, reference)
    fig.savefig(path, dpi=110)


def cmd_sample_efficiency(args, experiment="sample_efficiency", planned=None) -> None:
    """Train the runs of ``args.variants`` x ``args.seeds``; publish ``planned`` (default: the same variants)."""
    for seed in args.seeds:
        for variant in args.variants:
            train(experiment, variant, args.env, seed, args.env_steps, args.profile, args.eval_every, args.eval_episodes,
                  args.threads)
            summarise(experiment, planned or args.variants, args)  # publish after every finished run


def summarise(experiment: str, variants: list[str], args) -> None:
    """Publish every run found under ``experiment_runs(experiment, args.env, args.profile)`` (the current arms and the
    planned variants first, then any others in the order this module defines them), over every seed found there besides
    ``args.seeds``: a run of one variant and seed republishes them all."""
    runs = experiment_runs(experiment, args.env, args.profile)
    found = sorted(p.name for p in runs.glob("*") if p.is_dir() and p.name != "configs")
    listed = list(dict.fromkeys([*CURRENT_ARMS.get(experiment, []), *variants]))
    seeds = sorted({*args.seeds, *(int(p.name[4:]) for p in runs.glob("*/seed*") if p.name[4:].isdigit())})
    order = {variant: rank for rank, variant in enumerate([*COMPARED, *LADDER_VARIANTS, *INIT_VARIANTS])}  # as defined
    others = sorted((v for v in found if v not in listed), key=lambda v: (order.get(v, len(order)), v))
    results = collect(experiment, listed + others, seeds, args.env, args.profile)
    report = {"task": args.env, "profile": args.profile, "env_steps": args.env_steps, "eval_every_env_steps": args.eval_every,
              "eval_episodes": args.eval_episodes, "seeds_planned": args.seeds, "results": results,
              "paper": PAPER_REFERENCE[experiment][0].get(args.env, {}), "paper_source": PAPER_REFERENCE[experiment][1],
              "published": {"sample_efficiency": PUBLISHED_100K, "long_budget": PUBLISHED_500K}.get(experiment, {}).get(args.env, {}),
              "same_run": {variant: "/".join(SAME_RUN[experiment, variant]) for variant in results
                           if (experiment, variant) in SAME_RUN},
              "random_return": random_action_return(args.env, args.eval_episodes)}
    name = f"_{args.env}{profile_suffix(args.profile)}"
    (BENCH / f"{experiment}{name}.json").write_text(json.dumps(report, indent=1))
    if results:
        reference = {name: mean for name, (mean, _) in {**report["paper"], **report["published"]}.items()}
        reference["random actions"] = report["random_return"]["mean"]
        profile_note = "" if args.profile in DEFAULT_PROFILES else f", {args.profile} profile"
        title = f"{args.env}{profile_note}: {experiment.replace('_', ' ')}"
        current = {v: results[v] for v in CURRENT_ARMS[experiment] if v in results}
        if current:
            plot_curves(current, reference, BENCH / f"{experiment}{name}.png", f"{title}, current arms")
        ablations = {v: results[v] for v in ABLATION_FIGURES.get(experiment, []) if v in results}
        if len(ablations) > 1:
            plot_curves(ablations, {"random actions": reference["random actions"]},
                        BENCH / f"{experiment}_ablations{name}.png", f"{title}, ablations")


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
    summarise("init_ablation", list(INIT_VARIANTS), args)
    if experiment_runs("long_budget", args.env, args.profile).exists():
        summarise("long_budget", CURRENT_ARMS["long_budget"], argparse.Namespace(**{**vars(args), **LONG_BUDGET_DEFAULTS}))
    if experiment_runs("ladder", args.env, "state").exists():
        summarise("ladder", ["sac", *LADDER_VARIANTS], argparse.Namespace(**{**vars(args), "profile": "state"}))


def final_model(experiment: str, variant: str, seed: int, task: str, profile: str) -> Path | None:
    """The model the run's last part saved when it finished (the zoo names it after its log folder's env); without
    one, that of the run standing for the arm (``SAME_RUN``), as ``evaluations`` does."""
    finals = [folder / f"{folder.name.rsplit('_', 1)[0]}.zip" for folder in _zoo_folders(experiment, variant, seed, task, profile)]
    finals = [p for p in finals if p.exists()]
    if not finals and (experiment, variant) in SAME_RUN:
        return final_model(*SAME_RUN[experiment, variant], seed, task, profile)
    return finals[-1] if finals else None


def load_trained(variant: str, path: Path):
    """A run's saved model: SB3 SAC for ``sac``, RoboKoop for every other variant."""
    from stable_baselines3 import SAC

    from sb3_robokoop import RoboKoop

    return (SAC if variant == "sac" else RoboKoop).load(path, device="cpu")


def _shown(path: Path) -> str:
    """A file as the result files name it: relative to the repository when inside it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def cmd_eigenspectrum(args) -> None:
    from sb3_robokoop import RoboKoop
    from sb3_robokoop.koopman import SpectralKoopman
    from sb3_robokoop.plots import eigenvalue_figure

    eigen, summary = {}, {}

    def add(label: str, values: np.ndarray, source: str) -> None:
        eigen[label] = values
        summary[label] = {"n": len(values), "mean_real": float(values.real.mean()),
                          "fraction_negative_real": float((values.real < 0).mean()), "max_abs": float(np.abs(values).max()),
                          "model": source}

    learned = []  # (label, eigenvalues, model file) of every finished model
    for variant in ("robokoop", "dense", "robokoop-shared", "dense-shared"):
        for seed in args.seeds:
            path = final_model("sample_efficiency", variant, seed, BENCHMARK_TASK, "cpu")
            if path is None:
                continue
            values = RoboKoop.load(path, device="cpu").policy.actor.dynamics.discrete_eigenvalues()
            if not variant.startswith("dense"):
                values = np.concatenate([values, values.conj()])  # one eigenvalue per complex mode, and its conjugate
            learned.append((f"{variant} seed {seed}", values, _shown(path)))
    if not learned:
        print("no trained robokoop/dense models under benchmarks/runs/sample_efficiency yet")
        return
    for n_modes in sorted({len(values) // 2 for _, values, _ in learned}):  # each latent size's start, drawn first
        start = SpectralKoopman(n_modes, 1).discrete_eigenvalues()
        add(f"initialisation, {n_modes} modes", np.concatenate([start, start.conj()]),
            f"SpectralKoopman({n_modes}, 1): mu = -0.2, omega_j = j pi, dt = 1/{n_modes}")
    for entry in learned:
        add(*entry)
    eigenvalue_figure(eigen, title="learned discrete Koopman eigenvalues").savefig(BENCH / "eigenspectrum.png", dpi=110)
    (BENCH / "eigenspectrum.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


PERTURBATIONS = {
    "gaussian_noise_std": [0.0, 0.05, 0.1, 0.2, 0.3],
    "rain_density": ["none", "low", "medium", "high"],
    "camera_jerk": ["none", "low", "medium", "high"],
    "external_force_p": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25],
}


def perturbed_env(task: str, kind: str, level, size: int, seed: int, env_kwargs: dict | None = None):
    """The evaluation env of ``task`` at one ``level`` of one perturbation ``kind`` (level 0 or "none": no wrapper), its
    frames ``size`` px and otherwise drawn with ``env_kwargs`` (a run's own, such as its shadow map), 3 frames stacked."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_robokoop.envs import CameraJerk, ExternalForce, GaussianPixelNoise, Rain, make_dmc

    def wrap(env):
        if kind == "gaussian_noise_std" and level > 0:
            return GaussianPixelNoise(env, std=level)
        if kind == "rain_density" and level != "none":
            return Rain(env, density=level)
        if kind == "camera_jerk" and level != "none":
            return CameraJerk(env, level=level)
        if kind == "external_force_p" and level > 0:
            return ExternalForce(env, p=level)
        return env

    frames = {**(env_kwargs or {}), "height": size, "width": size}
    return VecFrameStack(make_vec_env(lambda: make_dmc(task, **frames), n_envs=1, seed=seed, wrapper_class=wrap), 3)


def run_env_kwargs(variant: str, task: str, profile: str) -> dict:
    """The ``env_kwargs`` a variant's runs train with (its YAML entry), for evaluation on the frames it learned from."""
    import tempfile

    with tempfile.TemporaryDirectory() as folder:  # the entry as variant_config writes it, without touching the runs
        _, config = variant_config(variant, task, profile, Path(folder))
        return _load_entry(config, task, profile).get("env_kwargs", {})


#: The robustness protocol's frames: drawn with each run's own ``env_kwargs`` (results without this mark were drawn
#: with dm-control's default shadow map and are measured again).
FRAMES_AS_TRAINED = "the run's env_kwargs"


def robustness_label(experiment: str, variant: str, profile: str) -> str:
    """How the robustness tables name a model: its arm, the budget where it is not the 100k one, and the profile where
    it is not a default one."""
    notes = ([] if experiment == "sample_efficiency" else [f"{LONG_BUDGET_DEFAULTS['env_steps'] // 1000}k"]) + (
        [] if profile in DEFAULT_PROFILES else [f"{profile} profile"])
    return f"{variant} ({', '.join(notes)})" if notes else variant


def cmd_robustness(args) -> None:
    """Evaluate the final model of each variant and seed of ``--models-from`` at every level of every perturbation."""
    from stable_baselines3.common.evaluation import evaluate_policy

    out = BENCH / f"robustness_{args.env}.json"
    previous = json.loads(out.read_text()) if out.exists() else {}
    same_protocol = (previous.get("episodes") == args.episodes and previous.get("levels") == json.loads(json.dumps(PERTURBATIONS))
                     and previous.get("frames") == FRAMES_AS_TRAINED)
    # Evaluation is deterministic (fixed env seeds, deterministic actions): a model evaluated before under the same
    # protocol keeps its scores, so adding one model does not re-evaluate the others.
    # A model no longer on disk keeps the scores it was measured at; one trained again is measured again.
    per_model = {key: entry for key, entry in previous.get("per_model", {}).items()
                 if same_protocol and (not (ROOT / entry["model"]).exists()
                                       or (ROOT / entry["model"]).stat().st_size == entry["bytes"])}
    experiment = args.models_from.replace("-", "_")
    for variant in args.variants:
        for seed in args.seeds:
            path = final_model(experiment, variant, seed, args.env, args.profile)
            key = f"{robustness_label(experiment, variant, args.profile)}/seed{seed}"
            if path is None or (key in per_model and per_model[key]["model"] == _shown(path)):
                continue
            model = load_trained(variant, path)
            size = model.observation_space.shape[-1]
            env_kwargs = run_env_kwargs(variant, args.env, args.profile)
            scores = {}
            for kind, levels in PERTURBATIONS.items():
                scores[kind] = []
                for level in levels:
                    env = perturbed_env(args.env, kind, level, size, seed=1000 + seed, env_kwargs=env_kwargs)
                    mean, _ = evaluate_policy(model, env, n_eval_episodes=args.episodes, deterministic=True)
                    scores[kind].append(float(mean))
                    env.close()
                print(variant, seed, kind, scores[kind], flush=True)
            per_model[key] = {"model": _shown(path), "bytes": path.stat().st_size, "scores": scores}
    results: dict = {kind: {} for kind in PERTURBATIONS}
    for key, entry in sorted(per_model.items()):
        for kind in PERTURBATIONS:
            results[kind].setdefault(key.split("/")[0], []).append(entry["scores"][kind])
    out.write_text(json.dumps({"levels": PERTURBATIONS, "results": results, "episodes": args.episodes,
                               "frames": FRAMES_AS_TRAINED, "per_model": per_model}, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PERTURBATIONS), figsize=(4 * len(PERTURBATIONS), 3.6))
    for ax, (kind, levels) in zip(axes, PERTURBATIONS.items()):
        for variant, runs in results[kind].items():
            runs = np.array(runs)
            ax.errorbar(range(len(levels)), runs.mean(0), yerr=runs.std(0) if len(runs) > 1 else None, marker="o",
                        label=f"{variant} ({len(runs)} seed{'s' if len(runs) > 1 else ''})", capsize=3)
        ax.set_xticks(range(len(levels)), [str(v) for v in levels])
        ax.set(title=kind.replace("_", " "), ylabel="return", xlabel="level")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(BENCH / f"robustness_{args.env}.png", dpi=110)


def cmd_report(args) -> None:
    from zoo_scripts.benchmarks_md import write_benchmarks_md

    write_benchmarks_md()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("sample-efficiency", "long-budget", "init-ablation", "ladder", "eigenspectrum", "robustness", "report",
                 "summary"):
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
        p.add_argument("--episodes", type=int, default=10, help="robustness: episodes per perturbation level")
        p.add_argument("--models-from", default="sample-efficiency", choices=["sample-efficiency", "long-budget"],
                       help="robustness: the experiment whose final models are evaluated")
        p.add_argument("--threads", type=int, default=-1,
                       help="torch threads per training run (-1: torch's default). On a 2-core machine two runs at 1 thread "
                            "each finish sooner than the same two runs one after the other at 2 threads")
        if name == "long-budget":
            p.set_defaults(**LONG_BUDGET_DEFAULTS)
    args = parser.parse_args(argv)
    {"sample-efficiency": cmd_sample_efficiency, "long-budget": cmd_long_budget, "init-ablation": cmd_init_ablation, "ladder": cmd_ladder,
     "eigenspectrum": cmd_eigenspectrum,
     "robustness": cmd_robustness, "report": cmd_report,
     "summary": cmd_summary}[args.command](args)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
