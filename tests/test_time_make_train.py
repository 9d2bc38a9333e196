"""The `make train` timing record: evaluations read from SB3's own EvalCallback output, and records kept per CPU."""

import contextlib
import io
import json

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import EvalCallback

from zoo_scripts.time_make_train import ACTION_REPEAT, add_record, build_record, parse_evaluations


def test_evaluations_are_read_from_what_sb3_prints(tmp_path):
    """The lines are SB3's EvalCallback's own; their numbers are the callback's stored results."""
    model = PPO("MlpPolicy", gym.make("CartPole-v1"), n_steps=64, batch_size=64, n_epochs=1, seed=0)
    callback = EvalCallback(gym.make("CartPole-v1"), eval_freq=64, n_eval_episodes=3, verbose=1,
                            log_path=str(tmp_path))  # the callback stores its results only with a log path
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        model.learn(192, callback=callback)
    evaluations = parse_evaluations("Seed: 3\nsome other output\n" + printed.getvalue())
    results = np.asarray(callback.evaluations_results)
    assert [e["env_steps"] for e in evaluations] == [int(t) * ACTION_REPEAT for t in callback.evaluations_timesteps]
    np.testing.assert_allclose([e["mean"] for e in evaluations], results.mean(axis=1), atol=0.005)  # printed to 2 places
    np.testing.assert_allclose([e["std"] for e in evaluations], results.std(axis=1), atol=0.005)
    assert len(evaluations) == 3


def test_record_holds_the_last_evaluation_and_the_curve_mean():
    log = ("Seed: 42\nEval num_timesteps=1250, episode_reward=100.00 +/- 1.00\n"
           "Eval num_timesteps=2500, episode_reward=-20.50 +/- 3.25\nEval num_timesteps=3750, episode_reward=310.00 +/- 0.00\n")
    record = build_record(log, setup_s=70.0, train_s=3600.0, load_1min=0.1, commit="abc1234")
    assert record["seed"] == 42 and record["train_min"] == 60.0
    assert record["final"] == 310.0
    assert record["curve_mean"] == round((100.0 - 20.5 + 310.0) / 3, 1)
    assert record["evaluations"][1] == {"env_steps": 20_000, "mean": -20.5, "std": 3.25}


def test_a_log_without_evaluations_is_refused():
    with pytest.raises(ValueError, match="Eval num_timesteps"):
        build_record("Seed: 1\nTraceback ...\n", setup_s=None, train_s=10.0, load_1min=0.0, commit=None)


def test_a_new_timing_replaces_the_same_cpu_and_commit_only(tmp_path):
    path = tmp_path / "make_train.json"
    add_record({"cpu": "A", "commit": "1", "train_s": 1.0}, path)
    add_record({"cpu": "B", "commit": "1", "train_s": 2.0}, path)
    add_record({"cpu": "A", "commit": "2", "train_s": 3.0}, path)
    add_record({"cpu": "A", "commit": "1", "train_s": 4.0}, path)
    assert [(r["cpu"], r["commit"], r["train_s"]) for r in json.loads(path.read_text())] == [
        ("B", "1", 2.0), ("A", "2", 3.0), ("A", "1", 4.0)]


def test_the_targets_judge_each_cpu_by_its_latest_timing(tmp_path, monkeypatch):
    """Timed in the order A 61.0, B 70.0, A 59.5: the targets say A met (59.5) and B missed, and the table shows the
    same two timings; the older A row is gone from both."""
    from zoo_scripts import benchmarks_md, paths, report_sections

    monkeypatch.setattr(paths, "BENCH", tmp_path)
    for cpu, commit, minutes in [("A", "1", 61.0), ("B", "1", 70.0), ("A", "2", 59.5)]:
        add_record({"cpu": cpu, "commit": commit, "native_bf16": False, "train_min": minutes}, tmp_path / "make_train.json")
    rows = [line for line in benchmarks_md.targets_section(None, None).splitlines() if "make train" in line]
    assert rows == ["| a fresh clone's `make train` alone <= 60 min (A, native bf16 False, 2) | 59.5 min | met |",
                    "| a fresh clone's `make train` alone <= 60 min (B, native bf16 False, 1) | 70.0 min | missed |"]
    for cpu, commit, minutes in [("A", "1", 61.0), ("B", "1", 70.0), ("A", "2", 59.5)]:  # the fields the table shows
        add_record({"cpu": cpu, "commit": commit, "native_bf16": False, "train_min": minutes, "cores": 2, "load_1min_at_start": 1.0,
                    "setup_s": 60.0, "evaluations": [{"mean": 100.0}], "final": 100.0, "curve_mean": 100.0},
                   tmp_path / "make_train.json")
    table = [line for line in report_sections.make_train_section().splitlines() if line.startswith(("| A ", "| B "))]
    assert sorted((line.split(" | ")[0], line.split(" | ")[3], line.split(" | ")[6]) for line in table) == [
        ("| A", "2", "59.5"), ("| B", "1", "70.0")]
