"""The SPR-form latent loss: its value, what it trains, its EMA targets, and save/load."""

import numpy as np
import pytest
import torch as th

from sb3_robokoop import RoboKoop
from sb3_robokoop.self_predictive import SelfPredictiveHead
from tests.helpers import SMALL_POLICY, small_model

SPR_POLICY = {**SMALL_POLICY, "self_predictive": True}


def test_loss_is_the_masked_mean_squared_distance_of_unit_projections():
    """Against NumPy: ||c(q(g(y_hat)))/|.| - c(g~(y~))/|.| ||^2 averaged over the unmasked steps (2 - 2 cos is that
    distance), c centring each step over the samples that lie in the episode."""
    th.manual_seed(0)
    head = th.nn.Sequential(th.nn.Linear(10, 6), th.nn.LayerNorm(6))
    spr = SelfPredictiveHead(head, latent_dim=6, projection_dim=8)
    with th.no_grad():  # a target projection that differs from the online one
        spr.target_projection.weight.add_(0.3 * th.randn_like(spr.target_projection.weight))
    predicted, targets = th.randn(3, 4, 6), th.randn(3, 4, 6)
    mask = th.tensor([[1.0, 1, 1, 1], [1, 1, 1, 0], [1, 0, 1, 0]])  # the last step is one sample's only: left out

    def linear(layer, x):
        return x @ layer.weight.detach().numpy().T + layer.bias.detach().numpy()

    keep = mask.numpy()[..., None]

    def centred(x):
        return x - (x * keep).sum(0, keepdims=True) / keep.sum(0, keepdims=True)

    online = centred(linear(spr.predictor, linear(spr.projection, predicted.numpy())))
    target = centred(linear(spr.target_projection, targets.numpy()))
    online, target = online[:, :3], target[:, :3]  # step 3 left out
    online /= np.linalg.norm(online, axis=-1, keepdims=True)
    target /= np.linalg.norm(target, axis=-1, keepdims=True)
    distance = ((online - target) ** 2).sum(-1)
    expected = (distance * mask.numpy()[:, :3]).sum() / mask.numpy()[:, :3].sum()
    assert spr.loss(predicted, targets, mask).item() == pytest.approx(expected, rel=1e-5)
    with th.no_grad():  # neither a projection's scale nor an offset shared by the batch changes it
        spr.target_projection.weight.mul_(5.0)
        spr.target_projection.bias.add_(100.0)
    assert spr.loss(predicted, targets, mask).item() == pytest.approx(expected, rel=1e-4)


def test_change_target_compares_each_sides_change_from_the_start():
    """Against NumPy: with ``target="change"`` the online side is q(g(y_hat_{t+k})) - q(g(y_t)) and the target side
    g~(y~_{t+k}) - g~(y~_t), each centred per step and normalised; an offset that differs between samples but is
    the same at every step of a sample (what never moves within an episode) leaves it unchanged, where it moves the
    latent form's loss."""
    th.manual_seed(1)
    head = th.nn.Sequential(th.nn.Linear(10, 6), th.nn.LayerNorm(6))
    spr = SelfPredictiveHead(head, latent_dim=6, projection_dim=8, target="change")
    with th.no_grad():
        spr.target_projection.weight.add_(0.3 * th.randn_like(spr.target_projection.weight))
    predicted, targets, start, start_target = th.randn(5, 3, 6), th.randn(5, 3, 6), th.randn(5, 6), th.randn(5, 6)
    mask = th.tensor([[1.0, 1, 1], [1, 1, 1], [1, 1, 0], [1, 0, 0], [1, 1, 0]])

    def linear(layer, x):
        return x @ layer.weight.detach().numpy().T + layer.bias.detach().numpy()

    keep = mask.numpy()[..., None]

    def unit_centred(x):
        x = x - (x * keep).sum(0, keepdims=True) / keep.sum(0, keepdims=True)
        return x / np.linalg.norm(x, axis=-1, keepdims=True)

    def project(x):
        return linear(spr.predictor, linear(spr.projection, x))

    online = unit_centred(project(predicted.numpy()) - project(start.numpy())[:, None])
    target = unit_centred(linear(spr.target_projection, targets.numpy()) - linear(spr.target_projection, start_target.numpy())[:, None])
    expected = (((online - target) ** 2).sum(-1) * mask.numpy()).sum() / mask.numpy().sum()
    assert spr.loss(predicted, targets, mask, start=start, start_target=start_target).item() == pytest.approx(expected, rel=1e-5)

    static = 3.0 * th.randn(5, 1, 6)  # one offset per sample, the same at t and at every t + k
    moved = spr.loss(predicted + static, targets + static, mask, start=start + static[:, 0], start_target=start_target + static[:, 0])
    assert moved.item() == pytest.approx(expected, rel=1e-4)
    spr.target = "latent"
    assert abs(spr.loss(predicted + static, targets + static, mask).item() - spr.loss(predicted, targets, mask).item()) > 0.05
    spr.target = "change"
    with pytest.raises(ValueError, match="needs start"):
        spr.loss(predicted, targets, mask)
    with pytest.raises(ValueError, match="target must be one of"):
        SelfPredictiveHead(head, latent_dim=6, target="delta")


def test_gradient_step_trains_encoder_projection_and_predictor_and_moves_targets_by_ema():
    """One gradient step: the SPR loss's Adam holds the encoder, projection and predictor (not the head or the
    dynamics), the encoder's trunk gets its gradient, and the target head and projection follow by
    ``target <- (1 - tau) target + tau online`` with the encoder tau."""
    model = small_model(policy_kwargs=SPR_POLICY)
    model.learn(60)
    policy, spr = model.policy, model.policy.self_predictive
    held = {id(p) for group in policy.self_predictive_optimizer.param_groups for p in group["params"]}
    assert all(id(p) in held for p in [*policy.encoder.parameters(), *spr.trainable_parameters()])
    assert not any(id(p) in held for p in [*policy.actor.koopman_head.parameters(), *policy.actor.dynamics.parameters()])
    assert not any(p.requires_grad for p in [*spr.target_head.parameters(), *spr.target_projection.parameters()])

    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    encodings = model._encode(batch)
    loss = model.aux_callback.losses(policy, encodings.latents, encodings.positives, batch.actions[:4], encodings.targets,
                                     batch.mask[:4], self_predictive_inputs=encodings.self_predictive_inputs,
                                     self_predictive_targets=encodings.self_predictive_targets)["self_predictive_loss"]
    trunk_grad = th.autograd.grad(loss, policy.encoder.trunk_output_layer.weight)[0]
    assert float(trunk_grad.abs().max()) > 0

    head_before = [p.detach().clone() for p in policy.actor.koopman_head.parameters()]
    projection_before = [p.detach().clone() for p in spr.projection.parameters()]
    targets_before = [p.detach().clone() for p in [*spr.target_head.parameters(), *spr.target_projection.parameters()]]
    stepped = []
    policy.self_predictive_optimizer.register_step_post_hook(lambda *_: stepped.append(True))
    model._gradient_step(16)
    assert stepped == [True]
    assert not all(th.equal(a, b) for a, b in zip(projection_before, spr.projection.parameters()))
    online = [*policy.actor.koopman_head.parameters(), *spr.projection.parameters()]
    targets = [*spr.target_head.parameters(), *spr.target_projection.parameters()]
    assert not all(th.equal(a, b) for a, b in zip(head_before, policy.actor.koopman_head.parameters()))  # the actor's step
    tau = model.encoder_tau
    for before, param, target in zip(targets_before, online, targets, strict=True):
        th.testing.assert_close(target, (1 - tau) * before + tau * param.detach(), rtol=1e-5, atol=1e-6)


def _same_optimizer_state(a: dict, b: dict) -> bool:
    """Two optimiser state dicts equal in every entry: each parameter's step, moments and the param groups."""
    if a["param_groups"] != b["param_groups"] or a["state"].keys() != b["state"].keys():
        return False
    return all(a["state"][k].keys() == b["state"][k].keys()
               and all(th.equal(th.as_tensor(v), th.as_tensor(b["state"][k][name])) for name, v in a["state"][k].items())
               for k in a["state"])


@pytest.mark.parametrize("target", ["latent", "change"])
def test_save_load_keeps_the_loss_modules_and_their_adam_and_the_next_step_matches(tmp_path, target):
    """The loss's modules, its target and its whole Adam state survive save/load, and one gradient step of the loaded
    model on the same batch and random state moves every parameter exactly as the never-saved model's step does."""
    model = small_model(policy_kwargs={**SPR_POLICY, "self_predictive_target": target})
    model.learn(60)
    model.save(tmp_path / "spr.zip")
    loaded = RoboKoop.load(tmp_path / "spr.zip", env=model.env, device="cpu")
    assert loaded.policy.self_predictive.target == target
    for a, b in zip(model.policy.self_predictive.state_dict().values(), loaded.policy.self_predictive.state_dict().values()):
        assert th.equal(a, b)
    saved, restored = model.policy.self_predictive_optimizer.state_dict(), loaded.policy.self_predictive_optimizer.state_dict()
    assert len(saved["state"]) > 0 and _same_optimizer_state(saved, restored)

    loaded.replay_buffer = model.replay_buffer  # the buffer is not in the zip: the same data for both
    loaded._init_callback(None)  # learn() installs the auxiliary losses' callback, as it did for the original
    for m in (model, loaded):
        np.random.seed(11)  # the batch
        th.manual_seed(11)  # the crops and the sampled actions
        m._gradient_step(16)
    for (name, a), b in zip(model.policy.state_dict().items(), loaded.policy.state_dict().values(), strict=True):
        assert th.equal(a, b), name
    assert _same_optimizer_state(model.policy.self_predictive_optimizer.state_dict(),
                                 loaded.policy.self_predictive_optimizer.state_dict())


def test_self_predictive_head_lets_the_loss_step_the_actors_head_and_the_actor_step_reads_the_stepped_head():
    """With ``self_predictive_head`` the loss's Adam holds the head too, and its first step moves every head
    parameter by lr * g / (|g| + eps) for g the gradient of L_spr alone (Adam's first step by hand); the actor's
    step then runs on the head as stepped (no stale graph), and learning goes on."""
    lr = 1e-3
    model = small_model(learning_starts=40, learning_rate=lr, policy_kwargs={**SPR_POLICY, "self_predictive_head": True})
    model.learn(40)
    policy = model.policy
    head = list(policy.actor.koopman_head.parameters())
    held = {id(p) for group in policy.self_predictive_optimizer.param_groups for p in group["params"]}
    assert all(id(p) in held for p in head)
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    encodings = model._encode(batch)
    loss = model.aux_callback.losses(policy, encodings.latents, encodings.positives, batch.actions[:4], encodings.targets,
                                     batch.mask[:4], self_predictive_inputs=encodings.self_predictive_inputs,
                                     self_predictive_targets=encodings.self_predictive_targets)
    grads = th.autograd.grad(loss["self_predictive_loss"], head, retain_graph=True)
    before = [p.detach().clone() for p in head]
    eps = policy.self_predictive_optimizer.defaults["eps"]
    model._step_per_loss({f"train/{k}": v for k, v in loss.items()} | {"train/critic_loss": 0.0 * encodings.latents.sum()})
    for p, p0, g in zip(head, before, grads, strict=True):
        th.testing.assert_close(p.detach(), p0 - lr * g / (g.abs() + eps), rtol=0, atol=1e-6)
    # the actor's gradient is taken on the head as stepped: by hand, the actor loss on the stepped head's latents
    actor, critic = policy.actor, policy.critic
    th.manual_seed(7)
    latents = actor.koopman_head(encodings.actor_head_inputs)
    actions, log_prob = actor.action_log_prob_from_features(latents, actor.lqr_gains())
    q_pi = th.cat(critic.q_values(encodings.latents.detach(), actions), dim=1).min(dim=1, keepdim=True).values
    expected = th.autograd.grad((model._entropy_coefficient() * log_prob.reshape(-1, 1) - q_pi).mean(), head)
    seen = []
    actor.optimizer.register_step_pre_hook(lambda *_: seen.append([p.grad.detach().clone() for p in head]))
    th.manual_seed(7)
    logs = model._actor_and_entropy_update(encodings)
    assert np.isfinite(logs["train/actor_loss"])
    for got, want in zip(seen[0], expected, strict=True):  # a graph built before the step (fused Adam does not bump
        th.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)  # version counters) would mix old and new weights
    model.learn(30, reset_num_timesteps=False)
    assert model._n_updates > 20


@pytest.mark.parametrize("scale", [0.25, 0.0])
def test_encoder_lr_scale_shrinks_the_losss_encoder_step_and_not_its_heads(tmp_path, scale):
    """With ``self_predictive_encoder_lr_scale`` s, the loss's first Adam step moves every encoder parameter by
    s * lr * g / (|g| + eps) and every projection and predictor parameter by lr * g / (|g| + eps), for g the gradient
    of L_spr alone (Adam's first step by hand); the scale survives save/load and the learning-rate schedule."""
    lr = 1e-3
    model = small_model(learning_starts=40, learning_rate=lr,
                        policy_kwargs={**SPR_POLICY, "self_predictive_encoder_lr_scale": scale})
    model.learn(40)
    policy = model.policy
    encoder, heads = list(policy.encoder.parameters()), policy.self_predictive.trainable_parameters()
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    encodings = model._encode(batch)
    loss = model.aux_callback.losses(policy, encodings.latents, encodings.positives, batch.actions[:4], encodings.targets,
                                     batch.mask[:4], self_predictive_inputs=encodings.self_predictive_inputs,
                                     self_predictive_targets=encodings.self_predictive_targets)["self_predictive_loss"]
    grads = th.autograd.grad(loss, encoder + heads, retain_graph=True, allow_unused=True)  # the critic head: unused
    grads = [th.zeros_like(p) if g is None else g for p, g in zip(encoder + heads, grads, strict=True)]
    assert float(max(g.abs().max() for g in grads[:len(encoder)])) > 0
    before = [p.detach().clone() for p in encoder + heads]
    eps = policy.self_predictive_optimizer.defaults["eps"]
    # the critic's Adam sees a zero gradient, so its first step leaves the encoder where it is
    model._step_per_loss({"train/self_predictive_loss": loss, "train/critic_loss": 0.0 * encodings.latents.sum()})
    steps = [scale * lr] * len(encoder) + [lr] * len(heads)
    for p, p0, g, step in zip(encoder + heads, before, grads, steps, strict=True):
        th.testing.assert_close(p.detach(), p0 - step * g / (g.abs() + eps), rtol=0, atol=1e-6)
    model.save(tmp_path / "scaled.zip")
    loaded = RoboKoop.load(tmp_path / "scaled.zip", env=model.env, device="cpu")
    loaded.learn(10, reset_num_timesteps=False)  # the learning-rate schedule, applied each update, keeps the scale
    assert [group["lr"] for group in loaded.policy.self_predictive_optimizer.param_groups] == [scale * lr, lr]


@pytest.mark.parametrize("options,message", [
    ({"self_predictive": "yes"}, "self_predictive must be True or False"),
    ({"self_predictive_head": True}, "self_predictive_head=True needs self_predictive=True"),
    ({"self_predictive": True, "self_predictive_head": 1}, "self_predictive_head must be True or False"),
    ({"self_predictive": True, "actor_features": "shared"}, "self_predictive=True needs an actor head"),
    ({"self_predictive": True, "encoder_updates": "joint"}, "encoder_updates='per_loss'"),
    ({"self_predictive_target": "change"}, "self_predictive_target='change' needs self_predictive=True"),
    ({"self_predictive": True, "self_predictive_target": "delta"}, "self_predictive_target must be one of"),
    ({"self_predictive_encoder_lr_scale": 0.5}, "self_predictive_encoder_lr_scale=0.5 needs self_predictive=True"),
    ({"self_predictive": True, "self_predictive_encoder_lr_scale": -0.1}, "self_predictive_encoder_lr_scale must be a finite"),
    ({"self_predictive": True, "self_predictive_encoder_lr_scale": "0.5"}, "self_predictive_encoder_lr_scale must be a finite"),
])
def test_unsupported_settings_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        small_model(policy_kwargs={**SMALL_POLICY, **options})


@pytest.mark.parametrize("n_step,target", [(1, "latent"), (3, "latent"), (1, "change"), (3, "change")])
def test_the_targets_are_the_target_head_of_the_key_trunk_on_each_later_frame(n_step, target):
    """With crops the size of the frames (no shift), the SPR targets of sample p at step k are
    ``target_head(key_encoder.trunk(o_{t+k+1}))``, computed here from the raw frames, for the one-step and the 3-step
    critic target (whose key rows are laid out differently); moving only ``target_head`` moves them and nothing
    else of the step's encodings; the inputs are the actor latents of o_t with gradient into the encoder."""
    from sb3_robokoop.returns import n_step_returns

    frame_size = 32  # LinearPointMass' frames
    policy = {**SPR_POLICY, "features_extractor_kwargs": {**SPR_POLICY["features_extractor_kwargs"], "crop_size": frame_size},
              "self_predictive_target": target}
    model = small_model(policy_kwargs=policy, n_step=n_step)
    model.learn(60)
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    returns = n_step_returns(batch.step_rewards, batch.step_dones, batch.mask, model.gamma, model.n_step)
    encodings = model._encode(batch, returns.bootstrap_index)
    n_pred, horizon = model.prediction_batch_size(16), model.koopman_horizon
    frames = batch.observations[:n_pred].float() / 255.0  # (P, H + 1, C, h, w)
    spr, key_encoder, head = model.policy.self_predictive, model.policy.key_encoder, model.policy.actor.koopman_head
    with th.no_grad():
        expected = spr.target_head(key_encoder.trunk(frames[:, 1:].flatten(0, 1))).reshape(n_pred, horizon, -1)
    th.testing.assert_close(encodings.self_predictive_targets, expected, rtol=1e-5, atol=1e-6)
    if target == "change":  # and o_t's, which each target's change is taken from
        with th.no_grad():
            start_target = spr.target_head(key_encoder.trunk(frames[:, 0]))
        th.testing.assert_close(encodings.self_predictive_start_target, start_target, rtol=1e-5, atol=1e-6)
    else:
        assert encodings.self_predictive_start_target is None

    inputs = encodings.self_predictive_inputs
    th.testing.assert_close(inputs, head(model.policy.encoder.trunk(frames[:, 0])), rtol=1e-5, atol=1e-6)
    trunk_weight = model.policy.encoder.trunk_output_layer.weight
    assert th.autograd.grad(inputs.sum(), trunk_weight)[0].abs().sum() > 0

    with th.no_grad():
        spr.target_head[0].weight.add_(0.05)
    moved = model._encode(batch, returns.bootstrap_index)
    assert not th.allclose(moved.self_predictive_targets, encodings.self_predictive_targets)
    for field in encodings._fields:
        if field not in ("self_predictive_targets", "self_predictive_start_target") and getattr(encodings, field) is not None:
            assert th.equal(getattr(moved, field), getattr(encodings, field)), field
