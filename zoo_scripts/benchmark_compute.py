"""Compute benchmarks, measured side by side in one run (medians of repeats, and ratios).

    python zoo_scripts/benchmark_compute.py [--repeats 15] [--quick]
    python zoo_scripts/benchmark_compute.py --precision [--repeats 7]   # only 5., for this CPU's table
    python zoo_scripts/benchmark_compute.py --step-parts [--repeats 15]  # only 6.
    python zoo_scripts/benchmark_compute.py --allocator [--repeats 5]    # only 7.
    python zoo_scripts/benchmark_compute.py --cadence [--repeats 9]      # only 8.
    python zoo_scripts/benchmark_compute.py --strides [--repeats 9]      # only 9.
    python zoo_scripts/benchmark_compute.py --render [--repeats 15]      # only 10.
    python zoo_scripts/benchmark_compute.py --relu [--repeats 15]        # only 11.
    python zoo_scripts/benchmark_compute.py --parts [--threads 1]        # only 12.
    python zoo_scripts/benchmark_compute.py --routes [--threads 1]       # only 13.

1. one full RoboKoop gradient step against a CURL-style contrastive-only SAC step with the
   same encoder, image size and batch, and against SB3 SAC "CnnPolicy", at the paper's
   configuration (100 -> 84 px, batch 128, fp32) and at the CPU profile (72 -> 64, batch 64, fp32);
2. latent prediction cost for horizons 5..512: spectral (Vandermonde, FFT), dense Koopman,
   MLP, GRU and Transformer dynamics of the same width: multiply-accumulates and wall time;
3. replay memory per transition and sampling time against SB3's ReplayBuffer;
4. environment throughput of DMCPixels against raw dm-control physics + render;
5. the CPU profile's step in fp32 and bf16, with and without channels_last, side by side,
   with the CPU's model name and whether it computes bf16 natively: which is fastest here;
6. the parts of an agent step that a cheaper form replaced, each against the form it replaced,
   interleaved: the target networks' EMA (SB3's ``polyak_update`` vs ``soft_update``), the
   actor's backward pass (every leaf vs the actor's parameters only), and a 72 px frame
   (dm-control's 2048 px shadow map vs ``shadow_size=1024``);
7. the CPU profile's step with glibc's default allocator against ``retain_freed_memory``: one child
   process each, run side by side so that the machine's load falls on both, CPU time, page faults
   and wall time per step;
8. other forms of the CPU profile's step against the default, interleaved: the one-step target it
   replaced, the actor and the temperature every second step, and the prediction loss on an eighth of the batch;
9. the CPU profile's step with a second stride-2 convolution (``conv_strides=(2, 2, 1, 1)``) against
   CURL's strides, at batch 64 and 128, with DrQ's K = M = 2 crops and at the paper's 84 px crop, interleaved: what a
   cheaper encoder pays for;
10. a pixel observation drawn by dm-control's ``physics.render`` (a new camera and scene per call) against
   ``DMCPixels``' one camera for every frame, at the CPU profile's 72 px and the paper's 100 px, interleaved;
11. the CPU profile's gradient step with the encoders' ReLUs in place (the default) against out of place, interleaved;
12. the CPU profile's agent step as a budget: the seconds and FLOPs of each part of the gradient step, the action
   selection, the env step and evaluation, against this machine's fp32 matmul and convolution rates at the step's
   shapes (``step_budget_report``);
13. routes to a cheaper step, each beside today's form: fused conv+ReLU passes, ``torch.compile``, a batched VJP for
   the per-loss encoder gradients, a foreach EMA (``step_budget_report.step_routes``).

Writes benchmarks/compute.json, benchmarks/compute.md and benchmarks/prediction_cost.png;
``--precision`` writes benchmarks/precision/<cpu>.json, one file per CPU it has run on;
``--step-parts`` writes benchmarks/step_parts.json; ``--allocator`` benchmarks/allocator.json; ``--cadence``
benchmarks/step_cadence.json; ``--strides`` benchmarks/conv_strides.json; ``--render`` benchmarks/render.json;
``--relu`` benchmarks/relu_inplace.json; ``--parts`` benchmarks/step_budget_<threads>t.json and ``.md``; ``--routes``
benchmarks/step_routes_<threads>t.json.
No number is asserted anywhere: this script prints what it measures.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import resource
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecFrameStack, VecTransposeImage
from torch import nn

from sb3_robokoop import RoboKoop
from sb3_robokoop.allocator import retain_freed_memory
from sb3_robokoop.buffers import SequenceReplayBuffer
from sb3_robokoop.envs import DMCPixels
from sb3_robokoop.koopman import DenseKoopman, SpectralKoopman
from sb3_robokoop.precision import cpu_has_native_bf16, cpu_model_name
from sb3_robokoop.robokoop.robokoop import soft_update

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from zoo_scripts import step_budget_report
from zoo_scripts.timing import interleaved_medians, median_time

OUT = Path(__file__).resolve().parent.parent / "benchmarks"
#: The CPU profile's step as it trains: float32, channels_last convolutions (``--precision`` times bf16 beside it).
CPU_PROFILE = "CPU profile (72->64 px, batch 64, fp32)"
CONFIGS = {
    "paper (100->84 px, batch 128, fp32)": dict(size=100, crop=84, batch=128, bf16=False, channels_last=False, fraction=0.25,
                                                features=256),
    "paper, prediction on the whole batch": dict(size=100, crop=84, batch=128, bf16=False, channels_last=False, fraction=1.0,
                                                 features=256),
    CPU_PROFILE: dict(size=72, crop=64, batch=64, bf16=False, channels_last=True, fraction=0.25, features=64,
                      strides=(2, 2, 1, 1), n_step=3, policy=dict(self_predictive=True)),
}


def training_env(seed: int = 0):
    """Pixel cartpole as the CPU profile trains on it (72 px, 1024 px shadow map, 3 stacked frames)."""
    return VecFrameStack(make_vec_env("RoboKoop/cartpole-swingup-v0", n_envs=1, seed=seed,
                                      env_kwargs=dict(height=72, width=72, shadow_size=1024)), 3)


def pixel_env(size: int, seed: int = 0):
    return VecFrameStack(make_vec_env("RoboKoop/cartpole-swingup-v0", n_envs=1, seed=seed,
                                      env_kwargs=dict(height=size, width=size, fast_render=True)), 3)


def robokoop_model(cfg: dict, controller: str = "lqr", env=None) -> RoboKoop:
    env = pixel_env(cfg["size"]) if env is None else env
    model = RoboKoop("CnnPolicy", env, batch_size=cfg["batch"], learning_starts=cfg["batch"] + 10,
                     buffer_size=2000, bf16=cfg["bf16"], prediction_batch_fraction=cfg["fraction"], device="cpu", seed=0,
                     n_step=cfg.get("n_step", 1),
                     target_augmentations=cfg.get("augmentations", 1), critic_augmentations=cfg.get("augmentations", 1),
                     policy_kwargs=dict(controller=controller, **cfg.get("policy", {}),
                                        features_extractor_kwargs=dict(crop_size=cfg["crop"], channels_last=cfg["channels_last"],
                                                                       features_dim=cfg["features"],
                                                                       conv_strides=cfg.get("strides"))))
    model.learn(cfg["batch"] + 20)
    return model


def curl_style_step(model: RoboKoop, batch_size: int) -> None:
    """A CURL update with RoboKoop's modules: what the contrastive-only baseline costs.

    CURL encodes o_t for the critic (grad), o_{t+1} with the online encoder for the next
    action and with the target encoder for the target Q, o_t again (detached) for the actor,
    an anchor crop (grad) and a positive crop (target encoder) for the contrastive loss.
    """
    policy, actor, critic = model.policy, model.policy.actor, model.policy.critic
    batch = model.replay_buffer.sample_sequences(batch_size, 1)
    dtype = th.bfloat16 if model.use_bf16 else th.float32
    obs, nxt = (policy.augment(batch.observations[:, k], dtype) for k in (0, 1))
    anchor, positive = (policy.augment(batch.observations[:, 0], dtype) for _ in range(2))
    alpha = th.exp(model.log_ent_coef.detach())
    with model._autocast():
        with th.no_grad():
            next_action, next_logp = actor.action_log_prob_from_features(policy.encoder(nxt).float())
            next_q = th.cat(policy.critic_target.q_values(policy.key_encoder(nxt), next_action), 1).min(1, keepdim=True).values
            target = batch.rewards + model.gamma * (next_q - alpha * next_logp.reshape(-1, 1))
        current = critic.q_values(policy.encoder(obs), batch.actions[:, 0])
    critic_loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
    critic.optimizer.zero_grad()
    critic_loss.backward()
    critic.optimizer.step()
    with model._autocast():
        with th.no_grad():
            z = policy.encoder(obs).float()
        action, logp = actor.action_log_prob_from_features(z)
        q_pi = th.cat(critic.q_values(z, action), 1).min(1, keepdim=True).values
    actor_loss = (alpha * logp.reshape(-1, 1) - q_pi).mean()
    actor.optimizer.zero_grad()
    actor_loss.backward()
    actor.optimizer.step()
    alpha_loss = -(model.log_ent_coef * (logp.reshape(-1, 1) + model.target_entropy).detach()).mean()
    model.ent_coef_optimizer.zero_grad()
    alpha_loss.backward()
    model.ent_coef_optimizer.step()
    with model._autocast():
        anchor_z = policy.encoder(anchor)
        with th.no_grad():
            positive_z = policy.key_encoder(positive)
    contrastive = policy.contrastive.loss(anchor_z, positive_z)
    critic.optimizer.zero_grad()
    contrastive.backward()
    critic.optimizer.step()
    soft_update(critic.q_parameters(), policy.critic_target.q_parameters(), model.tau)
    soft_update(policy.encoder.parameters(), policy.key_encoder.parameters(), model.encoder_tau)


def bench_step_parts(repeats: int) -> dict:
    """Each replaced part of the CPU profile's agent step against the form it replaced (medians, interleaved)."""
    th.manual_seed(0)
    model = robokoop_model(CONFIGS[CPU_PROFILE])
    policy = model.policy
    pairs = [(policy.critic.q_parameters(), policy.critic_target.q_parameters(), model.tau),
             (list(policy.encoder.parameters()), list(policy.key_encoder.parameters()), model.encoder_tau)]
    ema = interleaved_medians({
        "SB3 polyak_update": lambda: [polyak_update(*pair) for pair in pairs],
        "soft_update (lerp_)": lambda: [soft_update(*pair) for pair in pairs],
    }, repeats)

    batch = model.replay_buffer.sample_sequences(64, model.koopman_horizon)
    backward = th.Tensor.backward

    def actor_update(full: bool) -> float:
        encodings, goal = model._encode(batch), policy.actor.goal()  # set-up, not timed
        if full:  # the reference: a backward pass to every leaf, the Q networks' weights included
            th.Tensor.backward = lambda self, *args, inputs=None, **kw: backward(self, *args, **kw)
        try:
            start = time.perf_counter()
            model._actor_and_entropy_update(encodings, goal)
            return time.perf_counter() - start
        finally:
            th.Tensor.backward = backward

    actor = interleaved_medians({"backward to every leaf": lambda: actor_update(True),
                                  "backward to the actor's parameters": lambda: actor_update(False)}, repeats)

    envs = {name: DMCPixels("cartpole", "swingup", height=72, width=72, action_repeat=8, shadow_size=size)
            for name, size in (("shadow map 2048 (dm-control's)", None), ("shadow_size=1024", 1024))}
    for env in envs.values():
        env.reset(seed=0)
    render = interleaved_medians({name: env._render_frame for name, env in envs.items()}, 10 * repeats)

    result = {"cpu": cpu_model_name(), "native_bf16": cpu_has_native_bf16()[0], "torch_threads": th.get_num_threads(),
              "date": str(date.today()), "repeats": repeats,
              "target_ema_s": ema, "actor_update_s": actor, "render_72px_s": render}
    for name in ("target_ema_s", "actor_update_s", "render_72px_s"):
        before, after = result[name].values()
        result[name]["ratio"] = after / before
    return result


def bench_render(repeats: int) -> dict:
    """A frame from ``physics.render`` against the env's own camera, on the same physics state (medians, interleaved).

    Both draw the cartpole the way the profiles do (72 px with a 1024 px shadow map, 100 px with dm-control's
    2048 px one); the frames are checked to be equal before the clock starts.
    """
    rows = {}
    for label, size, shadow in (("72 px, shadow_size=1024 (CPU profile)", 72, 1024), ("100 px, shadow map 2048 (paper)", 100, None)):
        env = DMCPixels("cartpole", "swingup", height=size, width=size, action_repeat=8, shadow_size=shadow)
        env.reset(seed=0)
        env.step(np.array([0.5]))
        if not np.array_equal(env.physics.render(size, size, camera_id=0), env._draw()):
            raise RuntimeError("the env's camera and physics.render drew different frames")
        times = interleaved_medians({"physics.render (a camera per call)": functools.partial(env.physics.render, size, size, camera_id=0),
                                      "DMCPixels (one camera)": env._draw}, 10 * repeats)
        before, after = times.values()
        rows[label] = {**times, "ratio": after / before, "saved_ms": 1e3 * (before - after)}
        env.close()
    return {"cpu": cpu_model_name(), "date": str(date.today()), "repeats": 10 * repeats,
            "load_1min": round(os.getloadavg()[0], 1), "frame_s": rows}


def bench_relu(repeats: int) -> dict:
    """The CPU profile's gradient step with the encoders' ReLUs in place against out of place (medians, interleaved).

    In the CPU profile's float32; one model, its ReLU modules switched between the rounds.
    """
    model = robokoop_model(CONFIGS[CPU_PROFILE])
    relus = [m for encoder in (model.policy.encoder, model.policy.key_encoder) for m in encoder.modules() if isinstance(m, nn.ReLU)]

    def step(inplace: bool) -> float:
        for relu in relus:
            relu.inplace = inplace
        start = time.perf_counter()
        model.train(gradient_steps=1, batch_size=model.batch_size)
        return time.perf_counter() - start

    times = interleaved_medians({"ReLU out of place": lambda: step(False), "ReLU in place (default)": lambda: step(True)}, repeats)
    return {**_against_default(times, repeats), "date": str(date.today())}


def allocator_child(setting: str, steps: int) -> None:
    """One side of ``--allocator``: time ``steps`` CPU-profile gradient steps at one thread, print them per step as JSON."""
    retained = setting == "retained" and retain_freed_memory()
    th.set_num_threads(1)
    th.manual_seed(0)
    cfg = CONFIGS[CPU_PROFILE]
    model = robokoop_model(cfg)
    for _ in range(3):
        model._gradient_step(cfg["batch"])
    before, start = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    for _ in range(steps):
        model._gradient_step(cfg["batch"])
    after, wall = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter() - start
    print(json.dumps({"retained": retained, "wall_s": wall / steps, "user_s": (after.ru_utime - before.ru_utime) / steps,
                      "system_s": (after.ru_stime - before.ru_stime) / steps,
                      "minor_faults": (after.ru_minflt - before.ru_minflt) / steps}))


def bench_allocator(repeats: int, steps: int = 15) -> dict:
    """glibc's default allocator against ``retain_freed_memory``, side by side in ``repeats`` rounds; medians per step."""
    settings = {"glibc default": "default", "retain_freed_memory": "retained"}
    rows: dict[str, list[dict]] = {name: [] for name in settings}
    for _ in range(repeats):
        children = {name: subprocess.Popen([sys.executable, __file__, "--allocator-child", setting, "--steps", str(steps)],
                                           stdout=subprocess.PIPE, text=True) for name, setting in settings.items()}
        for name, child in children.items():
            out, _ = child.communicate()
            if child.returncode:
                raise RuntimeError(f"the {name} child failed with exit status {child.returncode}")
            rows[name].append(json.loads(out.strip().splitlines()[-1]))
    if not rows["retain_freed_memory"][0]["retained"]:
        raise RuntimeError("retain_freed_memory does nothing here: malloc is not glibc's")
    per_step = {name: {key: float(np.median([row[key] for row in values])) for key in values[0] if key != "retained"}
                for name, values in rows.items()}
    default, retained = per_step["glibc default"], per_step["retain_freed_memory"]
    cpu = {name: values["user_s"] + values["system_s"] for name, values in per_step.items()}
    return {"cpu": cpu_model_name(), "torch": th.__version__, "date": str(date.today()), "rounds": repeats,
            "steps_per_round": steps, "per_step": per_step, "cpu_s_per_step": cpu,
            "cpu_ratio (retained / default)": cpu["retain_freed_memory"] / cpu["glibc default"],
            "wall_ratio (retained / default)": retained["wall_s"] / default["wall_s"]}


def _step_report(steps: dict[str, float], repeats: int, **extra) -> dict:
    """Seconds per step of each form with the machine they ran on (CPU, bf16 support, threads, torch, load)."""
    native, why = cpu_has_native_bf16()
    return {"cpu": cpu_model_name(), "native_bf16": native, "bf16_evidence": why, "torch_threads": th.get_num_threads(),
            "torch": th.__version__, **extra, "repeats": repeats, "load_1min": round(os.getloadavg()[0], 1), "step_s": steps}


def _against_default(steps: dict[str, float], repeats: int) -> dict:
    """``_step_report`` with each form's ratio to the first one (the default, or the form it replaced)."""
    default = next(iter(steps.values()))
    return {**_step_report(steps, repeats), "ratio_to_default": {name: value / default for name, value in steps.items()}}


def bench_precision(repeats: int) -> dict:
    """The CPU profile's RoboKoop step in fp32 / bf16 x channels_last off / on, interleaved, medians."""
    profile, models = CONFIGS[CPU_PROFILE], {}
    for bf16 in (False, True):
        for channels_last in (False, True):
            th.manual_seed(0)
            cfg = dict(profile, bf16=bf16, channels_last=channels_last)
            models[f"{'bf16' if bf16 else 'fp32'}, channels_last {'on' if channels_last else 'off'}"] = robokoop_model(cfg)
    # interleaved, so load on a shared machine falls on every setting alike
    steps = interleaved_medians({name: lambda m=model: m._gradient_step(profile["batch"]) for name, model in models.items()},
                                 repeats)
    return {**_step_report(steps, repeats, date=str(date.today())), "fastest": min(steps, key=steps.get)}


def bench_cadence(repeats: int) -> dict:
    """Forms of the CPU profile's gradient step, each against the default, interleaved: the one-step target it replaced
    (``n_step=1``: its key encoder encodes o_{t+1} once for the target and the first prediction target, where the 3-step
    target's o_{t+3} is another image), the actor and the temperature every second step (CURL's cadence,
    ``actor_update_freq=2``) and the prediction loss on an eighth of the batch instead of a quarter, in the
    profile's float32. Seconds per gradient step, the mean of two consecutive steps (one with
    and one without the actor at cadence 2)."""
    profile = CONFIGS[CPU_PROFILE]
    variants = {"default (3-step targets, actor every step, 1/4 of the batch predicted)": {},
                "one-step target (the earlier default)": {"n_step": 1},
                "actor and temperature every 2nd step": {"actor_update_freq": 2},
                "1/8 of the batch predicted": {"fraction": 0.125}}
    models = {}
    for name, change in variants.items():
        th.manual_seed(0)
        models[name] = robokoop_model({**profile, **{k: v for k, v in change.items() if k in ("fraction", "n_step")}})
        models[name].actor_update_freq = change.get("actor_update_freq", 1)

    def two_steps(model):
        start = time.perf_counter()
        model._gradient_step(profile["batch"])
        model._gradient_step(profile["batch"])
        return (time.perf_counter() - start) / 2

    return _against_default(interleaved_medians({name: lambda m=model: two_steps(m) for name, model in models.items()},
                                                 repeats), repeats)


def bench_actor_forms(repeats: int) -> dict:
    """The CPU profile's step against the forms of its latent and actor that the experiments compare, interleaved:
    without the SPR-form latent loss (``self_predictive=False``, the earlier default: one encoder backward and Adam step
    fewer), a ReLU hidden layer of 1024 in the actor's head (``actor_head_arch=[1024]``) and the contrastive-only arm's
    MLP actor with no prediction loss (``controller="mlp"``, the auxiliary callback's ``prediction_coef=0``, no SPR-form
    loss, as that arm trains). Seconds per gradient step and the ratio to the default."""
    profile = CONFIGS[CPU_PROFILE]
    variants = {"default (SPR-form latent loss, LQR on Linear + LayerNorm head)": {},
                "without the SPR-form loss (self_predictive=False, the earlier default)": {"policy": {"self_predictive": False}},
                "head with a 1024 ReLU layer (actor_head_arch=[1024])": {"policy": {"actor_head_arch": [1024]}},
                "contrastive-only (MLP actor, no prediction loss)": {"controller": "mlp", "prediction_coef": 0.0,
                                                                     "policy": {"self_predictive": False}}}
    models = {}
    for name, change in variants.items():
        th.manual_seed(0)
        models[name] = robokoop_model({**profile, "policy": {**profile.get("policy", {}), **change.get("policy", {})}},
                                      change.get("controller", "lqr"))
        if "prediction_coef" in change:
            models[name].aux_callback.prediction_coef = change["prediction_coef"]
    return _against_default(interleaved_medians({name: lambda m=model: m._gradient_step(profile["batch"])
                                                  for name, model in models.items()}, repeats), repeats)


def bench_strides(repeats: int) -> dict:
    """The CPU profile's step (float32) with CURL's strides, the profile's earlier default,
    and with its second stride-2 convolution, at batch 64 and 128, interleaved; seconds per gradient step and the
    ratio to CURL's strides."""
    profile = CONFIGS[CPU_PROFILE]
    variants = {"strides 2, 1, 1, 1; batch 64 (CURL's; the earlier default)": {"strides": (2, 1, 1, 1)},
                "strides 2, 2, 1, 1; batch 64 (the default)": {"strides": (2, 2, 1, 1)},
                "strides 2, 1, 1, 1; batch 128": {"strides": (2, 1, 1, 1), "batch": 128},
                "strides 2, 2, 1, 1; batch 64; K = M = 2 crops": {"strides": (2, 2, 1, 1), "augmentations": 2},
                "strides 2, 2, 1, 1; batch 128": {"strides": (2, 2, 1, 1), "batch": 128},
                "strides 2, 2, 1, 1; batch 128; 92 -> 84 px": {"strides": (2, 2, 1, 1), "batch": 128, "size": 92, "crop": 84}}
    models = {}
    for name, change in variants.items():
        th.manual_seed(0)
        models[name] = (robokoop_model({**profile, **change}), change.get("batch", profile["batch"]))
    return _against_default(interleaved_medians({name: lambda m=model, b=batch: m._gradient_step(b)
                                                  for name, (model, batch) in models.items()}, repeats), repeats)


def bench_gradient_steps(repeats: int) -> dict:
    results = {}
    for name, cfg in CONFIGS.items():
        th.manual_seed(0)
        robokoop = robokoop_model(cfg)
        curl = robokoop_model(cfg, controller="mlp")
        sac = SAC("CnnPolicy", pixel_env(cfg["crop"]), batch_size=cfg["batch"], learning_starts=cfg["batch"] + 10,
                  buffer_size=2000, device="cpu", seed=0, policy_kwargs=dict(net_arch=[1024, 1024]))
        sac.learn(cfg["batch"] + 20)
        row = {
            "robokoop_step_s": median_time(lambda m=robokoop, b=cfg["batch"]: m._gradient_step(b), repeats),
            "curl_style_step_s": median_time(lambda m=curl, b=cfg["batch"]: curl_style_step(m, b), repeats),
            "sb3_sac_step_s": median_time(lambda m=sac, b=cfg["batch"]: m.train(1, b), repeats),
        }
        row["robokoop_over_curl"] = row["robokoop_step_s"] / row["curl_style_step_s"]
        row["robokoop_over_sb3_sac"] = row["robokoop_step_s"] / row["sb3_sac_step_s"]
        results[name] = row
        print(name, json.dumps(row, indent=1))
    return results


class StepwiseDynamics(nn.Module):
    """A nonlinear one-step model ``z' = f(z, u)`` rolled out step by step (no parallel form exists)."""

    def step(self, z, u):
        raise NotImplementedError

    def rollout(self, z, u):
        out = []
        for k in range(u.shape[1]):
            z = self.step(z, u[:, k])
            out.append(z)
        return th.stack(out, 1)


class MlpDynamics(StepwiseDynamics):
    def __init__(self, dim, m, hidden=1024):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim + m, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, dim))

    def step(self, z, u):
        return self.net(th.cat([z, u], 1))


class GruDynamics(StepwiseDynamics):
    def __init__(self, dim, m):
        super().__init__()
        self.cell = nn.GRUCell(m, dim)

    def step(self, z, u):
        return self.cell(u, z)


class TransformerDynamics(nn.Module):
    def __init__(self, dim, m):
        super().__init__()
        self.embed = nn.Linear(m, dim)
        self.layer = nn.TransformerEncoderLayer(dim, 4, 4 * dim, dropout=0.0, batch_first=True)

    def rollout(self, z, u):
        tokens = self.embed(u) + z.unsqueeze(1)
        mask = nn.Transformer.generate_square_subsequent_mask(u.shape[1])
        return self.layer(tokens, src_mask=mask, is_causal=True)


def prediction_macs(model: str, tau: int, n: int, m: int) -> float:
    """Multiply-accumulates of one tau-step rollout per sample (a complex MAC = 4 real)."""
    d = 2 * n
    if model == "spectral (cumsum, default)":
        return 4 * (tau * n * m + 3 * tau * n)
    if model == "spectral (Vandermonde)":
        return 4 * (tau * n * m + 2 * tau * n + tau * tau * n / 2)
    if model == "spectral (FFT)":
        size = 2 * tau
        return 4 * (tau * n * m + 2 * tau * n) + 4 * n * (3 * size / 2 * math.log2(size) + size)
    if model == "dense Koopman":
        return tau * (d * d + d * m)
    if model == "MLP":
        return tau * ((d + m) * 1024 + 1024 * 1024 + 1024 * d)
    if model == "GRU":
        return tau * 3 * (m * d + d * d)
    if model == "Transformer":
        return tau * (m * d + 4 * d * d + 8 * d * d) + 2 * tau * tau * d
    raise KeyError(model)


def bench_prediction(repeats: int, horizons: list[int], n: int = 128, m: int = 6, batch: int = 128) -> dict:
    th.manual_seed(0)
    models = {
        "spectral (cumsum, default)": SpectralKoopman(n, m, rollout="cumsum"),
        "spectral (Vandermonde)": SpectralKoopman(n, m, rollout="vandermonde"),
        "spectral (FFT)": SpectralKoopman(n, m, rollout="fft"),
        "dense Koopman": DenseKoopman(n, m),
        "MLP": MlpDynamics(2 * n, m),
        "GRU": GruDynamics(2 * n, m),
        "Transformer": TransformerDynamics(2 * n, m),
    }
    results = {name: {"tau": [], "macs": [], "seconds": []} for name in models}
    z = th.randn(batch, 2 * n)
    for tau in horizons:
        u = th.randn(batch, tau, m)
        for name, model in models.items():
            with th.no_grad():
                seconds = median_time(lambda mdl=model, uu=u: mdl.rollout(z, uu), max(3, repeats // 3), warmup=1)
            results[name]["tau"].append(tau)
            results[name]["macs"].append(prediction_macs(name, tau, n, m))
            results[name]["seconds"].append(seconds)
        print("tau", tau, {k: f"{v['seconds'][-1] * 1e3:.2f} ms" for k, v in results.items()})
    return results


def bench_replay(repeats: int) -> dict:
    env = VecTransposeImage(VecFrameStack(make_vec_env("RoboKoop/cartpole-swingup-v0", n_envs=1, seed=0,
                                                       env_kwargs=dict(fast_render=True)), 3))
    size = 1000
    ours = SequenceReplayBuffer(size, env.observation_space, env.action_space, device="cpu", frame_stack=3)
    stock = ReplayBuffer(size, env.observation_space, env.action_space, device="cpu", handle_timeout_termination=True)
    obs = env.reset()
    for _ in range(600):
        action = np.random.uniform(-1, 1, (1, 1)).astype(np.float32)
        new_obs, reward, done, infos = env.step(action)
        next_obs = infos[0]["terminal_observation"][None] if done[0] else new_obs
        ours.add(obs, next_obs, action, reward, done, infos)
        stock.add(obs, next_obs, action, reward, done, infos)
        obs = new_obs
    stock_bytes = sum(a.nbytes for a in (stock.observations, stock.next_observations, stock.actions, stock.rewards, stock.dones,
                                         stock.timeouts)) / size
    row = {
        "observation": list(env.observation_space.shape),
        "ours_bytes_per_transition": ours.nbytes_per_transition(),
        "sb3_bytes_per_transition": stock_bytes,
        "ours_sample_128x(1+5)_s": median_time(lambda: ours.sample_sequences(128, 5), repeats),
        "ours_sample_128x(1+1)_s": median_time(lambda: ours.sample_sequences(128, 1), repeats),
        "sb3_sample_128_s": median_time(lambda: stock.sample(128), repeats),
    }
    row["memory_ratio"] = row["ours_bytes_per_transition"] / row["sb3_bytes_per_transition"]
    print("replay", json.dumps(row, indent=1))
    return row


def bench_env(steps: int) -> dict:
    from dm_control import suite

    ours = DMCPixels("cartpole", "swingup", action_repeat=8)
    raw = suite.load("cartpole", "swingup", task_kwargs={"random": 0})
    action = np.zeros(1)

    def run_ours():
        ours.reset(seed=0)
        for _ in range(steps):
            ours.step(action)

    def run_raw():
        raw.reset()
        for _ in range(steps):
            for _ in range(8):
                raw.step(action)
            raw.physics.render(100, 100, camera_id=0)

    row = {"ours_s_per_agent_step": median_time(run_ours, 5, 1) / steps, "raw_s_per_agent_step": median_time(run_raw, 5, 1) / steps}
    row["overhead"] = row["ours_s_per_agent_step"] / row["raw_s_per_agent_step"] - 1
    print("env", json.dumps(row, indent=1))
    return row


def plot_prediction(results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, row in results.items():
        axes[0].loglog(row["tau"], row["macs"], marker="o", label=name)
        axes[1].loglog(row["tau"], np.array(row["seconds"]) * 1e3, marker="o", label=name)
    axes[0].set(xlabel="prediction horizon tau", ylabel="MACs per sample", title="Multiply-accumulates")
    axes[1].set(xlabel="prediction horizon tau", ylabel="ms per batch of 128", title="Wall time (CPU, median)")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "prediction_cost.png", dpi=110)


#: The horizons the latent-prediction table shows: the default koopman_horizon and each 4x to 512; the JSON and
#: the figure hold every measured horizon.
TABLE_HORIZONS = (5, 32, 128, 512)


def markdown(report: dict) -> str:
    lines = [f"Measured {report['date']} on {report['machine']} with `{report['command']}`.", "",
             "### Gradient step (median seconds)", "",
             "| configuration | RoboKoop | CURL-style contrastive-only | SB3 SAC CnnPolicy | RoboKoop / CURL | RoboKoop / SAC |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, row in report["gradient_step"].items():
        lines.append(f"| {name} | {row['robokoop_step_s']:.3f} | {row['curl_style_step_s']:.3f} | {row['sb3_sac_step_s']:.3f} | "
                     f"{row['robokoop_over_curl']:.2f} | {row['robokoop_over_sb3_sac']:.2f} |")
    lines += ["", "### Latent prediction (MACs per sample / ms per batch of 128; every horizon in the figure)", "",
              "| tau | " + " | ".join(report["prediction"]) + " |", "| --- |" + " --- |" * len(report["prediction"])]
    taus = next(iter(report["prediction"].values()))["tau"]
    for i, tau in ((i, tau) for i, tau in enumerate(taus) if tau in TABLE_HORIZONS):
        cells = [f"{row['macs'][i]:.3g} / {row['seconds'][i] * 1e3:.2f}" for row in report["prediction"].values()]
        lines.append(f"| {tau} | " + " | ".join(cells) + " |")
    r = report["replay"]
    lines += ["", "### Replay", "", "| | ours (SequenceReplayBuffer) | SB3 ReplayBuffer | ratio |", "| --- | --- | --- | --- |",
              f"| bytes per transition ({'x'.join(map(str, r['observation']))} uint8) | {r['ours_bytes_per_transition']:.0f} | "
              f"{r['sb3_bytes_per_transition']:.0f} | {r['memory_ratio']:.3f} |",
              f"| sample 128 (ours: 1+1 steps / 1+5 steps) | {r['ours_sample_128x(1+1)_s'] * 1e3:.2f} ms / "
              f"{r['ours_sample_128x(1+5)_s'] * 1e3:.2f} ms | {r['sb3_sample_128_s'] * 1e3:.2f} ms | |"]
    e = report["env"]
    lines += ["", "### Environment (cartpole, action repeat 8, 100 px, standard render)", "",
              "| DMCPixels | raw dm-control step x8 + render | overhead |", "| --- | --- | --- |",
              f"| {e['ours_s_per_agent_step'] * 1e3:.2f} ms | {e['raw_s_per_agent_step'] * 1e3:.2f} ms | {e['overhead'] * 100:+.1f}% |"]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--quick", action="store_true", help="fewer repeats and horizons (a smoke run)")
    parser.add_argument("--precision", action="store_true", help="only the fp32/bf16 x channels_last table of this CPU")
    parser.add_argument("--step-parts", action="store_true", help="only the replaced parts of a step against their old forms")
    parser.add_argument("--allocator", action="store_true", help="only glibc's default allocator against retain_freed_memory")
    parser.add_argument("--cadence", action="store_true", help="only the other step forms (n_step 1, actor cadence, predicted share)")
    parser.add_argument("--strides", action="store_true", help="only a second stride-2 convolution against CURL's strides")
    parser.add_argument("--actor-forms", action="store_true",
                        help="only the SPR-form loss, a hidden layer in the actor's head and the MLP actor against the default")
    parser.add_argument("--render", action="store_true", help="only dm-control's physics.render against the env's one camera")
    parser.add_argument("--relu", action="store_true", help="only the step with the encoders' ReLUs in place against out of place")
    parser.add_argument("--parts", action="store_true", help="only the budget of the CPU profile's agent step, part by part")
    parser.add_argument("--routes", action="store_true", help="only the routes to a cheaper step beside today's form")
    parser.add_argument("--threads", type=int, default=None, help="torch threads of --parts (default: torch's)")
    parser.add_argument("--allocator-child", choices=["default", "retained"], help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=15, help="gradient steps per round of --allocator")
    args = parser.parse_args()
    if args.allocator_child:
        allocator_child(args.allocator_child, args.steps)
        return
    repeats = 3 if args.quick else args.repeats
    if args.parts or args.routes:
        retain_freed_memory()  # as training does (zoo_scripts/train.py)
        threads = args.threads or th.get_num_threads()
    if args.routes:
        th.set_num_threads(threads)
        result = step_budget_report.step_routes(robokoop_model(CONFIGS[CPU_PROFILE], env=training_env()), repeats, threads)
        (OUT / f"step_routes_{threads}t.json").write_text(json.dumps(result, indent=1))
        print(json.dumps(result, indent=1))
        return
    if args.parts:
        result = step_budget_report.step_budget(lambda: robokoop_model(CONFIGS[CPU_PROFILE], env=training_env()),
                                                lambda: training_env(seed=1), repeats, threads)
        (OUT / f"step_budget_{threads}t.json").write_text(json.dumps(result, indent=1))
        table = step_budget_report.markdown(result)
        (OUT / f"step_budget_{threads}t.md").write_text(table)
        print(table)
        return
    single = {"allocator": (lambda: bench_allocator(repeats, args.steps), "allocator.json"),
              "cadence": (lambda: bench_cadence(repeats), "step_cadence.json"),
              "strides": (lambda: bench_strides(repeats), "conv_strides.json"),
              "actor_forms": (lambda: bench_actor_forms(repeats), "actor_forms.json"),
              "render": (lambda: bench_render(repeats), "render.json"),
              "relu": (lambda: bench_relu(repeats), "relu_inplace.json"),
              "step_parts": (lambda: bench_step_parts(repeats), "step_parts.json")}
    for flag, (bench, file_name) in single.items():
        if getattr(args, flag):
            result = bench()
            (OUT / file_name).write_text(json.dumps(result, indent=1))
            print(json.dumps(result, indent=1))
            return
    if args.precision:
        result = bench_precision(repeats)
        folder = OUT / "precision"
        folder.mkdir(parents=True, exist_ok=True)
        slug = "".join(c if c.isalnum() else "_" for c in result["cpu"]).strip("_")
        (folder / f"{slug}.json").write_text(json.dumps(result, indent=1))
        print(json.dumps(result, indent=1))
        return
    horizons = [5, 64] if args.quick else [5, 16, 32, 64, 128, 256, 512]
    OUT.mkdir(exist_ok=True)
    report = {
        "date": str(date.today()),
        "machine": f"{cpu_model_name()} (native bf16: {cpu_has_native_bf16()[0]}), {th.get_num_threads()} torch threads, "
                   f"torch {th.__version__}, 1-minute load {os.getloadavg()[0]:.1f} at the start",
        "command": "python zoo_scripts/benchmark_compute.py" + (" --quick" if args.quick else f" --repeats {repeats}"),
        "gradient_step": bench_gradient_steps(repeats),
        "prediction": bench_prediction(repeats, horizons),
        "replay": bench_replay(repeats),
        "env": bench_env(20 if args.quick else 60),
    }
    (OUT / "compute.json").write_text(json.dumps(report, indent=1))
    (OUT / "compute.md").write_text(markdown(report))
    plot_prediction(report["prediction"])
    print(markdown(report))


if __name__ == "__main__":
    main()
