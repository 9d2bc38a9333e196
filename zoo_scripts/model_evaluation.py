"""Evaluating trained models: under the paper's perturbations (``robustness``) and their learned Koopman eigenvalues
(``eigenspectrum``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zoo_scripts import paths
from zoo_scripts.registry import BENCHMARK_TASK, DEFAULT_PROFILES, LONG_BUDGET_DEFAULTS, load_entry, variant_config
from zoo_scripts.run_results import final_model


def load_trained(variant: str, path: Path):
    """A run's saved model: SB3 SAC for ``sac``, RoboKoop for every other variant."""
    from stable_baselines3 import SAC

    from sb3_robokoop import RoboKoop

    return (SAC if variant == "sac" else RoboKoop).load(path, device="cpu")


def eigenspectrum(seeds: list[int]) -> None:
    """The discrete Koopman eigenvalues of every finished RoboKoop and dense model of the benchmark task's ``seeds``,
    beside their initialisation: ``benchmarks/eigenspectrum.{json,png}``."""
    from sb3_robokoop import RoboKoop
    from sb3_robokoop.koopman import SpectralKoopman
    from sb3_robokoop.plots import eigenvalue_figure

    eigen, summary = {}, {}

    def add(label: str, values: np.ndarray, source: str) -> None:
        eigen[label] = values
        summary[label] = {"n": len(values), "mean_real": float(values.real.mean()),
                          "fraction_negative_real": float((values.real < 0).mean()), "max_abs": float(np.abs(values).max()),
                          "model": source}

    learned = []  # (label, eigenvalues, model file) of every finished model
    for variant in ("robokoop", "dense", "robokoop-shared", "dense-shared"):
        for seed in seeds:
            path = final_model("sample_efficiency", variant, seed, BENCHMARK_TASK, "cpu")
            if path is None:
                continue
            values = RoboKoop.load(path, device="cpu").policy.actor.dynamics.discrete_eigenvalues()
            if not variant.startswith("dense"):
                values = np.concatenate([values, values.conj()])  # one eigenvalue per complex mode, and its conjugate
            learned.append((f"{variant} seed {seed}", values, paths.shown(path)))
    if not learned:
        print("no trained robokoop/dense models under benchmarks/runs/sample_efficiency yet")
        return
    for n_modes in sorted({len(values) // 2 for _, values, _ in learned}):  # each latent size's start, drawn first
        start = SpectralKoopman(n_modes, 1).discrete_eigenvalues()
        add(f"initialisation, {n_modes} modes", np.concatenate([start, start.conj()]),
            f"SpectralKoopman({n_modes}, 1): mu = -0.2, omega_j = j pi, dt = 1/{n_modes}")
    for entry in learned:
        add(*entry)
    eigenvalue_figure(eigen, title="learned discrete Koopman eigenvalues").savefig(paths.BENCH / "eigenspectrum.png", dpi=110)
    (paths.BENCH / "eigenspectrum.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))



PERTURBATIONS = {
    "gaussian_noise_std": [0.0, 0.05, 0.1, 0.2, 0.3],
    "rain_density": ["none", "low", "medium", "high"],
    "camera_jerk": ["none", "low", "medium", "high"],
    "external_force_p": [0.0, 0.05, 0.1, 0.15, 0.2, 0.25],
}


def perturbed_env(task: str, kind: str, level, size: int, seed: int, env_kwargs: dict | None = None):
    """The evaluation env of ``task`` at one ``level`` of one perturbation ``kind`` (level 0 or "none": no wrapper), its
    frames ``size`` px and otherwise drawn with ``env_kwargs`` (a run's own, such as its shadow map), 3 frames stacked."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_robokoop.envs import CameraJerk, ExternalForce, GaussianPixelNoise, Rain, make_dmc

    def wrap(env):
        if kind == "gaussian_noise_std" and level > 0:
            return GaussianPixelNoise(env, std=level)
        if kind == "rain_density" and level != "none":
            return Rain(env, density=level)
        if kind == "camera_jerk" and level != "none":
            return CameraJerk(env, level=level)
        if kind == "external_force_p" and level > 0:
            return ExternalForce(env, p=level)
        return env

    frames = {**(env_kwargs or {}), "height": size, "width": size}
    return VecFrameStack(make_vec_env(lambda: make_dmc(task, **frames), n_envs=1, seed=seed, wrapper_class=wrap), 3)


def run_env_kwargs(variant: str, task: str, profile: str) -> dict:
    """The ``env_kwargs`` a variant's runs train with (its YAML entry), for evaluation on the frames it learned from."""
    import tempfile

    with tempfile.TemporaryDirectory() as folder:  # the entry as variant_config writes it, without touching the runs
        _, config = variant_config(variant, task, profile, Path(folder))
        return load_entry(config, task, profile).get("env_kwargs", {})


#: The robustness protocol's frames: drawn with each run's own ``env_kwargs`` (results without this mark were drawn
#: with dm-control's default shadow map and are measured again).
FRAMES_AS_TRAINED = "the run's env_kwargs"


def robustness_label(experiment: str, variant: str, profile: str) -> str:
    """How the robustness tables name a model: its arm, the budget where it is not the 100k one, and the profile where
    it is not a default one."""
    notes = ([] if experiment == "sample_efficiency" else [f"{LONG_BUDGET_DEFAULTS['env_steps'] // 1000}k"]) + (
        [] if profile in DEFAULT_PROFILES else [f"{profile} profile"])
    return f"{variant} ({', '.join(notes)})" if notes else variant


def robustness(task: str, variants: list[str], seeds: list[int], episodes: int, models_from: str = "sample_efficiency",
               profile: str = "cpu") -> None:
    """Evaluate the final model of each variant and seed of the experiment ``models_from`` at every level of every
    perturbation, ``episodes`` episodes each: ``benchmarks/robustness_<task>.{json,png}``."""
    from stable_baselines3.common.evaluation import evaluate_policy

    out = paths.BENCH / f"robustness_{task}.json"
    previous = json.loads(out.read_text()) if out.exists() else {}
    same_protocol = (previous.get("episodes") == episodes and previous.get("levels") == json.loads(json.dumps(PERTURBATIONS))
                     and previous.get("frames") == FRAMES_AS_TRAINED)
    # Evaluation is deterministic (fixed env seeds, deterministic actions): a model evaluated before under the same
    # protocol keeps its scores, so adding one model does not re-evaluate the others.
    # A model no longer on disk keeps the scores it was measured at; one trained again is measured again.
    per_model = {key: entry for key, entry in previous.get("per_model", {}).items()
                 if same_protocol and (not (paths.ROOT / entry["model"]).exists()
                                       or (paths.ROOT / entry["model"]).stat().st_size == entry["bytes"])}
    experiment = models_from
    for variant in variants:
        for seed in seeds:
            path = final_model(experiment, variant, seed, task, profile)
            key = f"{robustness_label(experiment, variant, profile)}/seed{seed}"
            if path is None or (key in per_model and per_model[key]["model"] == paths.shown(path)):
                continue
            model = load_trained(variant, path)
            size = model.observation_space.shape[-1]
            env_kwargs = run_env_kwargs(variant, task, profile)
            scores = {}
            for kind, levels in PERTURBATIONS.items():
                scores[kind] = []
                for level in levels:
                    env = perturbed_env(task, kind, level, size, seed=1000 + seed, env_kwargs=env_kwargs)
                    mean, _ = evaluate_policy(model, env, n_eval_episodes=episodes, deterministic=True)
                    scores[kind].append(float(mean))
                    env.close()
                print(variant, seed, kind, scores[kind], flush=True)
            per_model[key] = {"model": paths.shown(path), "bytes": path.stat().st_size, "scores": scores}
    results: dict = {kind: {} for kind in PERTURBATIONS}
    for key, entry in sorted(per_model.items()):
        for kind in PERTURBATIONS:
            results[kind].setdefault(key.split("/")[0], []).append(entry["scores"][kind])
    out.write_text(json.dumps({"levels": PERTURBATIONS, "results": results, "episodes": episodes,
                               "frames": FRAMES_AS_TRAINED, "per_model": per_model}, indent=1))
    plot_robustness(task)


def level_axes(task: str) -> dict[str, tuple[str, list[str]]]:
    """Each perturbation's x axis: its label with the level's unit, and each level's tick with its value."""
    from sb3_robokoop.envs import CameraJerk, Rain

    jerk = CameraJerk.TASK_LEVELS.get(task, CameraJerk.LEVELS)
    return {"gaussian_noise_std": ("pixel noise std (fraction of 255)", [f"{v:g}" for v in PERTURBATIONS["gaussian_noise_std"]]),
            "rain_density": ("rain: streak starts per pixel",
                             [f"{level}\n{Rain.LEVELS.get(level, 0):g}" for level in PERTURBATIONS["rain_density"]]),
            "camera_jerk": ("camera jerk: max shift (px at 100 px), max rotation (deg)",
                            [level if level == "none" else f"{level}\n{jerk[level][0]:g}, {jerk[level][1]:g}"
                             for level in PERTURBATIONS["camera_jerk"]]),
            "external_force_p": ("external force: probability a step's action is random",
                                 [f"{v:g}" for v in PERTURBATIONS["external_force_p"]])}


def plot_robustness(task: str) -> None:
    """``benchmarks/robustness_<task>.png`` from its JSON: each model's return at every level divided by its own
    unperturbed return (level 0), the mean over a variant's models with their spread."""
    from sb3_robokoop.plots import robustness_figure

    data = json.loads((paths.BENCH / f"robustness_{task}.json").read_text())
    normalised = {kind: {variant: np.array(runs) / np.array(runs)[:, :1] for variant, runs in by_variant.items()}
                  for kind, by_variant in data["results"].items()}
    fig = robustness_figure(normalised, level_axes(task),
                            f"{task}: return under each perturbation relative to the same model unperturbed "
                            f"({data['episodes']} episodes a level)")
    fig.savefig(paths.BENCH / f"robustness_{task}.png", dpi=110)
