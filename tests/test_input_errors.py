"""What RoboKoop does not support is refused where it enters, by a ValueError that names the setting and what is allowed."""

import numpy as np
import pytest
import yaml
from gymnasium import Env, spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecFrameStack

from sb3_robokoop import RoboKoop
from tests.helpers import SMALL_POLICY, pixel_env
from tests.test_zoo import ENV_ID, TINY_YAML, _zoo_result


class _FixedEnv(Env):
    """An env of the given spaces that always observes zeros."""

    def __init__(self, observation_space):
        self.observation_space, self.action_space = observation_space, spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample() * 0, {}

    def step(self, action):
        return self.observation_space.sample() * 0, 0.0, False, False, {}


DICT = spaces.Dict({"x": spaces.Box(-1.0, 1.0, (3,), np.float32)})
FLOAT_IMAGE = spaces.Box(0.0, 1.0, (9, 32, 32), np.float32)
ODD_FEATURES = {**SMALL_POLICY, "features_extractor_kwargs": dict(crop_size=28, features_dim=31, num_filters=8)}

def _strides(strides):
    return {**SMALL_POLICY, "features_extractor_kwargs": dict(crop_size=28, features_dim=32, num_filters=8, conv_strides=strides)}


CASES = {
    "Dict observations, MlpPolicy": (lambda: RoboKoop("MlpPolicy", _FixedEnv(DICT)), "needs a Box observation space"),
    "Dict observations, CnnPolicy": (lambda: RoboKoop("CnnPolicy", _FixedEnv(DICT)), "needs a Box observation space"),
    "MlpPolicy on images": (lambda: RoboKoop("MlpPolicy", pixel_env()), "MlpPolicy needs flat vector observations.*CnnPolicy"),
    "float image Box": (lambda: RoboKoop("CnnPolicy", _FixedEnv(FLOAT_IMAGE), policy_kwargs=SMALL_POLICY),
                        r"CnnPolicy needs uint8 image observations .* got Box\(0.0, 1.0, \(9, 32, 32\), float32\)"),
    "use_sde": (lambda: RoboKoop("CnnPolicy", pixel_env(), use_sde=True), "use_sde must be False"),
    "use_sde in policy_kwargs": (lambda: RoboKoop("CnnPolicy", pixel_env(), policy_kwargs={**SMALL_POLICY, "use_sde": True}),
                                 "use_sde must be False"),
    "share_features_extractor=False": (
        lambda: RoboKoop("CnnPolicy", pixel_env(), policy_kwargs={**SMALL_POLICY, "share_features_extractor": False}),
        "share_features_extractor must be True"),
    "odd features_dim": (lambda: RoboKoop("CnnPolicy", pixel_env(), policy_kwargs=ODD_FEATURES),
                         "features_dim must be even .* got 31"),
    "conv_strides of the wrong length": (lambda: RoboKoop("CnnPolicy", pixel_env(), policy_kwargs=_strides((2, 2))),
                                         r"conv_strides must be 4 positive integers .* got \(2, 2\)"),
    "conv_strides of zero": (lambda: RoboKoop("CnnPolicy", pixel_env(), policy_kwargs=_strides((2, 0, 1, 1))),
                             r"conv_strides\[1\] must be a positive integer, got 0"),
    "conv_strides leaving no feature map": (lambda: RoboKoop("CnnPolicy", pixel_env(), policy_kwargs=_strides((2, 2, 2, 2))),
                                            r"conv_strides=\(2, 2, 2, 2\) leave no feature map of a 28 px crop"),
    "n_envs=2": (lambda: RoboKoop("CnnPolicy", VecFrameStack(make_vec_env("RoboKoop/LinearPointMass-v0", n_envs=2), 3),
                                  policy_kwargs=SMALL_POLICY), r"one environment \(n_envs=1\).* got n_envs=2"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_unsupported_input_is_refused_by_the_constructor(case):
    build, message = CASES[case]
    with pytest.raises(ValueError, match=message):
        build()


def test_a_zoo_yaml_with_two_envs_is_refused_with_the_same_message(tmp_path):
    entry = yaml.safe_load(TINY_YAML)
    entry[ENV_ID]["n_envs"] = 2
    (tmp_path / "two.yml").write_text(yaml.safe_dump(entry))
    out = _zoo_result("train", "--algo", "robokoop", "--env", ENV_ID, "-conf", "two.yml", "--eval-freq", "-1", cwd=tmp_path)
    assert out.returncode != 0
    assert "RoboKoop trains on one environment (n_envs=1)" in out.stdout + out.stderr and "got n_envs=2" in out.stdout + out.stderr
