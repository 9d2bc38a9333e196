"""Rebuild BENCHMARKS.md from the result files under benchmarks/ (``experiments.py report``).

The page holds current results only: a summary of the current defaults beside the published peers, the
targets, one section per experiment with its current arms, the other tasks and the aggregate over them, the
compute figures, and a short list of open questions. The superseded and ablation variants and where every run
was trained (provenance) go to the archive page (``ARCHIVE_PAGE``), built by the same call. Every figure is read
from a committed JSON file; nothing here is typed by hand but the open questions and the targets' wording.
"""

from __future__ import annotations

import json
from pathlib import Path

from zoo_scripts import paths
from zoo_scripts.aggregate import task_results
from zoo_scripts.registry import CURRENT_ARMS, describe_pins, describe_variant, report_commands
from zoo_scripts.report_cells import git_last_commit, iqm_cell, load_result, reached, score
from zoo_scripts.report_sections import (
    aggregate_section,
    compute_section,
    eigenspectrum_section,
    latest_make_train_per_cpu,
    long_budget_section,
    make_train_section,
    other_ladders_section,
    other_tasks_section,
    probe_heading,
    probe_tables,
    reacher_retargeting_section,
    retargeting_section,
    robustness_section,
    tasks_figure,
)
from zoo_scripts.run_statistics import paired_curve_mean_difference, paired_test

HEADER = """# Benchmarks

Every number below is read from a committed result file under `benchmarks/`, written by the command
named in its section; `python zoo_scripts/experiments.py report` rebuilds this page. Returns are
cartpole-swingup evaluation returns (0-1000, 10 deterministic episodes per evaluation), at environment
steps (after action repeat 8). "Curve mean" is the mean over a run's evaluations, every 10k steps
(the area under its learning curve), averaged over seeds. The spread over seeds is NumPy's population
standard deviation (ddof 0).
"""


#: Open questions, kept short and impersonal and free of figures: the measurements are in the sections they name.
OPEN_QUESTIONS = """## Open questions

Each is followed up on [reading a run](docs/diagnostics.md#signs-of-trouble).

- Why the default's bf16 seeds stalled where its fp32 seeds did not is not isolated; the CPU profile trains in fp32.
- With mu fixed the default's modes end near the unit circle (Eigenspectrum); dense and learnable-mu arms contracted.
- The paper's "100k" beside its table's train steps: Long budget shows both readings.
- The SPR-form loss is the default's gain on cartpole and its loss on reacher; a change target, a quarter encoder
  step, an MLP transition and a lifted LQR latent each helped reacher, none to `spr-mlp`'s level.
- Ball_in_cup's seed 1 found no catch under white noise; pink noise (`exploration_noise_color=1`) caught within
  1,000 policy steps, level with white noise by 50k environment steps.
- Where the critic is slow (cheetah, ball_in_cup, walker's seed 1) the LQR head's Linear maps the trunk's mean to one
  vector for all frames and its latent stays narrow (`diagnostics/actor_head_constant_share`). `actor_head_centring`
  widens it but costs where it was wide: ball_in_cup 887.9 and 436.2 against 283.6 and 806.8, cartpole 427.2 and
  435.1 against 751.0 and 742.2.
"""


def _precision(part: dict) -> str:
    """Whether a run's CPU has native bf16 and, where it has, the precision the run used (a record without ``bf16``
    predates that field; the runs that wrote one on a CPU with native bf16 used bf16)."""
    if not part["native_bf16"]:
        return "no native bf16: fp32"
    return "native bf16, run in bf16" if part.get("bf16", True) else "native bf16, run in fp32"


def _run_provenance(experiment: str, variant: str, seeds: list[int]) -> tuple[str, str, str, str, str]:
    """(commit, CPU, torch, threads, load) of a variant's runs: their provenance files, else the record of runs made
    before runs wrote one (``benchmarks/provenance.json``)."""
    folder = paths.RUNS / experiment / variant
    parts = [part for seed in seeds if (folder / f"seed{seed}" / "provenance.json").exists()
             for part in json.loads((folder / f"seed{seed}" / "provenance.json").read_text())]
    commit = git_last_commit(folder) if folder.exists() else ""
    if not parts:
        unrecorded = paths.BENCH / "provenance.json"
        record = json.loads(unrecorded.read_text())["unrecorded"] if unrecorded.exists() else {}
        return commit, record.get("cpu", "not recorded"), record.get("torch", ""), record.get("threads", ""), record.get("load", "")

    def values(key: str) -> str:
        return ", ".join(sorted({str(part[key]) for part in parts}))

    cpus = ", ".join(sorted({f"{p['cpu']} ({_precision(p)})" for p in parts}))
    loads = [part["load_1min"] for part in parts]
    low, high = min(loads), max(loads)
    return commit, cpus, values("torch"), values("threads"), f"{low:g}" if low == high else f"{low:g}-{high:g}"


#: Why runs on the two EPYC generations are pooled: the same float32 AVX2 arithmetic, checked on one run.
SAME_ARITHMETIC = ("Zen 1 (family 23) and Zen 3 (family 25) EPYCs compute alike: `strides-2211-n-step-3` seed 4, run "
                   "on both at one commit, matched to the last digit over 10k env steps.")


def provenance_section(experiments: dict[str, dict]) -> str:
    """Where each experiment's runs were trained, one row per group of variants that share CPU, torch, threads and
    load; a torch version that every row shares is named once above the table instead of in a column."""
    rows = []
    for name, data in experiments.items():
        groups: dict[tuple, list[str]] = {}
        commits: dict[tuple, set[str]] = {}
        for variant, row in data["results"].items():
            same = data["same_run"].get(variant)
            source = same.split("/") if same else (name, variant)
            commit, *rest = _run_provenance(source[0], source[1], row["seeds"])
            groups.setdefault(tuple(rest), []).append(variant)
            commits.setdefault(tuple(rest), set()).add(commit)
        for key, variants in groups.items():
            rows.append([name.replace('_', ' '), ', '.join(variants), ', '.join(sorted(c for c in commits[key] if c)), *key])
    header = ["experiment", "variants", "last commit", "CPU", "torch", "threads", "1-min load at start"]
    column = header.index("torch")
    torch_versions = {row[column] for row in rows}
    lines = ["## Provenance", "", SAME_ARITHMETIC, ""]
    if len(torch_versions) == 1:
        lines += [f"Every run: torch {torch_versions.pop()}.", ""]
        for row in (header, *rows):
            del row[column]
    lines += ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def summary_section(pixels: dict | None, ladder: dict | None) -> str:
    """The current defaults at 100k environment steps, beside the published peers."""
    lines = ["## Summary: the current defaults", "",
             "| observations | arm | seeds | return at 100k | IQM [95% CI] | curve mean |", "| --- | --- | --- | --- | --- | --- |"]

    for label, data, experiment in (("pixels, CPU profile", pixels, "sample_efficiency"), ("states", ladder, "ladder")):
        if data is None:
            continue
        for variant in CURRENT_ARMS[experiment]:
            row = data["results"].get(variant)
            if row:
                lines.append(f"| {label} | {variant} | {len(row['seeds'])} | {score(row, data['env_steps'])} | "
                             f"{iqm_cell(row, data['env_steps'])} | {row['curve_mean']:.1f} |")
        lines.append(f"| {label} | random actions | | {data['random_return']['mean']:.1f} | | |")
    if pixels:
        for peer, (mean, std) in pixels.get("published", {}).items():
            lines.append(f"| pixels, 84 px | {peer} | (published) | {mean} ± {std} | | |")
    return "\n".join(lines) + "\n"


def experiment_section(name: str, data: dict, commands: dict[str, str]) -> tuple[str, str]:
    """The experiment's current arms for BENCHMARKS.md, and its ablations and superseded variants for the archive page
    (empty where it has none)."""

    budget = data["env_steps"]
    current = [v for v in CURRENT_ARMS[name] if v in data["results"]]
    others = [v for v in data["results"] if v not in current
              and f"{name}/{v}" not in data["same_run"].values()]  # not again under its own name
    hours = [h[-1] for variant in current for h in data.get("training_hours", {}).get(variant, []) if h]
    cost = (f" Its {len(hours)} runs of the current arms trained for {sum(hours):.1f} hours in all (their machines and "
            f"threads: [provenance]({ARCHIVE_PAGE}#provenance))." if hours else "")
    lines = [f"## {name.replace('_', ' ').capitalize()}: {data['task']}", "",
             " and ".join(f"`{command}`" for command in commands[name]) + f", profile `{data['profile']}`, "
             f"budget {budget // 1000}k environment steps." + cost, "",
             "| arm | seeds | reached | return at the end | IQM [95% CI] | curve mean | per seed |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for variant in current:
        row = data["results"][variant]
        per_seed = ", ".join(f"{c['mean_return'][-1]:.0f}" for c in row["curves"])
        lines.append(f"| **{variant}** | {len(row['seeds'])} | {reached(row, budget)} | {score(row, budget)} | {iqm_cell(row, budget)} | "
                     f"{row['curve_mean']:.1f} | {per_seed} |")
    lines.append(f"| random actions | | | {data['random_return']['mean']:.1f} ± {data['random_return']['std']:.1f} | | | |")
    for label, (mean, std) in {**data["paper"], **data.get("published", {})}.items():
        lines.append(f"| {label} | (published) | | {mean}{'' if std is None else f' ± {std}'} | | | |")
    if data["same_run"]:  # an arm whose configuration another run has: that run's results stand for it
        lines += ["", "Each arm shows the run of its configuration: "
                  + ", ".join(f"`{variant}` = `{other}`" for variant, other in data["same_run"].items()) + "."]
    png = paths.BENCH / f"{name}_{data['task']}.png"
    if png.exists():
        lines += ["", f"![{name}](benchmarks/{png.name})", "",
                  "Thick line: the mean over seeds; thin lines: one seed each; band: rliable's 95% stratified-bootstrap "
                  "interval of the mean; dotted lines: the paper's RoboKoop figure, DrQ's published one and the "
                  "random-action return, where the task has them."]
    wall_clock = paths.BENCH / f"{name}_wall_clock_{data['task']}.png"
    if wall_clock.exists():
        lines += ["", f"![{name}, against training time](benchmarks/{wall_clock.name})", "",
                  "The same runs against their hours of training, evaluation included, on each run's CPU and load "
                  f"([provenance]({ARCHIVE_PAGE}#provenance)): a run that shared its machine took longer."]
    title = lines[0]
    archive = []
    if others:
        lines += ["", f"Its ablations and superseded variants: [archive]({ARCHIVE_PAGE}#{_anchor(title)})."]
        archive = [title, "", "Each one change from the default of its time:", "",
                   "| variant | change | seeds | reached | return at the end | curve mean |", "| --- | --- | --- | --- | --- | --- |"]
        pin_marks: dict[str, str] = {}  # the earlier defaults kept, each under one mark: [a], [b], ...
        for variant in others:
            row = data["results"][variant]
            change = describe_variant(variant, data["profile"], data["task"])
            if pins := describe_pins(variant, data["profile"], data["task"]):
                change += f" [{pin_marks.setdefault(pins, chr(ord('a') + len(pin_marks)))}]"
            archive.append(f"| {variant} | {change} | {len(row['seeds'])} | {reached(row, budget, note='')} | "
                           f"{score(row, budget)} | {row['curve_mean']:.1f} |")
        if pin_marks:
            archive += ["", "Run under an earlier default of the profile, which it keeps: "
                        + "; ".join(f"[{mark}] {pins}" for pins, mark in pin_marks.items()) + "."]
        if any(min(data["results"][v]["final_env_steps"]) < budget for v in others):
            archive += ["", f"A seed short of {budget // 1000}k was stopped by the budget rule or is still training."]
        ablations = paths.BENCH / f"{name}_ablations_{data['task']}.png"
        if ablations.exists():
            archive += ["", f"![{name} ablations](../benchmarks/{ablations.name})"]
    return "\n".join(lines) + "\n", "\n".join(archive) + "\n" if archive else ""


#: The arms RoboKoop is paired against, seed by seed, and what each lacks of it.
PAIRED_ARMS = {"spr-mlp": "the same SPR-form self-prediction through an MLP transition, the MLP actor",
               "contrastive": "the contrastive loss alone, the MLP actor"}


def paired_tests_section(tasks: list[dict]) -> str:
    """RoboKoop against the arms without its Koopman dynamics and LQR actor, paired by seed (``paired_test``), a row per
    task of ``tasks`` (sample-efficiency result files) and arm: does the spectral Koopman model with the LQR actor beat
    the same self-prediction without them?"""

    rows = []
    for data in tasks:
        results, budget = data["results"], data["env_steps"]
        if "robokoop" not in results:
            continue
        for arm in PAIRED_ARMS:
            if arm not in results:
                continue
            test = paired_test(results["robokoop"], results[arm], budget)
            if not test["seeds"]:
                continue
            cells = []
            for metric in ("final", "curve_mean"):
                row = test[metric]
                error = "" if row["standard_error"] is None else f" ± {row['standard_error']:.1f}"
                cells += [f"{row['difference']:+.1f}{error}", "" if row["p"] is None else f"{row['p']:.{2 if row['p'] >= 0.01 else 3}f}"]
            rows.append(f"| {data['task']} | {arm} | {', '.join(map(str, test['seeds']))} | " + " | ".join(cells) + " |")
    if not rows:
        return ""
    arms = "; ".join(f"`{arm}`: {lacks}" for arm, lacks in PAIRED_ARMS.items())
    return "\n".join(["## RoboKoop against the same losses without Koopman dynamics", "",
                      f"Paired by seed over the seeds both arms finished ({arms}): robokoop minus the other arm, "
                      "± the standard error of the differences, and scipy's paired t-test's two-sided p.", "",
                      "| task | robokoop against | seeds | return at the end | p | curve mean | p |",
                      "| --- | --- | --- | --- | --- | --- | --- |", *rows]) + "\n"


#: The generated page of the ablations and superseded variants, beside BENCHMARKS.md's current results.
ARCHIVE_PAGE = "docs/benchmarks_archive.md"


ARCHIVE_HEADER = """# Benchmarks archive: ablations, superseded variants and provenance

The runs behind the choices of the defaults and where every run was trained, read from the same committed result
files as [BENCHMARKS.md](../BENCHMARKS.md) and rebuilt with it by `python zoo_scripts/experiments.py report`. A
score and a curve mean average only the seeds that reached the budget (every seed while none has); a seed stopped
short of it is shown apart.
"""


def _anchor(title: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped, spaces as hyphens."""
    text = title.lstrip("#").strip().lower()
    return "".join(c for c in text if c.isalnum() or c in " -_").replace(" ", "-")


#: The long budget's moonshot: CURL's published return at 500k environment steps.
LONG_BUDGET_BAR = ("CURL (its paper)", 500_000)


def targets_section(pixels: dict | None, ladder: dict | None, long_budget: dict | None = None) -> str:
    """The project's targets with the figure that decides each, read from the same files as the tables."""

    lines = ["## Targets", "", "| target | measured | status |", "| --- | --- | --- |"]
    if ladder and {"robokoop", "sac"} <= set(ladder["results"]):
        robokoop, sac = ladder["results"]["robokoop"], ladder["results"]["sac"]
        ratio = robokoop["final_mean"] / sac["final_mean"]
        lines.append(f"| states: RoboKoop >= 0.95 x SB3 SAC at 100k, 3 seeds | {robokoop['final_mean']:.1f} vs "
                     f"{sac['final_mean']:.1f} ({ratio:.2f}x) | {'met' if ratio >= 0.95 else 'missed'} |")
    if pixels and "robokoop" in pixels["results"]:
        row = pixels["results"]["robokoop"]
        five = len(row["seeds"]) >= 5
        for bar, label in ((500, "must"), (600, "target"), (759, "moonshot (DrQ's published 100k)")):
            status = "met" if five and row["final_mean"] >= bar else ("missed" if row["final_mean"] < bar else "not yet 5 seeds")
            lines.append(f"| pixels ({label}): the default's mean over 5 seeds at 100k >= {bar} | {row['final_mean']:.1f} "
                         f"({len(row['seeds'])} seeds) | {status} |")
        contrastive = pixels["results"].get("contrastive")
        if contrastive:
            seeds, gap, error = paired_curve_mean_difference(row, contrastive, pixels["env_steps"])
            status = "not yet 5 seeds" if len(seeds) < 5 else ("met" if gap > error else "missed")
            error_text = "" if error is None else f" ± {error:.1f} (standard error)"
            lines.append(f"| pixels: RoboKoop above contrastive-only in the curve mean, by more than one standard error, 5 seeds | "
                         f"{gap:+.1f}{error_text} on the seeds both ran ({', '.join(map(str, seeds))}) | {status} |")
    if long_budget:
        name, budget = LONG_BUDGET_BAR
        bar = long_budget["published"][name][0]
        row = long_budget["results"].get("robokoop")
        runs = zip(row["seeds"], row["curves"]) if row else [(seed, None) for seed in long_budget["seeds_planned"]]  # not run
        for seed, curve in runs:
            at = dict(zip(curve["env_steps"], curve["mean_return"])) if curve else {}
            if budget in at:
                measured, status = f"{at[budget]:.1f}", "met" if at[budget] >= bar else "missed"
            else:
                measured = f"{curve['mean_return'][-1]:.1f} at {curve['env_steps'][-1] // 1000}k" if curve else "not run"
                status = f"not yet {budget // 1000}k"
            lines.append(f"| pixels (moonshot, {name}'s published {budget // 1000}k): the default's seed {seed} at "
                         f"{budget // 1000}k >= {bar} | {measured} | {status} |")
    for record in latest_make_train_per_cpu():
        lines.append(f"| a fresh clone's `make train` alone <= 60 min ({record['cpu']}, native bf16 {record['native_bf16']}, "
                     f"{record['commit']}) | "
                     f"{record['train_min']:.1f} min | {'met' if record['train_min'] <= 60 else 'missed'} |")
    return "\n".join(lines) + "\n"


def probes_pointer(tasks: list[str]) -> str:
    """BENCHMARKS.md's line for the latent probes, whose tables (a diagnosis of the runs, not a result) are on the
    archive page: a link to each of ``tasks``' tables."""
    if not tasks:
        return ""
    links = ", ".join(f"[{task}]({ARCHIVE_PAGE}#{_anchor(probe_heading(task))})" for task in tasks)
    return ("## What the latents hold (`python zoo_scripts/probe_latent.py`)\n\nThe held-out R^2 of a linear probe from "
            f"each model's latents to the task's state, on the archive page: {links}.\n")


def write_benchmarks_md(out: Path | None = None) -> None:
    """Build the page from the committed result files and write it to ``out`` (default: the repository's BENCHMARKS.md),
    and the archive page of ablations to ``ARCHIVE_PAGE`` beside it."""

    tasks_figure(paths.BENCH if out is None else out.parent / "benchmarks")  # a page built elsewhere gets its own copy
    experiments = {name: data for name in ("sample_efficiency", "ladder", "init_ablation") if (data := load_result(name))}
    pixels, ladder = experiments.get("sample_efficiency"), experiments.get("ladder")
    long_budget = load_result("long_budget")
    parts = [HEADER, summary_section(pixels, ladder), targets_section(pixels, ladder, long_budget)]
    commands = report_commands()
    sections = [experiment_section(name, data, commands) for name, data in experiments.items()]
    parts += [current for current, _ in sections]
    probes = probe_tables()
    parts += [other_tasks_section(), other_ladders_section(), aggregate_section(),
              paired_tests_section(list(task_results(arms=("robokoop",)).values())),
              long_budget_section(), probes_pointer(list(probes)),
              make_train_section(), compute_section(),
              eigenspectrum_section(), robustness_section(), retargeting_section(),
              reacher_retargeting_section(), OPEN_QUESTIONS]
    page = paths.ROOT / "BENCHMARKS.md" if out is None else out
    page.write_text("\n".join(part for part in parts if part))
    archive = page.parent / ARCHIVE_PAGE
    archive.parent.mkdir(parents=True, exist_ok=True)
    archive.write_text("\n".join([ARCHIVE_HEADER, *(part for _, part in sections if part), *probes.values(),
                                  provenance_section({**experiments, **({"long_budget": long_budget} if long_budget else {})})]))


if __name__ == "__main__":
    write_benchmarks_md()
