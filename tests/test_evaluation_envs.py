"""The robustness evaluation's envs: the perturbation each level names, on the frames the run trained on."""

import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecFrameStack

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from sb3_robokoop.envs import CameraJerk, ExternalForce, GaussianPixelNoise, Rain  # noqa: E402
from zoo_scripts import model_evaluation  # noqa: E402

#: What each kind's level must put in the wrapper chain: the wrapper class and the parameter that level sets.
EXPECTED = {
    "gaussian_noise_std": (GaussianPixelNoise, lambda w: w.std, lambda level: level),
    "rain_density": (Rain, lambda w: w.density, lambda level: Rain.LEVELS[level]),
    "camera_jerk": (CameraJerk, lambda w: (w.max_shift, w.max_rotation), lambda level: CameraJerk.LEVELS[level]),
    "external_force_p": (ExternalForce, lambda w: w.p, lambda level: level),
}
NO_PERTURBATION = (0.0, "none")


def wrapper_chain(venv) -> list:
    """Every wrapper of the (single) env under a VecFrameStack, outermost first."""
    env, chain = venv.venv.envs[0], []
    while hasattr(env, "env"):
        chain.append(env)
        env = env.env
    return chain


@pytest.mark.parametrize("kind,level", [(kind, level) for kind, levels in model_evaluation.PERTURBATIONS.items() for level in levels])
def test_each_level_wraps_the_env_in_its_perturbation_and_level_0_in_none(kind, level):
    venv = model_evaluation.perturbed_env("cartpole-swingup", kind, level, size=32, seed=0, env_kwargs={"fast_render": True})
    perturbations = [w for w in wrapper_chain(venv) if isinstance(w, (GaussianPixelNoise, Rain, CameraJerk, ExternalForce))]
    if level in NO_PERTURBATION:
        assert perturbations == []
    else:
        wrapper, parameter, value = EXPECTED[kind]
        assert len(perturbations) == 1 and isinstance(perturbations[0], wrapper)
        assert parameter(perturbations[0]) == pytest.approx(value(level))
    venv.close()


def test_level_0_frames_are_the_training_frames_of_the_run():
    """The robustness env at level 0 draws the frames the run trained on (its env_kwargs: the CPU profile's 1024 px
    shadow map), seed for seed, as the zoo builds its training env; dm-control's default shadow map draws others."""
    env_kwargs = model_evaluation.run_env_kwargs("robokoop", "cartpole-swingup", "cpu")
    assert env_kwargs.get("shadow_size") == 1024
    size = env_kwargs["height"]
    training = VecFrameStack(make_vec_env("RoboKoop/cartpole-swingup-v0", n_envs=1, seed=7, env_kwargs=env_kwargs), 3)
    evaluation = model_evaluation.perturbed_env("cartpole-swingup", "gaussian_noise_std", 0.0, size, seed=7, env_kwargs=env_kwargs)
    default_shadows = model_evaluation.perturbed_env("cartpole-swingup", "gaussian_noise_std", 0.0, size, seed=7)
    venvs = (training, evaluation, default_shadows)
    frames = [venv.reset() for venv in venvs]
    rng = np.random.default_rng(0)
    for _ in range(12):  # the shadow maps' few differing pixels (on shadow edges) show within these steps
        action = rng.uniform(-1, 1, (1, 1)).astype(np.float32)
        frames = [np.concatenate([old, venv.step(action)[0]]) for old, venv in zip(frames, venvs)]
    np.testing.assert_array_equal(frames[1], frames[0])
    assert not np.array_equal(frames[2], frames[0])
