"""The runs on disk and what they measured: where each run lives, its evaluations (joined across resumed parts), its
final model, its diagnostics, and the result file and figures ``summarise`` publishes for an experiment.

A run is ``<runs>/<experiment>[_<task>][_<profile>]/<variant>/seed<k>/`` holding the zoo's log folders; an arm that
another run stands for (``registry.same_run``) reads that run.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zoo_scripts import paths
from zoo_scripts.registry import (
    ABLATION_FIGURES,
    ACTION_REPEAT,
    BENCHMARK_TASK,
    COMPARED,
    CURRENT_ARMS,
    DEFAULT_PROFILES,
    INIT_VARIANTS,
    LADDER_VARIANTS,
    PAPER_REFERENCE,
    PUBLISHED_100K,
    PUBLISHED_500K,
    describe_variant,
    env_id,
    pins_note,
    same_run,
)
from zoo_scripts.run_statistics import finished_curves, iqm_with_interval, mean_interval


def experiment_runs(experiment: str, task: str, profile: str) -> Path:
    """The folder of an experiment's runs on ``task`` and ``profile``: ``runs/<experiment>/`` for the benchmark task on
    a default profile, else with the task and the profile appended (``runs/<experiment>_<task>/``,
    ``runs/<experiment>_paper/``), so that runs of two tasks or profiles never read as each other's."""
    return paths.RUNS / (experiment + ("" if task == BENCHMARK_TASK else f"_{task}") + profile_suffix(profile))


def profile_suffix(profile: str) -> str:
    """What the names of an experiment's runs and results add for a profile other than the defaults."""
    return "" if profile in DEFAULT_PROFILES else f"_{profile}"


def run_dir(experiment: str, variant: str, seed: int, task: str, profile: str) -> Path:
    return experiment_runs(experiment, task, profile) / variant / f"seed{seed}"


def _zoo_folders(experiment: str, variant: str, seed: int, task: str, profile: str) -> list[Path]:
    """The zoo log folders of one run (``<algo>/<env>_<k>``), in the order the zoo numbered them."""
    folders = [p for p in run_dir(experiment, variant, seed, task, profile).glob("*/*_*")
               if p.is_dir() and p.name.rsplit("_", 1)[1].isdigit()]
    return sorted(folders, key=lambda p: int(p.name.rsplit("_", 1)[1]))


def evaluations(experiment: str, variant: str, seed: int, task: str, profile: str) -> dict[str, np.ndarray] | None:
    """The run's evaluations ``{"timesteps": (E,), "results": (E, episodes)}``, or None before the first.

    A run resumed from its checkpoints (see ``train``) has one zoo folder per part; their
    evaluations are joined, a later part's evaluation replacing an earlier one at the same step.
    """
    by_step: dict[int, np.ndarray] = {}
    source = continued_from(experiment, variant, seed, task, profile)
    if source is not None:  # the run this one continues, up to the checkpoint it started from
        earlier = evaluations(source["experiment"], source["variant"], source["seed"], task, profile)
        if earlier is not None:
            by_step.update({int(t): r for t, r in zip(earlier["timesteps"], earlier["results"]) if t <= source["agent_steps"]})
    for folder in _zoo_folders(experiment, variant, seed, task, profile):
        if (folder / "evaluations.npz").exists():
            data = np.load(folder / "evaluations.npz")
            by_step.update({int(t): r for t, r in zip(data["timesteps"], data["results"])})
    if not by_step:
        other = same_run(experiment, variant, task)
        return evaluations(*other, seed, task, profile) if other else None
    steps = sorted(by_step)
    return {"timesteps": np.array(steps), "results": np.stack([by_step[t] for t in steps])}


def continued_from(experiment: str, variant: str, seed: int, task: str, profile: str) -> dict | None:
    """The run this one started from (``experiment``, ``variant``, ``seed`` and its ``agent_steps``), or None."""
    path = run_dir(experiment, variant, seed, task, profile) / "continued_from.json"
    return json.loads(path.read_text()) if path.exists() else None



def final_model(experiment: str, variant: str, seed: int, task: str, profile: str) -> Path | None:
    """The model the run's last part saved when it finished (the zoo names it after its log folder's env); without
    one, that of the run standing for the arm (``same_run``), as ``evaluations`` does."""
    finals = [folder / f"{folder.name.rsplit('_', 1)[0]}.zip" for folder in _zoo_folders(experiment, variant, seed, task, profile)]
    finals = [p for p in finals if p.exists()]
    if not finals and (other := same_run(experiment, variant, task)):
        return final_model(*other, seed, task, profile)
    return finals[-1] if finals else None


def random_action_return(task: str, episodes: int) -> dict:
    """Mean and std of the return of uniformly random actions over ``episodes`` episodes (seeds 0..episodes-1).

    Measured on the state id: the physics, start states and rewards are the pixel task's, without rendering.
    Cached in benchmarks/random_returns.json.
    """
    import gymnasium as gym

    from sb3_robokoop.envs import register_envs

    cache_path = paths.BENCH / "random_returns.json"
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    key = f"{task}/{episodes}"
    if key not in cache:
        register_envs()
        env = gym.make(env_id(task, "state"))
        env.action_space.seed(0)
        returns = []
        for episode in range(episodes):
            env.reset(seed=episode)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
                total, done = total + reward, terminated or truncated
            returns.append(total)
        cache[key] = {"mean": float(np.mean(returns)), "std": float(np.std(returns)), "episodes": episodes}
        cache_path.write_text(json.dumps(cache, indent=1, sort_keys=True))
    return cache[key]


#: What the ladder reads from each run's TensorBoard log (the mean over the last tenth of the run).
DIAGNOSTICS = ("diagnostics/gain_norm", "diagnostics/b_norm", "koopman/dt", "diagnostics/mean_spread",
               "diagnostics/exploration_std", "koopman/closed_loop_spectral_radius", "koopman/q_mean", "koopman/r_mean",
               "diagnostics/encoder_grad_critic_loss", "diagnostics/encoder_grad_contrastive_loss",
               "diagnostics/encoder_grad_prediction_loss", "diagnostics/trunk_grad_prediction_loss",
               "diagnostics/trunk_grad_contrastive_loss", "diagnostics/trunk_grad_self_predictive_loss",
               "train/self_predictive_loss",
               "diagnostics/actor_latent_spread",
               "diagnostics/critic_latent_spread", "diagnostics/q_value_mean", "diagnostics/q_value_spread")


def run_diagnostics(experiment: str, variant: str, seed: int, task: str, profile: str) -> dict[str, float]:
    """The run's diagnostics at the end of training, from its TensorBoard events (empty for SB3 SAC)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values: dict[str, dict[int, float]] = {}
    for events in sorted(run_dir(experiment, variant, seed, task, profile).glob("tb/**/events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in set(DIAGNOSTICS) & set(accumulator.Tags()["scalars"]):
            values.setdefault(tag, {}).update({e.step: e.value for e in accumulator.Scalars(tag)})
    out = {}
    for tag, by_step in values.items():
        steps = sorted(by_step)
        last = steps[int(0.9 * len(steps)):]
        out[tag] = float(np.mean([by_step[t] for t in last]))
    return out


def training_hours(experiment: str, variant: str, seed: int, task: str, profile: str,
                   agent_steps: np.ndarray) -> list[float] | None:
    """The hours of training (evaluation included) the run had spent when it reached each of ``agent_steps``, read
    from the wall times of its TensorBoard events (``time/fps``, logged every few episodes): a resumed part continues
    from where its start lay on the earlier part's clock, so the time between parts is not counted. None without
    events."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = run_dir(*(same_run(experiment, variant, task) or (experiment, variant)), seed, task, profile)
    steps, elapsed = np.zeros(0), np.zeros(0)
    for events in sorted(run.glob("tb/**/events.out.tfevents.*"), key=lambda p: int(p.parent.name.rsplit("_", 1)[1])):
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        if "time/fps" not in accumulator.Tags()["scalars"]:
            continue
        points = accumulator.Scalars("time/fps")
        part_steps = np.array([p.step for p in points], dtype=float)
        part_wall = np.array([p.wall_time for p in points]) - points[0].wall_time
        if len(steps):
            start = np.interp(part_steps[0], steps, elapsed)
            keep = steps < part_steps[0]
            steps, elapsed = np.concatenate([steps[keep], part_steps]), np.concatenate([elapsed[keep], start + part_wall])
        else:  # before its first event the run went at the rate of its first stretch
            rate = part_wall[-1] / max(part_steps[-1] - part_steps[0], 1.0)
            steps, elapsed = part_steps, part_wall + part_steps[0] * rate
    if len(steps) < 2:
        return None
    rate = (elapsed[-1] - elapsed[-2]) / max(steps[-1] - steps[-2], 1.0)  # past the last event: its last rate
    hours = [np.interp(step, steps, elapsed) + max(0.0, step - steps[-1]) * rate for step in agent_steps]
    return [float(h) / 3600 for h in hours]


def collect(experiment: str, variants: list[str], seeds: list[int], task: str, profile: str,
            budget: int | None = None) -> dict:
    """Learning curves of every run found, finished or stopped, and each arm's scores over the seeds that reached
    ``budget`` (environment steps; None: every seed counts as finished).

    ``final_*`` and ``curve_mean`` are over ``summary_seeds``: the seeds that reached the budget, so a run stopped
    short of it (or still training) never moves an arm's figures; only while no seed has reached it are they over every
    seed found, as a view of the runs in progress."""
    repeat, out = ACTION_REPEAT[task], {}
    for variant in variants:
        curves, finals, seeds_found, episode_stds = [], [], [], []
        for seed in seeds:
            data = evaluations(experiment, variant, seed, task, profile)
            if data is None:
                continue
            curve = {"env_steps": (data["timesteps"] * repeat).tolist(), "mean_return": data["results"].mean(1).tolist()}
            source = continued_from(*(same_run(experiment, variant, task) or (experiment, variant)), seed, task, profile)
            if source is not None:  # its points up to there are the run it continues
                curve["continues_from_env_steps"] = source["agent_steps"] * repeat
            curves.append(curve)
            finals.append(float(data["results"][-1].mean()))
            episode_stds.append(float(data["results"][-1].std()))
            seeds_found.append(seed)
        if seeds_found:
            if experiment == "ladder":
                diagnostics = [run_diagnostics(experiment, variant, seed, task, profile) for seed in seeds_found]
                tags = sorted(set.intersection(*(set(d) for d in diagnostics)))
                extra = {"diagnostics": {tag: float(np.mean([d[tag] for d in diagnostics])) for tag in tags}}
            else:
                extra = {}
            finished = finished_curves({"seeds": seeds_found, "curves": curves}, budget) if budget is not None else {}
            counted = [i for i, seed in enumerate(seeds_found) if seed in finished] or list(range(len(curves)))
            finals, episode_stds = [finals[i] for i in counted], [episode_stds[i] for i in counted]
            point, low, high = iqm_with_interval(finals)
            curve_mean = float(np.mean([np.mean(curves[i]["mean_return"]) for i in counted]))  # area under the curve
            out[variant] = {**extra, "seeds": seeds_found, "curves": curves, "final_mean": float(np.mean(finals)),
                            "curve_mean": curve_mean, "summary_seeds": [seeds_found[i] for i in counted],
                            "final_std": float(np.std(finals)), "final_iqm": point, "final_iqm_ci95": [low, high],
                            "final_episode_std": float(np.mean(episode_stds)),
                            "final_env_steps": [c["env_steps"][-1] for c in curves]}
    return out


#: The reference lines a learning-curve figure draws, at most three, in this order of preference: the paper's
#: RoboKoop figure, DrQ's published one, and the random-action return.
FIGURE_REFERENCES = ("RoboKoop (paper)", "DrQ (its paper)", "random actions")


def curves_and_bands(results: dict) -> tuple[dict, dict]:
    """Each variant's ``(x in thousands of environment steps, returns (seeds, T))``, NaN past a seed's last evaluation,
    and rliable's 95% bootstrap interval of the mean at each x where two or more seeds reached it."""
    curves, bands = {}, {}
    for variant, row in results.items():
        x = np.array(sorted(set().union(*(c["env_steps"] for c in row["curves"]))))
        y = np.full((len(row["curves"]), len(x)), np.nan)
        for seed_row, c in zip(y, row["curves"]):
            seed_row[np.searchsorted(x, c["env_steps"])] = c["mean_return"]
        curves[variant] = (x / 1000, y)
        bands[variant] = tuple(np.array(edge) for edge in zip(*(mean_interval(column[~np.isnan(column)]) for column in y.T)))
    return curves, bands


def plot_curves(results: dict, reference: dict[str, float], path: Path, title: str) -> None:
    """Each variant's mean learning curve over seeds, its seeds as thin lines and rliable's 95% bootstrap interval of
    the mean as a band (where two or more seeds reached a point), x in thousands of environment steps; of
    ``reference``, the lines named in ``FIGURE_REFERENCES``."""
    from sb3_robokoop.plots import curves_figure

    curves, bands = curves_and_bands(results)
    shown = {name: reference[name] for name in FIGURE_REFERENCES if name in reference}
    fig = curves_figure(curves, "environment steps (thousands)", "evaluation return (10 episodes)",
                        f"{title}: mean over seeds, 95% bootstrap CI", shown, bands)
    fig.savefig(path, dpi=110)


def ablation_title(variant: str, profile: str, task: str) -> str:
    """A variant's panel title: its name, its own change and the earlier defaults its runs keep (``pins_note``)."""
    return f"{variant}: {describe_variant(variant, profile, task)}{pins_note(variant, profile, task)}"


def plot_ablations(results: dict, baseline: str, task: str, profile: str, path: Path, title: str) -> None:
    """One panel per ablation, each beside ``baseline`` (the default), titled by what the ablation changes."""
    import textwrap

    from sb3_robokoop.plots import panels_figure

    curves, bands = curves_and_bands(results)
    titles = {variant: textwrap.fill(textwrap.shorten(ablation_title(variant, profile, task), 130), 55)
              for variant in curves if variant != baseline}
    fig = panels_figure({titles[v]: {baseline: curves[baseline], v: curves[v]} for v in titles}, "environment steps (thousands)",
                        "evaluation return", f"{title}: each beside {baseline}, mean over seeds, 95% bootstrap CI",
                        {titles[v]: {baseline: bands[baseline], v: bands[v]} for v in titles})
    fig.savefig(path, dpi=110)


def plot_wall_clock(results: dict, hours: dict[str, list], path: Path, title: str) -> None:
    """Each variant's evaluation return against the hours its seeds had trained, from ``training_hours``."""
    from sb3_robokoop.plots import wall_clock_figure

    runs = {variant: [(seed_hours, curve["mean_return"]) for seed_hours, curve in zip(hours.get(variant, []), row["curves"])
                      if seed_hours is not None] for variant, row in results.items()}
    fig = wall_clock_figure({variant: seeds for variant, seeds in runs.items() if seeds},
                            f"{title}: return against training time (each run on the CPU it trained on)")
    fig.savefig(path, dpi=110)


def summarise(experiment: str, variants: list[str], args) -> None:
    """Publish every run found under ``experiment_runs(experiment, args.env, args.profile)`` (the current arms and the
    planned variants first, then any others in the order this module defines them), over every seed found there besides
    ``args.seeds``: a run of one variant and seed republishes them all."""
    runs = experiment_runs(experiment, args.env, args.profile)
    found = sorted(p.name for p in runs.glob("*") if p.is_dir() and p.name != "configs")
    listed = list(dict.fromkeys([*CURRENT_ARMS.get(experiment, []), *variants]))
    seeds = sorted({*args.seeds, *(int(p.name[4:]) for p in runs.glob("*/seed*") if p.name[4:].isdigit())})
    order = {variant: rank for rank, variant in enumerate([*COMPARED, *LADDER_VARIANTS, *INIT_VARIANTS])}  # as defined
    others = sorted((v for v in found if v not in listed), key=lambda v: (order.get(v, len(order)), v))
    results = collect(experiment, listed + others, seeds, args.env, args.profile, budget=args.env_steps)
    report = {"task": args.env, "profile": args.profile, "env_steps": args.env_steps, "eval_every_env_steps": args.eval_every,
              "eval_episodes": args.eval_episodes, "seeds_planned": args.seeds, "results": results,
              "paper": PAPER_REFERENCE[experiment][0].get(args.env, {}), "paper_source": PAPER_REFERENCE[experiment][1],
              "published": {"sample_efficiency": PUBLISHED_100K, "long_budget": PUBLISHED_500K}.get(experiment, {}).get(args.env, {}),
              "same_run": {variant: "/".join(other) for variant in results
                           if (other := same_run(experiment, variant, args.env))},
              "random_return": random_action_return(args.env, args.eval_episodes)}
    repeat = ACTION_REPEAT[args.env]
    report["training_hours"] = {
        variant: [training_hours(experiment, variant, seed, args.env, args.profile, np.array(curve["env_steps"]) // repeat)
                  for seed, curve in zip(results[variant]["seeds"], results[variant]["curves"])]
        for variant in CURRENT_ARMS.get(experiment, []) if variant in results}
    name = f"_{args.env}{profile_suffix(args.profile)}"
    (paths.BENCH / f"{experiment}{name}.json").write_text(json.dumps(report, indent=1))
    if results:
        reference = {name: mean for name, (mean, _) in {**report["paper"], **report["published"]}.items()}
        reference["random actions"] = report["random_return"]["mean"]
        profile_note = "" if args.profile in DEFAULT_PROFILES else f", {args.profile} profile"
        title = f"{args.env}{profile_note}: {experiment.replace('_', ' ')}"
        current = {v: results[v] for v in CURRENT_ARMS[experiment] if v in results}
        if current:
            plot_curves(current, reference, paths.BENCH / f"{experiment}{name}.png", f"{title}, current arms")
            plot_wall_clock(current, report["training_hours"], paths.BENCH / f"{experiment}_wall_clock{name}.png",
                            f"{title}, current arms")
        ablations = {v: results[v] for v in ABLATION_FIGURES.get(experiment, []) if v in results}
        if len(ablations) > 1:
            plot_ablations(ablations, ABLATION_FIGURES[experiment][0], args.env, args.profile,
                           paths.BENCH / f"{experiment}_ablations{name}.png", f"{title}, ablations")


