"""The MLP latent transition (``dynamics="mlp"``): its rollout, what it trains, and where it is refused."""

import numpy as np
import pytest
import torch as th

from sb3_robokoop import RoboKoop
from sb3_robokoop.transition import MlpTransition
from tests.helpers import SMALL_POLICY, small_model

SPR_MLP = {**SMALL_POLICY, "controller": "mlp", "dynamics": "mlp", "self_predictive": True}


def test_rollout_is_the_residual_step_applied_in_turn():
    """Against NumPy: y_{k+1} = y_k + W2 relu(W1 [y_k; u_k] + b1) + b2 for each step; it starts as the identity map."""
    th.manual_seed(0)
    transition = MlpTransition(n_modes=3, action_dim=2, hidden_dim=16)
    y0, actions = th.randn(4, 6), th.randn(4, 5, 2)
    np.testing.assert_array_equal(transition.rollout(y0, actions).detach().numpy(), np.repeat(y0.numpy()[:, None], 5, 1))
    with th.no_grad():
        transition.net[2].weight.normal_()
        transition.net[2].bias.normal_()
    w1, b1, w2, b2 = (p.detach().double().numpy() for p in transition.net.parameters())
    y, expected = y0.double().numpy(), []
    for k in range(5):
        hidden = np.maximum(np.concatenate([y, actions[:, k].double().numpy()], axis=1) @ w1.T + b1, 0.0)
        y = y + hidden @ w2.T + b2
        expected.append(y)
    np.testing.assert_allclose(transition.rollout(y0, actions).detach().numpy(), np.stack(expected, 1), rtol=1e-5, atol=1e-5)


def test_spr_with_the_mlp_transition_trains_the_encoder_through_it_and_the_transition_by_the_prediction_loss():
    """The SPR-form loss's gradient reaches the encoder's trunk through the MLP transition; the prediction loss's Adam
    steps the transition; learn() runs through the diagnostics (no closed-loop radius without a linear system)."""
    model = small_model(policy_kwargs=SPR_MLP, diagnostics_interval=5)
    model.learn(80)
    policy = model.policy
    assert isinstance(policy.actor.dynamics, MlpTransition) and policy.actor.lqr_gains() is None
    held = {id(p) for group in policy.koopman_optimizer.param_groups for p in group["params"]}
    assert all(id(p) in held for p in policy.actor.dynamics.parameters())
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    encodings = model._encode(batch)
    n_pred = encodings.targets.shape[0]
    rollout = policy.actor.dynamics.rollout(encodings.self_predictive_inputs, batch.actions[:n_pred])
    loss = policy.self_predictive.loss(rollout, encodings.self_predictive_targets, batch.mask[:n_pred])
    trunk_grad, transition_grad = th.autograd.grad(loss, [policy.encoder.trunk_output_layer.weight, policy.actor.dynamics.net[0].weight])
    assert trunk_grad.abs().sum() > 0 and transition_grad.abs().sum() > 0
    before = [p.detach().clone() for p in policy.actor.dynamics.parameters()]
    model._gradient_step(16)
    assert any(not th.equal(a, b) for a, b in zip(before, policy.actor.dynamics.parameters()))
    with pytest.raises(ValueError, match="needs linear latent dynamics"):
        model.closed_loop_spectral_radius()


def test_save_load_keeps_the_transition(tmp_path):
    model = small_model(policy_kwargs=SPR_MLP)
    model.learn(60)
    model.save(tmp_path / "spr_mlp.zip")
    loaded = RoboKoop.load(tmp_path / "spr_mlp.zip", device="cpu")
    for a, b in zip(model.policy.actor.dynamics.parameters(), loaded.policy.actor.dynamics.parameters(), strict=True):
        assert th.equal(a, b)


def test_the_lqr_needs_linear_dynamics():
    with pytest.raises(ValueError, match="dynamics='mlp' needs controller='mlp'"):
        small_model(policy_kwargs={**SMALL_POLICY, "dynamics": "mlp"})


SPR_OWN_TRANSITION = {**SMALL_POLICY, "self_predictive": True, "self_predictive_transition": "mlp"}


def test_spr_through_its_own_transition_leaves_the_koopman_model_to_the_prediction_loss():
    """With ``self_predictive_transition="mlp"`` the SPR-form loss is its loss of the own transition's rollout
    (recomputed here from ``MlpTransition.rollout``, checked against NumPy above), not of the Koopman rollout; its Adam
    holds that transition and the prediction loss's Adam the Koopman model, and neither holds the other's; a gradient
    step moves the transition through L_spr and the Koopman model through L_pred; the LQR keeps its gains."""
    model = small_model(policy_kwargs=SPR_OWN_TRANSITION)
    model.learn(60)
    policy, spr = model.policy, model.policy.self_predictive
    assert isinstance(spr.transition, MlpTransition) and policy.actor.lqr_gains() is not None
    spr_held = {id(p) for group in policy.self_predictive_optimizer.param_groups for p in group["params"]}
    pred_held = {id(p) for group in policy.koopman_optimizer.param_groups for p in group["params"]}
    own, koopman = list(spr.transition.parameters()), list(policy.actor.dynamics.parameters())
    assert all(id(p) in spr_held and id(p) not in pred_held for p in own)
    assert all(id(p) in pred_held and id(p) not in spr_held for p in koopman)

    with th.no_grad():  # a transition that is no longer the identity map, so that the two rollouts differ
        spr.transition.net[2].weight.normal_(std=0.1)
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    encodings = model._encode(batch)
    n_pred = encodings.targets.shape[0]
    actions = batch.actions[:n_pred]
    loss = model.aux_callback.losses(policy, encodings.latents, encodings.positives, actions, encodings.targets,
                                     batch.mask[:n_pred], self_predictive_inputs=encodings.self_predictive_inputs,
                                     self_predictive_targets=encodings.self_predictive_targets)["self_predictive_loss"]
    own_rollout = spr.transition.rollout(encodings.self_predictive_inputs, actions)
    koopman_rollout = policy.actor.dynamics.rollout(encodings.self_predictive_inputs, actions)
    mask = batch.mask[:n_pred]
    assert loss.item() == pytest.approx(spr.loss(own_rollout, encodings.self_predictive_targets, mask).item(), rel=1e-6)
    assert loss.item() != pytest.approx(spr.loss(koopman_rollout, encodings.self_predictive_targets, mask).item(), rel=1e-3)
    koopman_grads = th.autograd.grad(loss, koopman, allow_unused=True, retain_graph=True)
    assert all(g is None or not g.abs().any() for g in koopman_grads)
    trunk_grad, own_grad = th.autograd.grad(loss, [policy.encoder.trunk_output_layer.weight, spr.transition.net[0].weight])
    assert trunk_grad.abs().sum() > 0 and own_grad.abs().sum() > 0

    own_before = [p.detach().clone() for p in own]
    koopman_before = [p.detach().clone() for p in koopman]
    model._gradient_step(16)
    assert any(not th.equal(a, b) for a, b in zip(own_before, own))
    assert any(not th.equal(a, b) for a, b in zip(koopman_before, koopman))


def test_save_load_keeps_the_losss_own_transition(tmp_path):
    model = small_model(policy_kwargs=SPR_OWN_TRANSITION)
    model.learn(60)
    with th.no_grad():
        model.policy.self_predictive.transition.net[2].weight.normal_()
    model.save(tmp_path / "own_transition.zip")
    loaded = RoboKoop.load(tmp_path / "own_transition.zip", device="cpu")
    assert loaded.policy.koopman_options["self_predictive_transition"] == "mlp"
    for a, b in zip(model.policy.self_predictive.transition.parameters(),
                    loaded.policy.self_predictive.transition.parameters(), strict=True):
        assert th.equal(a, b)


@pytest.mark.parametrize("options,message", [
    ({"self_predictive_transition": "mlp"}, "self_predictive_transition='mlp' needs self_predictive=True"),
    ({"self_predictive": True, "self_predictive_transition": "gru"}, "self_predictive_transition must be one of"),
])
def test_the_own_transition_is_refused_where_it_cannot_apply(options, message):
    with pytest.raises(ValueError, match=message):
        small_model(policy_kwargs={**SMALL_POLICY, **options})
