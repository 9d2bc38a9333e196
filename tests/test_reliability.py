"""Checkpoints, kill -9 and resume, determinism, non-finite losses, stress."""

import json
import pickle
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_robokoop import RoboKoop
from sb3_robokoop.callbacks import AtomicCheckpointCallback, load_latest_checkpoint
from sb3_robokoop.training_state import restore_training_state
from tests.helpers import ACTION_ROUNDING, SMALL_POLICY, pixel_env, small_model

ROOT = Path(__file__).resolve().parent.parent
#: The CPU profile's own settings (hyperparams/robokoop_cpu.yml) on the small test images: the SPR-form loss, the
#: 3-step target, a second stride-2 convolution, channels_last, fp32, a quarter of the batch predicted.
CPU_DEFAULT = dict(n_step=3, prediction_batch_fraction=0.25, bf16=False,
                   policy_kwargs={**SMALL_POLICY, "self_predictive": True, "features_extractor_kwargs": {
                       **SMALL_POLICY["features_extractor_kwargs"], "channels_last": True, "conv_strides": [2, 2, 1, 1]}})
MODEL_KWARGS = json.dumps(dict(learning_starts=50, batch_size=16, buffer_size=1000, device="cpu", **CPU_DEFAULT))


def _resume_cmd(ckpt, total):
    return [sys.executable, str(ROOT / "zoo_scripts" / "resume.py"), "--checkpoint-dir", str(ckpt), "--env",
            "RoboKoop/LinearPointMass-v0", "--total-timesteps", str(total), "--save-freq", "100", "--model-kwargs", MODEL_KWARGS]


def _assert_same_buffer(a, b):
    """Every field of two replay buffers: each slot array, the write position, fullness, stamps, episode counters."""
    fields = {name for name, value in vars(a).items() if not name.endswith("_space") and name != "device"}
    assert fields == {name for name in vars(b) if not name.endswith("_space") and name != "device"}
    assert {"frames", "has_transition", "stamps", "episodes", "pos", "full", "_stamp", "_episode", "_current"} <= fields
    for name in sorted(fields):
        x, y = getattr(a, name), getattr(b, name)
        assert (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y), name


def _assert_same_run(a, b):
    """Two runs at the same point: update count, parameters (the SPR-form loss's target head and projection among them),
    every optimiser state, the temperature, the buffer."""
    assert a._n_updates == b._n_updates
    assert a.policy.state_dict().keys() == b.policy.state_dict().keys()
    assert th.equal(_params(a), _params(b))
    assert all(th.equal(x, y) for x, y in zip(_optimizer_states(a), _optimizer_states(b), strict=True))
    assert th.equal(a.log_ent_coef, b.log_ent_coef)
    _assert_same_buffer(a.replay_buffer, b.replay_buffer)


#: The first run of the kill -9 test kills itself (SIGKILL, no clean-up) at this step, between checkpoints every 100.
KILL_AT, SAVE_FREQ = 250, 100


def test_kill_9_then_resume_reaches_the_total(tmp_path):
    """zoo_scripts/resume.py's own run in the CPU profile's settings, killed by SIGKILL at step 250 (checkpoints every
    100), then resumed by the same command: it resumes from step 200, so exactly the 50 transitions after the last
    checkpoint are lost (fewer than one interval), and the resumed run ends as the run never killed does: every
    parameter, optimiser state, the temperature, the update count and every field of the replay buffer."""
    ckpt = tmp_path / "ckpt"
    killer = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(ROOT)!r})
        import zoo_scripts.resume as resume

        class KilledAt(resume.AtomicCheckpointCallback):
            def _on_step(self):
                if self.num_timesteps == {KILL_AT}:
                    os.kill(os.getpid(), signal.SIGKILL)
                return super()._on_step()

        resume.AtomicCheckpointCallback = KilledAt
        resume.main(sys.argv[1:])
    """)
    first = subprocess.run([sys.executable, "-c", killer, *_resume_cmd(ckpt, 400)[2:]], cwd=ROOT, capture_output=True,
                           text=True, timeout=1800)
    assert first.returncode == -signal.SIGKILL, first.stderr[-2000:]
    killed_at = json.loads((ckpt / "latest.json").read_text())["num_timesteps"]
    lost = KILL_AT - killed_at
    assert killed_at == 200 and 0 < lost < SAVE_FREQ
    out = subprocess.run(_resume_cmd(ckpt, 400), cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"Resuming from {killed_at} steps" in out.stdout and "Finished at 400 steps" in out.stdout
    model = load_latest_checkpoint(str(ckpt), RoboKoop, device="cpu")
    assert sorted(p.name for p in ckpt.iterdir()) == ["latest.json", "step_400.zip", "step_400_replay_buffer.pkl", "step_400_state.pkl"]
    straight_dir = tmp_path / "straight"
    out = subprocess.run(_resume_cmd(straight_dir, 400), cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-2000:]
    straight = load_latest_checkpoint(str(straight_dir), RoboKoop, device="cpu")
    assert model.num_timesteps == straight.num_timesteps == 400
    _assert_same_run(model, straight)


def test_resumed_run_checkpoints_on_the_multiples_of_save_freq_of_the_whole_run(tmp_path, monkeypatch):
    """resume.py to 150 steps (checkpoints at 100 and at the end), then to 260: the resumed part checkpoints at 200 as
    an uninterrupted run does, not 100 steps after its resume (250), and at its end."""
    from zoo_scripts import resume

    saved = []
    save = AtomicCheckpointCallback.save_checkpoint
    monkeypatch.setattr(AtomicCheckpointCallback, "save_checkpoint", lambda self: saved.append(self.num_timesteps) or save(self))
    resume.main(_resume_cmd(tmp_path / "ckpt", 150)[2:])
    assert saved == [100, 150]
    resume.main(_resume_cmd(tmp_path / "ckpt", 260)[2:])
    assert saved == [100, 150, 200, 260]


def test_crash_while_saving_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    model = small_model()
    callback = AtomicCheckpointCallback(10_000, str(tmp_path))
    callback.init_callback(model)
    model.learn(60)
    callback.save_checkpoint()

    def crash(path, *args, **kwargs):
        Path(path).write_bytes(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt("killed while writing")

    model.num_timesteps = 120
    monkeypatch.setattr(model, "save", crash)
    with pytest.raises(KeyboardInterrupt):
        callback.save_checkpoint()
    restored = load_latest_checkpoint(str(tmp_path), RoboKoop, device="cpu")
    assert restored.num_timesteps == 60


#: The CPU profile's code paths (channels-last convolutions, prediction on a quarter of the batch) with bf16
#: autocast, the option that halves the step where the CPU has native bf16, on the small test images, beside the
#: fp32 default.
PROFILES = {
    "fp32": {},
    "bf16 and channels_last": dict(bf16=True, prediction_batch_fraction=0.25,
                        policy_kwargs={**SMALL_POLICY, "features_extractor_kwargs": {
                            **SMALL_POLICY["features_extractor_kwargs"], "channels_last": True}}),
    "cpu default": CPU_DEFAULT,
    "joint encoder update": dict(policy_kwargs={**SMALL_POLICY, "encoder_updates": "joint"}),
    "prediction to encoder": dict(policy_kwargs={**SMALL_POLICY, "prediction_trains_encoder": True}),
    "latent exploration std": dict(policy_kwargs={**SMALL_POLICY, "exploration_std": "latent"}),
    "wrapped buffer": dict(buffer_size=100),
    "pink exploration noise": dict(exploration_noise_color=1.0, exploration_noise_steps=40),
}


def _params(model):
    return th.cat([p.detach().flatten() for p in model.policy.state_dict().values() if p.dtype.is_floating_point])


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_same_seed_same_parameters_different_seed_different(profile):
    models = []
    for seed in (3, 3, 4):  # SB3 seeds the global generators at construction: build and train one at a time
        models.append(small_model(seed=seed, **PROFILES[profile]))
        models[-1].learn(110)
    a, b, c = models
    assert th.equal(_params(a), _params(b))
    assert not th.equal(_params(a), _params(c))


def _optimizers(model):
    """Every optimiser of a RoboKoop model (the auxiliary one only with ``encoder_updates="per_loss"``, the SPR-form
    loss's only with ``self_predictive``)."""
    optimizers = [model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer, model.policy.koopman_optimizer,
                  model.policy.auxiliary_optimizer, model.policy.self_predictive_optimizer]
    return [o for o in optimizers if o is not None]


def _optimizer_states(model):
    return [th.cat([v.flatten().float() for s in o.state_dict()["state"].values() for v in s.values()]) for o in _optimizers(model)]


#: The environments of the exact-resume test: the linear point mass, and a dm-control pixel task (MuJoCo state).
RESUME_ENVS = {"point mass": dict(env_id="RoboKoop/LinearPointMass-v0"),
               "cartpole": dict(env_id="RoboKoop/cartpole-swingup-v0", height=32, width=32, fast_render=True)}


@pytest.mark.parametrize("checkpoint_at,profile,task", [(30, "fp32", "point mass"), (130, "fp32", "point mass"),
                                                        (130, "bf16 and channels_last", "point mass"),
                                                        (130, "cpu default", "point mass"),
                                                        (130, "joint encoder update", "point mass"),
                                                        (130, "prediction to encoder", "point mass"),
                                                        (130, "wrapped buffer", "point mass"),
                                                        (130, "pink exploration noise", "point mass"),
                                                        (130, "fp32", "cartpole")])
def test_resume_then_more_steps_equals_training_straight_through(tmp_path, checkpoint_at, profile, task):
    """Checkpoints before learning_starts (random actions) and mid-episode in training; on dm-control too, whose
    episode in progress (MuJoCo's state, the task's generator) must continue exactly, and so must a colored exploration
    noise's sequence."""
    straight = small_model(env=pixel_env(5, **RESUME_ENVS[task]), seed=5, **PROFILES[profile])
    straight.learn(230, callback=AtomicCheckpointCallback(checkpoint_at, str(tmp_path), keep=10))
    manifest = json.loads((tmp_path / "latest.json").read_text())
    assert [entry["num_timesteps"] for entry in manifest["history"]] == [*range(checkpoint_at, 230, checkpoint_at), 230]
    for entry in manifest["history"][1:]:  # resume from the first checkpoint: drop the later ones
        for name in ("model", "replay_buffer", "training_state"):
            (tmp_path / entry[name]).unlink()
    (tmp_path / "latest.json").write_text(json.dumps({**manifest["history"][0], "history": manifest["history"][:1]}))

    resumed = load_latest_checkpoint(str(tmp_path), RoboKoop, env=pixel_env(123, **RESUME_ENVS[task]), device="cpu")
    assert resumed.num_timesteps == checkpoint_at
    resumed.learn(230 - checkpoint_at, reset_num_timesteps=False)
    assert resumed.num_timesteps == 230
    _assert_same_run(resumed, straight)
    if profile == "cpu default":  # the SPR-form loss's EMA targets are part of what resumes exactly
        assert any(".target_head." in key for key in resumed.policy.state_dict())
        assert any(".target_projection." in key for key in resumed.policy.state_dict())
    assert resumed.replay_buffer.full == (profile == "wrapped buffer")  # 230 transitions and resets in 100 slots wrap
    assert resumed.use_bf16 == straight.use_bf16 == bool(PROFILES[profile].get("bf16"))


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_saved_model_loads_in_a_fresh_process_with_identical_deterministic_actions(tmp_path, profile):
    model = small_model(seed=2, **PROFILES[profile])
    model.learn(120)
    model.save(tmp_path / "model.zip")
    observations = np.stack([model.env.reset()[0] for _ in range(1)] + [model.env.step(np.zeros((1, 2)))[0][0] for _ in range(4)])
    np.save(tmp_path / "obs.npy", observations)
    expected = model.predict(observations, deterministic=True)[0]
    script = (f"import numpy as np; from sb3_robokoop import RoboKoop; m = RoboKoop.load({str(tmp_path / 'model.zip')!r}, "
              f"device='cpu'); np.save({str(tmp_path / 'actions.npy')!r}, m.predict(np.load({str(tmp_path / 'obs.npy')!r}), "
              "deterministic=True)[0]); print(m.use_bf16, m.policy.encoder.channels_last)")
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == [str(model.use_bf16), str(model.policy.encoder.channels_last)]
    np.testing.assert_allclose(np.load(tmp_path / "actions.npy"), expected, rtol=0, atol=ACTION_ROUNDING)


def test_envs_without_snapshots_resume_at_a_fresh_episode(tmp_path):
    model = RoboKoop("MlpPolicy", "Pendulum-v1", learning_starts=20, batch_size=16, buffer_size=500, seed=0, device="cpu",
                     policy_kwargs=dict(net_arch=[32, 32], features_extractor_kwargs=dict(features_dim=8)))
    model.learn(40, callback=AtomicCheckpointCallback(40, str(tmp_path)))
    state = pickle.loads((tmp_path / "step_40_state.pkl").read_bytes())
    assert state["env"] is None
    resumed = RoboKoop.load(tmp_path / "step_40.zip", env=make_vec_env("Pendulum-v1", n_envs=1), device="cpu")
    assert restore_training_state(resumed, state) is False and resumed._last_obs is None
    resumed.learn(20, reset_num_timesteps=False)
    assert resumed.num_timesteps == 60


#: A NaN in each place only training reads, and the loss whose check stops the step. The temperature enters
#: the critic target (alpha log pi), so the critic's check, the first before any optimiser step, catches it.
POISONS = {
    "critic Q network": (lambda m: next(m.policy.critic.q_networks[0].parameters()), "critic_loss", {}),
    "critic target network": (lambda m: next(m.policy.critic_target.q_networks[1].parameters()), "critic_loss", {}),
    "contrastive W": (lambda m: m.policy.contrastive.W, "contrastive_loss", {}),
    "temperature": (lambda m: m.log_ent_coef, "critic_loss", {}),
    # the CPU profile's SPR-form loss: only it reads its projection, and its own Adam must not move either
    "SPR projection": (lambda m: m.policy.self_predictive.projection.weight, "self_predictive_loss", CPU_DEFAULT),
}


def _all_state(model):
    tensors = [*model.policy.state_dict().values(), model.log_ent_coef.detach()]
    for optimizer in _optimizers(model):
        tensors += [v for state in optimizer.state_dict()["state"].values() for v in state.values() if th.is_tensor(v)]
    return [t.detach().clone() for t in tensors]


@pytest.mark.parametrize("where", sorted(POISONS))
def test_non_finite_loss_through_learn_stops_before_any_update_and_keeps_checkpoints(tmp_path, where):
    """Through learn() with the checkpoint callback: the error names the loss, no parameter or optimiser state moved
    (NaN compared as NaN), and the last checkpoint is the one written before."""
    target, loss, kwargs = POISONS[where]
    model = small_model(**kwargs)
    model.learn(60, callback=AtomicCheckpointCallback(60, str(tmp_path)))
    checkpoint = (tmp_path / "step_60.zip").read_bytes()
    with th.no_grad():
        target(model).fill_(float("nan"))
    before = _all_state(model)
    with pytest.raises(FloatingPointError, match=rf"{loss} became non-finite .* at gradient step"):
        model.learn(60, reset_num_timesteps=False, callback=AtomicCheckpointCallback(1, str(tmp_path)))
    after = _all_state(model)
    assert len(after) == len(before)
    assert all(th.equal(a.nan_to_num(7.0), b.nan_to_num(7.0)) for a, b in zip(after, before))
    assert (tmp_path / "step_60.zip").read_bytes() == checkpoint
    assert json.loads((tmp_path / "latest.json").read_text())["num_timesteps"] == 60


def test_a_non_finite_prediction_loss_stops_before_any_update(tmp_path, monkeypatch):
    """A NaN in the Koopman rollout, which only the prediction loss reads (the LQR uses the dynamics' matrices, not the
    rollout): the error names prediction_loss, and no parameter or optimiser state moved."""
    model = small_model()
    model.learn(60)
    dynamics = model.policy.actor.dynamics
    real = dynamics.rollout
    monkeypatch.setattr(dynamics, "rollout", lambda *args, **kwargs: real(*args, **kwargs) * float("nan"))
    before = _all_state(model)
    with pytest.raises(FloatingPointError, match=r"prediction_loss became non-finite .* at gradient step"):
        model.learn(60, reset_num_timesteps=False)
    assert all(th.equal(a.nan_to_num(7.0), b.nan_to_num(7.0)) for a, b in zip(_all_state(model), before))


def test_a_non_finite_temperature_loss_stops_before_the_temperature_step():
    """A NaN target entropy, which only the temperature's loss reads: the error names ent_coef_loss, and the
    temperature and its Adam state are as before the step (the critic's and actor's steps of that gradient step,
    which come first, have been applied)."""
    model = small_model()
    model.learn(60)
    model.target_entropy = float("nan")
    temperature = model.log_ent_coef.detach().clone()
    adam = [v.clone() for state in model.ent_coef_optimizer.state_dict()["state"].values() for v in state.values()]
    with pytest.raises(FloatingPointError, match=r"ent_coef_loss became non-finite .* at gradient step"):
        model.learn(60, reset_num_timesteps=False)
    assert th.equal(model.log_ent_coef.detach(), temperature)
    after = [v for state in model.ent_coef_optimizer.state_dict()["state"].values() for v in state.values()]
    assert len(after) == len(adam) and all(th.equal(a, b) for a, b in zip(after, adam))


@pytest.mark.slow
def test_stress_ten_times_the_learning_rates_stays_finite():
    model = small_model(learning_rate=1e-2, alpha_lr=1e-3, learning_starts=100, diagnostics_interval=50,
                        policy_kwargs={**SMALL_POLICY, "koopman_lr": 1e-2, "mu_init": "learnable"})
    radii = []
    original = model.closed_loop_spectral_radius

    def record():
        radii.append(original())
        return radii[-1]

    model.closed_loop_spectral_radius = record
    model.learn(3100)
    assert len(radii) >= 3000 // 50 and np.all(np.isfinite(radii))
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    mu = model.policy.actor.dynamics.mu.detach()
    assert float(mu.min()) >= -0.5 and float(mu.max()) <= -0.01


def test_a_non_finite_actor_loss_stops_before_the_actor_and_temperature_steps(tmp_path, monkeypatch):
    """The actor's check, reached by a NaN log-probability in the actor step alone (the critic target's, under
    no_grad, stays finite): the error names actor_loss; the actor's own parameters (the head, Q, R, the goal
    latent, the std), its optimiser, the temperature and its optimiser are as before, and so is the
    checkpoint. The critic's step of that gradient step, which comes first (SAC's order: the actor is
    trained on the updated critic), has been applied."""
    model = small_model()
    model.learn(60, callback=AtomicCheckpointCallback(60, str(tmp_path)))
    checkpoint = (tmp_path / "step_60.zip").read_bytes()
    actor = model.policy.actor
    real = actor.action_log_prob_from_features

    def nan_when_training_the_actor(*args, **kwargs):
        actions, log_prob = real(*args, **kwargs)
        return (actions, log_prob * float("nan")) if th.is_grad_enabled() else (actions, log_prob)

    monkeypatch.setattr(actor, "action_log_prob_from_features", nan_when_training_the_actor)
    optimizers = (model.actor.optimizer, model.ent_coef_optimizer)
    # the actor loss's own parameters (the dynamics also take the prediction loss's step in the critic update)
    own = [*actor.lqr.parameters(), *actor.koopman_head.parameters(), actor.log_std, actor.goal_latent, model.log_ent_coef]
    before = [p.detach().clone() for p in own]
    states = [[v.clone() for s in o.state_dict()["state"].values() for v in s.values()] for o in optimizers]
    with pytest.raises(FloatingPointError, match=r"actor_loss became non-finite"):
        model.learn(60, reset_num_timesteps=False, callback=AtomicCheckpointCallback(1, str(tmp_path)))
    after = [p.detach() for p in own]
    assert all(th.equal(a, b) for a, b in zip(after, before))
    assert all(th.equal(a, b) for old, o in zip(states, optimizers)
               for a, b in zip(old, [v for s in o.state_dict()["state"].values() for v in s.values()]))
    assert (tmp_path / "step_60.zip").read_bytes() == checkpoint
