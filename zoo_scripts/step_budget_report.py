"""The CPU profile's agent step as a budget: seconds and FLOPs of each part against this machine's kernel rates.

    python zoo_scripts/benchmark_compute.py --parts [--threads 1] [--repeats 30]

Each part of the gradient step is booked by ``sb3_robokoop.step_budget`` inside the real ``RoboKoop`` step (medians
over rounds of steps; FLOPs from ``torch.utils.flop_counter`` on one step: matmuls and convolutions, forward and
backward). Beside the step: the action selection, the env step with its 72 px render, and evaluation, per agent step of
``make train`` (an evaluation of 5 episodes every 1250 agent steps). The machine's fp32 rates are measured in the
same run, before and after the step (the better of the two), at the step's own shapes: a [64, 1024] x [1024, 1024]
matmul (the Q networks), a 1024^3 one, and the encoder's four 3x3 convolutions forward on the key batch (208 crops)
and backward on the query batch (64). Each part's achieved GFLOP/s is set against the rate of its kind of
arithmetic. Nothing is asserted: it prints and writes ``benchmarks/step_budget_<threads>t.json`` and ``.md``.

    python zoo_scripts/benchmark_compute.py --routes [--threads 1]

times cheaper forms of the step beside today's, interleaved (``step_routes``): ``benchmarks/step_routes_<threads>t.json``.
"""

from __future__ import annotations

import functools
import os
import time
from datetime import date

import numpy as np
import torch as th
from torch.utils.flop_counter import FlopCounterMode

from sb3_robokoop.precision import cpu_model_name
from sb3_robokoop.step_budget import StepBudget
from zoo_scripts.timing import interleaved_medians, median_time

#: The parts whose arithmetic is mostly convolution (the rest of the counted FLOPs are matmuls).
CONV_PARTS = ("encoder forward", "key-encoder passes", "backward: critic", "backward: contrastive", "backward: SPR")


def _flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def machine_rates(model, repeats: int) -> dict[str, float]:
    """GFLOP/s of this machine's fp32 kernels at the step's shapes (medians)."""
    rates = {}
    for name, (m, k, n) in {"matmul 1024^3": (1024, 1024, 1024), "matmul [64,1024]x[1024,1024] (Q layer)": (64, 1024, 1024)}.items():
        a, b = th.randn(m, k), th.randn(k, n)
        rates[name] = 2 * m * k * n / median_time(lambda a=a, b=b: a @ b, 5 * repeats) / 1e9
    encoder = model.policy.encoder
    crop, channels = encoder.crop_size, model.observation_space.shape[0]
    keys = th.rand(208, channels, crop, crop).contiguous(memory_format=th.channels_last)
    queries = th.rand(64, channels, crop, crop).contiguous(memory_format=th.channels_last)

    def forward():
        with th.no_grad():
            encoder.convs(keys)

    rates["3x3 convolutions forward (208 crops)"] = _flops(forward) / median_time(forward, repeats) / 1e9
    features = encoder.convs(queries)
    grad = th.randn_like(features)
    weights = [p for p in encoder.convs.parameters()]

    def backward():
        th.autograd.grad(features, weights, grad, retain_graph=True)

    rates["3x3 convolutions backward (64 crops)"] = _flops(backward) / median_time(backward, repeats) / 1e9
    return rates


def gradient_step_budget(model, repeats: int, steps_per_round: int = 5) -> dict:
    """Per step, in medians over ``repeats`` rounds of ``steps_per_round`` steps: the seconds of each part, and the
    whole step's (timed around the same rounds, so its time outside the parts is the Python between them); a part
    that does not run every step (the diagnostics) is its mean over all steps. The FLOPs of each part on one
    (non-diagnostic) step."""
    batch_size = model.batch_size
    for _ in range(3):
        model._gradient_step(batch_size)
    budgets, rounds = [], []
    for _ in range(repeats):
        with StepBudget() as budget:
            start = time.perf_counter()
            for _ in range(steps_per_round):
                model._gradient_step(batch_size)
            rounds.append((time.perf_counter() - start) / steps_per_round)
        budgets.append(budget)
    per_round: dict[str, list[float]] = {"outside the parts": [
        total - sum(budget.seconds.values()) / steps_per_round for total, budget in zip(rounds, budgets)]}
    for name in {name for budget in budgets for name in budget.seconds}:
        values = [budget.seconds.get(name, 0.0) / steps_per_round for budget in budgets]
        every_step = all(budget.calls.get(name, 0) >= steps_per_round for budget in budgets)
        per_round[name] = values if every_step else [float(np.mean(values))]
    while model._is_diagnostic_step():
        model._gradient_step(batch_size)
    with StepBudget(count_flops=True) as counted:
        model._gradient_step(batch_size)
    parts = {name: {"seconds": float(np.median(values)), "flops": int(counted.flops.get(name, 0))}
             for name, values in per_round.items()}
    return {"step_seconds": float(np.median(rounds)), "parts": parts}


def agent_step_extras(model, env, repeats: int, eval_episodes: int = 5, eval_freq: int = 1250) -> dict:
    """The action selection and the env step (with its render) per agent step, and one evaluation round of
    ``eval_episodes`` deterministic episodes amortised over ``eval_freq`` agent steps."""
    obs = env.reset()

    def act():
        return model.predict(obs, deterministic=False)[0]

    action = act()
    select = median_time(act, 10 * repeats)
    with FlopCounterMode(display=False) as counter:
        act()
    step = median_time(lambda: env.step(action), 10 * repeats)
    episode_steps = 1000 // env.get_attr("action_repeat")[0] if hasattr(env, "get_attr") else 125

    def episode():
        observation = env.reset()
        for _ in range(episode_steps):
            observation = env.step(model.predict(observation, deterministic=True)[0])[0]

    start = time.perf_counter()
    episode()
    per_episode = time.perf_counter() - start
    return {"action selection": {"seconds": select, "flops": counter.get_total_flops()},
            "env step with render": {"seconds": step, "flops": 0},
            "evaluation": {"seconds": per_episode * eval_episodes / eval_freq, "flops": 0,
                           "seconds_per_episode": per_episode, "episode_agent_steps": episode_steps,
                           "episodes": eval_episodes, "every_agent_steps": eval_freq}}


def step_budget(make_model, make_env, repeats: int, threads: int) -> dict:
    """The whole budget on ``threads`` torch threads (see the module docstring)."""
    th.set_num_threads(threads)
    model = make_model()
    before = machine_rates(model, repeats)
    gradient = gradient_step_budget(model, repeats)
    extras = agent_step_extras(model, make_env(), repeats)
    # the kernels' rate is what they reach on this machine: the better of a measurement before and after the step's
    # (a shared machine's speed drifts within a run)
    rates = {name: max(rate, again) for (name, rate), again in zip(before.items(), machine_rates(model, repeats).values())}
    return {"cpu": cpu_model_name(), "torch_threads": threads, "torch": th.__version__, "date": str(date.today()),
            "load_1min": os.getloadavg()[0], "repeats": repeats, "rates_gflops": rates, **gradient, "agent_step": extras}


def _rate_of(name: str, rates: dict) -> float:
    if name in CONV_PARTS:
        return rates["3x3 convolutions forward (208 crops)" if "forward" in name or "key" in name
                     else "3x3 convolutions backward (64 crops)"]
    return rates["matmul [64,1024]x[1024,1024] (Q layer)"]


def markdown(report: dict) -> str:
    """The budget as a table: each part's ms per agent step, share, GFLOP and GFLOP/s against its kernel rate."""
    rates, parts, extras = report["rates_gflops"], report["parts"], report["agent_step"]
    total = report["step_seconds"] + sum(row["seconds"] for row in extras.values())
    lines = [f"{report['cpu']}, {report['torch_threads']} torch thread(s), torch {report['torch']}, "
             f"1-minute load {report['load_1min']:.1f}; {report['repeats']} rounds of 5 steps.", "",
             "| part | ms per agent step | share | GFLOP | GFLOP/s | of its kernel's rate |", "| --- | --- | --- | --- | --- | --- |"]
    for name, row in sorted(parts.items(), key=lambda item: -item[1]["seconds"]):
        gflop = row["flops"] / 1e9
        rate = gflop / row["seconds"] if row["flops"] else 0.0
        share = f"{rate / _rate_of(name, rates):.0%}" if row["flops"] else ""
        lines.append(f"| {name} | {row['seconds'] * 1e3:.1f} | {row['seconds'] / total:.1%} | "
                     f"{gflop:.2f} | {rate:.0f} | {share} |" if row["flops"] else
                     f"| {name} | {row['seconds'] * 1e3:.1f} | {row['seconds'] / total:.1%} | | | |")
    step_flops = sum(row["flops"] for row in parts.values()) / 1e9
    lines.append(f"| **gradient step** | **{report['step_seconds'] * 1e3:.1f}** | {report['step_seconds'] / total:.1%} | "
                 f"{step_flops:.2f} | {step_flops / report['step_seconds']:.0f} | "
                 f"{step_flops / report['step_seconds'] / rates['matmul 1024^3']:.0%} of matmul 1024^3 |")
    for name, row in extras.items():
        lines.append(f"| {name} | {row['seconds'] * 1e3:.1f} | {row['seconds'] / total:.1%} | | | |")
    lines.append(f"| **agent step** | **{total * 1e3:.1f}** | 100% | | | |")
    lines += ["", "Measured fp32 rates (GFLOP/s): " + "; ".join(f"{name} {rate:.0f}" for name, rate in rates.items()) + "."]
    return "\n".join(lines) + "\n"


def fused_trunk(convs, x: th.Tensor) -> th.Tensor:
    """The CNN trunk without autograd with each ``Conv2d``/``ReLU`` pair as one oneDNN call (its ReLU post-op, through
    the private ``torch.ops.mkldnn._convolution_pointwise`` that inductor uses): the modules' features bit for bit."""
    for conv in (layer for layer in convs if isinstance(layer, th.nn.Conv2d)):
        x = th.ops.mkldnn._convolution_pointwise(x, conv.weight, conv.bias, list(conv.padding), list(conv.stride),
                                                 list(conv.dilation), conv.groups, "relu", [None], "")
    return x.flatten(1)


def step_routes(model, repeats: int, threads: int) -> dict:
    """Routes to a cheaper step, each beside today's form in one run (medians, interleaved):

    - the key encoder's convolutions with their ReLU fused into one oneDNN call (``fused_trunk``) against the
      modules, for the key batch and for the whole gradient step;
    - ``torch.compile`` (inductor) of the key encoder's trunk, with its compile time;
    - one batched VJP (``is_grads_batched``) for the critic's and the contrastive loss's encoder gradients against a
      backward pass each (the per-loss routing needs both gradients apart);
    - the target EMAs as one ``torch._foreach_lerp_`` against a ``lerp_`` per tensor.
    """
    from sb3_robokoop.robokoop.robokoop import soft_update

    th.set_num_threads(threads)
    batch_size = model.batch_size
    key_encoder, encoder = model.policy.key_encoder, model.policy.encoder
    modules_trunk = key_encoder.convs.forward

    def with_fusion(enabled: bool, fn):
        def run():
            key_encoder.convs.forward = functools.partial(fused_trunk, key_encoder.convs) if enabled else modules_trunk
            try:
                fn()
            finally:
                key_encoder.convs.forward = modules_trunk
        return run

    crop, channels = encoder.crop_size, model.observation_space.shape[0]
    keys = th.rand(208, channels, crop, crop).contiguous(memory_format=th.channels_last)

    def key_pass():
        with th.no_grad():
            key_encoder.trunk(keys)

    out: dict = {"torch_threads": threads, "cpu": cpu_model_name(), "load_1min": os.getloadavg()[0]}
    out["key-encoder trunk (208 crops)"] = interleaved_medians({"modules (today)": with_fusion(False, key_pass),
                                                         "fused conv+ReLU": with_fusion(True, key_pass)}, 5 * repeats)
    step = lambda: model._gradient_step(batch_size)  # noqa: E731
    out["gradient step"] = interleaved_medians({"modules (today)": with_fusion(False, step),
                                         "key trunk fused conv+ReLU": with_fusion(True, step)}, repeats)

    start = time.perf_counter()
    compiled = th.compile(key_encoder.convs)
    with th.no_grad():
        compiled(keys)
    compile_seconds = time.perf_counter() - start

    def compiled_pass():
        with th.no_grad():
            compiled(keys)

    out["torch.compile of the key trunk"] = {"compile_s": compile_seconds, **interleaved_medians(
        {"eager (today)": key_pass, "inductor": compiled_pass}, 5 * repeats)}

    queries = th.rand(batch_size, channels, crop, crop).contiguous(memory_format=th.channels_last)
    latents = encoder(queries)
    params = list(encoder.parameters())
    upstream = th.randn(2, *latents.shape)

    def two_passes():
        for grad in upstream:
            th.autograd.grad(latents, params, grad, retain_graph=True)

    def batched():
        th.autograd.grad(latents, params, upstream, retain_graph=True, is_grads_batched=True)

    out["two encoder gradients"] = interleaved_medians({"a backward pass each (today)": two_passes,
                                                 "one batched VJP (is_grads_batched)": batched}, repeats)
    pairs = [(list(model.critic.q_parameters()), list(model.critic_target.q_parameters()), model.tau),
             (list(encoder.parameters()), list(key_encoder.parameters()), model.encoder_tau)]

    def foreach():
        with th.no_grad():
            for params_, targets, tau in pairs:
                th._foreach_lerp_(targets, params_, tau)

    out["target EMAs"] = interleaved_medians({"lerp_ per tensor (today)": lambda: [soft_update(*pair) for pair in pairs],
                                       "torch._foreach_lerp_": foreach}, 5 * repeats)
    for row in out.values():
        if isinstance(row, dict) and len(row) >= 2:
            before, after = list(row.values())[-2:]
            row["ratio"] = after / before
    return out
