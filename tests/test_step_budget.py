"""The step budget's parts and FLOPs, and the fused convolution + ReLU of passes without autograd."""

import pytest
import torch as th
from torch.utils.flop_counter import FlopCounterMode

from sb3_robokoop import encoders
from sb3_robokoop.encoders import fused_conv_relu
from sb3_robokoop.step_budget import StepBudget, part
from tests.helpers import small_model


def conv_flops(batch: int, c_in: int, c_out: int, size: int, stride: int) -> int:
    """Multiply-adds of a 3x3 valid convolution, counted by hand (2 FLOPs each)."""
    out = (size - 3) // stride + 1
    return 2 * batch * out * out * c_out * c_in * 9


@pytest.mark.parametrize("channels_last", [False, True])
def test_fused_conv_relu_equals_the_convolution_then_relu(channels_last):
    th.manual_seed(0)
    conv = th.nn.Conv2d(9, 8, 3, stride=2)
    x = th.rand(5, 9, 30, 30)
    if channels_last:
        conv, x = conv.to(memory_format=th.channels_last), x.contiguous(memory_format=th.channels_last)
    with th.no_grad():
        assert th.equal(fused_conv_relu(x, conv), th.relu(conv(x)))


def test_the_trunk_fuses_only_without_autograd_and_autocast():
    """Without grad the trunk takes the fused route and gives the modules' features bit for bit; with grad (training's
    online pass) and under bf16 autocast it keeps the modules, whose backward and autocast rules it needs."""
    model = small_model()
    encoder = model.policy.encoder
    x = th.rand(6, *model.observation_space.shape)
    with th.no_grad():
        fused = encoder.trunk(x)
        modules = th.nn.Sequential.forward(encoder.convs, x[..., 2:30, 2:30])  # each module in turn
    assert th.equal(fused, modules)
    assert encoders._fused_conv_relu_applies(x) is False  # grad is on here
    assert encoder.trunk(x).grad_fn is not None
    with th.no_grad(), th.autocast("cpu", dtype=th.bfloat16):
        assert encoder.trunk(x).dtype == th.bfloat16  # the autocast convolution, not the fp32 fused call


def test_the_fused_convolution_counts_its_convolution_flops():
    conv = th.nn.Conv2d(9, 32, 3, stride=2)
    x = th.rand(4, 9, 64, 64)
    with th.no_grad(), FlopCounterMode(display=False) as counter:
        fused_conv_relu(x, conv)
    assert counter.get_total_flops() == conv_flops(4, 9, 32, 64, 2)


def test_part_records_nothing_outside_a_budget():
    assert part("anything") is part("other")  # the shared no-op context
    with StepBudget() as budget:
        with part("a"):
            with part("b"):  # nested: booked to the outer part
                pass
        with part("a"):
            pass
    assert budget.calls == {"a": 2}
    with pytest.raises(RuntimeError, match="do not nest"), StepBudget(), StepBudget():
        pass


def test_a_gradient_step_books_its_parts_and_the_key_passes_flops():
    """One step of a pixel model inside a budget books each part of the step; the key-encoder passes' FLOPs are the
    hand count of the key encoder's convolutions over the key batch plus its heads' matmuls."""
    model = small_model(n_step=1)
    model.learn(80)
    batch = model.batch_size
    with StepBudget(count_flops=True) as budget:
        model._gradient_step(batch)
    expected = {"replay sampling", "goal latent", "cropping", "encoder forward", "key-encoder passes", "critic target",
                "losses", "backward: critic", "backward: contrastive", "backward: prediction", "Adam: critic",
                "Adam: contrastive", "Adam: prediction", "LQR solve", "actor forward", "backward: actor", "Adam: actor",
                "temperature", "target EMAs", "n-step returns"}
    assert expected <= set(budget.seconds)
    n_pred = model.prediction_batch_size(batch)
    n_keys = batch + batch + n_pred * (model.koopman_horizon - 1)  # o_t (positives), o_{t+1}, o_{t+2..t+H} of P samples
    encoder = model.policy.key_encoder
    size, flops = encoder.crop_size, 0
    c_in = model.observation_space.shape[0]
    for conv in (layer for layer in encoder.convs if isinstance(layer, th.nn.Conv2d)):
        flops += conv_flops(n_keys, c_in, conv.out_channels, size, conv.stride[0])
        size, c_in = (size - 3) // conv.stride[0] + 1, conv.out_channels
    flat = encoder.head[0].in_features
    latent = encoder.features_dim
    head_rows = n_keys + (n_keys - batch)  # the key projection on every key, the actor's own head on all but o_t
    flops += 2 * head_rows * flat * latent
    assert budget.flops["key-encoder passes"] == flops
    assert budget.flops["encoder forward"] > 0 and budget.flops["backward: critic"] > budget.flops["encoder forward"]
