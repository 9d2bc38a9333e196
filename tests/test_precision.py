"""bf16 only where the processor has it: ``bf16="auto"`` against the CPU's own report."""

import copy

import gymnasium as gym
import pytest
import torch as th

import sb3_robokoop  # noqa: F401  (registers the ids)
from sb3_robokoop import RoboKoop, precision
from sb3_robokoop.precision import cpu_flags, cpu_has_native_bf16, resolve_bf16
from tests.helpers import skip_unless_ci

ICE_LAKE = "processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512bw avx512_vnni\n"
SAPPHIRE_RAPIDS = "processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"


@pytest.mark.parametrize("cpuinfo,native", [(ICE_LAKE, False), (SAPPHIRE_RAPIDS, True)])
def test_without_torch_probes_the_cpu_flags_decide(tmp_path, monkeypatch, cpuinfo, native):
    path = tmp_path / "cpuinfo"
    path.write_text(cpuinfo)
    for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        monkeypatch.delattr(th.cpu, name, raising=False)
    monkeypatch.setattr(precision, "cpu_flags", lambda: cpu_flags(str(path)))
    found, why = cpu_has_native_bf16()
    assert found is native and "CPU flags" in why
    assert resolve_bf16("auto", th.device("cpu"))[0] is native


#: The head of a 2-core AMD EPYC guest's /proc/cpuinfo (Zen 1), and an Arm board's, which names no model.
ZEN1_GUEST = ("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 23\nmodel\t\t: 1\nmodel name\t: AMD EPYC\n"
              "stepping\t: 2\nflags\t\t: fpu sse2 avx2\n\nprocessor\t: 1\ncpu family\t: 23\nmodel\t\t: 1\n")
ARM_BOARD = "processor\t: 0\nBogoMIPS\t: 108.00\nCPU implementer\t: 0x41\nCPU part\t: 0xd08\n"


def test_the_cpu_name_carries_the_family_and_model_that_tell_generations_apart(tmp_path, monkeypatch):
    path = tmp_path / "cpuinfo"
    path.write_text(ZEN1_GUEST)
    assert precision.cpu_model_name(str(path)) == "AMD EPYC (family 23, model 1)"
    path.write_text(ZEN1_GUEST.replace("model\t\t: 1\nmodel name\t: AMD EPYC\n", "model name\t: AMD EPYC\nmodel\t\t: 49\n"))
    assert precision.cpu_model_name(str(path)) == "AMD EPYC (family 23, model 49)"  # the key, not a prefix of it
    path.write_text(ARM_BOARD)
    monkeypatch.setattr("platform.processor", lambda: "aarch64")
    assert precision.cpu_model_name(str(path)) == "aarch64"


def test_torch_probes_agree_with_proc_cpuinfo():
    flags = cpu_flags()
    if not flags:
        skip_unless_ci("no /proc/cpuinfo flags on this machine")
    assert cpu_has_native_bf16()[0] == bool({"avx512_bf16", "amx_bf16"} & flags)


@pytest.mark.parametrize("setting", [True, False])
def test_forcing_wins_over_the_hardware(monkeypatch, setting):
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: (not setting, "patched"))
    assert resolve_bf16(setting, th.device("cpu")) == (setting, f"forced by bf16={setting}")


@pytest.mark.parametrize("bad", ["yes", 1, None, "true"])
def test_bad_setting_names_the_parameter(bad):
    with pytest.raises(ValueError, match="bf16 must be True, False or 'auto'"):
        RoboKoop("MlpPolicy", gym.make("RoboKoop/LinearPointMass-v0", observation="state"), bf16=bad)


def test_auto_is_resolved_again_on_load(tmp_path, monkeypatch):
    """A model saved with bf16="auto" where bf16 is native trains in fp32 when loaded where it is not."""
    env = gym.make("RoboKoop/LinearPointMass-v0", observation="state")
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: (True, "patched: native"))
    model = RoboKoop("MlpPolicy", env, bf16="auto", buffer_size=10, device="cpu")
    assert model.use_bf16 and "patched: native" in model.bf16_reason
    model.save(tmp_path / "m.zip")
    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: (False, "patched: emulated"))
    loaded = RoboKoop.load(tmp_path / "m.zip", device="cpu")
    assert loaded.bf16 == "auto" and not loaded.use_bf16 and "emulated" in loaded.bf16_reason


@pytest.mark.parametrize("fp32_q_heads", [False, True])
def test_fp32_q_heads_resolve_what_bf16_rounds_away(fp32_q_heads):
    """Two Q values near 100 (the last bias set to 100) about 0.1 apart: bf16 Q heads put both on
    bf16's 0.5-wide grid there, fp32 heads keep the difference that a float64 copy of the network gives."""
    env = gym.make("RoboKoop/LinearPointMass-v0", observation="state")
    model = RoboKoop("MlpPolicy", env, bf16=True, fp32_q_heads=fp32_q_heads, buffer_size=10, device="cpu", seed=0)
    q_net = model.policy.critic.q_networks[0]
    reference = copy.deepcopy(q_net).double()
    with th.no_grad():
        q_net[-1].bias.fill_(100.0)
        reference[-1].bias.fill_(100.0)
        features, direction = th.randn(2, model.policy.encoder.features_dim, dtype=th.float64)
        actions = th.zeros(2, 2, dtype=th.float64)

        def exact(step):
            inputs = th.stack([features, features + step * direction])
            return reference(th.cat([inputs, actions], 1)).squeeze(1)

        slope = (exact(1e-4)[1] - exact(1e-4)[0]) / 1e-4
        inputs = th.stack([features, features + 0.1 / slope * direction]).float()
        with model._q_autocast():
            q = model.policy.critic.q_values(inputs, actions.float())[0].squeeze(1)
        truth = reference(th.cat([inputs.double(), actions], 1)).squeeze(1)
    assert 0.05 < abs((truth[1] - truth[0]).item()) < 0.2
    if fp32_q_heads:
        assert q.dtype == th.float32 and (q.double() - truth).abs().max().item() < 1e-4
    else:
        assert th.all(th.remainder(q, 0.5) == 0)  # bf16's grid on [64, 128)


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_fp32_q_heads_must_be_a_bool(bad):
    with pytest.raises(ValueError, match="fp32_q_heads must be True or False"):
        RoboKoop("MlpPolicy", gym.make("RoboKoop/LinearPointMass-v0", observation="state"), fp32_q_heads=bad)


def _profile_model(bf16: bool, channels_last: bool):
    """A small pixel model with the CPU profile's two settings, a few gradient steps in."""
    from tests.helpers import SMALL_POLICY, small_model

    encoder_kwargs = {**SMALL_POLICY["features_extractor_kwargs"], "channels_last": channels_last}
    model = small_model(bf16=bf16, policy_kwargs={**SMALL_POLICY, "features_extractor_kwargs": encoder_kwargs})
    model.learn(60)
    return model


def _convolutions(model):
    encoders = (model.policy.encoder, model.policy.key_encoder)
    return [layer for encoder in encoders for layer in encoder.convs if isinstance(layer, th.nn.Conv2d)]


@pytest.mark.parametrize("bf16,channels_last", [(True, True), (False, False), (True, False), (False, True)])
def test_a_gradient_step_runs_the_convolutions_in_the_precision_and_layout_it_reports(bf16, channels_last):
    """Observed inside ``_gradient_step`` by hooks on every convolution of the encoder and the key encoder: on the
    batch's images their outputs are bfloat16 exactly when bf16 is on (fp32 otherwise), and their inputs and weights
    are channels_last exactly when that is set. (The goal image, one frame encoded once per step outside the batch's
    autocast region, is left out.)"""
    model = _profile_model(bf16, channels_last)
    assert model.use_bf16 is bf16
    seen = []

    def record(layer, inputs, output):
        if inputs[0].shape[0] > 1:
            seen.append((output.dtype, inputs[0].is_contiguous(memory_format=th.channels_last),
                         layer.weight.is_contiguous(memory_format=th.channels_last)))

    handles = [layer.register_forward_hook(record) for layer in _convolutions(model)]
    try:
        model._gradient_step(16)
    finally:
        for handle in handles:
            handle.remove()
    assert len(seen) >= len(_convolutions(model))  # every convolution ran (the query encoder more than once)
    assert {dtype for dtype, _, _ in seen} == {th.bfloat16 if bf16 else th.float32}
    assert {layout for _, layout, _ in seen} == {channels_last}
    assert {layout for _, _, layout in seen} == {channels_last}


#: How far the bf16 step's encodings and losses may lie from fp32's on the same batch, crops and weights. bf16 keeps
#: 8 significant bits (relative rounding 2^-9 = 0.2% per operation); over the four convolutions and the head the
#: LayerNorm-scaled latents (entries of order 1) moved by at most 0.013 here, and each loss by at most 0.05%.
LATENT_TOLERANCE, LOSS_TOLERANCE = 0.05, 0.01


def test_bf16_encodings_and_losses_stay_near_fp32_on_the_same_batch():
    model = _profile_model(bf16=True, channels_last=True)
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)

    def encode_and_losses(use_bf16):
        model.use_bf16 = use_bf16
        th.manual_seed(7)  # the same random crops
        with th.no_grad():
            encodings = model._encode(batch)
            n_pred = encodings.targets.shape[0]
            losses = model.aux_callback.losses(model.policy, encodings.latents, encodings.positives, batch.actions[:n_pred],
                                               encodings.targets, batch.mask[:n_pred],
                                               prediction_inputs=encodings.prediction_inputs)
        return encodings, {name: value.item() for name, value in losses.items()}

    low, low_losses = encode_and_losses(True)
    full, full_losses = encode_and_losses(False)
    for name in ("latents", "positives", "next_latents", "actor_latents", "targets"):
        difference = (getattr(low, name).float() - getattr(full, name)).abs().max().item()
        assert 0 < difference < LATENT_TOLERANCE, name  # bf16 did change them, and only by rounding
    for name, value in full_losses.items():
        assert low_losses[name] == pytest.approx(value, rel=LOSS_TOLERANCE), name
