"""The RL Zoo through its real command line: train, enjoy, optimize, load, eval-env settings."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

from tests.helpers import skip_unless_ci

ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "RoboKoop/cartpole-swingup-v0"
TINY_YAML = """
RoboKoop/cartpole-swingup-v0:
  policy: 'CnnPolicy'
  n_timesteps: 200
  frame_stack: 3
  env_kwargs: {height: 40, width: 40, fast_render: true}
  buffer_size: 1000
  learning_starts: 100
  batch_size: 16
  policy_kwargs: "dict(net_arch=[64, 64], features_extractor_kwargs=dict(features_dim=32, crop_size=36, num_filters=8))"
"""


def _zoo_result(*args, cwd) -> subprocess.CompletedProcess:
    """``rl_zoo3 <args>`` of this environment, run in ``cwd``."""
    rl_zoo3 = Path(sys.executable).with_name("rl_zoo3")
    return subprocess.run([str(rl_zoo3), *args], cwd=cwd, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})


def _zoo(*args, cwd):
    out = _zoo_result(*args, cwd=cwd)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out.stdout + out.stderr


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    work = tmp_path_factory.mktemp("zoo")
    (work / "tiny.yml").write_text(TINY_YAML)
    out = _zoo("train", "--algo", "robokoop", "--env", ENV_ID, "-conf", "tiny.yml", "--eval-freq", "100", "--eval-episodes",
               "1", "--save-replay-buffer", "--seed", "0", cwd=work)
    assert "no -conf given" not in out and "Loading hyperparameters from: tiny.yml" in out  # an explicit -conf wins
    run = work / "logs" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    return work, run


def test_without_conf_the_zoo_uses_the_bundled_profile_of_the_device(tmp_path):
    """The design card's command, from a folder with no hyperparams/ of its own: the package's CPU profile on a host
    without a GPU, the paper's with one; run past the profile's learning_starts (1000), so it takes gradient steps."""
    import torch as th

    import sb3_robokoop
    from sb3_robokoop import RoboKoop

    gpu = th.cuda.is_available()
    name, why = (("robokoop.yml", "a GPU is available: the paper's configuration") if gpu
                 else ("robokoop_cpu.yml", "no GPU: the CPU profile"))
    out = _zoo("train", "--algo", "robokoop", "--env", ENV_ID, "-n", "1010", "--eval-freq", "-1", "--seed", "0", cwd=tmp_path)
    bundled = Path(sb3_robokoop.__file__).parent / "hyperparams" / name
    assert f"RoboKoop: no -conf given, using the bundled {name} ({why})" in out
    assert f"Loading hyperparameters from: {bundled}" in out
    run = tmp_path / "logs" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    config = (run / "RoboKoop-cartpole-swingup-v0" / "config.yml").read_text()
    assert ("crop_size=84" if gpu else "crop_size=64") in config and "learning_starts" in config
    model = RoboKoop.load(run / "RoboKoop-cartpole-swingup-v0.zip", device="cpu")
    assert model.num_timesteps == 1010 and model._n_updates >= 10  # a gradient step for every step past learning_starts
    if not gpu:
        _assert_the_cpu_profile(model)


def _assert_the_cpu_profile(model) -> None:
    """The CPU profile's settings (robokoop_cpu.yml) reached the model, and it took gradient steps."""
    encoder = model.policy.encoder
    assert (model.n_step, model.batch_size, model.use_bf16) == (3, 64, False)
    assert model.policy.self_predictive is not None and encoder.channels_last
    assert (encoder.crop_size, encoder.conv_strides, encoder.features_dim) == (64, (2, 2, 1, 1), 64)
    assert model.observation_space.shape == (9, 72, 72) and model._n_updates >= 10


def test_the_bundled_cpu_profile_trains_through_the_zoo_on_a_gpu_host(tmp_path):
    """The CPU profile named explicitly (``-conf`` of the installed file, ``--device cpu``), so that a host with a GPU,
    whose bare command takes the paper's profile, tests the profile CPU users get too. On a host without a GPU the bare
    command above is this run, and its test checks the same settings."""
    import torch as th

    import sb3_robokoop
    from sb3_robokoop import RoboKoop

    if not th.cuda.is_available():
        pytest.skip("no GPU: the bare command's test above trains and checks the CPU profile")
    profile = Path(sb3_robokoop.__file__).parent / "hyperparams" / "robokoop_cpu.yml"
    _zoo("train", "--algo", "robokoop", "--env", ENV_ID, "-conf", str(profile), "--device", "cpu", "-n", "1010",
         "--eval-freq", "-1", "--seed", "0", cwd=tmp_path)
    _assert_the_cpu_profile(RoboKoop.load(
        tmp_path / "logs" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1" / "RoboKoop-cartpole-swingup-v0.zip", device="cpu"))


def test_train_saves_final_best_and_buffer(trained):
    _, run = trained
    for name in ("RoboKoop-cartpole-swingup-v0.zip", "best_model.zip", "replay_buffer.pkl"):
        assert (run / name).is_file(), name


def test_enjoy_reports_the_returns_evaluate_policy_gives_for_the_same_zip_and_seed(trained):
    """``rl_zoo3 enjoy`` over two whole episodes (125 agent steps each) against SB3's ``evaluate_policy`` of the saved
    final model on an env built as the zoo builds it (the run's env_kwargs, frame stack 3, the same seed)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_robokoop import RoboKoop

    work, run = trained
    out = _zoo("enjoy", "--algo", "robokoop", "--env", ENV_ID, "-f", "logs", "-n", "250", "--no-render", "--deterministic",
               "--seed", "3", cwd=work)
    reported = [float(value) for value in re.findall(r"Episode Reward: (-?[\d.]+)", out)]
    assert len(reported) == 2, out[-2000:]
    env = VecFrameStack(make_vec_env(ENV_ID, n_envs=1, seed=3, env_kwargs=dict(height=40, width=40, fast_render=True)), 3)
    # seed=3 as the zoo loads it: without a seed SB3's load re-seeds the env with the seed the model was trained with
    model = RoboKoop.load(run / "RoboKoop-cartpole-swingup-v0.zip", env=env, device="cpu", seed=3)
    returns, _ = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True, return_episode_rewards=True)
    np.testing.assert_allclose(reported, returns, atol=0.006)  # enjoy prints two decimals
    assert len(set(reported)) == 2  # two different episodes, not one repeated


def test_continue_training_from_a_saved_model(trained):
    work, run = trained
    _zoo("train", "--algo", "robokoop", "--env", ENV_ID, "-conf", "tiny.yml", "-n", "50", "-i",
         str(run / "RoboKoop-cartpole-swingup-v0.zip"), cwd=work)


LOAD = """
import sys, numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from sb3_robokoop import RoboKoop
from stable_baselines3.common.vec_env import VecFrameStack
from stable_baselines3.common.env_util import make_vec_env
model = RoboKoop.load(sys.argv[1], device="cpu")
obs = np.load(sys.argv[2])
np.save(sys.argv[3], model.predict(obs, deterministic=True)[0])
env = VecFrameStack(make_vec_env("RoboKoop/cartpole-swingup-v0", n_envs=1, seed=0,
                    env_kwargs=dict(height=40, width=40, fast_render=True)), 3)
with_env = RoboKoop.load(sys.argv[1], env=env, device="cpu")
mean, std = evaluate_policy(with_env, env, n_eval_episodes=1)
print("EVAL", mean)
"""


def test_zoo_models_load_in_a_fresh_process_with_identical_actions(trained, tmp_path):
    from sb3_robokoop import RoboKoop

    _, run = trained
    for name in ("RoboKoop-cartpole-swingup-v0.zip", "best_model.zip"):
        model = RoboKoop.load(run / name, device="cpu")
        obs = np.random.default_rng(0).integers(0, 255, (4, *model.observation_space.shape), dtype=np.uint8)
        np.save(tmp_path / "obs.npy", obs)
        (tmp_path / "load.py").write_text(LOAD)
        out = subprocess.run([sys.executable, str(tmp_path / "load.py"), str(run / name), str(tmp_path / "obs.npy"),
                              str(tmp_path / "act.npy")], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-3000:]
        np.testing.assert_array_equal(np.load(tmp_path / "act.npy"), model.predict(obs, deterministic=True)[0])
        assert "EVAL" in out.stdout


def test_checkpoint_dir_flag_starts_then_resumes_to_the_total(tmp_path):
    """A run checkpointed at 120 and 150 steps, between its evaluations every 100, resumes from 150 and still evaluates
    at 200, the step a run never interrupted evaluates at (counted from the resume it would be 250); it ends with that
    run's parameters, and its evaluation at 200 plays that run's episode there, not a fresh evaluation env's first."""

    def train(n_timesteps, folder="."):
        (tmp_path / folder).mkdir(exist_ok=True)
        (tmp_path / folder / "tiny.yml").write_text(TINY_YAML)
        cmd = [sys.executable, str(ROOT / "zoo_scripts" / "train.py"), "--algo", "robokoop", "--env", ENV_ID, "-conf", "tiny.yml",
               "-n", str(n_timesteps), "--seed", "0", "--eval-freq", "100", "--eval-episodes", "1",
               "--checkpoint-dir", "ckpt", "--checkpoint-freq", "120"]
        out = subprocess.run(cmd, cwd=tmp_path / folder, capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
        return out.stdout

    assert "Resuming" not in train(150)  # checkpoints at 120 and at the end
    assert json.loads((tmp_path / "ckpt" / "latest.json").read_text())["num_timesteps"] == 150
    assert "Resuming from 150 steps" in train(260)  # the same command, a larger total: continues, does not restart
    from sb3_robokoop import RoboKoop

    final = RoboKoop.load(tmp_path / "logs" / "robokoop" / "RoboKoop-cartpole-swingup-v0_2" / "RoboKoop-cartpole-swingup-v0.zip",
                          device="cpu")
    assert final.num_timesteps == 260
    assert json.loads((tmp_path / "ckpt" / "latest.json").read_text())["num_timesteps"] == 260
    parts = [np.load(tmp_path / "logs" / "robokoop" / f"RoboKoop-cartpole-swingup-v0_{k}" / "evaluations.npz")
             for k in (1, 2)]
    assert [part["timesteps"].tolist() for part in parts] == [[100], [200]]

    train(260, "straight")
    straight_run = tmp_path / "straight" / "logs" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    straight = RoboKoop.load(straight_run / "RoboKoop-cartpole-swingup-v0.zip", device="cpu")
    for key, value in straight.policy.state_dict().items():
        assert th.equal(final.policy.state_dict()[key], value), key
    evaluations = np.load(straight_run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [100, 200]
    np.testing.assert_array_equal(parts[1]["results"][0], evaluations["results"][1])


def test_eval_env_gets_the_yaml_env_kwargs(tmp_path):
    from rl_zoo3.exp_manager import ExperimentManager

    from sb3_robokoop.zoo import register_with_zoo

    register_with_zoo()
    (tmp_path / "tiny.yml").write_text(TINY_YAML)
    manager = ExperimentManager(args=None, algo="robokoop", env_id=ENV_ID, log_folder=str(tmp_path / "logs"),
                                config=str(tmp_path / "tiny.yml"), eval_freq=100, n_eval_episodes=1)
    hyperparams, _ = manager.read_hyperparameters()
    manager._preprocess_hyperparams(hyperparams)
    assert manager.eval_env_kwargs == manager.env_kwargs == {"height": 40, "width": 40, "fast_render": True}
    train_env, eval_env = manager.create_envs(1, no_log=True), manager.create_envs(1, eval_env=True)
    assert train_env.observation_space == eval_env.observation_space
    assert eval_env.observation_space.shape[-2:] == (40, 40) or eval_env.observation_space.shape[:2] == (40, 40)


def test_optimize_two_trials_on_embedded_storage(tmp_path):
    (tmp_path / "tiny.yml").write_text(TINY_YAML.replace("n_timesteps: 200", "n_timesteps: 150"))
    out = _zoo("train", "--algo", "robokoop", "--env", ENV_ID, "-conf", "tiny.yml", "-optimize", "--n-trials", "2",
               "--n-jobs", "1", "--sampler", "random", "--pruner", "none", "--n-evaluations", "1", "--eval-episodes", "1",
               "--storage", str(tmp_path / "study.log"), "--study-name", "robokoop-test", cwd=tmp_path)
    assert "Number of finished trials:  2" in out or "Number of finished trials: 2" in out, out[-2000:]
    assert (tmp_path / "study.log").is_file()


def test_unknown_env_and_bad_hyperparameter(tmp_path):
    (tmp_path / "tiny.yml").write_text(TINY_YAML)
    rl_zoo3 = Path(sys.executable).with_name("rl_zoo3")
    out = subprocess.run([str(rl_zoo3), "train", "--algo", "robokoop", "--env", "RoboKoop/nope-v0", "-conf", "tiny.yml"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "nope" in (out.stdout + out.stderr)
    out = subprocess.run([str(rl_zoo3), "train", "--algo", "robokoop", "--env", ENV_ID, "-conf", "tiny.yml", "-params",
                          "not_a_param:3"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "not_a_param" in (out.stdout + out.stderr)


def test_repository_scripts_and_video_recording(trained):
    work, _ = trained
    out = subprocess.run([sys.executable, str(ROOT / "zoo_scripts" / "enjoy.py"), "--algo", "robokoop", "--env", ENV_ID, "-f", "logs",
                          "-n", "20", "--no-render"], cwd=work, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    # the zoo's record_video does not read the YAML env_kwargs: they are repeated on its command line
    out = subprocess.run([sys.executable, "-m", "rl_zoo3.record_video", "--algo", "robokoop", "--env", ENV_ID, "-f", "logs",
                          "-n", "20", "-o", "videos", "--env-kwargs", "height:40", "width:40", "fast_render:True"],
                         cwd=work, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert list((work / "videos").glob("*.mp4"))


def test_sac_baseline_config_runs_through_the_same_command(tmp_path):
    import yaml

    with open(ROOT / "sb3_robokoop" / "hyperparams" / "sac.yml") as f:
        entry = yaml.safe_load(f)[ENV_ID]
    entry.update(n_timesteps=60, buffer_size=200, learning_starts=40, batch_size=8, env_kwargs={"height": 40, "width": 40},
                 policy_kwargs="dict(net_arch=[32])")
    (tmp_path / "sac.yml").write_text(yaml.safe_dump({ENV_ID: entry}))
    _zoo("train", "--algo", "sac", "--env", ENV_ID, "-conf", "sac.yml", cwd=tmp_path)
    assert list((tmp_path / "logs" / "sac").glob("*/RoboKoop-cartpole-swingup-v0.zip"))


def test_sampler_merges_policy_kwargs_and_converts_trials():
    import optuna

    from sb3_robokoop import zoo

    zoo._STATE["policy_kwargs"] = {"features_extractor_kwargs": {"crop_size": 36}}
    trial = optuna.trial.FixedTrial({"learning_rate": 1e-3, "tau": 0.01, "encoder_tau": 0.05, "koopman_horizon": 4,
                                     "koopman_coef": 0.1, "lqr_horizon": 7, "init_strategy": "learnable-random"})
    params = zoo.sample_robokoop_params(trial, 1, 1, {})
    assert params["policy_kwargs"] == {"features_extractor_kwargs": {"crop_size": 36}, "lqr_horizon": 7, "mu_init": "learnable",
                                       "omega_init": "random"}
    assert params["koopman_horizon"] == 4 and "init_strategy" not in params


def test_optimize_two_workers_share_one_study_on_a_real_postgresql_server(tmp_path):
    """The README's multi-machine recipe: two `rl_zoo3 train -optimize` processes on one Optuna study in PostgreSQL."""
    import optuna

    from tests.postgres import postgres_server, server_binaries

    if server_binaries() is None:
        skip_unless_ci("PostgreSQL server not installed (make test installs the Debian package postgresql)")
    (tmp_path / "tiny.yml").write_text(TINY_YAML.replace("n_timesteps: 200", "n_timesteps: 120"))
    rl_zoo3 = Path(sys.executable).with_name("rl_zoo3")
    with postgres_server() as url:
        # created once first, as the README says: two workers on an empty database race to create Optuna's tables
        optuna.create_study(study_name="shared-study", storage=url, direction="maximize")
        workers = []
        for worker in range(2):
            log = open(tmp_path / f"worker{worker}.log", "w")
            workers.append((subprocess.Popen(
                [str(rl_zoo3), "train", "--algo", "robokoop", "--env", ENV_ID, "-conf", "tiny.yml", "-optimize", "--n-trials", "1",
                 "--n-jobs", "1", "--sampler", "random", "--pruner", "none", "--n-evaluations", "1", "--eval-episodes", "1",
                 "--storage", url, "--study-name", "shared-study", "--seed", str(worker), "-f", f"logs{worker}"],
                cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT), log))
        for proc, log in workers:
            proc.wait(timeout=900)
            log.close()
        logs = [(tmp_path / f"worker{w}.log").read_text()[-2000:] for w in range(2)]
        assert all(proc.returncode == 0 for proc, _ in workers), logs
        trials = optuna.load_study(study_name="shared-study", storage=url).trials
    assert len(trials) == 2 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials), trials
    assert len({t.number for t in trials}) == 2
