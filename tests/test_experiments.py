"""The experiment harness of zoo_scripts/experiments.py: variant configs, statistics, robustness evaluation."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml
from scipy import stats

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from tests.helpers import episode_returns  # noqa: E402
from zoo_scripts import experiments, model_evaluation, paths, registry, report_sections, run_results, run_statistics, runner  # noqa: E402


@pytest.mark.parametrize("variant", ["robokoop", "dense", "contrastive", "spr-mlp", "sac", "init-constant-random",
                                     "robokoop-shared", "robokoop-joint"])
def test_variant_configs_differ_from_the_profile_only_where_the_variant_says(tmp_path, variant):
    algo, path = registry.variant_config(variant, "cartpole-swingup", "cpu", tmp_path)
    entry = yaml.safe_load(path.read_text())["RoboKoop/cartpole-swingup-v0"]
    base = yaml.safe_load((ROOT / "sb3_robokoop" / "hyperparams" / "robokoop_cpu.yml").read_text())["RoboKoop/cartpole-swingup-v0"]
    assert entry["batch_size"] == base["batch_size"] and entry["n_timesteps"] == base["n_timesteps"]
    if variant == "sac":
        # SAC sees crop-sized frames, rendered like RoboKoop's
        assert algo == "sac" and entry["env_kwargs"] == {**base["env_kwargs"], "height": 64, "width": 64}
        return
    assert algo == "robokoop" and entry["env_kwargs"] == base["env_kwargs"]
    # the profile's 3-step target, except in the variants whose runs were made with one-step targets
    assert entry["n_step"] == (1 if variant in ("init-constant-random", "robokoop-shared", "robokoop-joint") else 3)
    policy_kwargs = eval(entry["policy_kwargs"], {"dict": dict})  # the zoo evaluates this string the same way
    expected = {"dense": {"dynamics": "dense"}, "contrastive": {"controller": "mlp", "self_predictive": False},
                "init-constant-random": {"mu_init": "constant", "omega_init": "random", "actor_features": "shared",
                                         "encoder_updates": "joint"},
                "robokoop-shared": {"actor_features": "shared", "encoder_updates": "joint"},
                "robokoop-joint": {"encoder_updates": "joint"},
                "spr-mlp": {"controller": "mlp", "dynamics": "mlp"}}.get(variant, {})
    assert {k: policy_kwargs[k] for k in expected} == expected
    base_kwargs = eval(base["policy_kwargs"], {"dict": dict})
    if variant in ("init-constant-random", "robokoop-shared", "robokoop-joint"):  # run while the latent was 256 reals
        base_kwargs["features_extractor_kwargs"].update(features_dim=256, conv_strides=(2, 1, 1, 1))  # and one stride 2
        base_kwargs["self_predictive"] = False  # and without the SPR-form loss
    assert {k: v for k, v in policy_kwargs.items() if k not in expected} == {k: v for k, v in base_kwargs.items()
                                                                            if k not in expected}
    callbacks = entry.get("callback", [])
    assert callbacks == ([{"sb3_robokoop.callbacks.AuxiliaryLossCallback": {"prediction_coef": 0.0}}] if variant == "contrastive"
                         else [])


@pytest.mark.parametrize("profile", ["cpu", "state"])
@pytest.mark.parametrize("variant", sorted(registry.SHARED_ABLATIONS))
def test_an_ablation_changes_only_its_own_arguments(tmp_path, variant, profile):
    """Each shared ablation's YAML is the profile's entry with the spec's algorithm, policy and encoder arguments set."""
    spec = registry.SHARED_ABLATIONS[variant]
    _, path = registry.variant_config(variant, "cartpole-swingup", profile, tmp_path)
    entry = next(iter(yaml.safe_load(path.read_text()).values()))
    profile_file, env = {"cpu": ("robokoop_cpu.yml", "RoboKoop/cartpole-swingup-v0"),
                         "state": ("robokoop_state.yml", "RoboKoop/cartpole-swingup-state-v0")}[profile]
    base = yaml.safe_load((ROOT / "sb3_robokoop" / "hyperparams" / profile_file).read_text())[env]
    policy_kwargs, base_kwargs = (eval(e.pop("policy_kwargs"), {"dict": dict}) for e in (entry, base))
    callback = {"callback": [{"sb3_robokoop.callbacks.AuxiliaryLossCallback": spec["callback"]}]} if "callback" in spec else {}
    one_step = {"n_step": 1} if profile == "cpu" and variant in registry.CPU_ONE_STEP_TARGETS else {}  # run with them
    hyper = dict(spec.get("hyper", {}))
    if "env_kwargs" in hyper:  # the variant's frame keys over the profile's: its shadow map stays
        hyper["env_kwargs"] = {**base.get("env_kwargs", {}), **hyper["env_kwargs"]}
    assert entry == {**base, **one_step, **hyper, **callback}
    expected = {**base_kwargs, **spec.get("policy", {})}
    expected["features_extractor_kwargs"] = {**base_kwargs.get("features_extractor_kwargs", {}), **spec.get("features", {})}
    if profile == "cpu" and variant in registry.CPU_LATENT_256:  # run while the CPU profile's latent was 256
        expected["features_extractor_kwargs"]["features_dim"] = 256
    if profile == "cpu" and variant in registry.CPU_EARLIER_STRIDES:  # run with one stride-2 convolution
        expected["features_extractor_kwargs"]["conv_strides"] = (2, 1, 1, 1)
    if profile == "cpu" and variant in registry.CPU_WITHOUT_SELF_PREDICTION:  # run without the SPR-form loss
        expected["self_predictive"] = spec.get("policy", {}).get("self_predictive", False)
    assert policy_kwargs == expected


def test_the_cpu_profile_latent_is_64_and_the_runs_made_at_256_keep_it(tmp_path):
    """The CPU profile's default latent is 64 reals; runs made before keep 256 there, and only there."""
    def features_dim(variant, profile):
        entry = next(iter(yaml.safe_load(registry.variant_config(variant, "cartpole-swingup", profile, tmp_path)[1]
                                         .read_text()).values()))
        return eval(entry["policy_kwargs"], {"dict": dict})["features_extractor_kwargs"]["features_dim"]

    assert [features_dim(v, "cpu") for v in ("robokoop", "dense", "contrastive", "latent-64")] == [64] * 4
    assert [features_dim(v, "cpu") for v in ("per-loss-encoder", "contrastive-latent-256", "robokoop-shared",
                                             "init-learnable-random")] == [256] * 4
    assert features_dim("per-loss-encoder", "paper") == 256 and features_dim("per-loss-encoder", "state") == 64


def _conv_strides(entry: dict) -> tuple:
    """The encoder strides a config trains with: its own, or the encoder's default (CURL's 2, then 1s)."""
    features = eval(entry["policy_kwargs"], {"dict": dict}).get("features_extractor_kwargs", {})
    return tuple(features.get("conv_strides", (2, 1, 1, 1)))


@pytest.mark.parametrize("committed", sorted(path for path in (ROOT / "benchmarks" / "runs").glob("*/configs/*_cartpole-swingup_cpu.yml")
                                              if path.name.split("_cartpole-swingup")[0] != "sac"  # SB3 SAC's own encoder
                                              and (path.parent.parent / path.name.split("_cartpole-swingup")[0]).is_dir()),
                         ids=lambda path: path.name)
def test_each_committed_pixel_run_keeps_the_strides_and_the_td_target_it_was_run_with(tmp_path, committed):
    """The CPU profile's default has a second stride-2 convolution and 3-step targets; a variant regenerated today has
    the encoder strides and the n of the config its committed runs were trained with (read back from that file), so a
    resumed run stays one run."""
    variant = committed.name.split("_cartpole-swingup_cpu.yml")[0]
    ran_with = next(iter(yaml.safe_load(committed.read_text()).values()))
    regenerated = next(iter(yaml.safe_load(registry.variant_config(variant, "cartpole-swingup", "cpu", tmp_path)[1]
                                           .read_text()).values()))
    assert _conv_strides(regenerated) == _conv_strides(ran_with)
    assert regenerated.get("n_step", 1) == ran_with.get("n_step", 1)  # RoboKoop's n_step defaults to 1


@pytest.mark.parametrize("pair", sorted(registry.TASK_SAME_RUN.items()))
def test_a_run_standing_for_an_arm_on_one_task_has_its_configuration_there(tmp_path, pair):
    """TASK_SAME_RUN's premise: on its task the arm and the run standing for it train with the same entry."""
    (_, variant, task), (_, other) = pair
    entries = [registry.variant_config(v, task, "cpu", tmp_path / v)[1].read_text() for v in (variant, other)]
    assert entries[0] == entries[1]


@pytest.mark.parametrize("committed", sorted(path for path in (ROOT / "benchmarks" / "runs").glob("sample_efficiency_*/configs/*_cpu.yml")
                                              if path.name.split("_")[0] != "sac"
                                              and (path.parent.parent / path.name.split("_")[0]).is_dir()),
                         ids=lambda path: f"{path.parent.parent.name}/{path.name}")
def test_each_committed_run_of_another_task_regenerates_to_the_config_it_was_run_with(tmp_path, committed):
    """A variant's config regenerated today for another task is the one its committed runs trained with (read back from
    that file), the learning rate included where the task's entry set one of its own since (cheetah-run), so a
    resumed run stays one run and the report describes it as it ran."""
    variant, task = committed.name.split("_")[0], committed.parent.parent.name.split("sample_efficiency_")[1]
    regenerated = registry.variant_config(variant, task, "cpu", tmp_path)[1]
    assert yaml.safe_load(regenerated.read_text()) == yaml.safe_load(committed.read_text())


def test_a_variant_run_on_the_current_default_is_described_by_what_it_changes_from_the_profile():
    """The report's change column: a variant without earlier-default pins names only the values that differ from the
    profile's YAML; a variant run under an earlier default keeps its spec whole."""
    base = yaml.safe_load((ROOT / "sb3_robokoop" / "hyperparams" / "robokoop_cpu.yml").read_text())["RoboKoop/cartpole-swingup-v0"]
    features = eval(base["policy_kwargs"], {"dict": dict})["features_extractor_kwargs"]
    assert base["n_step"] == 3 and features["conv_strides"] == (2, 2, 1, 1) and base["env_kwargs"]["height"] == 72
    lever = registry.describe_variant("strides-2211-n-step-3-84px-batch-128")  # sets n_step=3 and the strides too
    assert lever == "batch_size=128, env_kwargs={'height': 92, 'width': 92}, crop_size=84"
    assert registry.describe_variant("strides-2211-n-step-3-self-predictive") == "(default)"
    assert registry.describe_variant("contrastive-strides-2211-n-step-3") == \
        "controller='mlp', self_predictive=False, callback prediction_coef=0.0"
    assert registry.describe_variant("strides-2211-n-step-3") == "n_step=3, conv_strides=(2, 2, 1, 1)"  # pinned


def test_every_run_on_disk_is_described_by_its_variant_or_as_an_unnamed_earlier_run():
    """A run folder whose name is no variant (an early run kept as it was made) says what it was, so the report's
    tables never call it the default."""
    known = {"sac", *registry.VARIANT_SPECS}
    runs = {path.name for path in (ROOT / "benchmarks" / "runs").glob("*/*") if path.is_dir() and path.name != "configs"}
    unnamed = runs - known
    assert unnamed == set(registry.UNNAMED_RUNS)
    for variant in unnamed:
        assert registry.describe_variant(variant) == registry.UNNAMED_RUNS[variant] != "(default)"


def _pairs(text: str) -> dict[str, str]:
    """The ``key=value`` pairs of a report cell (tuples kept whole)."""
    return dict(re.findall(r"(\w+)=(\([^)]*\)|[^,;]+)", text))


def test_the_ablation_table_names_the_earlier_defaults_each_committed_run_was_trained_with(tmp_path):
    """Each ablation row of the archive page's pixel table, with the pins its mark stands for, names the latent size,
    the encoder strides, the TD target's n and the SPR-form loss of the config its runs were trained with (the
    committed YAML); a row without a mark was trained with today's CPU-profile values of the four."""
    section = (ROOT / "docs" / "benchmarks_archive.md").read_text().split("## Sample efficiency")[1].split("\n## ")[0]
    legend = dict(re.findall(r"\[([a-z])\] ([^;\n]+?)(?:;|\.\n)", section.split("Run under an earlier default")[1]))
    today = next(iter(yaml.safe_load(registry.variant_config("robokoop", "cartpole-swingup", "cpu", tmp_path)[1]
                                     .read_text()).values()))
    configs = ROOT / "benchmarks" / "runs" / "sample_efficiency" / "configs"
    rows = re.findall(r"^\| ([\w.-]+) \| ([^|]+?)(?: \[([a-z])\])? \| \d", section.split("Each one change")[1], re.M)
    checked = 0
    for variant, change, mark in rows:
        if not (configs / f"{variant}_cartpole-swingup_cpu.yml").is_file():
            continue
        ran_with = next(iter(yaml.safe_load((configs / f"{variant}_cartpole-swingup_cpu.yml").read_text()).values()))
        named = {**_pairs(change), **(_pairs(legend[mark]) if mark else {})}
        for key, read in [("features_dim", lambda e: eval(e["policy_kwargs"], {"dict": dict})["features_extractor_kwargs"]
                           .get("features_dim", 256)), ("conv_strides", _conv_strides), ("n_step", lambda e: e.get("n_step", 1)),
                          ("self_predictive", lambda e: eval(e["policy_kwargs"], {"dict": dict}).get("self_predictive", False))]:
            expected = named.get(key, repr(read(today)))
            assert repr(read(ran_with)) == expected, (variant, key)
        checked += 1
    assert checked >= 20 and set(legend) == set("abcdef")


def test_an_ablation_panel_title_names_the_earlier_defaults_its_runs_keep():
    """A figure's panel of a variant run under an earlier default names that default as the committed config has it
    (reacher's strides-2211-n-step-3 ran without the SPR-form loss); a variant of today's default names only its change."""
    config = ROOT / "benchmarks" / "runs" / "sample_efficiency_reacher-easy" / "configs" / "strides-2211-n-step-3_reacher-easy_cpu.yml"
    ran_with = next(iter(yaml.safe_load(config.read_text()).values()))
    assert eval(ran_with["policy_kwargs"], {"dict": dict}).get("self_predictive", False) is False
    title = run_results.ablation_title("strides-2211-n-step-3", "cpu", "reacher-easy")
    assert title == "strides-2211-n-step-3: n_step=3, conv_strides=(2, 2, 1, 1) (earlier default kept: self_predictive=False)"
    assert run_results.ablation_title("self-predictive-change", "cpu", "reacher-easy") == \
        "self-predictive-change: self_predictive_target='change'"


def test_the_cpu_profile_has_a_second_stride_2_convolution_3_step_targets_and_the_spr_form_loss_and_the_paper_profile_none(
        tmp_path):
    entries = {profile: next(iter(yaml.safe_load(registry.variant_config("robokoop", "cartpole-swingup", profile,
                                                                            tmp_path / profile)[1].read_text()).values()))
               for profile in ("cpu", "paper")}
    assert {profile: _conv_strides(entry) for profile, entry in entries.items()} == {"cpu": (2, 2, 1, 1), "paper": (2, 1, 1, 1)}
    assert {profile: entry.get("n_step", 1) for profile, entry in entries.items()} == {"cpu": 3, "paper": 1}
    assert {profile: eval(entry["policy_kwargs"], {"dict": dict}).get("self_predictive", False)
            for profile, entry in entries.items()} == {"cpu": True, "paper": False}


@pytest.mark.parametrize("variant", ["robokoop", "shared-latent", "per-step-control", "bf16"])
def test_ladder_configs_are_the_state_profile_with_one_change(tmp_path, variant):
    algo, path = registry.variant_config(variant, "cartpole-swingup", "state", tmp_path)
    entry = yaml.safe_load(path.read_text())["RoboKoop/cartpole-swingup-state-v0"]
    base = yaml.safe_load((ROOT / "sb3_robokoop" / "hyperparams" / "robokoop_state.yml").read_text())["RoboKoop/cartpole-swingup-state-v0"]
    assert algo == "robokoop" and entry["policy"] == "MlpPolicy"
    assert {k: v for k, v in entry.items() if k not in ("policy_kwargs", "bf16")} == {k: v for k, v in base.items()
                                                                                    if k != "policy_kwargs"}
    assert entry.get("bf16", False) is (variant == "bf16")
    policy_kwargs = eval(entry["policy_kwargs"], {"dict": dict})
    changed = {k: v for k, v in policy_kwargs.items() if k not in eval(base["policy_kwargs"], {"dict": dict})}
    assert changed == registry.VARIANT_SPECS[variant].get("policy", {})
    sac_algo, sac_path = registry.variant_config("sac", "cartpole-swingup", "state", tmp_path)
    assert sac_algo == "sac" and yaml.safe_load(sac_path.read_text()) == {
        "RoboKoop/cartpole-swingup-state-v0": {"policy": "MlpPolicy", "n_timesteps": 12500}}  # all of SB3's defaults


def test_random_action_return_is_the_mean_of_uniform_action_episodes(tmp_path, monkeypatch):
    """Against an independent roll-out: gymnasium's own env, seeds 0..k-1, the action space seeded with 0."""
    import gymnasium as gym

    monkeypatch.setattr(paths, "BENCH", tmp_path)
    measured = run_results.random_action_return("cartpole-swingup", 2)
    env = gym.make("RoboKoop/cartpole-swingup-state-v0")
    env.action_space.seed(0)
    returns = episode_returns(lambda obs: env.action_space.sample(), env, range(2))
    assert measured["mean"] == pytest.approx(returns.mean()) and measured["episodes"] == 2
    assert json.loads((tmp_path / "random_returns.json").read_text())["cartpole-swingup/2"] == measured


def test_iqm_is_the_25_percent_trimmed_mean_with_a_bootstrap_interval_over_runs():
    scores = np.random.default_rng(0).normal(500, 100, size=12)
    point, low, high = run_statistics.iqm_with_interval(scores, reps=4000)
    assert point == pytest.approx(stats.trim_mean(scores, 0.25))
    assert scores.min() <= low < point < high <= scores.max()
    # a percentile bootstrap of the IQM over runs, by hand: ours is its 95% interval, not its 90% one. The
    # tolerance is a third of the distance between the two intervals' ends (the resampling noise is a tenth of it)
    rng = np.random.default_rng(1)
    resampled = [stats.trim_mean(rng.choice(scores, len(scores)), 0.25) for _ in range(20000)]
    ends_95, ends_90 = np.percentile(resampled, [2.5, 97.5]), np.percentile(resampled, [5.0, 95.0])
    tolerance = np.abs(ends_95 - ends_90) / 3
    assert np.all(np.abs(np.array([low, high]) - ends_95) < tolerance)
    assert np.all(np.abs(np.array([low, high]) - ends_90) > tolerance)
    assert run_statistics.iqm_with_interval([612.0]) == (612.0, None, None)  # one seed: no interval


def test_robustness_evaluates_saved_models_under_every_perturbation(tmp_path, monkeypatch):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_robokoop import RoboKoop
    from sb3_robokoop.envs import make_dmc

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(model_evaluation, "PERTURBATIONS", {"gaussian_noise_std": [0.0, 0.3], "rain_density": ["none", "high"],
                                                       "camera_jerk": ["none", "high"], "external_force_p": [0.0, 0.25]})
    env = VecFrameStack(make_vec_env(lambda: make_dmc("cartpole-swingup", height=40, width=40, fast_render=True), n_envs=1), 3)
    model = RoboKoop("CnnPolicy", env, buffer_size=10, device="cpu",
                     policy_kwargs=dict(net_arch=[32], features_extractor_kwargs=dict(crop_size=36, features_dim=16, num_filters=8)))
    folder = tmp_path / "runs" / "sample_efficiency" / "robokoop" / "seed0" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    folder.mkdir(parents=True)
    model.save(folder / "RoboKoop-cartpole-swingup-v0.zip")
    experiments.main(["robustness", "--variants", "robokoop", "--seeds", "0", "--episodes", "1"])
    report = json.loads((tmp_path / "robustness_cartpole-swingup.json").read_text())
    for kind, levels in model_evaluation.PERTURBATIONS.items():
        scores = report["results"][kind]["robokoop"]
        assert np.array(scores).shape == (1, len(levels)) and np.all(np.isfinite(scores))
    assert (tmp_path / "robustness_cartpole-swingup.png").stat().st_size > 0

    calls = []
    monkeypatch.setattr("stable_baselines3.common.evaluation.evaluate_policy", lambda *a, **k: calls.append(1) or (0.0, 0.0))
    experiments.main(["robustness", "--variants", "robokoop", "sac", "--seeds", "0", "--episodes", "1"])  # no sac model
    assert calls == [] and json.loads((tmp_path / "robustness_cartpole-swingup.json").read_text()) == report  # reused
    experiments.main(["robustness", "--variants", "robokoop", "--seeds", "0", "--episodes", "2"])  # another protocol
    n_levels = sum(len(levels) for levels in model_evaluation.PERTURBATIONS.values())
    assert len(calls) == n_levels

    # the long budget's final model, beside the 100k one; then the 100k model gone: its scores stay as measured
    long_run = tmp_path / "runs" / "long_budget" / registry.SAME_RUN["long_budget", "robokoop"][1] / "seed0"
    (long_run / "robokoop" / "RoboKoop-cartpole-swingup-v0_2").mkdir(parents=True)
    model.save(long_run / "robokoop" / "RoboKoop-cartpole-swingup-v0_2" / "RoboKoop-cartpole-swingup-v0.zip")
    experiments.main(["robustness", "--models-from", "long-budget", "--variants", "robokoop", "--seeds", "0", "--episodes", "2"])
    assert len(calls) == 2 * n_levels
    (folder / "RoboKoop-cartpole-swingup-v0.zip").unlink()
    experiments.main(["robustness", "--variants", "robokoop", "--seeds", "0", "--episodes", "2"])
    assert len(calls) == 2 * n_levels
    report = json.loads((tmp_path / "robustness_cartpole-swingup.json").read_text())
    assert sorted(report["per_model"]) == ["robokoop (500k)/seed0", "robokoop/seed0"]
    assert all(sorted(report["results"][kind]) == ["robokoop", "robokoop (500k)"] for kind in model_evaluation.PERTURBATIONS)


@pytest.mark.parametrize("pair", sorted(registry.SAME_RUN.items()))
def test_a_reused_run_has_the_same_configuration(tmp_path, pair):
    """SAME_RUN's premise: the arm and the run standing for it train with the same hyperparameters and policy."""
    import inspect

    from sb3_robokoop.robokoop.policies import RoboKoopPolicy

    (experiment, variant), (_, other) = pair
    profile = "state" if experiment == "ladder" else "cpu"
    entries = [next(iter(yaml.safe_load(registry.variant_config(v, "cartpole-swingup", profile, tmp_path / v)[1]
                                        .read_text()).values())) for v in (variant, other)]
    kwargs = [eval(entry.pop("policy_kwargs"), {"dict": dict}) for entry in entries]
    assert entries[0] == entries[1]
    defaults = {k: p.default for k, p in inspect.signature(RoboKoopPolicy.__init__).parameters.items()}
    assert {**defaults, **kwargs[0]} == {**defaults, **kwargs[1]}


def test_the_default_initialisation_reuses_the_robokoop_run(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "RUNS", tmp_path)
    assert run_results.evaluations("init_ablation", "init-constant-increasing", 0, "cartpole-swingup", "cpu") is None
    robokoop = tmp_path / "sample_efficiency" / "robokoop-shared" / "seed0" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    robokoop.mkdir(parents=True)
    np.savez(robokoop / "evaluations.npz", timesteps=np.array([1250]), results=np.full((1, 10), 7.0))
    reused = run_results.evaluations("init_ablation", "init-constant-increasing", 0, "cartpole-swingup", "cpu")
    assert reused["timesteps"].tolist() == [1250] and reused["results"].tolist() == [[7.0] * 10]
    assert run_results.evaluations("init_ablation", "init-learnable-random", 0, "cartpole-swingup", "cpu") is None


def test_a_resumed_run_joins_the_evaluations_of_its_parts(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "RUNS", tmp_path)
    algo_folder = tmp_path / "sample_efficiency" / "sac" / "seed1" / "sac"
    parts = {1: ([1250, 2500, 3750], 1.0), 2: ([3750, 5000], 2.0), 10: ([6250], 3.0)}  # part 2 resumed from 2500
    for k, (steps, value) in parts.items():
        (algo_folder / f"RoboKoop-cartpole-swingup-v0_{k}").mkdir(parents=True)
        np.savez(algo_folder / f"RoboKoop-cartpole-swingup-v0_{k}" / "evaluations.npz", timesteps=np.array(steps),
                 results=np.full((len(steps), 2), value))
    checkpoints = tmp_path / "sample_efficiency" / "sac" / "seed1" / "checkpoints"  # the run's checkpoints: not zoo folders
    checkpoints.mkdir()
    (checkpoints / "step_5000_state.pkl").write_bytes(b"")
    joined = run_results.evaluations("sample_efficiency", "sac", 1, "cartpole-swingup", "cpu")
    assert joined["timesteps"].tolist() == [1250, 2500, 3750, 5000, 6250]
    assert joined["results"][:, 0].tolist() == [1.0, 1.0, 2.0, 2.0, 3.0]  # the later part wins at 3750; _10 after _2


def test_a_run_whose_checkpoint_is_gone_starts_again_with_its_earlier_part_set_aside(tmp_path, monkeypatch):
    """A run folder with an earlier part but no checkpoint (another machine, a fresh clone of a run committed part-way)
    trains from its first step, and that part's evaluations, logs and provenance move to ``restarted/<k>/``: its
    evaluations are never joined with the new trajectory's. With its checkpoint there, the run resumes and its parts
    join; a folder a Ray task sends back sets aside what was there before."""
    import io
    import tarfile

    commands = _experiments_without_training(tmp_path, monkeypatch)
    run = run_results.run_dir("sample_efficiency", "sac", 0, "cartpole-swingup", "cpu")

    def part(k, steps, value):
        folder = run / "sac" / f"RoboKoop-cartpole-swingup-v0_{k}"
        folder.mkdir(parents=True)
        np.savez(folder / "evaluations.npz", timesteps=np.array(steps), results=np.full((len(steps), 2), value))

    part(1, [1250, 2500], 5.0)
    (run / "tb").mkdir()
    (run / "tb" / "events.out.tfevents.1").write_bytes(b"old")
    (run / "train.log").write_text("old part\n")
    (run / "provenance.json").write_text("[]")
    runner.train("sample_efficiency", "sac", "cartpole-swingup", 0, 100_000, "cpu", 10_000, 10)
    assert len(commands) == 1 and run_results.evaluations("sample_efficiency", "sac", 0, "cartpole-swingup", "cpu") is None
    aside = run / "restarted" / "1"
    assert sorted(p.name for p in aside.iterdir()) == ["provenance.json", "sac", "tb", "train.log"]
    assert (aside / "train.log").read_text() == "old part\n" and (run / "train.log").read_text() == ""
    part(1, [1250], 9.0)  # the new trajectory's first evaluation: the zoo numbers its folder _1 again
    assert run_results.evaluations("sample_efficiency", "sac", 0, "cartpole-swingup", "cpu")["results"][:, 0].tolist() == [9.0]

    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "latest.json").write_text("{}")  # resumable: nothing moves, the next part joins
    runner.train("sample_efficiency", "sac", "cartpole-swingup", 0, 100_000, "cpu", 10_000, 10)
    part(2, [2500], 11.0)
    assert run_results.evaluations("sample_efficiency", "sac", 0, "cartpole-swingup", "cpu")["results"][:, 0].tolist() == [9.0, 11.0]
    assert sorted(p.name for p in (run / "restarted").iterdir()) == ["1"]

    sent = tmp_path / "sent"
    (sent / "sac" / "RoboKoop-cartpole-swingup-v0_1").mkdir(parents=True)
    np.savez(sent / "sac" / "RoboKoop-cartpole-swingup-v0_1" / "evaluations.npz", timesteps=np.array([12_500]),
             results=np.full((1, 2), 20.0))
    archive = io.BytesIO()
    with tarfile.open(fileobj=archive, mode="w:gz") as files:
        files.add(sent, arcname=".")
    runner.unpack_run(runner.Run("sample_efficiency", "sac", "cartpole-swingup", 0, 100_000, "cpu", 10_000, 10), archive.getvalue())
    joined = run_results.evaluations("sample_efficiency", "sac", 0, "cartpole-swingup", "cpu")
    assert joined["timesteps"].tolist() == [12_500] and joined["results"][:, 0].tolist() == [20.0]
    assert sorted(p.name for p in (run / "restarted" / "2" / "sac").iterdir()) == [
        "RoboKoop-cartpole-swingup-v0_1", "RoboKoop-cartpole-swingup-v0_2"]
    assert (run / "checkpoints" / "latest.json").exists()


def _experiments_without_training(tmp_path, monkeypatch) -> list[list[str]]:
    """experiments.py on ``tmp_path`` with the zoo's training replaced by recording its command line (returned, and
    filled as ``train`` calls it), and the random-action return and the plots stubbed."""

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(run_results, "random_action_return", lambda task, episodes: {"mean": 1.0, "std": 0.0})
    monkeypatch.setattr(run_results, "plot_curves", lambda *a, **k: None)
    commands = []
    monkeypatch.setattr(runner.subprocess, "run", lambda cmd, **kwargs: commands.append(cmd))
    monkeypatch.setattr(runner, "record_provenance", lambda *args: None)
    return commands


def test_runs_of_another_task_lie_apart_from_the_benchmark_tasks(tmp_path, monkeypatch):
    """A finished cartpole run neither stands for nor blocks the same arm and seed on reacher-easy: that run trains
    (100k env steps at action repeat 4: 25 000 agent steps) into its own folder, and its summary holds only its runs."""
    import argparse

    commands = _experiments_without_training(tmp_path, monkeypatch)
    cartpole = tmp_path / "runs" / "sample_efficiency" / "sac" / "seed0" / "sac" / "RoboKoop-cartpole-swingup-v0_1"
    cartpole.mkdir(parents=True)
    np.savez(cartpole / "evaluations.npz", timesteps=np.array([12_500]), results=np.full((1, 10), 150.0))
    assert run_results.evaluations("sample_efficiency", "sac", 0, "reacher-easy", "cpu") is None
    runner.train("sample_efficiency", "sac", "reacher-easy", 0, 100_000, "cpu", 10_000, 10)
    [cmd] = commands
    reacher = tmp_path / "runs" / "sample_efficiency_reacher-easy" / "sac" / "seed0"
    assert (cmd[cmd.index("-f") + 1], cmd[cmd.index("-n") + 1], cmd[cmd.index("--env") + 1]) == (
        str(reacher), "25000", "RoboKoop/reacher-easy-v0")
    runner.train("sample_efficiency", "sac", "cartpole-swingup", 0, 100_000, "cpu", 10_000, 10)
    assert len(commands) == 1  # the cartpole run is finished: skipped
    folder = reacher / "sac" / "RoboKoop-reacher-easy-v0_1"
    folder.mkdir(parents=True)
    np.savez(folder / "evaluations.npz", timesteps=np.array([2500, 25_000]), results=np.full((2, 10), 300.0))
    args = argparse.Namespace(env="reacher-easy", profile="cpu", env_steps=100_000, eval_every=10_000, eval_episodes=10,
                              seeds=[0])
    experiments.summarise("sample_efficiency", ["sac"], args)
    data = json.loads((tmp_path / "sample_efficiency_reacher-easy.json").read_text())
    assert list(data["results"]) == ["sac"] and data["results"]["sac"]["curves"][0] == {
        "env_steps": [10_000, 100_000], "mean_return": [300.0, 300.0]}
    # BENCHMARKS.md shows it under the other tasks, beside the paper's table and DrQ's figure for reacher-easy

    (tmp_path / "sample_efficiency_cartpole-swingup.json").write_text("{}")  # the benchmark task: its own section
    rows = [line for line in report_sections.other_tasks_section().splitlines() if line.startswith("| reacher")]
    assert rows == ["| reacher-easy | sac | 1 | 100k | 300.0 (1 seed) | 300.0 | RoboKoop (paper) 679 ± 300, "
                    "CURL (paper) 460 ± 65, To-KPM (paper) 238 ± 352, DrQ (its paper) 601 ± 213 |"]


def test_runs_of_the_paper_profile_lie_apart_from_the_cpu_profiles(tmp_path, monkeypatch):
    """``--profile paper`` neither skips nor overwrites the CPU profile's finished runs and results: it trains into
    runs/<experiment>_paper/ and publishes <experiment>_<task>_paper.json beside the CPU profile's file."""
    import argparse


    commands = _experiments_without_training(tmp_path, monkeypatch)
    for profile, value in (("cpu", 150.0), ("paper", 400.0)):
        folder = run_results.run_dir("sample_efficiency", "sac", 0, "cartpole-swingup", profile) / "sac" / "RoboKoop-cartpole-swingup-v0_1"
        if profile == "paper":
            runner.train("sample_efficiency", "sac", "cartpole-swingup", 0, 100_000, profile, 10_000, 10)
            [cmd] = commands
            assert cmd[cmd.index("-f") + 1] == str(tmp_path / "runs" / "sample_efficiency_paper" / "sac" / "seed0")
            assert cmd[cmd.index("-conf") + 1].endswith("sac_cartpole-swingup_paper.yml")
        folder.mkdir(parents=True)
        np.savez(folder / "evaluations.npz", timesteps=np.array([12_500]), results=np.full((1, 10), value))
        args = argparse.Namespace(env="cartpole-swingup", profile=profile, env_steps=100_000, eval_every=10_000,
                                  eval_episodes=10, seeds=[0])
        experiments.summarise("sample_efficiency", ["sac"], args)
    for name, value in (("sample_efficiency_cartpole-swingup", 150.0), ("sample_efficiency_cartpole-swingup_paper", 400.0)):
        data = json.loads((tmp_path / f"{name}.json").read_text())
        assert data["results"]["sac"]["final_mean"] == value and data["profile"] == ("cpu" if value == 150.0 else "paper")
    rows = [line for line in report_sections.other_tasks_section().splitlines() if line.startswith("| cartpole")]
    assert [row.split(" | ")[:5] for row in rows] == [["| cartpole-swingup (paper profile)", "sac", "1", "100k", "400.0 (1 seed)"]]


def test_summary_publishes_both_experiments_with_the_papers_numbers_beside_ours(tmp_path, monkeypatch):
    from zoo_scripts import benchmarks_md

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(paths, "ROOT", tmp_path)
    default_run = registry.SAME_RUN["sample_efficiency", "robokoop"][1]
    for experiment, variant, value in [("sample_efficiency", "robokoop-shared", 7.0), ("init_ablation", "init-learnable-random", 3.0),
                                       ("sample_efficiency", default_run, 5.0)]:
        folder = tmp_path / "runs" / experiment / variant / "seed0" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
        folder.mkdir(parents=True)
        np.savez(folder / "evaluations.npz", timesteps=np.array([1250, 2500]), results=np.full((2, 10), value))
    experiments.main(["summary", "--seeds", "0"])
    ablation = json.loads((tmp_path / "init_ablation_cartpole-swingup.json").read_text())
    # the ablation's default arm is the shared-latent robokoop run
    assert set(ablation["results"]) == {"init-constant-increasing", "init-learnable-random"}
    assert ablation["results"]["init-constant-increasing"]["final_mean"] == 7.0
    assert ablation["same_run"] == {"init-constant-increasing": "sample_efficiency/robokoop-shared"}
    random = ablation["random_return"]
    assert random == json.loads((tmp_path / "random_returns.json").read_text())["cartpole-swingup/10"]
    assert ablation["paper"]["init-constant-increasing (paper)"] == [874, None]
    assert json.loads((tmp_path / "sample_efficiency_cartpole-swingup.json").read_text())["paper"]["RoboKoop (paper)"] == [864, 4.2]
    experiments.main(["report"])
    report = (tmp_path / "BENCHMARKS.md").read_text()
    # arm, seeds, reached, final (a seed short of the budget shown apart, no IQM of it), curve mean (3.0 at 10k and 20k
    # env steps), per seed
    assert "| **init-learnable-random** | 1 | 20k (stopped or running) | stopped: 3.0 at 20k |  | 3.0 | 3 |" in report
    assert "| init-constant-increasing (paper) | (published) | | 874 | | | |" in report
    assert "| RoboKoop (paper) | (published) | | 864 ± 4.2 | | | |" in report
    assert "| DrQ (its paper) | (published) | | 759 ± 92 | | | |" in report
    assert f"| random actions | | | {random['mean']:.1f} ± {random['std']:.1f} | | | |" in report
    # the run standing for the robokoop arm is its row, not again an ablation under its own name
    assert "| **robokoop** | 1 | 20k (stopped or running) | stopped: 5.0 at 20k |  | 5.0 | 5 |" in report
    archive = (tmp_path / benchmarks_md.ARCHIVE_PAGE).read_text()  # the ablations live on the archive page
    ablation_rows = [line.split(" | ")[0] for line in archive.splitlines() if line.startswith("| ")]
    assert "| robokoop-shared" in ablation_rows and f"| {default_run}" not in ablation_rows
    assert "| robokoop-shared" not in report and "(docs/benchmarks_archive.md#sample-efficiency-cartpole-swingup)" in report


def test_the_provenance_table_names_a_torch_version_every_run_shares_once(tmp_path, monkeypatch):
    """Runs trained with one torch get it in a line above the table and no torch column; runs with two keep the
    column, and a row per version."""
    from zoo_scripts import benchmarks_md

    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(paths, "ROOT", tmp_path)
    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    part = {"commit": "abc1234", "cpu": "CPU A", "native_bf16": True, "bf16": False, "threads": 1, "load_1min": 0.5}

    def table(torch_versions):
        for variant, version in zip(("one", "two"), torch_versions):
            folder = tmp_path / "runs" / "sample_efficiency" / variant / "seed0"
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "provenance.json").write_text(json.dumps([{**part, "torch": version, "threads": len(variant)}]))
        data = {"sample_efficiency": {"results": {"one": {"seeds": [0]}, "two": {"seeds": [0]}}, "same_run": {}}}
        return benchmarks_md.provenance_section(data).splitlines()

    shared = table(["2.13.0+cpu", "2.13.0+cpu"])
    assert "Every run: torch 2.13.0+cpu." in shared
    assert "| experiment | variants | last commit | CPU | threads | 1-min load at start |" in shared
    assert "| sample efficiency | one, two |  | CPU A (native bf16, run in fp32) | 3 | 0.5 |" in shared
    mixed = table(["2.13.0+cpu", "2.5.1"])
    assert not any(line.startswith("Every run") for line in mixed)
    assert "| sample efficiency | one |  | CPU A (native bf16, run in fp32) | 2.13.0+cpu | 3 | 0.5 |" in mixed
    assert "| sample efficiency | two |  | CPU A (native bf16, run in fp32) | 2.5.1 | 3 | 0.5 |" in mixed


def test_the_provenance_table_gives_the_range_of_the_loads_its_runs_started_under(tmp_path, monkeypatch):
    from zoo_scripts import benchmarks_md

    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(paths, "ROOT", tmp_path)
    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    part = {"commit": "abc1234", "cpu": "CPU A", "native_bf16": False, "torch": "2.13.0+cpu", "threads": 1}
    for seed, loads in enumerate([[1.25, 0.5], [2.0]]):  # a resumed seed has a part per start
        folder = tmp_path / "runs" / "sample_efficiency" / "one" / f"seed{seed}"
        folder.mkdir(parents=True)
        (folder / "provenance.json").write_text(json.dumps([{**part, "load_1min": load} for load in loads]))
    data = {"sample_efficiency": {"results": {"one": {"seeds": [0, 1]}}, "same_run": {}}}
    assert "| sample efficiency | one |  | CPU A (no native bf16: fp32) | 1 | 0.5-2 |" in benchmarks_md.provenance_section(data)
    data["sample_efficiency"]["results"]["one"]["seeds"] = [1]
    assert "| sample efficiency | one |  | CPU A (no native bf16: fp32) | 1 | 2 |" in benchmarks_md.provenance_section(data)


def test_a_run_of_one_variant_republishes_the_current_arms(tmp_path, monkeypatch):
    """After ``ladder --variants drq-k2`` the ladder's JSON still holds ``robokoop`` (read from the run it is the same
    as) and ``sac``, not only the variants found as folders or named on the command line."""
    import argparse

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(run_results, "random_action_return", lambda task, episodes: {"mean": 1.0, "std": 0.0})
    for variant, value in [("per-loss-encoder", 5.0), ("sac", 4.0), ("drq-k2", 6.0)]:
        folder = tmp_path / "runs" / "ladder" / variant / "seed0" / variant / "RoboKoop-cartpole-swingup-state-v0_1"
        folder.mkdir(parents=True)
        np.savez(folder / "evaluations.npz", timesteps=np.array([1250, 2500]), results=np.full((2, 10), value))
    args = argparse.Namespace(env="cartpole-swingup", profile="state", env_steps=20_000, eval_every=10_000, eval_episodes=10,
                              seeds=[0])
    experiments.summarise("ladder", ["drq-k2"], args)
    results = json.loads((tmp_path / "ladder_cartpole-swingup.json").read_text())["results"]
    assert list(results)[:3] == ["robokoop", "sac", "drq-k2"]
    assert (results["robokoop"]["final_mean"], results["sac"]["final_mean"], results["drq-k2"]["final_mean"]) == (5.0, 4.0, 6.0)


def test_a_run_of_one_seed_republishes_every_seed_found(tmp_path, monkeypatch):
    """After ``sample-efficiency --variants batch-128 --seeds 2`` the JSON still holds seeds 0 and 1 of every arm,
    and the seed 3 found on disk, not only the seed named on the command line."""
    import argparse

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(run_results, "random_action_return", lambda task, episodes: {"mean": 1.0, "std": 0.0})
    monkeypatch.setattr(run_results, "plot_curves", lambda *a, **k: None)
    robokoop_run = registry.SAME_RUN["sample_efficiency", "robokoop"][1]  # the run folder the robokoop arm reads
    for variant, seeds in [(robokoop_run, [0, 1, 3]), ("batch-128", [0, 1, 2])]:
        for seed in seeds:
            folder = tmp_path / "runs" / "sample_efficiency" / variant / f"seed{seed}" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
            folder.mkdir(parents=True)
            np.savez(folder / "evaluations.npz", timesteps=np.array([1250]), results=np.full((1, 10), 100.0 * seed))
    args = argparse.Namespace(env="cartpole-swingup", profile="cpu", env_steps=10_000, eval_every=10_000, eval_episodes=10,
                              seeds=[2])
    experiments.summarise("sample_efficiency", ["batch-128"], args)
    results = json.loads((tmp_path / "sample_efficiency_cartpole-swingup.json").read_text())["results"]
    assert results["robokoop"]["seeds"] == [0, 1, 3] and results["robokoop"]["final_mean"] == 400 / 3
    assert results["batch-128"]["seeds"] == [0, 1, 2] and results["batch-128"]["final_mean"] == 100.0


def test_a_stopped_run_is_kept_out_of_the_arms_figures(tmp_path, monkeypatch):
    """A seed stopped short of the budget stays in the curves but never in ``final_mean`` or ``curve_mean``: with
    seed 0 finished (returns 20 then 100) and seed 1 stopped after its first evaluation (300), the arm's figures are
    seed 0's alone, 100 and 60; with no seed finished they are over the runs in progress."""
    import argparse

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(run_results, "random_action_return", lambda task, episodes: {"mean": 1.0, "std": 0.0})
    monkeypatch.setattr(run_results, "plot_curves", lambda *a, **k: None)
    monkeypatch.setattr(run_results, "plot_wall_clock", lambda *a, **k: None)
    run = registry.SAME_RUN["sample_efficiency", "robokoop"][1]
    for seed, steps, values in [(0, [1250, 2500], [20.0, 100.0]), (1, [1250], [300.0])]:
        folder = tmp_path / "runs" / "sample_efficiency" / run / f"seed{seed}" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
        folder.mkdir(parents=True)
        np.savez(folder / "evaluations.npz", timesteps=np.array(steps), results=np.repeat(np.array(values)[:, None], 10, 1))
    args = argparse.Namespace(env="cartpole-swingup", profile="cpu", env_steps=20_000, eval_every=10_000, eval_episodes=10,
                              seeds=[0, 1])
    experiments.summarise("sample_efficiency", ["robokoop"], args)
    row = json.loads((tmp_path / "sample_efficiency_cartpole-swingup.json").read_text())["results"]["robokoop"]
    assert row["seeds"] == [0, 1] and row["final_env_steps"] == [20_000, 10_000] and row["summary_seeds"] == [0]
    assert (row["final_mean"], row["curve_mean"], row["final_std"]) == (100.0, 60.0, 0.0)
    in_progress = run_results.collect("sample_efficiency", ["robokoop"], [0, 1], "cartpole-swingup", "cpu", budget=40_000)
    assert in_progress["robokoop"]["summary_seeds"] == [0, 1] and in_progress["robokoop"]["final_mean"] == 200.0


def test_the_ablation_trains_only_its_own_arms():
    with pytest.raises(SystemExit):
        experiments.main(["init-ablation", "--variants", "robokoop"])


def test_action_spread_reads_the_action_of_every_step_from_the_images():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_robokoop import RoboKoop
    from sb3_robokoop.envs import make_dmc
    from zoo_scripts.action_spread import action_spread

    env = VecFrameStack(make_vec_env(lambda: make_dmc("cartpole-swingup", height=40, width=40), n_envs=1), 3)
    model = RoboKoop("CnnPolicy", env, buffer_size=10, device="cpu", seed=0,
                     policy_kwargs=dict(net_arch=[32], features_extractor_kwargs=dict(crop_size=36, features_dim=16, num_filters=8)))
    actions = action_spread(model, "cartpole-swingup", steps=20, seed=3)
    assert actions.shape == (20,) and np.all(np.abs(actions) <= 1)
    assert actions.std() > 0  # the LQR actor's mean depends on the latent of each image


def test_retargeting_reports_every_goal_and_arm_and_the_true_state_lqr_reaches_each_goal(tmp_path):
    """Plumbing at a tiny budget (no gradient step yet): every goal gets every arm; the LQR on the true
    state, tracking the goal it is given, ends on it (the reference the re-targeted model is held to);
    and the published ratios are those of the published means."""
    from zoo_scripts import retargeting

    retargeting.main(["--steps", "60", "--episodes", "2", "--trained-goals", "1", "--out", str(tmp_path)])
    report = json.loads((tmp_path / "retargeting_point_mass.json").read_text())
    assert len(report["results"]) == 8 and (tmp_path / "retargeting_point_mass.png").exists()
    for index, row in enumerate(report["results"].values()):
        assert {"lqr", "re-targeted", "not re-targeted"} <= set(row)
        assert ("trained on goal" in row) == (index == 0)
        assert row["lqr"]["final_distance"] < 1e-3
        assert row["not re-targeted"]["final_distance"] > 0.1  # the untrained model goes nowhere in particular
    means = report["mean_final_distance"]
    assert report["targets"]["re-targeted / not re-targeted <= 0.25"] == pytest.approx(means["re-targeted"] / means["not re-targeted"])


class TrueStateReacher:
    """Stands in for a trained model on reacher: drives the fingertip to its goal by PD control of the true joint
    angles (inverse kinematics), the goal being the position whose goal frame it was given, else the target the frames
    show (the physics' own)."""

    def __init__(self, raw, goals):
        self.raw, self.goal = raw, None
        self.positions = {raw.goal_image(target=g).tobytes(): np.asarray(g) for g in goals}

    def set_goal(self, frame):
        self.goal = None if frame is None else self.positions[np.asarray(frame).tobytes()]

    def predict(self, obs, deterministic=True):
        physics = self.raw.physics
        x, y = physics.named.data.geom_xpos["target", ["x", "y"]] if self.goal is None else self.goal
        upper, lower = physics.named.model.body_pos["hand", "x"], physics.named.model.body_pos["finger", "x"]
        wrist = np.arccos(np.clip((x * x + y * y - upper**2 - lower**2) / (2 * upper * lower), -1, 1))
        shoulder = np.arctan2(y, x) - np.arctan2(lower * np.sin(wrist), upper + lower * np.cos(wrist))
        error = np.array([shoulder, wrist]) - physics.named.data.qpos[["shoulder", "wrist"]]
        error = (error + np.pi) % (2 * np.pi) - np.pi
        return np.clip(3 * error - 0.3 * physics.named.data.qvel[["shoulder", "wrist"]], -1, 1)[None].astype(np.float32), None


def test_reacher_retargeting_measures_the_fingertip_against_each_goal_in_every_arm():
    """With a stand-in that goes wherever its goal says: re-targeted and target-on-the-goal end on the goal, the
    reward registers the moved target, and not re-targeted ends on the episode's own target, which a fresh env drawn
    from the same start seed places (its distance to the goal is the arm's figure)."""
    from sb3_robokoop.envs import DMCPixels
    from zoo_scripts import reacher_retargeting

    goal, start = (0.1, 0.0), 3000
    env = reacher_retargeting.reacher_env(48, {}, seed=0)
    raw = env.venv.envs[0].unwrapped
    result = reacher_retargeting.retarget(TrueStateReacher(raw, [goal]), env, [goal], [start])
    row = result["goals"][str(goal)]
    assert row["re-targeted"]["final_distance"] < 0.02 and row["target on the goal"]["final_distance"] < 0.02
    assert row["re-targeted"]["within_radius"] == 1.0 and row["target on the goal"]["return"] > 900
    fresh = DMCPixels("reacher", "easy", height=48, width=48)
    fresh.reset(seed=start)
    own_target = fresh.physics.named.data.geom_xpos["target", ["x", "y"]]
    assert row["not re-targeted"]["final_distance"] == pytest.approx(np.linalg.norm(own_target - goal), abs=0.02)
    assert row["re-targeted"]["to_own_target"] == pytest.approx(np.linalg.norm(own_target - goal), abs=0.02)
    assert result["not re-targeted to own target"] < 0.02 and result["radius"] == pytest.approx(0.06)


def test_reacher_retargeting_keeps_a_model_measured_before_whose_file_is_gone_and_measures_a_retrained_one(tmp_path, monkeypatch):
    """A seed measured under the same protocol keeps its figures when its model file is not on this machine, and the
    summary averages it with the seeds measured now; a file that differs from the one measured is measured again, and a
    seed with neither a model nor a measurement is refused."""
    from zoo_scripts import reacher_retargeting

    models = {1: tmp_path / "seed1.zip", 2: tmp_path / "seed2.zip"}
    for path in models.values():
        path.write_bytes(b"model")
    monkeypatch.setattr(reacher_retargeting, "final_model", lambda experiment, arm, seed, task, profile: models.get(seed))
    model = type("Model", (), {"observation_space": np.zeros((9, 8, 8))})()
    monkeypatch.setattr(reacher_retargeting, "load_trained", lambda arm, path: model)
    monkeypatch.setattr(reacher_retargeting, "reacher_env", lambda *args: type("Env", (), {"close": lambda self: None})())
    measured = []

    def retarget(model, env, goals, starts):
        measured.append(len(measured))
        distance = 0.1 * len(measured)
        return {"goals": {str(g): {arm: {"final_distance": distance, "within_radius": 0.0} for arm in reacher_retargeting.ARMS}
                          for g in goals}}

    monkeypatch.setattr(reacher_retargeting, "retarget", retarget)

    def earlier(distance, path, size):
        return {"model": path, "bytes": size, "goals": {str(g): {arm: {"final_distance": distance, "within_radius": 0.5}
                                                              for arm in reacher_retargeting.ARMS} for g in reacher_retargeting.GOALS}}

    previous = {"start_seeds": [3000, 3001], "goals": [list(g) for g in reacher_retargeting.GOALS],
                "models": {"seed0": earlier(0.4, "gone.zip", 5), "seed2": earlier(0.9, paths.shown(models[2]), 4)}}
    report = reacher_retargeting.measure("reacher-easy", [0, 1, 2], episodes=2, previous=previous)
    assert report["models"]["seed0"] == previous["models"]["seed0"]  # its file is gone: kept
    assert report["models"]["seed1"]["goals"][str(reacher_retargeting.GOALS[0])]["re-targeted"]["final_distance"] == pytest.approx(0.1)
    assert report["models"]["seed2"]["goals"][str(reacher_retargeting.GOALS[0])]["re-targeted"]["final_distance"] == pytest.approx(0.2)
    assert len(measured) == 2  # seed 1 (new) and seed 2 (the file measured before had another size)
    assert report["mean_final_distance"]["re-targeted"] == pytest.approx((0.4 + 0.1 + 0.2) / 3)
    with pytest.raises(SystemExit, match="seed 3"):
        reacher_retargeting.measure("reacher-easy", [3], episodes=2, previous=previous)


def test_an_arm_that_another_run_stands_for_trains_that_run(tmp_path, monkeypatch):
    """``sample-efficiency --variants robokoop`` resumes the runs that stand for it instead of starting new ones."""
    monkeypatch.setattr(paths, "RUNS", tmp_path)
    commands = []
    monkeypatch.setattr(runner.subprocess, "run", lambda cmd, **kwargs: commands.append(cmd))
    monkeypatch.setattr(runner, "record_provenance", lambda *args: None)
    runner.train("sample_efficiency", "robokoop", "cartpole-swingup", 1, 40_000, "cpu", 10_000, 10)
    folder = commands[0][commands[0].index("-f") + 1]
    standing_in = registry.SAME_RUN["sample_efficiency", "robokoop"][1]
    assert standing_in != "robokoop"
    assert folder == str(tmp_path / "sample_efficiency" / standing_in / "seed1")
    assert not (tmp_path / "sample_efficiency" / "robokoop").exists()


def test_eigenspectrum_shows_the_default_arms_models_and_their_own_start(tmp_path, monkeypatch):
    """The `robokoop` arm's models are the run standing for it (SAME_RUN); each model's eigenvalues are
    exp(dt (mu_j +- i omega_j)) of its own parameters, and the start drawn is that of its mode count."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_robokoop import RoboKoop
    from sb3_robokoop.envs import make_dmc

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    env = VecFrameStack(make_vec_env(lambda: make_dmc("cartpole-swingup", height=40, width=40, fast_render=True), n_envs=1), 3)
    model = RoboKoop("CnnPolicy", env, buffer_size=10, device="cpu",
                     policy_kwargs=dict(net_arch=[32], features_extractor_kwargs=dict(crop_size=36, features_dim=12, num_filters=8)))
    dynamics = model.policy.actor.dynamics
    with th.no_grad():
        dynamics.omega.add_(th.linspace(0.1, 0.6, 6))  # a learned spectrum, not the start
    standing_in = registry.SAME_RUN["sample_efficiency", "robokoop"][1]
    folder = tmp_path / "runs" / "sample_efficiency" / standing_in / "seed0" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    folder.mkdir(parents=True)
    model.save(folder / "RoboKoop-cartpole-swingup-v0.zip")

    experiments.main(["eigenspectrum", "--seeds", "0"])
    summary = json.loads((tmp_path / "eigenspectrum.json").read_text())
    assert list(summary) == ["initialisation, 6 modes", "robokoop seed 0"]
    dt, mu, omega = float(dynamics.dt.detach()), dynamics.mu.detach().double().numpy(), dynamics.omega.detach().double().numpy()
    by_hand = np.exp(dt * np.concatenate([mu + 1j * omega, mu - 1j * omega]))
    learned = summary["robokoop seed 0"]
    assert learned["n"] == 12 and learned["model"].endswith(f"{standing_in}/seed0/robokoop/RoboKoop-cartpole-swingup-v0_1/"
                                                             "RoboKoop-cartpole-swingup-v0.zip")
    np.testing.assert_allclose(learned["max_abs"], np.abs(by_hand).max(), rtol=1e-5)
    np.testing.assert_allclose(learned["mean_real"], by_hand.real.mean(), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(learned["fraction_negative_real"], (by_hand.real < 0).mean())
    start = np.exp(np.concatenate([-0.2 + 1j * np.pi * np.arange(1, 7), -0.2 - 1j * np.pi * np.arange(1, 7)]) / 6)
    np.testing.assert_allclose(summary["initialisation, 6 modes"]["mean_real"], start.real.mean(), rtol=1e-5, atol=1e-6)
    assert (tmp_path / "eigenspectrum.png").stat().st_size > 0


def test_a_run_records_where_it_was_trained(tmp_path):
    """provenance.json gains one entry per part of a run: the checkout's commit, the CPU, the precision its bf16
    setting gives there, torch, threads and load; the report says whether a CPU with native bf16 ran it in fp32."""
    from sb3_robokoop.precision import cpu_has_native_bf16, cpu_model_name
    from zoo_scripts import benchmarks_md

    runner.record_provenance(tmp_path, 1, False)
    runner.record_provenance(tmp_path, 2, True)
    runner.record_provenance(tmp_path, 2, "auto")
    parts = json.loads((tmp_path / "provenance.json").read_text())
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=paths.ROOT, capture_output=True, text=True).stdout.strip()
    assert [part["threads"] for part in parts] == [1, 2, 2]
    assert [part["bf16"] for part in parts] == [False, True, cpu_has_native_bf16()[0]]
    assert all(part["commit"] == head and part["cpu"] == cpu_model_name() and part["torch"] == th.__version__ for part in parts)
    described = [benchmarks_md._precision({"native_bf16": native, "bf16": used}) for native, used in
                 [(False, False), (True, True), (True, False)]]
    assert described == ["no native bf16: fp32", "native bf16, run in bf16", "native bf16, run in fp32"]


def _finished_sample_efficiency_run(root, variant: str, seed: int) -> dict[str, bytes]:
    """A sample-efficiency run on disk that finished at 12 500 agent steps: evaluations every 1250 and its final
    checkpoint (files of made-up bytes); returns the checkpoint files' contents."""
    run = root / "sample_efficiency" / variant / f"seed{seed}"
    folder = run / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    folder.mkdir(parents=True)
    steps = np.arange(1250, 12_501, 1250)
    np.savez(folder / "evaluations.npz", timesteps=steps, results=np.repeat(steps[:, None] / 100.0, 10, axis=1))
    files = {"model": "step_12500.zip", "replay_buffer": "step_12500_replay_buffer.pkl", "training_state": "step_12500_state.pkl"}
    (run / "checkpoints").mkdir()
    contents = {}
    for key, name in files.items():
        contents[name] = f"{key} of seed {seed}".encode()
        (run / "checkpoints" / name).write_bytes(contents[name])
    (run / "checkpoints" / "latest.json").write_text(json.dumps({**files, "num_timesteps": 12_500, "history": [files]}))
    return contents


def test_the_long_budget_continues_the_sample_efficiency_run_from_its_final_checkpoint(tmp_path, monkeypatch):
    """``long-budget`` copies the 100k run's final checkpoint for the zoo to resume from, trains to 62 500 agent steps
    with evaluations every 6250 and checkpoints every 1250 (10k environment steps), and its curve is that run's
    evaluations followed by its own."""
    monkeypatch.setattr(paths, "RUNS", tmp_path)
    commands = []
    monkeypatch.setattr(runner.subprocess, "run", lambda cmd, **kwargs: commands.append(cmd))
    monkeypatch.setattr(runner, "record_provenance", lambda *args: None)
    monkeypatch.setattr(experiments, "summarise", lambda *args: None)
    run_name = registry.SAME_RUN["long_budget", "robokoop"][1]
    contents = _finished_sample_efficiency_run(tmp_path, run_name, 0)
    experiments.main(["long-budget", "--threads", "1"])
    [cmd] = commands
    option = {name: cmd[cmd.index(name) + 1] for name in ("-f", "-n", "--eval-freq", "--checkpoint-freq", "--seed")}
    long_run = tmp_path / "long_budget" / run_name / "seed0"
    assert option == {"-f": str(long_run), "-n": "62500", "--eval-freq": "6250", "--checkpoint-freq": "1250", "--seed": "0"}
    for name, data in contents.items():
        assert (long_run / "checkpoints" / name).read_bytes() == data
    assert json.loads((long_run / "checkpoints" / "latest.json").read_text())["num_timesteps"] == 12_500
    assert json.loads((long_run / "continued_from.json").read_text()) == {
        "experiment": "sample_efficiency", "variant": run_name, "seed": 0, "agent_steps": 12_500}
    # the resumed part evaluates from 150k on; the curve joins the 100k run's ten evaluations before it
    own = long_run / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
    own.mkdir(parents=True)
    np.savez(own / "evaluations.npz", timesteps=np.array([18_750, 25_000]), results=np.full((2, 10), 900.0))
    joined = run_results.evaluations("long_budget", "robokoop", 0, "cartpole-swingup", "cpu")
    assert joined["timesteps"].tolist() == [*range(1250, 12_501, 1250), 18_750, 25_000]
    assert joined["results"][:, 0].tolist() == [12.5 * k for k in range(1, 11)] + [900.0, 900.0]
    # a second call resumes from the run's own checkpoints: nothing is copied over them again
    (long_run / "checkpoints" / "step_12500.zip").write_bytes(b"trained on")
    experiments.main(["long-budget", "--threads", "1"])
    assert (long_run / "checkpoints" / "step_12500.zip").read_bytes() == b"trained on" and len(commands) == 2


def test_the_long_budget_trains_from_the_start_without_the_100k_checkpoint(tmp_path, monkeypatch):
    """A fresh clone has the 100k run's evaluations but not its (untracked) checkpoint: the long run starts at 0."""
    monkeypatch.setattr(paths, "RUNS", tmp_path)
    commands = []
    monkeypatch.setattr(runner.subprocess, "run", lambda cmd, **kwargs: commands.append(cmd))
    monkeypatch.setattr(runner, "record_provenance", lambda *args: None)
    run_name = registry.SAME_RUN["long_budget", "robokoop"][1]
    _finished_sample_efficiency_run(tmp_path, run_name, 1)
    for path in (tmp_path / "sample_efficiency" / run_name / "seed1" / "checkpoints").iterdir():
        path.unlink()
    runner.train("long_budget", "robokoop", "cartpole-swingup", 1, 500_000, "cpu", 50_000, 10)
    long_run = tmp_path / "long_budget" / run_name / "seed1"
    assert len(commands) == 1 and not (long_run / "checkpoints").exists() and not (long_run / "continued_from.json").exists()
    assert run_results.evaluations("long_budget", "robokoop", 1, "cartpole-swingup", "cpu") is None


def test_the_long_budget_report_shows_every_50k_beside_the_published_500k_figures(tmp_path, monkeypatch):
    import argparse

    from zoo_scripts import benchmarks_md

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    monkeypatch.setattr(run_results, "random_action_return", lambda task, episodes: {"mean": 1.0, "std": 0.0})
    monkeypatch.setattr(run_results, "plot_curves", lambda *a, **k: None)
    run_name = registry.SAME_RUN["long_budget", "robokoop"][1]
    for name, scale in ((run_name, 1.0), ("an-earlier-default", 0.5)):
        folder = tmp_path / "runs" / "long_budget" / name / "seed0" / "robokoop" / "RoboKoop-cartpole-swingup-v0_1"
        folder.mkdir(parents=True)
        np.savez(folder / "evaluations.npz", timesteps=np.array([6250, 12_500, 13_750, 18_750]),
                 results=scale * np.array([[400.0] * 10, [500.0] * 10, [510.0] * 10, [700.0] * 10]))
    (folder.parent.parent / "continued_from.json").write_text(json.dumps(  # the earlier default continues its 100k run
        {"experiment": "sample_efficiency", "variant": "an-earlier-default", "seed": 0, "agent_steps": 12_500}))
    args = argparse.Namespace(env="cartpole-swingup", profile="cpu", **registry.LONG_BUDGET_DEFAULTS, eval_episodes=10)
    experiments.summarise("long_budget", ["robokoop"], args)
    data = json.loads((tmp_path / "long_budget_cartpole-swingup.json").read_text())
    assert data["published"] == {"DrQ (its paper)": [868, 10], "CURL (its paper)": [841, 45]}
    assert data["paper"]["RoboKoop (paper)"] == [874, 1.7]
    section = report_sections.long_budget_section()
    assert "| arm | seed | 50k | 100k | 150k | 200k | 250k | 300k | 350k | 400k | 450k | 500k |" in section
    rows = [line for line in section.splitlines() if line.startswith("| ") and line[2:3] != "-" and "arm" not in line]
    assert rows[0] == "| robokoop | 0 | 400.0 | 500.0 | 700.0 |  |  |  |  |  |  |  |"  # the default first; 110k is no 50k mark
    assert "| an-earlier-default | 0 * | 200.0 | 250.0 | 350.0 |  |  |  |  |  |  |  |" in rows  # kept, marked as continued
    assert data["results"]["an-earlier-default"]["curves"][0]["continues_from_env_steps"] == 100_000
    assert "CURL (its paper) 841 ± 45" in section and "RoboKoop (paper) 874 ± 1.7" in section
    target = [row for row in benchmarks_md.targets_section(None, None, data).splitlines() if "500k >= 841" in row]
    assert target == ["| pixels (moonshot, CURL (its paper)'s published 500k): the default's seed 0 at 500k >= 841 | "
                      "700.0 at 150k | not yet 500k |"]
    for reached, status in ((841.0, "met"), (840.9, "missed")):  # decided at 500k against CURL's 841
        data["results"]["robokoop"]["curves"][0] = {"env_steps": [450_000, 500_000], "mean_return": [900.0, reached]}
        row = next(row for row in benchmarks_md.targets_section(None, None, data).splitlines() if "500k >= 841" in row)
        assert row.endswith(f"| {reached:.1f} | {status} |")
    del data["results"]["robokoop"]  # only other arms reached the long budget: the default's row says so
    row = next(row for row in benchmarks_md.targets_section(None, None, data).splitlines() if "500k >= 841" in row)
    assert row.endswith("the default's seed 0 at 500k >= 841 | not run | not yet 500k |")


def test_the_contrastive_target_is_the_paired_curve_mean_difference_against_its_standard_error():
    """The target compares the two arms seed by seed: the mean over the seeds both ran to the budget of the difference
    of their curve means, against scipy's standard error of the mean of those differences; a seed one arm has not
    run, or has not run to the budget, is left out, and below 5 seeds nothing is decided."""
    from zoo_scripts.benchmarks_md import targets_section

    rng = np.random.default_rng(0)
    steps = [10_000 * k for k in range(1, 11)]

    def arm(seeds, shift, short=()):
        curves = [{"env_steps": steps[:5] if seed in short else steps, "mean_return": (rng.uniform(100, 200, 10) + shift)
                   [:5 if seed in short else 10].tolist()} for seed in seeds]
        finals = [c["mean_return"][-1] for c in curves]
        return {"seeds": list(seeds), "curves": curves, "final_mean": float(np.mean(finals)),
                "curve_mean": float(np.mean([np.mean(c["mean_return"]) for c in curves])),
                "final_env_steps": [c["env_steps"][-1] for c in curves]}

    robokoop, contrastive = arm(range(6), 40.0, short=(5,)), arm([0, 1, 2, 3, 4, 5, 7], 0.0)
    seeds, gap, error = run_statistics.paired_curve_mean_difference(robokoop, contrastive, 100_000)
    differences = [np.mean(robokoop["curves"][s]["mean_return"]) - np.mean(contrastive["curves"][s]["mean_return"]) for s in range(5)]
    assert seeds == [0, 1, 2, 3, 4]
    assert gap == pytest.approx(np.mean(differences)) and error == pytest.approx(stats.sem(differences))
    pixels = {"results": {"robokoop": robokoop, "contrastive": contrastive}, "env_steps": 100_000}
    line = next(row for row in targets_section(pixels, None).splitlines() if "contrastive-only" in row)
    assert line.endswith(f"| {gap:+.1f} ± {error:.1f} (standard error) on the seeds both ran (0, 1, 2, 3, 4) | "
                         f"{'met' if gap > error else 'missed'} |")
    assert gap > error  # a 40-point shift over noise of +-50 per evaluation: met
    behind = {**pixels, "results": {"robokoop": robokoop, "contrastive": arm(range(5), 80.0)}}
    assert next(row for row in targets_section(behind, None).splitlines() if "contrastive-only" in row).endswith("| missed |")
    four = {**pixels, "results": {"robokoop": robokoop, "contrastive": arm([0, 1, 2, 3], 0.0)}}
    assert next(row for row in targets_section(four, None).splitlines() if "contrastive-only" in row).endswith("| not yet 5 seeds |")


def test_the_paired_test_of_two_arms_is_the_t_test_of_their_per_seed_differences():
    """Seed by seed on the seeds both arms ran to the budget: the mean difference of the finals and of the curve means,
    the standard error of those differences, and the two-sided p of Student's t with n - 1 degrees of freedom,
    computed here from its formula; the section prints them for each task and arm it pairs RoboKoop against."""
    from zoo_scripts.benchmarks_md import paired_tests_section

    steps = [10_000 * k for k in range(1, 11)]
    rng = np.random.default_rng(1)

    def arm(curves):
        return {"seeds": list(curves), "curves": list(curves.values()),
                "final_env_steps": [c["env_steps"][-1] for c in curves.values()]}

    robokoop = arm({seed: {"env_steps": steps, "mean_return": rng.uniform(300, 800, 10).tolist()} for seed in range(4)})
    spr_mlp = arm({seed: {"env_steps": steps[:6] if seed == 2 else steps,
                          "mean_return": rng.uniform(200, 700, 6 if seed == 2 else 10).tolist()}
                   for seed in (0, 1, 2, 3, 5)})  # seed 2 stopped at 60k, seed 5 has no pair: both left out
    test = run_statistics.paired_test(robokoop, spr_mlp, 100_000)
    assert test["seeds"] == [0, 1, 3]
    for metric, value in (("final", lambda c: c["mean_return"][-1]),
                          ("curve_mean", lambda c: sum(c["mean_return"]) / len(c["mean_return"]))):
        d = [value(robokoop["curves"][s]) - value(spr_mlp["curves"][i]) for s, i in ((0, 0), (1, 1), (3, 3))]
        mean = sum(d) / 3
        error = (sum((x - mean) ** 2 for x in d) / 2) ** 0.5 / 3 ** 0.5
        assert test[metric]["difference"] == pytest.approx(mean)
        assert test[metric]["standard_error"] == pytest.approx(error)
        assert test[metric]["t"] == pytest.approx(mean / error)
        assert test[metric]["p"] == pytest.approx(2 * stats.t.sf(abs(mean / error), df=2))
    one = run_statistics.paired_test(robokoop, arm({0: robokoop["curves"][0]}), 100_000)
    assert one["seeds"] == [0] and one["final"] == {"difference": 0.0, "standard_error": None, "t": None, "p": None}
    pixels = {"task": "cartpole-swingup", "env_steps": 100_000, "results": {"robokoop": robokoop, "spr-mlp": spr_mlp}}
    other = {"task": "reacher-easy", "env_steps": 100_000,
             "results": {"robokoop": arm({0: robokoop["curves"][0]}), "contrastive": arm({0: spr_mlp["curves"][0]})}}
    rows = [line for line in paired_tests_section([pixels, other]).splitlines() if line.startswith("| ") and "---" not in line]
    final, curve = test["final"], test["curve_mean"]
    assert rows[1] == (f"| cartpole-swingup | spr-mlp | 0, 1, 3 | {final['difference']:+.1f} ± {final['standard_error']:.1f} | "
                       f"{final['p']:.2f} | {curve['difference']:+.1f} ± {curve['standard_error']:.1f} | {curve['p']:.2f} |")
    one_seed = [robokoop["curves"][0]["mean_return"][-1] - spr_mlp["curves"][0]["mean_return"][-1],
                np.mean(robokoop["curves"][0]["mean_return"]) - np.mean(spr_mlp["curves"][0]["mean_return"])]
    assert rows[2] == f"| reacher-easy | contrastive | 0 | {one_seed[0]:+.1f} |  | {one_seed[1]:+.1f} |  |"  # no error or p
    assert len(rows) == 3  # the header and one row per task and arm that pair
    assert paired_tests_section([{**pixels, "results": {"robokoop": robokoop}}]) == ""  # nothing to pair against


def test_probe_table_shows_every_probed_variable_and_a_dash_where_a_model_was_probed_without_it(tmp_path, monkeypatch):
    """A model probed before a state variable was added keeps its row; the new variable's column shows '-' there."""
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    old = {"task": "reacher-easy", "label": "old", "model": "a.zip", "samples": 10, "data": "random poses",
           "r2": {"z (encoder)": {"target x": 0.91}}}
    new = {**old, "label": "new", "model": "b.zip", "r2": {"z (encoder)": {"target x": 0.5, "sin target - shoulder": 0.25}}}
    (tmp_path / "latent_probe_reacher-easy.json").write_text(json.dumps([old, new]))
    lines = report_sections.probe_tables()["reacher-easy"].splitlines()
    assert "| model | latent | target x | sin target - shoulder |" in lines
    assert "| old | z (encoder) | 0.91 | - |" in lines and "| new | z (encoder) | 0.50 | 0.25 |" in lines


def test_probe_table_names_a_budget_every_model_shares_once_and_keeps_differing_ones_in_the_labels(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "BENCH", tmp_path)
    row = {"task": "reacher-easy", "model": "a.zip", "samples": 10, "data": "random poses", "r2": {"z (encoder)": {"target x": 0.9}}}
    probes = tmp_path / "latent_probe_reacher-easy.json"
    probes.write_text(json.dumps([{**row, "label": "a seed 0, 100k env steps"}, {**row, "label": "b seed 1, 100k env steps"}]))
    text = report_sections.probe_tables()["reacher-easy"]
    assert "each model at 100k env steps." in text and "| a seed 0 | z (encoder) | 0.90 |" in text.splitlines()
    probes.write_text(json.dumps([{**row, "label": "a seed 0, 100k env steps"}, {**row, "label": "b seed 1, 50k env steps"}]))
    lines = report_sections.probe_tables()["reacher-easy"].splitlines()
    assert "each model at" not in "\n".join(lines)
    assert "| a seed 0, 100k env steps | z (encoder) | 0.90 |" in lines and "| b seed 1, 50k env steps | z (encoder) | 0.90 |" in lines


def test_benchmarks_md_links_each_tasks_probe_table_on_the_archive_page(tmp_path, monkeypatch):
    from zoo_scripts.benchmarks_md import _anchor, probes_pointer

    monkeypatch.setattr(paths, "BENCH", tmp_path)
    row = {"model": "a.zip", "label": "a", "samples": 10, "data": "random poses", "r2": {"z (encoder)": {"target x": 0.9}}}
    (tmp_path / "latent_probe.json").write_text(json.dumps([{**row, "task": "cartpole-swingup"}]))
    (tmp_path / "latent_probe_reacher-easy.json").write_text(json.dumps([{**row, "task": "reacher-easy"}]))
    probes = report_sections.probe_tables()
    assert list(probes) == ["cartpole-swingup", "reacher-easy"]
    headings = [line.removeprefix("## ") for table in probes.values() for line in table.splitlines() if line.startswith("## ")]
    pointer = probes_pointer(list(probes))
    assert headings == [report_sections.probe_heading(task) for task in probes] and "| a | z (encoder) | 0.90 |" not in pointer
    for task, heading in zip(probes, headings, strict=True):
        assert f"[{task}](docs/benchmarks_archive.md#{_anchor(heading)})" in pointer
    assert probes_pointer([]) == ""
