"""The auxiliary losses against hand computations: bilinear InfoNCE and the masked prediction loss."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.special
import torch as th

from sb3_robokoop.callbacks import AuxiliaryLossCallback
from sb3_robokoop.encoders import ContrastiveHead
from sb3_robokoop.koopman import SpectralKoopman


def test_bilinear_infonce_equals_the_hand_written_cross_entropy():
    th.manual_seed(0)
    head = ContrastiveHead(6)
    queries, keys = th.randn(5, 6), th.randn(5, 6)
    logits = queries.double().numpy() @ head.W.detach().double().numpy() @ keys.double().numpy().T
    expected = np.mean(scipy.special.logsumexp(logits, axis=1) - np.diag(logits))  # -log softmax of the positives
    assert head.loss(queries, keys).item() == pytest.approx(expected, rel=1e-5)


def test_contrastive_keys_get_no_gradient():
    head = ContrastiveHead(4)
    queries, keys = th.randn(3, 4, requires_grad=True), th.randn(3, 4, requires_grad=True)
    head.loss(queries, keys).backward()
    assert queries.grad is not None and keys.grad is None


def test_prediction_loss_ignores_steps_past_the_episode_end():
    """Masked-out targets (another episode) may hold anything: the loss is the mean error over the kept steps only."""
    th.manual_seed(1)
    dynamics = SpectralKoopman(3, 2, dt_init=0.1)
    policy = SimpleNamespace(actor=SimpleNamespace(dynamics=dynamics), contrastive=None)
    callback = AuxiliaryLossCallback(contrastive_coef=0.0, prediction_coef=0.5)
    z0, actions = th.randn(4, 6), th.randn(4, 3, 2)
    targets = th.randn(4, 3, 6)
    mask = th.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    loss = callback.losses(policy, z0, None, actions, targets, mask)["prediction_loss"]
    garbage = targets.clone()
    garbage[mask == 0] = 1e6
    assert callback.losses(policy, z0, None, actions, garbage, mask)["prediction_loss"].item() == pytest.approx(loss.item())
    with th.no_grad():  # by hand: roll the recurrence z_{k+1} = A z_k + B u_k, squared error per step, mean over kept steps
        z, errors = z0, []
        for k in range(3):
            z = dynamics.step(z, actions[:, k])
            errors.append(((z - targets[:, k]) ** 2).mean(dim=-1))
        errors = th.stack(errors, dim=1)
    assert loss.item() == pytest.approx(0.5 * (errors * mask).sum().item() / mask.sum().item(), rel=1e-4)
