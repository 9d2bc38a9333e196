"""RoboKoop as an SB3 algorithm: training, save/load, gradient routing, bad input."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

from sb3_robokoop import RoboKoop
from sb3_robokoop.callbacks import AuxiliaryLossCallback
from sb3_robokoop.encoders import RunningCentre
from sb3_robokoop.envs import LinearPointMass
from sb3_robokoop.returns import NStepReturns
from sb3_robokoop.robokoop.robokoop import constant_share
from tests.helpers import ACTION_ROUNDING, SMALL_POLICY, pixel_env, small_model, target_and_soft_values


def test_learn_logs_every_loss_and_koopman_diagnostic():
    model = small_model()
    model.learn(120)
    logged = model.logger.name_to_value
    for key in ("train/critic_loss", "train/actor_loss", "train/contrastive_loss", "train/prediction_loss",
                "train/ent_coef", "koopman/dt", "koopman/mu_min", "koopman/mu_max"):
        assert key in logged, key
    assert model.goal_source == "goal image"
    assert isinstance(model.aux_callback, AuxiliaryLossCallback)


def test_defaults_are_the_papers():
    model = RoboKoop("CnnPolicy", pixel_env(), buffer_size=10, policy_kwargs=dict(features_extractor_kwargs=dict(crop_size=28)),
                     device="cpu")
    assert (model.learning_rate, model.batch_size, model.gamma, model.tau, model.encoder_tau) == (1e-3, 128, 0.99, 0.01, 0.05)
    assert (model.learning_starts, model.koopman_horizon, model.koopman_coef, model.alpha_lr) == (1000, 5, 0.1, 1e-4)
    assert model.ent_coef_optimizer.param_groups[0]["betas"][0] == 0.5
    assert model.log_ent_coef.exp().item() == pytest.approx(0.1)
    policy = model.policy
    assert policy.encoder.features_dim == 256 and policy.actor.dynamics.n_modes == 128
    assert policy.net_arch == [1024, 1024] and policy.actor.lqr.horizon == 5
    assert len(policy.encoder.convs) == 9  # 4 convolutions + ReLUs + flatten
    small = RoboKoop("CnnPolicy", pixel_env(), buffer_size=10, learning_starts=100, device="cpu",
                     policy_kwargs=dict(features_extractor_kwargs=dict(crop_size=28)))
    small.learn(30)  # 30 transitions into 10 slots: the buffer keeps only the newest
    buffer = small.replay_buffer
    assert buffer.full and buffer.size() <= 10 and sorted(buffer.stamps) == list(range(buffer._stamp - 10, buffer._stamp))


@pytest.mark.parametrize("actor_features,bf16", [("shared", False), ("own_head", False), ("own_head", True), ("latent_head", True)])
def test_actor_loss_leaves_the_encoder_without_gradient(actor_features, bf16):
    model = small_model(bf16=bf16, policy_kwargs={**SMALL_POLICY, "actor_features": actor_features})
    model.learn(60)
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    encodings, _ = model._critic_and_auxiliary_update(batch)
    model.policy.zero_grad(set_to_none=True)
    model._actor_and_entropy_update(encodings)
    conv_grads = [p.grad for p in model.policy.encoder.parameters()]
    assert all(g is None or float(g.abs().max()) == 0.0 for g in conv_grads)
    actor = model.policy.actor
    assert actor.dynamics.omega.grad is not None and float(actor.dynamics.omega.grad.abs().max()) > 0
    assert float(actor.lqr.log_q.grad.abs().max()) > 0 and float(actor.lqr.log_r.grad.abs().max()) > 0
    if actor_features != "shared":  # the actor loss trains the actor's own head
        assert all(float(p.grad.abs().max()) > 0 for p in actor.koopman_head.parameters())


@pytest.mark.parametrize("actor_features,prediction_trains_encoder",
                         [("own_head", False), ("latent_head", False), ("own_head", True)])
def test_own_head_is_trained_by_the_actor_alone_and_its_latent_drives_the_lqr(actor_features, prediction_trains_encoder):
    """With the actor's own head the critic and auxiliary step leaves the head as it was (the prediction
    loss trains the dynamics, and with ``prediction_trains_encoder`` the encoder, never the head), and the
    deterministic action is the LQR control of the head's latent: on the encoder's trunk (own_head) or on
    its latent (latent_head)."""
    model = small_model(policy_kwargs={**SMALL_POLICY, "actor_features": actor_features,
                                       "prediction_trains_encoder": prediction_trains_encoder})
    model.learn(60)
    actor = model.policy.actor
    head_before = [p.detach().clone() for p in actor.koopman_head.parameters()]
    control_before = actor.dynamics.control_real.detach().clone()
    model._critic_and_auxiliary_update(model.replay_buffer.sample_sequences(16, model.koopman_horizon))
    assert all(th.equal(a, b) for a, b in zip(head_before, actor.koopman_head.parameters()))
    assert not th.equal(control_before, actor.dynamics.control_real)  # the prediction loss stepped the dynamics
    obs = model.env.reset()
    with th.no_grad():
        frames = th.as_tensor(obs).float() / 255.0  # the model's env is channel-first already (VecTransposeImage)
        encoder = model.policy.encoder
        z = actor.koopman_head(encoder(frames) if actor_features == "latent_head" else encoder.trunk(frames))
        gain, offset = actor.lqr_gains()
        expected = th.tanh(offset - z @ gain.T)
    low, high = model.action_space.low, model.action_space.high
    action = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(action, low + 0.5 * (expected.numpy() + 1.0) * (high - low), rtol=1e-5, atol=1e-5)


def lqr_action_of_head_output(model, pre_norm, norm, gain, offset):
    """The squashed deterministic action (NumPy) of an actor head's output before its LayerNorm ``norm``: the LayerNorm,
    the LQR's mean ``-K_0 y + k_0`` and tanh rescaled to the action space."""
    y = (pre_norm - pre_norm.mean(-1, keepdims=True)) / np.sqrt(pre_norm.var(-1, keepdims=True) + norm.eps)
    y = y * norm.weight.detach().numpy() + norm.bias.detach().numpy()
    low, high = model.action_space.low, model.action_space.high
    return low + 0.5 * (np.tanh(offset - y @ gain.T) + 1.0) * (high - low)


def test_actor_head_arch_lifts_the_trunk_through_relu_layers_before_the_lqr_and_survives_save_load(tmp_path):
    """``actor_head_arch=[16, 12]``: the actor's head is Linear-ReLU-Linear-ReLU-Linear-LayerNorm on the trunk, its
    output (computed here by hand in NumPy from its weights) is the latent the LQR acts on, the actor loss trains its
    first layer, and a saved model rebuilds the same head and actions."""
    model = small_model(policy_kwargs={**SMALL_POLICY, "actor_head_arch": [16, 12]})
    head = model.policy.actor.koopman_head
    linears = [m for m in head if isinstance(m, th.nn.Linear)]
    assert [type(m).__name__ for m in head] == ["Linear", "ReLU", "Linear", "ReLU", "Linear", "LayerNorm"]
    assert [(m.in_features, m.out_features) for m in linears][1:] == [(16, 12), (12, 32)]
    first_before = linears[0].weight.detach().clone()
    model.learn(70)
    assert not th.equal(first_before, linears[0].weight)  # the actor loss reaches the hidden layer

    obs = model.env.reset()
    with th.no_grad():
        trunk = model.policy.encoder.trunk(th.as_tensor(obs).float() / 255.0).numpy().astype(np.float64)
        gain, offset = (t.numpy().astype(np.float64) for t in model.policy.actor.lqr_gains())
    (w1, b1), (w2, b2), (w3, b3) = [(m.weight.detach().numpy().astype(np.float64), m.bias.detach().numpy()) for m in linears]
    x = np.maximum(np.maximum(trunk @ w1.T + b1, 0.0) @ w2.T + b2, 0.0) @ w3.T + b3
    expected = lqr_action_of_head_output(model, x, head[-1], gain, offset)
    action = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(action, expected, rtol=1e-4, atol=1e-5)

    model.save(tmp_path / "lifted")
    loaded = RoboKoop.load(tmp_path / "lifted", device="cpu")
    assert loaded.policy.koopman_options["actor_head_arch"] == [16, 12]
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], action)


def test_feedforward_control_adds_a_learned_constant_to_the_lqr_mean_and_survives_save_load(tmp_path):
    """``feedforward_control=True``: the mean is ``-K_0 y + k_0 + u_ff`` (computed here in NumPy from the LQR's gains,
    the head's latent and ``u_ff``), ``u_ff`` starts at 0 and the actor loss moves it, and a saved model keeps it."""
    model = small_model(policy_kwargs={**SMALL_POLICY, "feedforward_control": True})
    actor = model.policy.actor
    assert th.equal(actor.feedforward.detach(), th.zeros(model.action_space.shape[0]))
    assert any(p is actor.feedforward for group in actor.optimizer.param_groups for p in group["params"])
    model.learn(70)
    feedforward = actor.feedforward.detach().numpy().astype(np.float64)
    assert np.abs(feedforward).min() > 0  # the actor loss reaches it

    obs = model.env.reset()
    with th.no_grad():
        y = actor.koopman_latent(model.policy.encoder, th.as_tensor(obs).float() / 255.0).numpy().astype(np.float64)
        gain, offset = (t.numpy().astype(np.float64) for t in actor.lqr_gains())
    low, high = model.action_space.low, model.action_space.high
    expected = low + 0.5 * (np.tanh(offset - y @ gain.T + feedforward) + 1.0) * (high - low)
    action = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(action, expected, rtol=1e-4, atol=1e-5)
    without = low + 0.5 * (np.tanh(offset - y @ gain.T) + 1.0) * (high - low)
    assert np.abs(action - without).max() > 1e-4  # the term is in the action, not beside it

    model.save(tmp_path / "feedforward")
    loaded = RoboKoop.load(tmp_path / "feedforward", device="cpu")
    assert loaded.policy.koopman_options["feedforward_control"] is True
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], action)
    assert small_model().policy.actor.feedforward is None  # off unless asked for


def test_running_centre_centres_each_training_batch_and_keeps_a_running_mean_for_single_and_eval_inputs():
    """``RunningCentre``: in training mode a batch is centred on its own mean (gradient included: the common part of
    the inputs gets none); under autograd the first batch sets the running mean and each later one moves it by
    ``momentum`` (the recurrence in NumPy); a no-grad batch leaves it; one input, and every input in eval mode, is
    centred on the running mean."""
    centre = RunningCentre(3, momentum=0.25)
    rng = np.random.default_rng(0)
    batches = [rng.normal(loc=5.0, size=(8, 3)) for _ in range(4)]
    expected = batches[0].mean(0)
    for i, batch in enumerate(batches):
        inputs = th.tensor(batch, dtype=th.float32, requires_grad=True)
        out = centre(inputs)
        if i:
            expected = 0.75 * expected + 0.25 * batch.mean(0)
        np.testing.assert_allclose(centre.running_mean.numpy(), expected, rtol=1e-6)
        np.testing.assert_allclose(out.detach().numpy(), batch - batch.mean(0), rtol=1e-5, atol=1e-5)
        (grad,) = th.autograd.grad(out[:, 0].sum(), inputs)
        np.testing.assert_allclose(grad.numpy(), 0.0, atol=1e-6)  # a shift of every input changes nothing
    with th.no_grad():
        np.testing.assert_allclose(centre(th.ones(8, 3)).numpy(), 0.0, atol=1e-6)
    single = rng.normal(size=(1, 3))
    np.testing.assert_allclose(centre(th.tensor(single, dtype=th.float32)).detach().numpy(), single - expected, rtol=1e-5)
    centre.eval()
    np.testing.assert_allclose(centre(th.tensor(batches[0], dtype=th.float32)).detach().numpy(), batches[0] - expected,
                               rtol=1e-5)
    np.testing.assert_allclose(centre.running_mean.numpy(), expected, rtol=1e-6)
    with pytest.raises(ValueError, match="momentum"):
        RunningCentre(3, momentum=0.0)


def test_actor_head_centring_subtracts_the_trunks_running_mean_before_the_head_and_survives_save_load(tmp_path):
    """``actor_head_centring=True``: over a run, the head's running mean is the recurrence (NumPy) of the batches of the
    calls that train it (at least one per gradient step; acting and the no-grad targets leave it), the action (one
    frame, eval mode) is the LQR's on LayerNorm(W (f - mean) + b) (NumPy), the SPR-form loss's EMA head follows the
    mean, and a saved model keeps it; without a head, or given a non-bool, the option is refused."""
    model = small_model(policy_kwargs={**SMALL_POLICY, "actor_head_centring": True, "self_predictive": True})
    policy = model.policy
    head = policy.actor.koopman_head
    assert [type(m).__name__ for m in head] == ["RunningCentre", "Linear", "LayerNorm"]
    calls = []
    head[0].register_forward_pre_hook(
        lambda module, args: calls.append((module.training and th.is_grad_enabled() and len(args[0]) > 1,
                                           args[0].detach().double().mean(0))))
    model.learn(120)
    trained = [batch_mean.numpy() for trains, batch_mean in calls if trains]
    assert len(trained) >= model._n_updates > 0 and len(trained) < len(calls)
    expected = trained[0]
    for batch_mean in trained[1:]:
        expected = (1 - head[0].momentum) * expected + head[0].momentum * batch_mean
    mean = head[0].running_mean.numpy().astype(np.float64)
    np.testing.assert_allclose(mean, expected, rtol=1e-4, atol=1e-6)
    target_mean = policy.self_predictive.target_head[0].running_mean.numpy()
    assert np.abs(target_mean).mean() > 0 and np.abs(target_mean - mean).mean() < np.abs(mean).mean()

    obs = model.env.reset()
    with th.no_grad():
        trunk = policy.encoder.trunk(th.as_tensor(obs).float() / 255.0).numpy().astype(np.float64)
        gain, offset = (t.numpy().astype(np.float64) for t in policy.actor.lqr_gains())
    linear = head[1]
    x = (trunk - mean) @ linear.weight.detach().numpy().T + linear.bias.detach().numpy()
    expected = lqr_action_of_head_output(model, x, head[2], gain, offset)
    action = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(action, expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(head[0].running_mean.numpy(), mean.astype(np.float32))  # acting does not move it

    model.save(tmp_path / "centred")
    loaded = RoboKoop.load(tmp_path / "centred", device="cpu")
    np.testing.assert_array_equal(loaded.policy.actor.koopman_head[0].running_mean.numpy(), mean.astype(np.float32))
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], action)
    assert type(small_model().policy.actor.koopman_head[0]).__name__ == "Linear"  # off unless asked for
    with pytest.raises(ValueError, match="actor_head_centring"):
        small_model(policy_kwargs={**SMALL_POLICY, "actor_head_centring": True, "actor_features": "shared"})
    with pytest.raises(ValueError, match="actor_head_centring"):
        small_model(policy_kwargs={**SMALL_POLICY, "actor_head_centring": 1})


def _prediction_loss(model, batch, seed):
    """L_pred of one batch, the random crops drawn from ``seed``."""
    th.manual_seed(seed)
    encodings = model._encode(batch)
    n_pred = encodings.targets.shape[0]
    return model.aux_callback.losses(model.policy, encodings.latents, encodings.positives, batch.actions[:n_pred],
                                     encodings.targets, batch.mask[:n_pred],
                                     prediction_inputs=encodings.prediction_inputs)["prediction_loss"]


def _prediction_gradients(actor_features, trains_encoder):
    """L_pred's autograd gradient at the encoder's last convolution (None without a path), its central finite
    difference along a random direction, that direction, and the convolution's gradient when the prediction loss's
    optimiser (``koopman_optimizer``) stepped, and whether that optimiser holds the encoder."""
    model = small_model(policy_kwargs={**SMALL_POLICY, "actor_features": actor_features,
                                       "prediction_trains_encoder": trains_encoder})
    model.learn(60)
    model.aux_callback.contrastive_coef = 0.0  # the auxiliary step is then L_pred alone
    conv = model.policy.encoder.trunk_output_layer.weight
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    grad = th.autograd.grad(_prediction_loss(model, batch, seed=5), conv, allow_unused=True)[0]
    direction = th.randn(conv.shape, generator=th.Generator().manual_seed(1))
    eps = 1e-3  # small: ReLU kinks and the LayerNorm bend L_pred within 1e-2
    with th.no_grad():
        conv += eps * direction
        up = _prediction_loss(model, batch, seed=5).item()
        conv -= 2 * eps * direction
        down = _prediction_loss(model, batch, seed=5).item()
        conv += eps * direction
    optimizer = model.policy.koopman_optimizer
    held = {id(p) for group in optimizer.param_groups for p in group["params"]}
    holds_encoder = all(id(p) in held for p in model.policy.encoder.parameters())
    stepped = []
    optimizer.register_step_pre_hook(lambda *_: stepped.append(conv.grad if holds_encoder else None))
    model._critic_and_auxiliary_update(batch)
    return grad, (up - down) / (2 * eps), direction, stepped[0], holds_encoder


@pytest.mark.parametrize("actor_features", ["own_head", "latent_head"])
def test_prediction_trains_encoder_sends_the_exact_prediction_gradient_to_the_encoder(actor_features):
    """With ``prediction_trains_encoder`` L_pred's autograd gradient at the encoder's last convolution matches a
    central finite difference of L_pred along a random direction, and the per-loss step hands it to L_pred's own
    Adam, which then holds the encoder; without it (the default) the encoder gets no L_pred gradient although
    L_pred depends on it, and L_pred's Adam holds the dynamics alone."""
    grad, finite_difference, direction, stepped, holds_encoder = _prediction_gradients(actor_features, trains_encoder=True)
    assert abs(finite_difference) > 1e-6
    assert float((grad * direction).sum()) == pytest.approx(finite_difference, rel=2e-2)
    assert stepped is not None and float(stepped.abs().max()) > 0 and holds_encoder
    grad, finite_difference, _, stepped, holds_encoder = _prediction_gradients(actor_features, trains_encoder=False)
    assert abs(finite_difference) > 1e-6  # L_pred depends on the encoder, but its gradient stops at the head
    assert grad is None and stepped is None and not holds_encoder


def test_critic_target_bootstraps_except_at_terminations():
    """Against a hand assembly of r + gamma (1 - d) (min(Q1', Q2') - alpha log pi'), with the same sampled u'."""
    model = small_model()
    model.learn(60)
    batch = model.replay_buffer.sample_sequences(8, model.koopman_horizon)
    encodings = model._encode(batch)
    dones = th.tensor([[1.0], [0.0]] * 4)
    returns = NStepReturns(th.arange(8.0).reshape(8, 1), 0.99 * (1 - dones), th.ones(8, dtype=th.long))
    target, soft = target_and_soft_values(model, encodings, returns)
    for i in range(8):
        if i % 2 == 0:  # terminal: the reward alone
            assert target[i, 0].item() == float(i)
        else:
            assert target[i, 0].item() == pytest.approx(i + 0.99 * soft[i], rel=1e-5, abs=1e-5)


def test_target_networks_are_exponential_moving_averages():
    """After one gradient step: key = (1 - 0.05) key + 0.05 encoder and Q_targ = (1 - 0.01) Q_targ + 0.01 Q."""
    model = small_model()
    model.learn(60)
    policy = model.policy
    key_before = [p.detach().clone() for p in policy.key_encoder.parameters()]
    target_before = [p.detach().clone() for p in policy.critic_target.q_parameters()]
    model._gradient_step(16)
    for old, key, online in zip(key_before, policy.key_encoder.parameters(), policy.encoder.parameters()):
        th.testing.assert_close(key, 0.95 * old + 0.05 * online)
    for old, target, online in zip(target_before, policy.critic_target.q_parameters(), policy.critic.q_parameters()):
        th.testing.assert_close(target, 0.99 * old + 0.01 * online)


def test_critic_and_auxiliary_losses_train_the_encoder():
    model = small_model()
    model.learn(60)
    before = [p.detach().clone() for p in model.policy.encoder.parameters()]
    model._critic_and_auxiliary_update(model.replay_buffer.sample_sequences(16, model.koopman_horizon))
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.encoder.parameters()))


@pytest.mark.parametrize("actor_features", ["shared", "own_head"])
def test_each_image_is_encoded_once_per_gradient_step(actor_features):
    """Counted at the convolutions, where the cost is: the actor's own head reuses the encoder's trunk features."""
    model = small_model(prediction_batch_fraction=1.0, policy_kwargs={**SMALL_POLICY, "actor_features": actor_features})
    model.learn(60)
    counts = {"query": 0, "key": 0}
    hooks = [model.policy.encoder.convs.register_forward_hook(lambda m, i, o: counts.__setitem__("query", counts["query"] + len(o))),
             model.policy.key_encoder.convs.register_forward_hook(lambda m, i, o: counts.__setitem__("key", counts["key"] + len(o)))]
    model._gradient_step(16)
    for h in hooks:
        h.remove()
    horizon = model.koopman_horizon
    # query: o_t once; key: one positive crop of o_t, o_{t+1..t+H}, and the goal image.
    assert counts == {"query": 16, "key": 16 * (1 + horizon) + 1}
    model.prediction_batch_fraction = 0.25
    counts.update(query=0, key=0)
    hooks = [model.policy.encoder.convs.register_forward_hook(lambda m, i, o: counts.__setitem__("query", counts["query"] + len(o))),
             model.policy.key_encoder.convs.register_forward_hook(lambda m, i, o: counts.__setitem__("key", counts["key"] + len(o)))]
    model._gradient_step(16)
    # the far prediction targets o_{t+2..t+H} only for a quarter of the batch
    assert counts == {"query": 16, "key": 16 * 2 + 4 * (horizon - 1) + 1}


def test_auxiliary_losses_can_be_configured_or_switched_off():
    """A coefficient scales its loss (0.5 x the unit-weight loss on the same encodings), and a zero coefficient
    leaves the contrastive head without gradient: W stays at its initial value through training."""
    model = small_model()
    w_initial = model.policy.contrastive.W.detach().clone()
    model.learn(80, callback=AuxiliaryLossCallback(contrastive_coef=0.0, prediction_coef=0.5))
    assert "train/contrastive_loss" not in model.logger.name_to_value
    assert th.equal(model.policy.contrastive.W, w_initial)
    batch = model.replay_buffer.sample_sequences(16, model.koopman_horizon)
    e = model._encode(batch)
    n_pred = e.targets.shape[0]
    args = (model.policy, e.latents, e.positives, batch.actions[:n_pred], e.targets, batch.mask[:n_pred])
    half = model.aux_callback.losses(*args, prediction_inputs=e.prediction_inputs)
    unit = AuxiliaryLossCallback(contrastive_coef=1.0, prediction_coef=1.0).losses(*args, prediction_inputs=e.prediction_inputs)
    assert set(half) == {"prediction_loss"} and float(unit["contrastive_loss"]) > 0
    th.testing.assert_close(half["prediction_loss"], 0.5 * unit["prediction_loss"])
    plain = small_model(auxiliary_losses=False)
    plain.learn(80)
    assert plain.aux_callback is None and "train/prediction_loss" not in plain.logger.name_to_value


@pytest.mark.parametrize("kwargs", [dict(dynamics="dense"), dict(controller="mlp"), dict(mu_init="learnable", omega_init="random"),
                                    dict(actor_features="own_head"), dict(actor_features="latent_head"), dict(control="per_step"),
                                    dict(actor_features="latent_head", actor_head_arch=[16]),
                                    dict(actor_head_arch=[16], self_predictive=True, self_predictive_head=True)])
def test_variants_train(kwargs):
    model = small_model(policy_kwargs={**SMALL_POLICY, **kwargs}, diagnostics_interval=5)
    model.learn(70)
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])
    if kwargs.get("controller") != "mlp":  # the LQR variants log the closed-loop spectral radius
        assert np.isfinite(model.closed_loop_spectral_radius())


@pytest.mark.parametrize("actor_features", ["shared", "own_head"])
def test_one_step_prediction_horizon_trains(actor_features):
    """koopman_horizon=1 (the sampler's lower bound) has no far targets o_{t+2..}: the step must still run."""
    model = small_model(koopman_horizon=1, policy_kwargs={**SMALL_POLICY, "actor_features": actor_features})
    model.learn(80)
    assert np.isfinite(model.logger.name_to_value["train/prediction_loss"])


def test_mlp_policy_on_states():
    env = make_vec_env(LinearPointMass, n_envs=1, seed=0, env_kwargs=dict(observation="state"))
    model = RoboKoop("MlpPolicy", env, learning_starts=30, batch_size=16, buffer_size=500, device="cpu",
                     policy_kwargs=dict(features_extractor_kwargs=dict(features_dim=16), net_arch=[32, 32]))
    model.learn(60)
    assert model.goal_source == "learned latent"
    assert model.predict(env.reset(), deterministic=True)[0].shape == (1, 2)


def test_adam_is_fused_where_torch_has_it_unless_told_otherwise():
    from sb3_robokoop.robokoop.policies import fused_adam_available

    model = small_model()
    optimizers = [model.actor.optimizer, model.critic.optimizer, model.policy.koopman_optimizer]
    expected = fused_adam_available(th.optim.Adam, th.device("cpu"))
    assert all(group["fused"] is expected for opt in optimizers for group in opt.param_groups)
    assert not fused_adam_available(th.optim.SGD, th.device("cpu"))
    plain = small_model(policy_kwargs={**SMALL_POLICY, "optimizer_kwargs": {"fused": False}})
    assert all(not group["fused"] for group in plain.actor.optimizer.param_groups)


def test_mlp_policy_is_sized_for_states_unless_told():
    env = make_vec_env(LinearPointMass, n_envs=1, seed=0, env_kwargs=dict(observation="state"))
    model = RoboKoop("MlpPolicy", env, buffer_size=10, device="cpu")
    assert model.policy.net_arch == [256, 256] and model.policy.encoder.features_dim == 64
    assert [layer.out_features for layer in model.critic.qf0 if isinstance(layer, th.nn.Linear)] == [256, 256, 1]
    sized = RoboKoop("MlpPolicy", env, buffer_size=10, device="cpu",
                     policy_kwargs=dict(net_arch=[32], features_extractor_kwargs=dict(features_dim=16, hidden_dim=8)))
    assert sized.policy.net_arch == [32] and sized.policy.encoder.features_dim == 16
    assert RoboKoop("CnnPolicy", pixel_env(), buffer_size=10, device="cpu",
                    policy_kwargs=dict(features_extractor_kwargs=dict(crop_size=28))).policy.net_arch == [1024, 1024]


LOAD_SCRIPT = textwrap.dedent(
    """
    import sys, numpy as np
    from sb3_robokoop import RoboKoop
    model = RoboKoop.load(sys.argv[1], device="cpu")
    obs = np.load(sys.argv[2])
    np.save(sys.argv[3], model.predict(obs, deterministic=True)[0])
    model.load_replay_buffer(sys.argv[4])
    print(model.replay_buffer.size())
    """
)


def test_save_load_in_a_new_process_gives_identical_actions(tmp_path):
    model = small_model()
    model.learn(80)
    with th.no_grad():  # randomise every parameter so nothing matches by accident
        for p in model.policy.parameters():
            p.add_(0.05 * th.randn_like(p))
    env = model.get_env()
    obs = np.stack([env.reset()[0]] + [env.step(np.zeros((1, 2)))[0][0] for _ in range(5)])
    expected = model.predict(obs, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    np.save(tmp_path / "obs.npy", obs)
    script = tmp_path / "load.py"
    script.write_text(LOAD_SCRIPT)
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "model.zip"), str(tmp_path / "obs.npy"),
                          str(tmp_path / "actions.npy"), str(tmp_path / "buffer.pkl")], capture_output=True, text=True, check=True)
    np.testing.assert_allclose(np.load(tmp_path / "actions.npy"), expected, rtol=0, atol=ACTION_ROUNDING)
    assert int(out.stdout.strip().splitlines()[-1]) == model.replay_buffer.size()


def test_load_continues_training_with_an_env(tmp_path):
    model = small_model()
    model.learn(60)
    model.save(tmp_path / "m.zip")
    loaded = RoboKoop.load(tmp_path / "m.zip", env=pixel_env(1), device="cpu")
    assert loaded.goal_source == "goal image"
    loaded.learning_starts = 0
    loaded.learn(30, reset_num_timesteps=False)
    assert loaded.num_timesteps == 90


# ----------------------------------------------------------------------------- bad input
class _Discrete(gym.Env):
    observation_space = gym.spaces.Box(0, 255, (32, 32, 3), np.uint8)
    action_space = gym.spaces.Discrete(3)


def test_set_goal_retargets_the_lqr_without_training_and_survives_save_load(tmp_path):
    from sb3_robokoop.robokoop.robokoop import GOAL_FRAME

    model = small_model()
    model.learn(60)
    actor, obs = model.policy.actor, model.env.reset()
    env_goal, env_action = actor.goal().clone(), model.predict(obs, deterministic=True)[0]
    parameters = [p.detach().clone() for p in model.policy.parameters()]
    new_goal = LinearPointMass(image_size=32).reset(seed=5)[0]  # the point mass where a reset put it, not at the origin
    model.set_goal(new_goal)
    assert model.goal_source == GOAL_FRAME and not th.equal(actor.goal(), env_goal)
    moved = model.predict(obs, deterministic=True)[0]
    assert not np.allclose(moved, env_action)
    assert all(th.equal(a, b) for a, b in zip(parameters, model.policy.parameters()))  # no gradient step
    model.save(tmp_path / "m.zip")
    for env in (None, pixel_env(1)):  # with an env, its own goal image must not replace the frame
        loaded = RoboKoop.load(tmp_path / "m.zip", env=env, device="cpu")
        assert loaded.goal_source == GOAL_FRAME and th.equal(loaded.policy.actor.goal(), actor.goal())
        np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], moved, rtol=1e-6)
    model.set_goal(None)
    assert model.goal_source == "goal image" and th.equal(actor.goal(), env_goal)
    with pytest.raises(ValueError, match=r"shape \(32, 32, 3\)"):
        model.set_goal(np.zeros((28, 28, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        model.set_goal(new_goal.astype(np.float32))
    state = RoboKoop("MlpPolicy", make_vec_env(LinearPointMass, n_envs=1, env_kwargs=dict(observation="state")), buffer_size=10)
    with pytest.raises(ValueError, match="image policy"):
        state.set_goal(new_goal)


def _closed_loop_fixed_point(actor):
    """z* = A z* + B (-K z* + k), solved with NumPy: where the deterministic closed loop settles in the latent."""
    a, b, _ = actor.closed_loop()
    with th.no_grad():
        gain, offset = actor.lqr_gains()
    a, b, gain, offset = (t.double().numpy() for t in (a, b, gain, offset))
    return np.linalg.solve(np.eye(len(a)) - a + b @ gain, b @ offset)


def test_set_goal_moves_the_closed_loop_fixed_point_toward_the_new_goal_latent():
    """Re-targeting moves z* (linear in the goal: z*(g) = M g) in the direction the goal latent moved,
    and brings it nearer the new goal latent than the old z* was."""
    model = small_model()
    model.learn(60)
    actor = model.policy.actor
    old_goal, old_fixed = actor.goal().double().numpy(), _closed_loop_fixed_point(actor)
    model.set_goal(LinearPointMass(image_size=32, goal=(1.0, -1.0)).goal_image())
    new_goal, new_fixed = actor.goal().double().numpy(), _closed_loop_fixed_point(actor)
    assert np.dot(new_fixed - old_fixed, new_goal - old_goal) > 0
    assert np.linalg.norm(new_fixed - new_goal) < np.linalg.norm(old_fixed - new_goal)
    model.set_goal(None)
    np.testing.assert_allclose(_closed_loop_fixed_point(actor), old_fixed, rtol=1e-6, atol=1e-9)


def test_discrete_actions_are_refused():
    with pytest.raises(ValueError, match="continuous Box action space"):
        RoboKoop("CnnPolicy", make_vec_env(_Discrete, n_envs=1), device="cpu")


def test_unbounded_actions_are_refused():
    class Unbounded(_Discrete):
        action_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    with pytest.raises(ValueError, match="bounded action space"):
        RoboKoop("CnnPolicy", make_vec_env(Unbounded, n_envs=1), device="cpu")


def test_cnn_policy_needs_images():
    env = make_vec_env(LinearPointMass, n_envs=1, env_kwargs=dict(observation="state"))
    with pytest.raises(ValueError, match="CnnPolicy needs"):
        RoboKoop("CnnPolicy", env, device="cpu")


def test_image_smaller_than_crop_is_refused():
    with pytest.raises(ValueError, match="smaller than crop_size=84"):
        RoboKoop("CnnPolicy", pixel_env(), buffer_size=10, device="cpu")


def test_wrong_frame_stack_is_refused():
    env = VecFrameStack(make_vec_env("RoboKoop/LinearPointMass-v0", n_envs=1), 2)
    with pytest.raises(ValueError, match="frame_stack=3"):
        RoboKoop("CnnPolicy", env, buffer_size=10, device="cpu",
                 policy_kwargs=dict(features_extractor_kwargs=dict(crop_size=28, frame_stack=3)))


def test_non_finite_rewards_are_refused():
    class NanReward(LinearPointMass):
        def step(self, action):
            obs, _, term, trunc, info = super().step(action)
            return obs, float("nan"), term, trunc, info

    env = VecFrameStack(make_vec_env(NanReward, n_envs=1), 3)
    with pytest.raises(ValueError, match="non-finite reward"):
        small_model(env).learn(10)


def test_non_finite_observations_are_refused():
    class NanState(LinearPointMass):
        def _obs(self):
            return np.full(4, np.nan, dtype=np.float32)

    env = make_vec_env(NanState, n_envs=1, env_kwargs=dict(observation="state"))
    model = RoboKoop("MlpPolicy", env, buffer_size=100, device="cpu", policy_kwargs=dict(net_arch=[8]))
    with pytest.raises(ValueError, match="NaN or inf"):
        model.learn(5)


def test_loading_into_other_spaces_is_refused(tmp_path):
    small_model().save(tmp_path / "m.zip")
    other = VecFrameStack(make_vec_env("RoboKoop/LinearPointMass-v0", n_envs=1, env_kwargs=dict(image_size=40)), 3)
    with pytest.raises(ValueError, match="spaces do not match"):
        RoboKoop.load(tmp_path / "m.zip", env=other, device="cpu")


def test_truncated_zip_is_refused(tmp_path):
    small_model().save(tmp_path / "m.zip")
    data = (tmp_path / "m.zip").read_bytes()
    (tmp_path / "cut.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="zip"):
        RoboKoop.load(tmp_path / "cut.zip", device="cpu")


def test_tampered_zip_is_refused_and_nothing_on_disk_changes(tmp_path):
    small_model().save(tmp_path / "m.zip")
    data = bytearray((tmp_path / "m.zip").read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(b ^ 0xFF for b in data[middle : middle + 64])  # corrupt a stored member
    (tmp_path / "tampered.zip").write_bytes(bytes(data))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(ValueError, match="zip"):
        RoboKoop.load(tmp_path / "tampered.zip", device="cpu")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_foreign_zip_is_refused(tmp_path):
    env = make_vec_env(LinearPointMass, n_envs=1, env_kwargs=dict(observation="state"))
    SAC("MlpPolicy", env, buffer_size=10, policy_kwargs=dict(net_arch=[8]), device="cpu").save(tmp_path / "sac.zip")
    with pytest.raises(ValueError, match="another algorithm"):
        RoboKoop.load(tmp_path / "sac.zip", device="cpu")


def test_bad_hyperparameters_name_themselves():
    for kwargs, match in [(dict(koopman_horizon=0), "koopman_horizon"), (dict(encoder_tau=2.0), "encoder_tau"),
                          (dict(koopman_coef=-1.0), "koopman_coef"),
                          (dict(koopman_coef=True), "koopman_coef must be a finite number >= 0, got True"),
                          (dict(contrastive_coef=float("nan")), "contrastive_coef must be a finite number >= 0, got nan"),
                          (dict(contrastive_coef="0.1"), "contrastive_coef must be a finite number >= 0, got '0.1'"),
                          (dict(diagnostics_interval=0), "diagnostics_interval must be a positive integer, got 0"),
                          (dict(policy_kwargs={**SMALL_POLICY, "prediction_trains_encoder": "yes"}),
                           "prediction_trains_encoder must be True or False"),
                          (dict(policy_kwargs={**SMALL_POLICY, "prediction_trains_encoder": True, "actor_features": "shared"}),
                           "needs an actor head"),
                          (dict(policy_kwargs={**SMALL_POLICY, "dynamics": "sparse"}), "dynamics"),
                          (dict(policy_kwargs={**SMALL_POLICY, "actor_head_arch": [64, 0]}),
                           r"actor_head_arch\[1\] must be a positive integer, got 0"),
                          (dict(policy_kwargs={**SMALL_POLICY, "actor_head_arch": 1024}), "actor_head_arch must be a list"),
                          (dict(policy_kwargs={**SMALL_POLICY, "actor_head_arch": [64], "actor_features": "shared"}),
                           "actor_head_arch needs an actor head"),
                          (dict(policy_kwargs={**SMALL_POLICY, "feedforward_control": 1}),
                           "feedforward_control must be True or False, got 1"),
                          (dict(policy_kwargs={**SMALL_POLICY, "feedforward_control": True, "controller": "mlp"}),
                           "feedforward_control=True needs controller='lqr'"),
                          (dict(policy_kwargs={**SMALL_POLICY, "lqr_horizon": 0}), "lqr_horizon")]:
        with pytest.raises(ValueError, match=match):
            small_model(**kwargs)
    with pytest.raises(ValueError, match="prediction_coef"):
        AuxiliaryLossCallback(prediction_coef=-0.1)
    with pytest.raises(ValueError, match="contrastive_coef must be a finite number >= 0, got False"):
        AuxiliaryLossCallback(contrastive_coef=False)
    assert AuxiliaryLossCallback(contrastive_coef=np.float32(0.5), prediction_coef=None).contrastive_coef == 0.5


def test_cached_inference_gains_follow_every_parameter_change():
    model = small_model()
    model.learn(60)
    actor = model.policy.actor
    with th.no_grad():
        first = actor.lqr_gains()
        assert actor.lqr_gains() is first  # unchanged parameters: reused
        actor.lqr.log_q.add_(0.5)
        changed = actor.lqr_gains()
        assert changed is not first and not th.equal(changed[0], first[0])
        model.policy.key_encoder.convs[0].weight.mul_(1.1)  # the goal encoding moves with the key encoder's trunk
        assert not th.equal(actor.lqr_gains()[1], changed[1])
    fresh = actor.lqr.gains(*actor.dynamics.linear_system(), actor.goal())
    th.testing.assert_close(actor.lqr_gains()[0].detach(), fresh[0].detach())


def test_cached_gains_follow_the_key_encoders_ema_update():
    """SB3's polyak_update writes the key (goal) encoder through .data, which bumps no version counter."""
    from stable_baselines3.common.utils import polyak_update

    model = small_model()
    model.learn(60)
    actor, policy = model.policy.actor, model.policy
    with th.no_grad():
        cached = actor.lqr_gains()
        for p in policy.encoder.parameters():
            p.add_(0.05)
        polyak_update(policy.encoder.parameters(), policy.key_encoder.parameters(), 0.5)  # the goal encoder alone moves
        after = actor.lqr_gains()
        fresh = actor.lqr.gains(*actor.dynamics.linear_system(), actor.goal())
    assert not th.equal(after[1], cached[1])
    th.testing.assert_close(after[1], fresh[1])


def test_eigenspectrum_callback_writes_a_picture(tmp_path):
    from sb3_robokoop.callbacks import EigenspectrumCallback

    model = small_model()
    model.learn(60, callback=EigenspectrumCallback(log_freq=30, save_path=str(tmp_path)))
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["eigenvalues_30.png", "eigenvalues_60.png"]


def test_the_critic_target_reuses_the_gains_predict_solved_and_solves_anew_for_another_goal(monkeypatch):
    """One Riccati solve fewer per step: the target's gains (no grad, the step's goal) are predict's, unchanged
    parameters and goal; a different goal value is solved afresh."""
    from sb3_robokoop.koopman import lqr

    model = small_model()
    model.learn(60)
    actor = model.policy.actor
    model.predict(model.env.reset(), deterministic=True)
    solves = []
    real = lqr.riccati_gains
    monkeypatch.setattr(lqr, "riccati_gains", lambda *a, **k: solves.append(1) or real(*a, **k))
    with th.no_grad():
        goal = actor.goal()
        reused = actor.lqr_gains(goal)
        assert solves == []
        other = actor.lqr_gains(goal + 0.1)
    assert solves == [1]
    fresh = real(*actor.dynamics.linear_system(), actor.lqr.q, actor.lqr.r, goal + 0.1, actor.lqr.horizon)
    th.testing.assert_close(other[1], fresh[1])
    assert not th.equal(other[1], reused[1])


def test_a_zip_saved_before_the_own_head_default_loads_as_it_was_trained(tmp_path):
    """Such a zip has no head weights and no actor_features in its policy kwargs (the shared latent was the default)."""
    from stable_baselines3.common.save_util import load_from_zip_file, save_to_zip_file

    model = small_model(policy_kwargs={**SMALL_POLICY, "actor_features": "shared"})
    model.learn(60)
    model.save(tmp_path / "new.zip")
    data, params, variables = load_from_zip_file(tmp_path / "new.zip")
    data["policy_kwargs"] = {k: v for k, v in data["policy_kwargs"].items() if k != "actor_features"}  # as the old default wrote it
    save_to_zip_file(tmp_path / "old.zip", data=data, params=params, pytorch_variables=variables)
    obs = model.env.reset()
    loaded = RoboKoop.load(tmp_path / "old.zip", device="cpu")
    assert loaded.policy.actor.koopman_head is None
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    own = small_model()
    own.save(tmp_path / "own.zip")
    assert RoboKoop.load(tmp_path / "own.zip", device="cpu").policy.actor.koopman_head is not None


def test_a_zip_saved_before_the_per_loss_default_loads_and_trains_as_it_was_trained(tmp_path):
    """Such a zip has no auxiliary optimiser and no encoder_updates in its policy kwargs (joint was the default)."""
    from stable_baselines3.common.save_util import load_from_zip_file, save_to_zip_file

    model = small_model(policy_kwargs={**SMALL_POLICY, "encoder_updates": "joint"})
    model.learn(60)
    model.save(tmp_path / "new.zip")
    data, params, variables = load_from_zip_file(tmp_path / "new.zip")
    assert "policy.auxiliary_optimizer" not in params
    data["policy_kwargs"] = {k: v for k, v in data["policy_kwargs"].items() if k != "encoder_updates"}
    save_to_zip_file(tmp_path / "old.zip", data=data, params=params, pytorch_variables=variables)
    loaded = RoboKoop.load(tmp_path / "old.zip", env=model.env, device="cpu")
    assert loaded.policy.auxiliary_optimizer is None and loaded.policy.koopman_options["encoder_updates"] == "joint"
    obs = model.env.reset()
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    loaded.learn(5, reset_num_timesteps=False)  # its optimisers' states fit: training goes on
    assert small_model().policy.auxiliary_optimizer is not None  # the default now


def test_actor_diagnostics_against_numpy():
    """The logged explanation of the actor: gain norm, the pre-tanh mean's spread, the exploration std, and the
    batch spread of the actor's latent beside the critic's, recomputed with NumPy from the same tensors."""
    model = small_model()
    model.learn(60)
    actor = model.policy.actor
    th.manual_seed(0)
    y, z = th.randn(32, 32) * 0.1, th.randn(32, 32)
    with th.no_grad():
        gains = actor.lqr_gains()
        out = model._actor_diagnostics(y, gains, z)
    gain, offset = (g.numpy().astype(np.float64) for g in gains)
    mean = offset - y.numpy().astype(np.float64) @ gain.T
    assert out["diagnostics/gain_norm"] == pytest.approx(np.linalg.norm(gain), rel=1e-5)
    assert out["diagnostics/mean_spread"] == pytest.approx(mean.std(axis=0, ddof=1).mean(), rel=1e-4)
    assert out["diagnostics/mean_abs"] == pytest.approx(np.abs(mean).mean(), rel=1e-4)
    assert out["diagnostics/exploration_std"] == pytest.approx(np.exp(actor.log_std.detach().numpy()).mean(), rel=1e-6)
    assert out["diagnostics/actor_latent_spread"] == pytest.approx(y.numpy().std(axis=0, ddof=1).mean(), rel=1e-5)
    assert out["diagnostics/critic_latent_spread"] == pytest.approx(z.numpy().std(axis=0, ddof=1).mean(), rel=1e-5)
    assert "diagnostics/actor_head_constant_share" not in out  # without the head's inputs


def test_the_actor_heads_constant_share_is_its_batch_means_rms_over_its_rms_before_the_layernorm():
    """``diagnostics/actor_head_constant_share``: the head's Linear output (computed here in NumPy from its weights)
    before the LayerNorm, the RMS of its batch mean over its RMS; 1 for a batch of one frame repeated, near 0 for
    inputs centred on the batch with no bias; a short run logs it."""
    model = small_model()
    model.learn(60)
    linear = model.policy.actor.koopman_head[0]
    weight, bias = (t.detach().numpy().astype(np.float64) for t in (linear.weight, linear.bias))
    th.manual_seed(0)
    y, z = th.randn(32, 32) * 0.1, th.randn(32, 32)
    for inputs in (th.rand(32, linear.in_features) + 0.5, th.rand(1, linear.in_features).expand(32, -1)):
        with th.no_grad():
            out = model._actor_diagnostics(y, model.policy.actor.lqr_gains(), z, inputs)
        pre = inputs.numpy().astype(np.float64) @ weight.T + bias
        expected = np.sqrt((pre.mean(axis=0) ** 2).mean() / (pre ** 2).mean())
        assert out["diagnostics/actor_head_constant_share"] == pytest.approx(expected, rel=1e-5)
    assert out["diagnostics/actor_head_constant_share"] == pytest.approx(1.0, rel=1e-6)  # the last: one frame repeated
    centred = th.randn(64, 8)
    assert constant_share(centred - centred.mean(dim=0)) < 1e-6
    assert 0.0 <= model.logger.name_to_value["diagnostics/actor_head_constant_share"] <= 1.0


def test_q_scale_is_the_twins_batch_mean_and_spread_and_is_logged():
    """``diagnostics/q_value_mean`` and ``q_value_spread``: the mean of the two Q heads per sample, then its mean and
    (unbiased) std over the batch, recomputed with NumPy; a short run logs both beside the other diagnostics."""
    th.manual_seed(0)
    q1, q2 = th.randn(32, 1) * 3 + 5, th.randn(32, 1) * 2 - 1
    out = RoboKoop._q_scale((q1, q2))
    per_sample = (q1.numpy().astype(np.float64) + q2.numpy().astype(np.float64)).ravel() / 2
    assert out["diagnostics/q_value_mean"] == pytest.approx(per_sample.mean(), rel=1e-5)
    assert out["diagnostics/q_value_spread"] == pytest.approx(per_sample.std(ddof=1), rel=1e-5)
    model = small_model()
    model.learn(60)
    logged = model.logger.name_to_value
    assert {"diagnostics/q_value_mean", "diagnostics/q_value_spread"} <= set(logged)
    assert np.isfinite(logged["diagnostics/q_value_mean"]) and logged["diagnostics/q_value_spread"] >= 0


def test_latent_exploration_std_starts_constant_then_follows_the_latent_and_gives_the_squashed_gaussian_density():
    """``exploration_std="latent"``: log sigma = W_s z + b_s starts at ``log_std_init`` for every latent; after training
    it differs across a batch, the actor loss trains it, and the log-density of sampled actions is the tanh-squashed
    Gaussian's, recomputed with NumPy from the per-sample mean and std (SB3's 1e-6 in the Jacobian term)."""
    model = small_model(policy_kwargs={**SMALL_POLICY, "exploration_std": "latent"}, learning_rate=3e-3)
    actor = model.policy.actor
    assert actor.log_std is None
    latents = th.randn(16, 32)
    with th.no_grad():
        assert th.equal(actor.log_std_from_features(latents), th.full((16, 2), -1.0))
    layer_before = [p.detach().clone() for p in actor.log_std_layer.parameters()]
    model.learn(150)
    assert not all(th.equal(a, b) for a, b in zip(layer_before, actor.log_std_layer.parameters()))
    with th.no_grad():
        log_std = actor.log_std_from_features(latents)
        assert float(log_std.std(dim=0).min()) > 1e-5  # state-dependent
        th.manual_seed(1)
        actions, log_prob = actor.action_log_prob_from_features(latents)
        mean = actor.mean_from_features(latents).numpy().astype(np.float64)
    u = actions.numpy().astype(np.float64)
    sigma = np.exp(log_std.numpy().astype(np.float64))
    x = np.arctanh(np.clip(u, -1 + 1e-7, 1 - 1e-7))
    gaussian = -0.5 * ((x - mean) / sigma) ** 2 - np.log(sigma) - 0.5 * np.log(2 * np.pi)
    expected = (gaussian - np.log(1 - u ** 2 + 1e-6)).sum(axis=1)
    np.testing.assert_allclose(log_prob.numpy(), expected, rtol=1e-3, atol=1e-3)
    diagnostics = model._actor_diagnostics(latents, actor.lqr_gains(), latents)
    assert diagnostics["diagnostics/exploration_std"] == pytest.approx(sigma.mean(), rel=1e-5)


def test_exploration_std_is_checked():
    with pytest.raises(ValueError, match="exploration_std must be one of"):
        small_model(policy_kwargs={**SMALL_POLICY, "exploration_std": "wide"})


def _is_orthogonal(matrix, gain=1.0):
    """Rows (or columns, whichever are fewer) of ``matrix / gain`` orthonormal, checked with NumPy."""
    m = matrix.detach().numpy().astype(np.float64) / gain
    gram = m @ m.T if m.shape[0] <= m.shape[1] else m.T @ m
    return np.allclose(gram, np.eye(len(gram)), atol=1e-5)


@pytest.mark.parametrize("controller", ["lqr", "mlp"])
def test_orthogonal_weight_init_gives_orthogonal_linears_and_delta_orthogonal_convolutions(controller):
    """``weight_init="orthogonal"``: every Linear of the encoder, the actor's head (or MLP) and the Q networks has an
    orthogonal weight and a zero bias; every convolution is zero but for its centre tap, sqrt(2) times an orthogonal
    matrix; the key encoder and the target Q networks start as copies; the zero-initialised and the Koopman
    parameters keep their own starts. The default leaves PyTorch's initialisation (not orthogonal, non-zero biases)."""
    policy_kwargs = {**SMALL_POLICY, "controller": controller, "exploration_std": "latent"}
    policy = small_model(policy_kwargs={**policy_kwargs, "weight_init": "orthogonal"}).policy
    actor = policy.actor
    head = actor.mlp_head if controller == "mlp" else actor.koopman_head
    linears = [m for module in (policy.encoder, head, *policy.critic.q_networks) for m in module.modules()
               if isinstance(m, th.nn.Linear)]
    assert len(linears) == 1 + (3 if controller == "mlp" else 1) + 2 * 3
    for layer in linears:
        assert _is_orthogonal(layer.weight) and not layer.bias.any()
    convolutions = [m for m in policy.encoder.modules() if isinstance(m, th.nn.Conv2d)]
    assert len(convolutions) == 4
    for conv in convolutions:
        weight = conv.weight.detach()
        centre = weight[:, :, 1, 1]
        assert _is_orthogonal(centre, gain=np.sqrt(2.0)) and not conv.bias.any()
        assert float((weight.abs().sum(dim=(0, 1)) > 0).sum()) == 1  # only the centre tap is non-zero
    for key, value in policy.key_encoder.state_dict().items():
        assert th.equal(value, policy.encoder.state_dict()[key])
    for target, online in zip(policy.critic_target.q_networks, policy.critic.q_networks):
        assert all(th.equal(a, b) for a, b in zip(target.state_dict().values(), online.state_dict().values()))
    assert not actor.log_std_layer.weight.any() and th.equal(actor.log_std_layer.bias, th.full((2,), -1.0))

    default = small_model(policy_kwargs=policy_kwargs).policy
    assert not _is_orthogonal(default.encoder.output_layer.weight) and default.encoder.output_layer.bias.any()
    assert not _is_orthogonal(default.encoder.trunk_output_layer.weight[:, :, 1, 1], gain=np.sqrt(2.0))


def test_orthogonal_weight_init_trains_and_weight_init_is_checked():
    model = small_model(policy_kwargs={**SMALL_POLICY, "weight_init": "orthogonal"})
    model.learn(80)
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    with pytest.raises(ValueError, match="weight_init must be one of"):
        small_model(policy_kwargs={**SMALL_POLICY, "weight_init": "xavier"})


@pytest.mark.parametrize("encoder_updates", ["joint", "per_loss"])
def test_encoder_updates_one_adam_step_or_one_per_loss(encoder_updates):
    """Adam's first step moves each element by lr * g / (|g| + eps), about lr wherever g != 0 (a hand formula).
    One joint step moves the encoder by about lr everywhere; per loss, the critic's and the auxiliary losses'
    steps add up: about 2 lr where their gradients agree in sign, about 0 where they do not. W takes one
    step in both."""
    lr = 1e-3
    model = small_model(learning_starts=40, learning_rate=lr, policy_kwargs={**SMALL_POLICY, "encoder_updates": encoder_updates})
    model.learn(40)
    encoder = [p.detach().clone() for p in model.policy.encoder.parameters()]
    w = model.policy.contrastive.W.detach().clone()
    model.learn(1, reset_num_timesteps=False)  # exactly one gradient step
    assert model._n_updates == 1
    moves = th.cat([(p.detach() - p0).abs().flatten() for p, p0 in zip(model.policy.encoder.parameters(), encoder)]) / lr
    moved = moves[moves > 0.01]
    assert len(moved) > 0.1 * len(moves)
    assert ((model.policy.contrastive.W - w).abs() / lr).max().item() == pytest.approx(1.0, abs=0.01)
    if encoder_updates == "joint":
        assert moved.max().item() == pytest.approx(1.0, abs=0.01)
    else:
        assert moved.max().item() == pytest.approx(2.0, abs=0.02) and (moved > 1.5).float().mean().item() > 0.2
        assert model.policy.auxiliary_optimizer is not None


@pytest.mark.parametrize("prediction_trains_encoder", [False, True])
def test_every_per_loss_first_step_is_adams_step_on_the_gradient_its_optimiser_holds(prediction_trains_encoder):
    """On the first gradient step each optimiser's step moves each of its parameters by lr * g / (|g| + eps) (Adam's
    first step by hand) for the g its parameter holds at that step, element by element: the gradients handed to the
    optimisers keep their parameters' memory layout (a gradient laid out as a transposed view had the fused kernel
    step the Koopman control matrix against its gradient)."""
    lr = 1e-3
    model = small_model(learning_starts=40, learning_rate=lr,
                        policy_kwargs={**SMALL_POLICY, "prediction_trains_encoder": prediction_trains_encoder})
    model.learn(40)
    checked = []
    for optimizer in (model.policy.critic.optimizer, model.policy.auxiliary_optimizer, model.policy.koopman_optimizer):
        params = [p for group in optimizer.param_groups for p in group["params"]]
        lrs = [group["lr"] for group in optimizer.param_groups for _ in group["params"]]
        seen = {}

        def before(*_, params=params, seen=seen):
            seen["before"] = [p.detach().clone() for p in params]
            seen["grads"] = [None if p.grad is None else p.grad.detach().clone() for p in params]

        def after(*_, params=params, lrs=lrs, seen=seen, eps=optimizer.defaults["eps"]):
            for p, p0, g, step_lr in zip(params, seen["before"], seen["grads"], lrs):
                expected = p0 if g is None else p0 - step_lr * g / (g.abs() + eps)
                checked.append(th.allclose(p.detach(), expected, rtol=0, atol=1e-6))

        optimizer.register_step_pre_hook(before)
        optimizer.register_step_post_hook(after)
    model.learn(1, reset_num_timesteps=False)  # exactly one gradient step
    assert model._n_updates == 1 and len(checked) > 10 and all(checked)


def test_encoder_updates_is_checked():
    with pytest.raises(ValueError, match="encoder_updates must be one of"):
        small_model(policy_kwargs={**SMALL_POLICY, "encoder_updates": "curl"})


def test_soft_update_matches_sb3_polyak_update():
    from stable_baselines3.common.utils import polyak_update

    from sb3_robokoop.robokoop.robokoop import soft_update

    th.manual_seed(0)
    source, reference = th.nn.Linear(20, 7), th.nn.Linear(20, 7)
    ours = th.nn.Linear(20, 7)
    ours.load_state_dict(reference.state_dict())
    for _ in range(3):
        polyak_update(source.parameters(), reference.parameters(), 0.05)
        soft_update(source.parameters(), ours.parameters(), 0.05)
    for mine, theirs in zip(ours.parameters(), reference.parameters()):
        th.testing.assert_close(mine, theirs, rtol=1e-6, atol=1e-7)
    assert not th.equal(ours.weight, source.weight)  # moved 14% of the way, not copied
    with pytest.raises(ValueError):  # a target list that does not pair with the parameters
        soft_update(source.parameters(), list(ours.parameters())[:1], 0.05)


def test_actor_step_takes_the_full_backwards_actor_gradients_and_leaves_the_critic_alone(monkeypatch):
    """The actor loss goes back only to the actor's parameters: the same gradients as a full backward pass
    (the reference, with ``inputs`` dropped), and none at all for the Q networks."""
    grads, backward = {}, th.Tensor.backward
    for name in ("actor parameters only", "full backward"):
        clone = small_model()  # the same seed: the same model and replay buffer (tests/test_reliability.py)
        clone.learn(60)
        th.manual_seed(2)
        encodings = clone._encode(clone.replay_buffer.sample_sequences(16, clone.koopman_horizon))
        for p in clone.policy.critic.parameters():
            p.grad = None
        if name == "full backward":
            monkeypatch.setattr(th.Tensor, "backward", lambda self, *args, inputs=None, **kw: backward(self, *args, **kw))
        th.manual_seed(3)
        clone._actor_and_entropy_update(encodings, clone.policy.actor.goal())
        actor_params = [p for group in clone.policy.actor.optimizer.param_groups for p in group["params"]]
        grads[name] = ([None if p.grad is None else p.grad.clone() for p in actor_params],
                       [p.grad for p in clone.policy.critic.q_parameters()])
    ours, full = grads["actor parameters only"], grads["full backward"]
    assert all(g is None for g in ours[1])
    assert all(g is not None for g in full[1])  # the reference did compute the Q networks' gradients
    assert sum(g is not None for g in ours[0]) == sum(g is not None for g in full[0]) > 0
    for mine, reference in zip(ours[0], full[0]):
        if reference is not None:
            th.testing.assert_close(mine, reference)


class _OneFrameEnv(gym.Env):
    """Shows the same non-square, asymmetric frame at every step: three steps stack it three times."""

    def __init__(self, frame):
        self.frame = frame
        self.observation_space = gym.spaces.Box(0, 255, frame.shape, np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        return self.frame.copy(), {}

    def step(self, action):
        return self.frame.copy(), 0.0, False, False, {}


def test_goal_observation_from_frame_is_the_observation_the_env_stacks_for_that_frame():
    """Against the observation SB3's VecFrameStack and VecTransposeImage build from three steps of one frame; a
    frame whose height and width were swapped, or a wrong channel order, does not give it."""
    frame = np.random.default_rng(0).integers(0, 256, (30, 36, 3), dtype=np.uint8)
    env = VecFrameStack(DummyVecEnv([lambda: _OneFrameEnv(frame)]), 3)
    model = RoboKoop("CnnPolicy", env, buffer_size=10, device="cpu", policy_kwargs=SMALL_POLICY)
    model.env.reset()
    for _ in range(3):
        stacked = model.env.step(np.zeros((1, 1), dtype=np.float32))[0][0]
    policy = model.policy
    np.testing.assert_array_equal(policy.goal_observation_from_frame(frame), stacked)
    assert policy.goal_observation_from_frame(np.ascontiguousarray(frame.transpose(1, 0, 2))) is None  # (36, 30, 3)
    assert not np.array_equal(policy.goal_observation_from_frame(frame[..., ::-1]), stacked)


def test_set_goal_with_a_reacher_target_frame_changes_the_action_and_survives_save_load(tmp_path):
    """Reacher's ``goal_image(target=...)`` (the fingertip on a target) as the LQR's goal: the deterministic action
    moves, and a saved and reloaded model keeps the frame and acts the same."""
    from sb3_robokoop.robokoop.robokoop import GOAL_FRAME

    env = VecFrameStack(make_vec_env("RoboKoop/reacher-easy-v0", n_envs=1, seed=0,
                                     env_kwargs=dict(height=32, width=32, fast_render=True)), 3)
    model = RoboKoop("CnnPolicy", env, buffer_size=10, device="cpu", seed=0, policy_kwargs=SMALL_POLICY)
    assert model.goal_source == "learned latent"  # reacher has no static goal
    obs = model.env.reset()
    before = model.predict(obs, deterministic=True)[0]
    frame = model.env.env_method("goal_image", target=(0.1, -0.15), indices=0)[0]
    model.set_goal(frame)
    after = model.predict(obs, deterministic=True)[0]
    assert model.goal_source == GOAL_FRAME and not np.allclose(after, before)
    model.save(tmp_path / "reacher.zip")
    loaded = RoboKoop.load(tmp_path / "reacher.zip", env=env, device="cpu")
    assert loaded.goal_source == GOAL_FRAME
    np.testing.assert_array_equal(loaded.policy.actor.goal_observation.numpy(),
                                  model.policy.goal_observation_from_frame(frame).astype(np.float32))
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], after, rtol=1e-6)


@pytest.mark.parametrize("strides,side", [(None, 7), ((2, 2, 1, 1), 2), ((1, 1, 1, 1), 20)])
def test_conv_strides_set_each_layers_stride_and_the_feature_map(strides, side):
    """A 28 px crop through 3x3 convolutions, side = floor((side - 3) / stride) + 1 per layer, by hand: CURL's
    (2, 1, 1, 1) 28 -> 13 -> 11 -> 9 -> 7, (2, 2, 1, 1) 13 -> 6 -> 4 -> 2, (1, 1, 1, 1) 26 -> 24 -> 22 -> 20; the
    head reads 8 filters x side^2."""
    kwargs = dict(crop_size=28, features_dim=32, num_filters=8)
    if strides is not None:
        kwargs["conv_strides"] = strides
    model = small_model(policy_kwargs={**SMALL_POLICY, "features_extractor_kwargs": kwargs})
    encoder = model.policy.encoder
    assert [conv.stride for conv in encoder.convs if isinstance(conv, th.nn.Conv2d)] == [
        (s, s) for s in (strides or (2, 1, 1, 1))]
    assert encoder.output_layer.in_features == 8 * side ** 2
    model.learn(70)  # trains past learning_starts with the key encoder built alike
    assert model._n_updates > 0
    keys = [conv.stride for conv in model.policy.key_encoder.convs if isinstance(conv, th.nn.Conv2d)]
    assert keys == [(s, s) for s in (strides or (2, 1, 1, 1))]


@pytest.mark.parametrize("options", [{}, {"self_predictive": True}])
def test_in_place_relus_train_bit_for_bit_as_out_of_place_ones(options):
    """The encoders' ReLUs act in place; gradient steps from the same state and random draws leave every parameter
    exactly where ReLUs that allocate their output leave it (the reference), with each loss reaching the encoder."""
    import copy

    from torch import nn

    model = small_model(policy_kwargs={**SMALL_POLICY, **options}, learning_starts=40)
    model.learn(60)
    relus = [m for encoder in (model.policy.encoder, model.policy.key_encoder) for m in encoder.modules() if isinstance(m, nn.ReLU)]
    assert relus and all(relu.inplace for relu in relus)
    start = copy.deepcopy(model.policy.state_dict())
    optimisers = [model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer, *(
        o for o in (model.policy.auxiliary_optimizer, model.policy.koopman_optimizer, model.policy.self_predictive_optimizer)
        if o is not None)]
    optimiser_states = [copy.deepcopy(o.state_dict()) for o in optimisers]
    log_ent_coef, n_updates = model.log_ent_coef.detach().clone(), model._n_updates

    def trained(inplace: bool) -> list[th.Tensor]:
        model.policy.load_state_dict(start)
        for optimiser, state in zip(optimisers, optimiser_states):
            optimiser.load_state_dict(copy.deepcopy(state))
        with th.no_grad():
            model.log_ent_coef.copy_(log_ent_coef)
        model._n_updates = n_updates
        for relu in relus:
            relu.inplace = inplace
        th.manual_seed(7)
        np.random.seed(7)
        model.train(gradient_steps=3, batch_size=16)
        return [p.detach().clone() for p in model.policy.parameters()]

    model.policy.load_state_dict(start)
    initial = [p.detach().clone() for p in model.policy.encoder.parameters()]
    reference, in_place = trained(False), trained(True)
    assert not any(th.equal(a, b) for a, b in zip(initial, model.policy.encoder.parameters()))  # the steps moved the encoder
    assert all(th.equal(a, b) for a, b in zip(reference, in_place))
