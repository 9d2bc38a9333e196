"""The step budget: the parts a gradient step books, their FLOPs against a hand count, and no cost outside a budget."""

import pytest
import torch as th

from sb3_robokoop.step_budget import StepBudget, part
from tests.helpers import SMALL_POLICY, small_model


def conv_flops(batch: int, c_in: int, c_out: int, size: int, stride: int) -> int:
    """Multiply-adds of a 3x3 valid convolution, counted by hand (2 FLOPs each)."""
    out = (size - 3) // stride + 1
    return 2 * batch * out * out * c_out * c_in * 9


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
    for conv in encoder.convs[:-1:2]:
        flops += conv_flops(n_keys, c_in, conv.out_channels, size, conv.stride[0])
        size, c_in = (size - 3) // conv.stride[0] + 1, conv.out_channels
    flat = encoder.head[0].in_features
    latent = encoder.features_dim
    head_rows = n_keys + (n_keys - batch)  # the key projection on every key, the actor's own head on all but o_t
    flops += 2 * head_rows * flat * latent
    assert budget.flops["key-encoder passes"] == flops
    assert budget.flops["encoder forward"] > 0 and budget.flops["backward: critic"] > budget.flops["encoder forward"]


def test_the_routes_fused_trunk_gives_the_modules_features():
    """The fused convolution + ReLU route that ``benchmark_compute.py --routes`` times computes the trunk's features."""
    from zoo_scripts.step_budget_report import fused_trunk

    model = small_model(policy_kwargs={**SMALL_POLICY, "features_extractor_kwargs": {
        **SMALL_POLICY["features_extractor_kwargs"], "channels_last": True}})
    x = th.rand(6, 9, 28, 28).contiguous(memory_format=th.channels_last)
    with th.no_grad():
        assert th.equal(fused_trunk(model.policy.key_encoder.convs, x), model.policy.key_encoder.convs(x))
