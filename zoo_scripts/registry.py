"""The experiments' registry: each task's action repeat, the published numbers, the profiles, every arm (variant) by
name with what it changes, and the YAML entry each arm trains with.

A variant is a spec of ``hyper`` (algorithm), ``policy``, ``features`` (encoder) and ``callback`` arguments laid over a
profile's entry in ``sb3_robokoop/hyperparams/``. Runs made under an earlier default keep that default through
``earlier_cpu_profile_pins``, so that every published number keeps the configuration that made it.
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

from zoo_scripts import paths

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
    # the SPR-form loss predicting each latent's change from o_t, in which what never moves within an episode cancels
    # (self_predictive is on in the CPU profile already; on the state ladder this turns it on)
    "self-predictive-change": {"policy": {"self_predictive": True, "self_predictive_target": "change"}},
    # CURL's and DrQ's cheetah-run learning rate (1e-3 on their other tasks), for the actor, critic and encoder
    "lr-2e-4": {"hyper": {"learning_rate": 2e-4}},
    # the SPR-form loss stepping the encoder a quarter as far as the critic and the contrastive loss do: on reacher,
    # cheetah and ball_in_cup the full step held the contrastive loss 2-6x above the runs without it
    "self-predictive-encoder-lr-0.25": {"policy": {"self_predictive": True, "self_predictive_encoder_lr_scale": 0.25}},
    # pink exploration noise (Eberhard et al., 2023): the rollout's Gaussian noise correlated over each episode, where
    # ball_in_cup's seed 1 found no catch in 7.5k agent steps of white noise around a mean near 0
    "pink-noise": {"hyper": {"exploration_noise_color": 1.0}},
    # the SPR-form loss through a transition of its own (SPR's residual MLP, trained by that loss) rather than the
    # Koopman model, which L_pred still fits for the LQR: on reacher the same loss through an MLP transition with the
    # MLP actor (spr-mlp) scored 683.6 and 272.9 on seeds 0 and 1 where the default scored 110.5 and 201.1
    "self-predictive-mlp-transition": {"policy": {"self_predictive": True, "self_predictive_transition": "mlp"}},
    # ... with a ReLU hidden layer of 1024 in the actor's head: with that transition the encoder held reacher's arm again
    # (probe_latent.py), but the LQR's mean is linear in the head's latent, and reacher's pointing needs products of
    # angle features that the MLP actor forms
    "self-predictive-mlp-transition-lifted-head": {"policy": {"self_predictive": True, "self_predictive_transition": "mlp",
                                                             "actor_head_arch": [1024]}},
    # the control embedding read per step, B near unit scale: under "continuous" (B about dt L) the LQR's per-action
    # gain at init falls with the action dimension (0.56, 0.42, 0.24 for 1, 2, 6 actions; about 1.07 for each per
    # step), and an Adam step moves B dt times less than it moves a linear layer
    "control-per-step": {"policy": {"control": "per_step"}},
    # the control embedding's init at +-1 for every action count (1/sqrt(m) by default): each action's LQR gain starts
    # where a one-action task's does (cartpole's init is unchanged), with B still about dt L
    "control-bound-1": {"policy": {"control_bound": 1.0}},
    # a learned constant added to the LQR's control (LQR tracking's reference control): the MLP actor's last layer has
    # a bias for the batch's common action, the LQR mean only its head's output; on ball_in_cup's seed 1 at 2k agent
    # steps it centred the mean but left the head's latent as narrow (docs/diagnostics.md)
    "feedforward-control": {"policy": {"feedforward_control": True}},
    # the actor's head centres the trunk features on the batch's mean before its Linear: their shared mean, mapped to one
    # vector for every frame, otherwise outweighs the frames' differences before the LayerNorm (docs/diagnostics.md)
    "actor-head-centring": {"policy": {"actor_head_centring": True}},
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
CURRENT_ARMS = {"sample_efficiency": ["robokoop", "contrastive", "spr-mlp", "sac"], "ladder": ["robokoop", "sac"],
                "init_ablation": list(INIT_VARIANTS), "long_budget": ["robokoop"]}
#: ``long-budget``'s defaults: the default arm's seed 0 to 500k environment steps, evaluated every 50k.
LONG_BUDGET_DEFAULTS = {"env_steps": 500_000, "eval_every": 50_000, "seeds": [0], "variants": ["robokoop"]}
#: The few ablations drawn beside the default in each experiment's second figure.
ABLATION_FIGURES = {"sample_efficiency": ["robokoop", "latent-64", "batch-128", "self-predictive", "strides-2211-batch-128",
                                         "strides-2211-n-step-3", "strides-2211-n-step-3-drq-k2-m2",
                                         "strides-2211-n-step-3-84px-batch-128", "self-predictive-change",
                                         "self-predictive-encoder-lr-0.25"],
                    "ladder": ["robokoop", "self-predictive", "self-predictive-head", "drq-k2", "prediction-to-encoder",
                               "self-predictive-change"],
                    "long_budget": ["robokoop", "bf16", "strides-2211-n-step-3"]}
#: Runs that are the same configuration as another (RoboKoop's default initialisation is constant mu,
#: increasing omega): the same seed gives the same run on CPU, so the other one's results are reused.
SAME_RUN = {("init_ablation", "init-constant-increasing"): ("sample_efficiency", "robokoop-shared"),
            ("ladder", "robokoop"): ("ladder", "per-loss-encoder"),
            ("sample_efficiency", "robokoop"): ("sample_efficiency", "strides-2211-n-step-3-self-predictive"),
            ("sample_efficiency", "contrastive"): ("sample_efficiency", "contrastive-strides-2211-n-step-3"),
            ("long_budget", "robokoop"): ("long_budget", "strides-2211-n-step-3-self-predictive")}
#: On a task whose entry in the CPU profile sets a value of its own (cheetah-run's learning rate), the run that stands
#: for an arm there in place of SAME_RUN's.
TASK_SAME_RUN = {("sample_efficiency", "robokoop", "cheetah-run"): ("sample_efficiency", "lr-2e-4")}
#: What a variant's CPU-profile runs on one task were made with before that task's entry set a value of its own.
TASK_EARLIER_PINS = {("cheetah-run", "strides-2211-n-step-3-self-predictive"): {"hyper": {"learning_rate": 1e-3}}}


def same_run(experiment: str, variant: str, task: str) -> tuple[str, str] | None:
    """The ``(experiment, variant)`` whose runs stand for ``variant`` of ``experiment`` on ``task``, or None."""
    return TASK_SAME_RUN.get((experiment, variant, task), SAME_RUN.get((experiment, variant)))


def variant_spec(variant: str) -> dict:
    """What a RoboKoop variant changes: ``hyper`` (algorithm), ``policy``, ``features`` (encoder) and ``callback`` arguments."""
    return VARIANT_SPECS.get(variant, {})


def earlier_cpu_profile_pins(variant: str, profile: str, task: str = BENCHMARK_TASK) -> dict:
    """The arguments a variant's CPU-profile runs on ``task`` were made with where that profile's default, or the
    task's entry, has changed since (``CPU_LATENT_256``, ``CPU_EARLIER_STRIDES``, ``CPU_ONE_STEP_TARGETS``,
    ``CPU_WITHOUT_SELF_PREDICTION``, ``TASK_EARLIER_PINS``), as a part of a spec (``features``, ``hyper``, ``policy``)
    without the arguments the variant sets itself; empty on the other profiles."""
    if profile != "cpu":
        return {}
    spec, on_task = variant_spec(variant), TASK_EARLIER_PINS.get((task, variant), {})
    pins = {"features": {**({"features_dim": 256} if variant in CPU_LATENT_256 else {}),
                         **({"conv_strides": CURL_CONV_STRIDES} if variant in CPU_EARLIER_STRIDES else {})},
            "hyper": {"n_step": 1} if variant in CPU_ONE_STEP_TARGETS else {},
            "policy": {"self_predictive": False} if variant in CPU_WITHOUT_SELF_PREDICTION else {}}
    pins = {part: {**values, **on_task.get(part, {})} for part, values in pins.items()}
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
    if not earlier_cpu_profile_pins(variant, profile, task):
        entry = load_entry(paths.ROOT / "sb3_robokoop" / "hyperparams" / PROFILES[profile][0], task, profile)
        policy = eval(entry["policy_kwargs"], {"dict": dict})  # the profile's string, as the zoo evaluates it
        profile_values = {"hyper": entry, "policy": policy, "features": policy.get("features_extractor_kwargs", {})}
        spec = {**spec, **{part: _changed(spec.get(part, {}), values) for part, values in profile_values.items()}}
    changes = [f"{key}={value!r}" for part in ("hyper", "policy", "features") for key, value in spec.get(part, {}).items()]
    changes += [f"callback {key}={value!r}" for key, value in spec.get("callback", {}).items()]
    return ", ".join(changes) or "(default)"


def _changed(arguments: dict, profile_arguments: dict) -> dict:
    """The ``arguments`` whose values differ from ``profile_arguments``."""
    return {key: value for key, value in arguments.items() if value != profile_arguments.get(key)}


def describe_pins(variant: str, profile: str = "cpu", task: str = BENCHMARK_TASK) -> str:
    """The earlier defaults a variant's runs on ``profile`` and ``task`` keep (``earlier_cpu_profile_pins``) as
    ``key=value`` pairs; empty where it was run on the current default."""
    return ", ".join(f"{key}={value!r}" for values in earlier_cpu_profile_pins(variant, profile, task).values()
                     for key, value in values.items())


def pins_note(variant: str, profile: str = "cpu", task: str = BENCHMARK_TASK) -> str:
    """``" (earlier default kept: <describe_pins>)"`` after a variant's name or title; empty without pins."""
    pins = describe_pins(variant, profile, task)
    return f" (earlier default kept: {pins})" if pins else ""


def report_commands() -> dict[str, list[str]]:
    """The commands that train and publish exactly the runs of each experiment's table of current arms, as the report
    names them (an ablation of the archive adds ``--variants <its name>``)."""
    experiments = "python zoo_scripts/experiments.py"
    return {"sample_efficiency": [f"{experiments} sample-efficiency --variants robokoop contrastive spr-mlp --seeds 0 1 2 3 4 --jobs 2",
                                  f"{experiments} sample-efficiency --variants sac --seeds 0"],
            "ladder": [f"{experiments} ladder --variants robokoop sac --seeds 0 1 2 --jobs 2"],
            "init_ablation": [f"{experiments} init-ablation --seeds 0 --jobs 2"],
            "long_budget": [f"{experiments} long-budget --seeds 0 --threads 1"]}


def env_id(task: str, profile: str = "cpu") -> str:
    """The Gymnasium id of a task: pixels, or the state vector for the ``state`` profile."""
    return f"RoboKoop/{task}{'-state' if profile == 'state' else ''}-v0"


def load_entry(config: Path, task: str, profile: str = "cpu") -> dict:
    """The entry of a task's env id in a zoo hyperparameter file."""
    with open(config) as f:
        return copy.deepcopy(yaml.safe_load(f)[env_id(task, profile)])


def _dict_expression(kwargs: dict) -> str:
    """``kwargs`` as the ``dict(...)`` expression the zoo's YAML holds (nested dicts as ``dict(...)`` too)."""
    return "dict(" + ", ".join(f"{k}={_dict_expression(v) if isinstance(v, dict) else repr(v)}" for k, v in kwargs.items()) + ")"


def variant_config(variant: str, task: str, profile: str, out_dir: Path) -> tuple[str, Path]:
    """Write the YAML of one variant (derived from sb3_robokoop/hyperparams/) and return (algo, path)."""
    robokoop_file, sac_file = PROFILES[profile]
    entry = load_entry(paths.ROOT / "sb3_robokoop" / "hyperparams" / robokoop_file, task, profile)
    if variant == "sac":
        algo, sac = "sac", load_entry(paths.ROOT / "sb3_robokoop" / "hyperparams" / sac_file, task, profile)
        if profile != "state":  # the crop-sized frames and RoboKoop's batch; the state baseline keeps SB3's defaults
            crop = 64 if profile == "cpu" else 84
            sac.update(env_kwargs={**entry.get("env_kwargs", {}), "height": crop, "width": crop}, batch_size=entry["batch_size"])
        entry = sac
    else:
        algo = "robokoop"
        spec = variant_spec(variant)
        spec = {**spec, **{part: {**pins, **spec.get(part, {})}
                           for part, pins in earlier_cpu_profile_pins(variant, profile, task).items()}}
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


