"""The sections of BENCHMARKS.md that read result files other than an experiment's own: compute, latent probe,
eigenspectrum, robustness, re-targeting (point mass and reacher), long budget, ``make train``, the other tasks and
the aggregate over tasks."""

from __future__ import annotations

import json
from pathlib import Path

from zoo_scripts import aggregate, paths
from zoo_scripts.reacher_retargeting import ARMS as ARMS_RETARGETING
from zoo_scripts.registry import BENCHMARK_TASK, CURRENT_ARMS, DEFAULT_PROFILES, PUBLISHED_100K, pins_note
from zoo_scripts.report_cells import load_result, reached, score, seeds_text


def compute_section() -> str:
    parts = []
    compute = paths.BENCH / "compute.md"
    if compute.exists():
        parts.append("## Compute (`python zoo_scripts/benchmark_compute.py`)\n\n"
                     + "Ratios come from one run.\n\n"
                     + compute.read_text()
                     + "\n![prediction cost](benchmarks/prediction_cost.png)\n")
    precision = sorted((paths.BENCH / "precision").glob("*.json"))
    if precision:
        lines = ["## Precision and memory layout per CPU (`python zoo_scripts/benchmark_compute.py --precision`)", "",
                 "The CPU profile's gradient step of its time, median seconds, settings interleaved: compare within a row.",
                 "", "| CPU | native bf16 | threads | torch | load | " + " | ".join(_PRECISION_SETTINGS) + " |",
                 "| --- | --- | --- | --- | --- |" + " --- |" * len(_PRECISION_SETTINGS)]
        for path in precision:
            data = json.loads(path.read_text())
            lines.append(f"| {data['cpu']} | {data['native_bf16']} | {data['torch_threads']} | {data['torch']} | "
                         f"{data.get('load_1min', 'not recorded')} | "
                         + " | ".join(f"{data['step_s'][s]:.3f}" for s in _PRECISION_SETTINGS) + " |")
        parts.append("\n".join(lines) + "\n")
    for file, title, flag in (("step_cadence.json", "Other forms of the step", "--cadence"),
                              ("conv_strides.json", "Encoder strides and batch", "--strides")):
        if not (paths.BENCH / file).exists():
            continue
        data = json.loads((paths.BENCH / file).read_text())
        lines = [f"## {title} (`python zoo_scripts/benchmark_compute.py {flag}`)", "",
                 f"The CPU profile's gradient step on {data['cpu']} (native bf16: {data['native_bf16']}; "
                 f"{data['torch_threads']} threads, load {data.get('load_1min')}), seconds per step, interleaved medians.", "",
                 "| form | step (s) | ratio to the first form |", "| --- | --- | --- |"]
        lines += [f"| {name} | {step:.3f} | {data['ratio_to_default'][name]:.2f} |" for name, step in data["step_s"].items()]
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def data_text(result: dict) -> str:
    """What a probe result was fitted and scored on, as the report says it."""
    if "random poses" in result.get("data", ""):
        return f"{result['samples']} {result['data']}"
    return f"{result['episodes']} episodes of each model's own stochastic policy"


def probe_heading(task: str) -> str:
    """The heading of ``task``'s latent-probe table, without its ``## ``: the pages that link to the table build it here."""
    command = "python zoo_scripts/probe_latent.py" + ("" if task == BENCHMARK_TASK else f" --task {task}")
    return "What the latents hold" + ("" if task == BENCHMARK_TASK else f": {task}") + f" (`{command}`)"


def probe_tables() -> dict[str, str]:
    """What the latents hold: the linear probe's held-out R^2 per model (``probe_latent.py --out``), a table per task
    (``latent_probe.json`` for the benchmark task, ``latent_probe_<task>.json`` for the others), by task."""
    tables = {}
    for path in sorted(paths.BENCH.glob("latent_probe*.json")):
        results = json.loads(path.read_text())
        task = results[0].get("task", BENCHMARK_TASK)
        names = list(dict.fromkeys(name for result in results for scores in result["r2"].values() for name in scores))
        budgets = {result["label"].rpartition(", ")[2] if ", " in result["label"] else None for result in results}
        budget = next(iter(budgets)) if len(budgets) == 1 else None  # said once when every model shares it
        lines = [f"## {probe_heading(task)}", "",
                 f"Held-out R^2 of a ridge regression from each latent to {task}'s state, scored on the second half of "
                 f"{data_text(results[0])} (the first half fits it)" + (f", each model at {budget}. " if budget else ". ") +
                 "The LQR is linear in y: it cannot use what y holds only nonlinearly. Untrained z's scores are in the "
                 "JSON.", "",
                 "| model | latent | " + " | ".join(names) + " |", "| --- | --- |" + " --- |" * len(names)]
        for result in results:
            label = result["label"].removesuffix(f", {budget}") if budget else result["label"]  # on its first row only
            for latent, scores in result["r2"].items():
                if latent.endswith("at initialisation"):  # the untrained baseline stays in the JSON
                    continue
                lines.append(f"| {label} | {latent} | " + " | ".join(f"{scores[n]:.2f}" if n in scores else "-" for n in names)
                             + " |")
                label = ""
        tables[task] = "\n".join(lines) + "\n"
    return tables


_PRECISION_SETTINGS = ("fp32, channels_last off", "fp32, channels_last on", "bf16, channels_last off", "bf16, channels_last on")


def eigenspectrum_section() -> str:
    path = paths.BENCH / "eigenspectrum.json"
    if not path.exists():
        return ""
    rows = json.loads(path.read_text())
    lines = ["## Eigenspectrum (`python zoo_scripts/experiments.py eigenspectrum`)", "",
             "| model | eigenvalues | mean real part | share with negative real part | max abs |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {k} | {v['n']} | {v['mean_real']:.3f} | {v['fraction_negative_real']:.2f} | {v['max_abs']:.3f} |"
              for k, v in rows.items()]
    return "\n".join(lines) + "\n\n![eigenspectrum](benchmarks/eigenspectrum.png)\n"


def robustness_section() -> str:
    parts = []
    for path in sorted(paths.BENCH.glob("robustness_*.json")):
        data = json.loads(path.read_text())
        counts = {len(runs) for kind in data["results"].values() for runs in kind.values()}
        alike = len(counts) == 1  # one seed count for every model: said once, above the tables
        lines = [f"## Robustness: {path.stem.split('_', 1)[1]} (`python zoo_scripts/experiments.py robustness`)", "",
                 f"Mean return over {data['episodes']} episodes per level of each perturbation, for the models named"
                 + (f" ({seeds_text(counts.pop())} each)" if alike else "") + "."
                 + (" The `-shared` arms (an earlier default: 256-real latent, LQR on the shared latent) and `sac` "
                    "met cartpole's camera-jerk levels of their time (medium (8, 8), now (9, 9))."
                    if any(key.split("/")[0].endswith("-shared") for key in data.get("per_model", {})) else ""), ""]
        for kind, levels in data["levels"].items():
            lines += [f"| {kind.replace('_', ' ')} | " + " | ".join(map(str, levels)) + " |", "| --- |" + " --- |" * len(levels)]
            for variant, runs in data["results"][kind].items():
                means = [sum(r[i] for r in runs) / len(runs) for i in range(len(levels))]
                name = variant if alike else f"{variant} ({seeds_text(len(runs))})"
                lines.append(f"| {name} | " + " | ".join(f"{m:.0f}" for m in means) + " |")
            lines.append("")
        parts.append("\n".join(lines) + f"\n![robustness](benchmarks/{path.stem}.png)\n")
    return "\n".join(parts)


def retargeting_section() -> str:
    path = paths.BENCH / "retargeting_point_mass.json"
    if not path.exists():
        return ""
    data = json.loads(path.read_text())
    means = data["mean_final_distance"]
    trained = data["training_goal_results"]
    return "\n".join([
        "## New goals at test time: point mass (`python zoo_scripts/retargeting.py`)", "",
        f"RoboKoop trained from pixels for {data['agent_steps']} agent steps (seed {data['seed']}) on `LinearPointMass` with the goal at "
        f"the origin, then `set_goal(goal_image)` for {len(data['results'])} new goals, no gradient step, "
        f"{data['episodes_per_goal']} episodes each. Mean final distance to the goal:", "",
        "| arm | mean final distance |", "| --- | --- |",
        *[f"| {arm} | {value:.3f} |" for arm, value in means.items()],
        f"| trained model, on its training goal | {trained['trained']['final_distance']:.3f} |",
        f"| true-state LQR, on the training goal | {trained['lqr']['final_distance']:.3f} |", "",
        "![re-targeting](benchmarks/retargeting_point_mass.png)", ""])


def reacher_retargeting_section() -> str:
    """Goal frames for the trained reacher models (``experiments.py retargeting``): each arm's final fingertip distance to
    the goal and the fraction inside the reward's radius, per model and over them."""
    parts = []
    for path in sorted(paths.BENCH.glob("retargeting_reacher-*.json")):
        data = json.loads(path.read_text())
        models, radius = data["models"], next(iter(data["models"].values()))["radius"]
        goals = [str(tuple(goal)) for goal in data["goals"]]
        lines = [f"## New goals at test time: {data['task']} (`python zoo_scripts/experiments.py retargeting --env {data['task']} "
                 f"--seeds {' '.join(m[4:] for m in models)}`)", "",
                 f"The final robokoop models of the sample-efficiency runs, frozen, with `set_goal(env.goal_image(target=p))` for "
                 f"{len(goals)} fingertip goals p, {data['episodes_per_goal']} episodes each from the same starts. The episode's "
                 "own target stays where the task drew it and shows in the frames (re-targeted); the same starts with the learned "
                 "goal latent (not re-targeted); the task as trained with its target moved onto p (target on the goal). Final "
                 f"fingertip distance to p, and in brackets the fraction of episodes ending inside the reward's radius ({radius:.2f}):", "",
                 "| model | return of its own task | " + " | ".join(ARMS_RETARGETING) + " |",
                 "| --- | --- |" + " --- |" * len(ARMS_RETARGETING)]
        for name, model in models.items():
            cells = [f"{sum(model['goals'][g][arm]['final_distance'] for g in goals) / len(goals):.3f} "
                     f"({sum(model['goals'][g][arm]['within_radius'] for g in goals) / len(goals):.2f})" for arm in ARMS_RETARGETING]
            lines.append(f"| {name} | {model['own return']:.0f} | " + " | ".join(cells) + " |")
        lines.append("| all | | " + " | ".join(f"{data['mean_final_distance'][arm]:.3f} ({data['within_radius'][arm]:.2f})"
                                                 for arm in ARMS_RETARGETING) + " |")
        ratio = data["targets"]["re-targeted / not re-targeted <= 0.5"]
        lines += ["", f"Re-targeted / not re-targeted: {ratio:.2f}x (the target: <= 0.5x).", "",
                  f"![re-targeting {data['task']}](benchmarks/{path.stem}.png)", ""]
        parts.append("\n".join(lines))
    return "\n".join(parts)


def long_budget_section() -> str:
    """Each arm run to the long budget (``experiments.py long-budget``), the default first: its return at every 50k
    beside the 500k figures."""

    data = load_result("long_budget")
    if not data or not data["results"]:
        return ""
    every, budget = data["eval_every_env_steps"], data["env_steps"]
    steps = list(range(every, budget + 1, every))
    references = {**data["paper"], **data["published"]}
    arms = [*(v for v in CURRENT_ARMS["long_budget"] if v in data["results"]),
            *(v for v in data["results"] if v not in CURRENT_ARMS["long_budget"]
              and f"long_budget/{v}" not in data["same_run"].values())]  # not again under its own name
    lines = [f"## Long budget: {data['task']} to {budget // 1000}k (`python zoo_scripts/experiments.py long-budget`)", "",
             f"{data['eval_episodes']} episodes every {every // 1000}k env steps; `robokoop` is the default. "
             "A seed marked * continues its arm's 100k run from its final checkpoint. "
             "At 500k: " + ", ".join(f"{name} {mean} ± {std}" for name, (mean, std) in references.items()) + ".", "",
             "| arm | seed | " + " | ".join(f"{step // 1000}k" for step in steps) + " |", "| --- | --- |" + " --- |" * len(steps)]
    for arm in arms:
        row = data["results"][arm]
        for seed, curve in zip(row["seeds"], row["curves"]):
            at = dict(zip(curve["env_steps"], curve["mean_return"]))
            mark = " *" if "continues_from_env_steps" in curve else ""
            lines.append(f"| {arm} | {seed}{mark} | " + " | ".join(f"{at[step]:.1f}" if step in at else "" for step in steps) + " |")
    figures = [(label, f"long_budget{kind}_{data['task']}.png") for label, kind in
               (("the arms", ""), ("against training time", "_wall_clock"), ("each beside the default", "_ablations"))]
    shown = [f"[{label}](benchmarks/{name})" for label, name in figures if (paths.BENCH / name).exists()]
    if shown:
        lines += ["", "Figures: " + ", ".join(shown) + "."]
    return "\n".join(lines) + "\n"


def latest_make_train_per_cpu() -> list[dict]:
    """The last timed `make train` of each CPU (``benchmarks/make_train.json`` holds them in the order they were timed)."""
    path = paths.BENCH / "make_train.json"
    return list({record["cpu"]: record for record in (json.loads(path.read_text()) if path.exists() else [])}.values())


def make_train_section() -> str:
    """The latest timed `make train` of a fresh clone on each CPU (``time_make_train.py``): the machine, the wall time
    and the curve; the earlier ones stay in ``benchmarks/make_train.json``."""
    records = latest_make_train_per_cpu()
    if not records:
        return ""
    lines = ["## `make train` (`python zoo_scripts/time_make_train.py`)", "",
             "A fresh clone's latest `make train` per CPU, alone on the machine: the CPU profile on pixel "
             "cartpole-swingup to 100k env steps, 5 evaluation episodes every 10k, the zoo's random seed.", "",
             "| CPU | cores | native bf16 | commit | load | setup (s) | train (min) | evaluations every 10k | final | curve mean |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        curve = "/".join(f"{e['mean']:.0f}" for e in r["evaluations"])
        lines.append(f"| {r['cpu']} | {r['cores']} | {r['native_bf16']} | {r['commit']} | {r['load_1min_at_start']} | "
                     f"{r['setup_s']} | {r['train_min']:.1f} | {curve} | {r['final']:.1f} | {r['curve_mean']:.1f} |")
    return "\n".join(lines) + "\n"


def _standing_runs(data: dict) -> set[str]:
    """The variants of a result file whose runs stand for a current arm (``same_run``): shown under the arm's name,
    not again under their own."""
    return {run.split("/", 1)[1] for run in data.get("same_run", {}).values()}


def other_tasks_section() -> str:
    """The current arms on the tasks beyond the benchmark task (``sample-efficiency --env <task>``) and on profiles other
    than the CPU one, one row per task and arm, beside the paper's and the peers' figures at the same budget."""

    tasks = sorted(path for path in paths.BENCH.glob("sample_efficiency_*.json") if path.stem != f"sample_efficiency_{BENCHMARK_TASK}")
    rows = []
    for path in tasks:
        data = json.loads(path.read_text())
        published = ", ".join(f"{name} {mean} ± {std}" for name, (mean, std) in {**data["paper"], **data["published"]}.items())
        task = data["task"] if data["profile"] in DEFAULT_PROFILES else f"{data['task']} ({data['profile']} profile)"
        standing = _standing_runs(data)
        current = [a for a in CURRENT_ARMS["sample_efficiency"] if a in data["results"]]
        for arm in current + [a for a in data["results"] if a not in current and a not in standing]:
            row = data["results"][arm]
            name = arm if arm in current else arm + pins_note(arm, data["profile"], data["task"])
            rows.append(f"| {task} | {name} | {len(row['seeds'])} | {reached(row, data['env_steps'], ' (running)')} | "
                        f"{score(row, data['env_steps'])} | {row['curve_mean']:.1f} | {published} |")
            published = ""  # once per task
    if not rows:
        return ""
    names = [path.stem.split("_", 2)[2] for path in tasks]  # sample_efficiency_<task>
    figures = [f"[{label}](benchmarks/{figure})" for name in names for label, figure in
               ((name, f"sample_efficiency_{name}.png"), (f"{name} against training time", f"sample_efficiency_wall_clock_{name}.png"),
                (f"{name}'s other variants", f"sample_efficiency_ablations_{name}.png"))
               if (paths.BENCH / figure).exists()]
    panels = paths.BENCH / TASKS_FIGURE
    return "\n".join(["## Other tasks (`python zoo_scripts/experiments.py sample-efficiency --env <task>`)", "",
                      "The current arms, then any other variant run on the task (`--variants <name>`; the names as on "
                      "[the archive](docs/benchmarks_archive.md)).", "",
                      "| task | arm | seeds | reached | return at the end | curve mean | published |",
                      "| --- | --- | --- | --- | --- | --- | --- |", *rows,
                      *(["", f"![the paper's tasks](benchmarks/{TASKS_FIGURE})", "",
                         "A panel per task: the mean over seeds with rliable's 95% bootstrap interval where two or more "
                         "seeds reached a point, each seed a thin line."] if panels.exists() else []),
                      "", "Each task's own figure, with its reference lines: " + ", ".join(figures) + "."]) + "\n"


def other_ladders_section() -> str:
    """The state ladder on the tasks beyond the benchmark task (``ladder --env <task>``): each arm's return at the end
    and curve mean, with its figures."""
    rows, figures = [], []
    for path in sorted(paths.BENCH.glob("ladder_*.json")):
        data = json.loads(path.read_text())
        if data["task"] == BENCHMARK_TASK:
            continue
        standing = _standing_runs(data)
        for arm, row in data["results"].items():
            if arm not in standing:
                rows.append(f"| {data['task']} | {arm} | {len(row['seeds'])} | {reached(row, data['env_steps'], ' (running)')} | "
                            f"{score(row, data['env_steps'])} | {row['curve_mean']:.1f} |")
        figures += [f"[{data['task']}{label}](benchmarks/{name})" for label, name in
                    (("", f"{path.stem}.png"), (" against training time", f"ladder_wall_clock_{data['task']}.png"))
                    if (path.parent / name).exists()]
    if not rows:
        return ""
    return "\n".join(["## The state ladder on other tasks (`python zoo_scripts/experiments.py ladder --env <task>`)", "",
                      "RoboKoop `MlpPolicy` and SB3 SAC `MlpPolicy` on the task's states, 100k environment steps.", "",
                      "| task | arm | seeds | reached | return at the end | curve mean |", "| --- | --- | --- | --- | --- | --- |",
                      *rows, "", "Figures: " + ", ".join(figures) + "."]) + "\n"


#: The figure of the paper's tasks, a panel each, that ``tasks_figure`` writes under benchmarks/.
TASKS_FIGURE = "sample_efficiency_tasks.png"


def tasks_figure(folder: Path) -> None:
    """Draw the current arms of every task with a result file, a panel per task, into ``folder / TASKS_FIGURE``."""
    from sb3_robokoop.plots import panels_figure
    from zoo_scripts.run_results import curves_and_bands

    panels, bands = {}, {}
    for task in aggregate.TASKS:
        path = paths.BENCH / f"sample_efficiency_{task}.json"
        if not path.exists():
            continue
        results = json.loads(path.read_text())["results"]
        arms = {arm: results[arm] for arm in CURRENT_ARMS["sample_efficiency"] if arm in results and arm != "sac"}
        curves, task_bands = curves_and_bands(arms)
        panels[task] = {arm: curves[arm] for arm in arms}
        bands[task] = task_bands
    if len(panels) < 2:
        return
    fig = panels_figure(panels, "environment steps (thousands)", "evaluation return",
                        "the paper's tasks from pixels, CPU profile: mean over seeds, 95% bootstrap CI",
                        bands, columns=min(len(panels), 3))
    folder.mkdir(parents=True, exist_ok=True)
    fig.savefig(folder / TASKS_FIGURE, dpi=110)


def aggregate_section() -> str:
    """RoboKoop against contrastive-only over the tasks with results, normalised by DrQ's 100k figures
    (``zoo_scripts.aggregate``)."""

    results = aggregate.task_results(paths.BENCH)
    if not results:
        return ""
    out = aggregate.aggregate(results)
    lines = ["## Across tasks (`python zoo_scripts/experiments.py report`)", ""]
    if out["tasks"]:
        lines += ["Returns at the budget divided by DrQ's published 100k figure per task (1.0 = DrQ's level) on "
                  f"{', '.join(out['tasks'])}, {out['runs_per_task']} run(s) of each task and arm (a task enters with "
                  f"{aggregate.MIN_RUNS} of each); rliable's IQM and mean with 95% stratified-bootstrap intervals.", "",
                  "| arm | IQM [95% CI] | mean [95% CI] |", "| --- | --- | --- |"]
        for arm in aggregate.ARMS:
            row = out[arm]
            lines.append(f"| {arm} | {row['iqm']:.2f} [{row['iqm_ci95'][0]:.2f}, {row['iqm_ci95'][1]:.2f}] | "
                         f"{row['mean']:.2f} [{row['mean_ci95'][0]:.2f}, {row['mean_ci95'][1]:.2f}] |")
        low, high = out["probability_of_improvement_ci95"]
        lines += ["", f"Probability that robokoop improves on contrastive-only: {out['probability_of_improvement']:.2f} "
                  f"[{low:.2f}, {high:.2f}].", ""]
    else:
        lines += [f"No task has {aggregate.MIN_RUNS} seeds of both arms at the budget yet.", ""]
    lines += ["| task | seeds of both arms at the budget | curve mean, robokoop - contrastive (paired, ± s.e.) | DrQ at 100k |",
              "| --- | --- | --- | --- |"]
    for task, row in out["per_task"].items():
        difference = "" if not row["seeds"] else f"{row['curve_mean_difference']:+.1f}" + (
            "" if row["standard_error"] is None else f" ± {row['standard_error']:.1f}")
        lines.append(f"| {task} | {len(row['seeds'])} | {difference} | {PUBLISHED_100K[task][aggregate.NORMALISER][0]} |")
    return "\n".join(lines) + "\n"
