"""DrQ's averaging over augmentations: K crops of o_{t+n'} for the critic target, M crops of o_t for the critic loss.

The truths: every crop is found, by brute force over all offsets, as a window of the frame it should come from; the
target and the loss are assembled by hand from the same crops and the same sampled next actions."""

import numpy as np
import pytest
import torch as th
import torch.nn.functional as F

from sb3_robokoop import RoboKoop
from sb3_robokoop.returns import n_step_returns
from tests.helpers import small_model, target_and_soft_values

CROP = 28  # SMALL_POLICY's crop of LinearPointMass's 32 px frames: 5 x 5 offsets


def _record_augment(model):
    """Wrap ``policy.augment`` so each call's input and output are kept, in call order."""
    calls, augment = [], model.policy.augment

    def recording(observations, dtype=th.float32):
        out = augment(observations, dtype)
        calls.append((observations, out))
        return out

    model.policy.augment = recording
    return calls


def _crop_offset(frame: np.ndarray, crop: np.ndarray) -> tuple[int, int] | None:
    """The (row, column) at which ``crop`` (C, s, s, scaled to [0, 1]) is a window of the uint8 ``frame``, or None."""
    size, levels = crop.shape[-1], np.rint(crop * 255.0)
    for row in range(frame.shape[-2] - size + 1):
        for col in range(frame.shape[-1] - size + 1):
            if np.array_equal(frame[:, row:row + size, col:col + size], levels):
                return row, col
    return None


def _offsets(frames: th.Tensor, crops: th.Tensor) -> list[tuple[int, int]]:
    found = [_crop_offset(frame.numpy(), crop.numpy()) for frame, crop in zip(frames, crops, strict=True)]
    assert all(offset is not None for offset in found), "a crop is not a window of its frame"
    return found


def test_target_averages_the_soft_value_over_k_independent_crops_of_the_next_frame():
    model = small_model(target_augmentations=2)
    model.learn(60)
    batch = model.replay_buffer.sample_sequences(8, model.koopman_horizon)
    calls = _record_augment(model)
    encodings = model._encode(batch)
    (_, query), (_, keys) = calls
    assert query.shape[0] == 8  # M = 1: one crop of o_t
    extra = keys[-8:]  # after o_t's positives, o_{t+1} and the predicted samples' later frames
    primary = keys[8:16]
    next_frames = batch.observations[:, 1]
    extra_offsets, primary_offsets = _offsets(next_frames, extra), _offsets(next_frames, primary)
    assert extra_offsets != primary_offsets  # independent crops, not a copy
    with th.no_grad():
        th.testing.assert_close(encodings.next_latents, model.policy.key_encoder(th.cat([primary, extra])))
    assert encodings.latents.shape[0] == 8 and encodings.positives.shape[0] == 8

    returns = n_step_returns(batch.step_rewards, batch.step_dones, batch.mask, model.gamma, model.n_step)
    target, soft = target_and_soft_values(model, encodings, returns)
    expected = returns.returns.numpy().ravel() + returns.discounts.numpy().ravel() * (soft[:8] + soft[8:]) / 2
    np.testing.assert_allclose(target.numpy().ravel(), expected, rtol=1e-5, atol=1e-5)
    assert not np.allclose(soft[:8], soft[8:])  # the two crops' values differ, so the mean is not either one


def test_critic_loss_is_the_mean_over_m_crops_of_the_current_frame(monkeypatch):
    model = small_model(critic_augmentations=2)
    model.learn(60)
    batch = model.replay_buffer.sample_sequences(8, model.koopman_horizon)
    policy = model.policy
    for optimizer in (policy.critic.optimizer, policy.auxiliary_optimizer, policy.koopman_optimizer):
        monkeypatch.setattr(optimizer, "step", lambda *args, **kwargs: None)  # the loss is read on unchanged weights
    targets, critic_target = [], model._critic_target
    monkeypatch.setattr(model, "_critic_target", lambda *args: targets.append(critic_target(*args)) or targets[-1])
    calls = _record_augment(model)
    encodings, logs = model._critic_and_auxiliary_update(batch)
    (_, query), _ = calls
    assert query.shape[0] == 16
    first, second = _offsets(batch.observations[:, 0], query[:8]), _offsets(batch.observations[:, 0], query[8:])
    assert first != second
    assert encodings.critic_latents.requires_grad and encodings.critic_latents.shape[0] == 16
    th.testing.assert_close(encodings.latents, encodings.critic_latents[:8])  # the first crop serves the other losses

    with th.no_grad():
        latents = policy.encoder(query)
        q1, q2 = (q.numpy().ravel() for q in policy.critic.q_values(latents, batch.actions[:, 0].repeat(2, 1)))
    target = np.tile(targets[0].numpy().ravel(), 2)
    expected = 0.5 * (np.mean((q1 - target) ** 2) + np.mean((q2 - target) ** 2))
    assert logs["train/critic_loss"] == pytest.approx(expected, rel=1e-5)
    one_crop = 0.5 * (np.mean((q1[:8] - target[:8]) ** 2) + np.mean((q2[:8] - target[:8]) ** 2))
    assert logs["train/critic_loss"] != pytest.approx(one_crop, rel=1e-3)  # the second crop counts


def test_both_averages_train_save_and_load_on_states(tmp_path):
    from sb3_robokoop.envs import LinearPointMass

    model = RoboKoop("MlpPolicy", LinearPointMass(observation="state"), learning_starts=30, batch_size=16, buffer_size=500,
                     target_augmentations=2, critic_augmentations=2, device="cpu", seed=0,
                     policy_kwargs=dict(net_arch=[32, 32], features_extractor_kwargs=dict(features_dim=8)))
    model.learn(80)
    assert model._n_updates > 0 and np.isfinite(model.logger.name_to_value["train/critic_loss"])
    model.save(tmp_path / "averaged")
    loaded = RoboKoop.load(tmp_path / "averaged", device="cpu")
    assert (loaded.target_augmentations, loaded.critic_augmentations) == (2, 2)


@pytest.mark.parametrize("name", ["target_augmentations", "critic_augmentations"])
@pytest.mark.parametrize("value", [0, 1.5, True])
def test_augmentation_counts_must_be_positive_integers(name, value):
    with pytest.raises(ValueError, match=f"{name} must be a positive integer"):
        small_model(**{name: value})


def test_one_crop_each_is_the_single_crop_step():
    """K = M = 1 (the default) encodes B crops of o_t and one of o_{t+1}: the rows a step had before the option."""
    model = small_model()
    model.learn(60)
    batch = model.replay_buffer.sample_sequences(8, model.koopman_horizon)
    calls = _record_augment(model)
    encodings = model._encode(batch)
    (_, query), (_, keys) = calls
    n_pred = model.prediction_batch_size(8)
    assert query.shape[0] == 8 and keys.shape[0] == 16 + n_pred * (model.koopman_horizon - 1)
    assert encodings.next_latents.shape[0] == 8 and encodings.critic_latents is not None
    assert F.mse_loss(encodings.critic_latents, encodings.latents).item() == 0.0
