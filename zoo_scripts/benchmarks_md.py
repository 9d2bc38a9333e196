"""Rebuild BENCHMARKS.md from the result files under benchmarks/ (``experiments.py report``).

The page holds current results only: where each number was measured (provenance), a summary of the
current defaults beside the published peers, the targets, one section per experiment (its current arms
first, the superseded and ablation variants in one compact table), the compute figures, and a short list
of open questions. Every figure is read from a committed JSON file; nothing here is typed by hand but the
open questions and the targets' wording.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"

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

- Why the default's bf16 seeds stalled where its fp32 seeds did not is not isolated; the CPU profile trains in fp32.
- With mu fixed the default's modes end near the unit circle (Eigenspectrum); earlier dense and learnable-mu arms
  learned contracting ones.
- The paper's "100k" stands beside its table's train steps: Long budget sets the default beside both readings.
- The fp32 long run dips mid-way while its training return rises
  ([reading a run](docs/diagnostics.md#signs-of-trouble)).
"""


def _git_last_commit(path: Path) -> str:
    out = subprocess.run(["git", "log", "-1", "--format=%h", "--", str(path.relative_to(ROOT))], cwd=ROOT,
                         capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else ""


def _precision(part: dict) -> str:
    """Whether a run's CPU has native bf16 and, where it has, the precision the run used (a record without ``bf16``
    predates that field; the runs that wrote one on a CPU with native bf16 used bf16)."""
    if not part["native_bf16"]:
        return "no native bf16: fp32"
    return "native bf16, run in bf16" if part.get("bf16", True) else "native bf16, run in fp32"


def _run_provenance(experiment: str, variant: str, seeds: list[int]) -> tuple[str, str, str, str, str]:
    """(commit, CPU, torch, threads, load) of a variant's runs: their provenance files, else the record of runs made
    before runs wrote one (``benchmarks/provenance.json``)."""
    folder = BENCH / "runs" / experiment / variant
    parts = [part for seed in seeds if (folder / f"seed{seed}" / "provenance.json").exists()
             for part in json.loads((folder / f"seed{seed}" / "provenance.json").read_text())]
    commit = _git_last_commit(folder) if folder.exists() else ""
    if not parts:
        record = json.loads((BENCH / "provenance.json").read_text())["unrecorded"] if (BENCH / "provenance.json").exists() else {}
        return commit, record.get("cpu", "not recorded"), record.get("torch", ""), record.get("threads", ""), record.get("load", "")

    def values(key: str) -> str:
        return ", ".join(sorted({str(part[key]) for part in parts}))

    cpus = ", ".join(sorted({f"{p['cpu']} ({_precision(p)})" for p in parts}))
    loads = [part["load_1min"] for part in parts]
    low, high = min(loads), max(loads)
    return commit, cpus, values("torch"), values("threads"), f"{low:g}" if low == high else f"{low:g}-{high:g}"


def _results(name: str) -> dict | None:
    """The benchmark task's result file of experiment ``name``, None before its first run."""
    from zoo_scripts.experiments import BENCHMARK_TASK

    path = BENCH / f"{name}_{BENCHMARK_TASK}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _finals(row: dict, budget: int) -> tuple[list[float], list[tuple[int, float]]]:
    """Each seed's last evaluation: the returns of the seeds that reached ``budget``, and ``(env steps, return)`` of
    those stopped short of it (or still training)."""
    finished, stopped = [], []
    for curve in row["curves"]:
        steps, value = curve["env_steps"][-1], curve["mean_return"][-1]
        (finished.append(value) if steps >= budget else stopped.append((steps, value)))
    return finished, stopped


def _score(row: dict, budget: int) -> str:
    """Mean ± population std of the seeds that reached ``budget``; a seed stopped short of it is shown apart with the
    steps it reached, never averaged in."""
    finished, stopped = _finals(row, budget)
    parts = []
    if finished:
        parts.append(f"{np.mean(finished):.1f} ± {np.std(finished):.1f}" if len(finished) > 1 else f"{finished[0]:.1f} (1 seed)")
    if stopped:
        parts.append("stopped: " + ", ".join(f"{value:.1f} at {steps // 1000}k" for steps, value in stopped))
    return "; ".join(parts)


def _reached(row: dict, budget: int, note: str = " (stopped or running)") -> str:
    """The budget, or the steps each seed reached followed by ``note`` where one fell short of it."""
    steps = row["final_env_steps"]
    if min(steps) >= budget:
        return f"{budget // 1000}k"
    return ", ".join(f"{s // 1000}k" for s in steps) + note


def _iqm(row: dict, budget: int) -> str:
    """IQM with its 95% bootstrap interval over the seeds that reached ``budget`` (empty if none has)."""
    from zoo_scripts.experiments import iqm_with_interval

    finished, _ = _finals(row, budget)
    if not finished:
        return ""
    point, low, high = iqm_with_interval(finished)
    return f"{point:.1f}" + ("" if low is None else f" [{low:.1f}, {high:.1f}]")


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
    from zoo_scripts.experiments import CURRENT_ARMS

    for label, data, experiment in (("pixels, CPU profile", pixels, "sample_efficiency"), ("states", ladder, "ladder")):
        if data is None:
            continue
        for variant in CURRENT_ARMS[experiment]:
            row = data["results"].get(variant)
            if row:
                lines.append(f"| {label} | {variant} | {len(row['seeds'])} | {_score(row, data['env_steps'])} | "
                             f"{_iqm(row, data['env_steps'])} | {row['curve_mean']:.1f} |")
        lines.append(f"| {label} | random actions | | {data['random_return']['mean']:.1f} | | |")
    if pixels:
        for peer, (mean, std) in pixels.get("published", {}).items():
            lines.append(f"| pixels, 84 px | {peer} | (published) | {mean} ± {std} | | |")
    return "\n".join(lines) + "\n"


def experiment_section(name: str, data: dict, commands: dict[str, str]) -> tuple[str, str]:
    """The experiment's current arms for BENCHMARKS.md, and its ablations and superseded variants for the archive page
    (empty where it has none)."""
    from zoo_scripts.experiments import CURRENT_ARMS, describe_pins, describe_variant

    budget = data["env_steps"]
    current = [v for v in CURRENT_ARMS[name] if v in data["results"]]
    others = [v for v in data["results"] if v not in current
              and f"{name}/{v}" not in data["same_run"].values()]  # not again under its own name
    lines = [f"## {name.replace('_', ' ').capitalize()}: {data['task']}", "", f"`{commands[name]}`, profile `{data['profile']}`, "
             f"budget {budget // 1000}k environment steps.", "",
             "| arm | seeds | reached | return at the end | IQM [95% CI] | curve mean | per seed |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for variant in current:
        row = data["results"][variant]
        per_seed = ", ".join(f"{c['mean_return'][-1]:.0f}" for c in row["curves"])
        lines.append(f"| **{variant}** | {len(row['seeds'])} | {_reached(row, budget)} | {_score(row, budget)} | {_iqm(row, budget)} | "
                     f"{row['curve_mean']:.1f} | {per_seed} |")
    lines.append(f"| random actions | | | {data['random_return']['mean']:.1f} ± {data['random_return']['std']:.1f} | | | |")
    for label, (mean, std) in {**data["paper"], **data.get("published", {})}.items():
        lines.append(f"| {label} | (published) | | {mean}{'' if std is None else f' ± {std}'} | | | |")
    if data["same_run"]:  # an arm whose configuration another run has: that run's results stand for it
        lines += ["", "Each arm shows the run of its configuration: "
                  + ", ".join(f"`{variant}` = `{other}`" for variant, other in data["same_run"].items()) + "."]
    png = BENCH / f"{name}_{data['task']}.png"
    if png.exists():
        lines += ["", f"![{name}](benchmarks/{png.name})"]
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
            if pins := describe_pins(variant, data["profile"]):
                change += f" [{pin_marks.setdefault(pins, chr(ord('a') + len(pin_marks)))}]"
            archive.append(f"| {variant} | {change} | {len(row['seeds'])} | {_reached(row, budget, note='')} | "
                           f"{_score(row, budget)} | {row['curve_mean']:.1f} |")
        if pin_marks:
            archive += ["", "Run under an earlier default of the profile, which it keeps: "
                        + "; ".join(f"[{mark}] {pins}" for pins, mark in pin_marks.items()) + "."]
        if any(min(data["results"][v]["final_env_steps"]) < budget for v in others):
            archive += ["", f"A seed short of {budget // 1000}k was stopped by the budget rule or is still training."]
        ablations = BENCH / f"{name}_ablations_{data['task']}.png"
        if ablations.exists():
            archive += ["", f"![{name} ablations](../benchmarks/{ablations.name})"]
    return "\n".join(lines) + "\n", "\n".join(archive) + "\n" if archive else ""


#: The generated page of the ablations and superseded variants, beside BENCHMARKS.md's current results.
ARCHIVE_PAGE = "docs/benchmarks_archive.md"
ARCHIVE_HEADER = """# Benchmarks archive: ablations and superseded variants

The runs behind the choices of the defaults, read from the same committed result files as
[BENCHMARKS.md](../BENCHMARKS.md) and rebuilt with it by `python zoo_scripts/experiments.py report`. A score
averages only the seeds that reached the budget; a seed stopped short of it is shown apart.
"""


def _anchor(title: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped, spaces as hyphens."""
    text = title.lstrip("#").strip().lower()
    return "".join(c for c in text if c.isalnum() or c in " -_").replace(" ", "-")


def compute_section() -> str:
    parts = []
    compute = BENCH / "compute.md"
    if compute.exists():
        parts.append("## Compute (`python zoo_scripts/benchmark_compute.py`)\n\n"
                     + "Ratios come from one run.\n\n"
                     + compute.read_text()
                     + "\n![prediction cost](benchmarks/prediction_cost.png)\n")
    precision = sorted((BENCH / "precision").glob("*.json"))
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
        if not (BENCH / file).exists():
            continue
        data = json.loads((BENCH / file).read_text())
        lines = [f"## {title} (`python zoo_scripts/benchmark_compute.py {flag}`)", "",
                 f"The CPU profile's gradient step on {data['cpu']} (native bf16: {data['native_bf16']}; "
                 f"{data['torch_threads']} threads, load {data.get('load_1min')}), seconds per step, interleaved medians.", "",
                 "| form | step (s) | ratio to the first form |", "| --- | --- | --- |"]
        lines += [f"| {name} | {step:.3f} | {data['ratio_to_default'][name]:.2f} |" for name, step in data["step_s"].items()]
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def probe_section() -> str:
    """What the latents hold: the linear probe's held-out R^2 per model (``probe_latent.py --out``)."""
    path = BENCH / "latent_probe.json"
    if not path.exists():
        return ""
    results = json.loads(path.read_text())
    names = list(results[0]["r2"][next(iter(results[0]["r2"]))])
    lines = ["## What the latents hold (`python zoo_scripts/probe_latent.py`)", "",
             "Held-out R^2 of a ridge regression from each latent to cartpole's state, scored on the second half of "
             f"{results[0]['episodes']} episodes of each model's own stochastic policy (the first half fits it). "
             "The LQR is linear in y: it cannot use what y holds only nonlinearly. Untrained z's scores are in the "
             "JSON.", "",
             "| model | latent | " + " | ".join(names) + " |", "| --- | --- |" + " --- |" * len(names)]
    for result in results:
        label = result["label"]  # named on its first row only
        for latent, scores in result["r2"].items():
            if latent.endswith("at initialisation"):  # the untrained baseline stays in the JSON
                continue
            lines.append(f"| {label} | {latent} | " + " | ".join(f"{scores[n]:.2f}" for n in names) + " |")
            label = ""
    return "\n".join(lines) + "\n"


_PRECISION_SETTINGS = ("fp32, channels_last off", "fp32, channels_last on", "bf16, channels_last off", "bf16, channels_last on")


def eigenspectrum_section() -> str:
    path = BENCH / "eigenspectrum.json"
    if not path.exists():
        return ""
    rows = json.loads(path.read_text())
    lines = ["## Eigenspectrum (`python zoo_scripts/experiments.py eigenspectrum`)", "",
             "| model | eigenvalues | mean real part | share with negative real part | max abs |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {k} | {v['n']} | {v['mean_real']:.3f} | {v['fraction_negative_real']:.2f} | {v['max_abs']:.3f} |"
              for k, v in rows.items()]
    return "\n".join(lines) + "\n\n![eigenspectrum](benchmarks/eigenspectrum.png)\n"


def _seeds(count: int) -> str:
    return f"{count} seed{'s' if count > 1 else ''}"


def robustness_section() -> str:
    parts = []
    for path in sorted(BENCH.glob("robustness_*.json")):
        data = json.loads(path.read_text())
        counts = {len(runs) for kind in data["results"].values() for runs in kind.values()}
        alike = len(counts) == 1  # one seed count for every model: said once, above the tables
        lines = [f"## Robustness: {path.stem.split('_', 1)[1]} (`python zoo_scripts/experiments.py robustness`)", "",
                 f"Mean return over {data['episodes']} episodes per level of each perturbation, for the models named"
                 + (f" ({_seeds(counts.pop())} each)" if alike else "") + "."
                 + (" The `-shared` arms (an earlier default: 256-real latent, LQR on the shared latent) and `sac` "
                    "met cartpole's camera-jerk levels of their time (medium (8, 8), now (9, 9))."
                    if any(key.split("/")[0].endswith("-shared") for key in data.get("per_model", {})) else ""), ""]
        for kind, levels in data["levels"].items():
            lines += [f"| {kind.replace('_', ' ')} | " + " | ".join(map(str, levels)) + " |", "| --- |" + " --- |" * len(levels)]
            for variant, runs in data["results"][kind].items():
                means = [sum(r[i] for r in runs) / len(runs) for i in range(len(levels))]
                name = variant if alike else f"{variant} ({_seeds(len(runs))})"
                lines.append(f"| {name} | " + " | ".join(f"{m:.0f}" for m in means) + " |")
            lines.append("")
        parts.append("\n".join(lines) + f"\n![robustness](benchmarks/{path.stem}.png)\n")
    return "\n".join(parts)


def retargeting_section() -> str:
    path = BENCH / "retargeting_point_mass.json"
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


#: The long budget's moonshot: CURL's published return at 500k environment steps.
LONG_BUDGET_BAR = ("CURL (its paper)", 500_000)


def targets_section(pixels: dict | None, ladder: dict | None, long_budget: dict | None = None) -> str:
    """The project's targets with the figure that decides each, read from the same files as the tables."""
    from zoo_scripts.experiments import paired_curve_mean_difference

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
    for record in _latest_make_train_per_cpu():
        lines.append(f"| a fresh clone's `make train` alone <= 60 min ({record['cpu']}, native bf16 {record['native_bf16']}, "
                     f"{record['commit']}) | "
                     f"{record['train_min']:.1f} min | {'met' if record['train_min'] <= 60 else 'missed'} |")
    return "\n".join(lines) + "\n"


def long_budget_section() -> str:
    """Each arm run to the long budget (``experiments.py long-budget``), the default first: its return at every 50k
    beside the 500k figures."""
    from zoo_scripts.experiments import CURRENT_ARMS

    data = _results("long_budget")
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
    return "\n".join(lines) + "\n"


def _latest_make_train_per_cpu() -> list[dict]:
    """The last timed `make train` of each CPU (``benchmarks/make_train.json`` holds them in the order they were timed)."""
    path = BENCH / "make_train.json"
    return list({record["cpu"]: record for record in (json.loads(path.read_text()) if path.exists() else [])}.values())


def make_train_section() -> str:
    """The latest timed `make train` of a fresh clone on each CPU (``time_make_train.py``): the machine, the wall time
    and the curve; the earlier ones stay in ``benchmarks/make_train.json``."""
    records = _latest_make_train_per_cpu()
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


def other_tasks_section() -> str:
    """The current arms on the tasks beyond the benchmark task (``sample-efficiency --env <task>``) and on profiles other
    than the CPU one, one row per task and arm, beside the paper's and the peers' figures at the same budget."""
    from zoo_scripts.experiments import BENCHMARK_TASK, CURRENT_ARMS, DEFAULT_PROFILES

    tasks = sorted(path for path in BENCH.glob("sample_efficiency_*.json") if path.stem != f"sample_efficiency_{BENCHMARK_TASK}")
    rows = []
    for path in tasks:
        data = json.loads(path.read_text())
        published = ", ".join(f"{name} {mean} ± {std}" for name, (mean, std) in {**data["paper"], **data["published"]}.items())
        task = data["task"] if data["profile"] in DEFAULT_PROFILES else f"{data['task']} ({data['profile']} profile)"
        for arm in (a for a in CURRENT_ARMS["sample_efficiency"] if a in data["results"]):
            row = data["results"][arm]
            rows.append(f"| {task} | {arm} | {len(row['seeds'])} | {_reached(row, data['env_steps'], ' (running)')} | "
                        f"{_score(row, data['env_steps'])} | {row['curve_mean']:.1f} | {published} |")
            published = ""  # once per task
    if not rows:
        return ""
    return "\n".join(["## Other tasks (`python zoo_scripts/experiments.py sample-efficiency --env <task>`)", "",
                      "| task | arm | seeds | reached | return at the end | curve mean | published |",
                      "| --- | --- | --- | --- | --- | --- | --- |", *rows]) + "\n"


def aggregate_section() -> str:
    """RoboKoop against contrastive-only over the tasks with results, normalised by DrQ's 100k figures
    (``zoo_scripts.aggregate``)."""
    from zoo_scripts import aggregate
    from zoo_scripts.experiments import PUBLISHED_100K

    results = aggregate.task_results(BENCH)
    if not results:
        return ""
    out = aggregate.aggregate(results)
    lines = ["## Across tasks (`python zoo_scripts/experiments.py report`)", ""]
    if out["tasks"]:
        lines += ["Returns at the budget divided by DrQ's published 100k figure per task (1.0 = DrQ's level) on "
                  f"{', '.join(out['tasks'])}, {out['runs_per_task']} run(s) of each task and arm; rliable's IQM and mean "
                  "with 95% stratified-bootstrap intervals.", "",
                  "| arm | IQM [95% CI] | mean [95% CI] |", "| --- | --- | --- |"]
        for arm in aggregate.ARMS:
            row = out[arm]
            lines.append(f"| {arm} | {row['iqm']:.2f} [{row['iqm_ci95'][0]:.2f}, {row['iqm_ci95'][1]:.2f}] | "
                         f"{row['mean']:.2f} [{row['mean_ci95'][0]:.2f}, {row['mean_ci95'][1]:.2f}] |")
        low, high = out["probability_of_improvement_ci95"]
        lines += ["", f"Probability that robokoop improves on contrastive-only: {out['probability_of_improvement']:.2f} "
                  f"[{low:.2f}, {high:.2f}].", ""]
    else:
        lines += ["No task has both arms at the budget yet.", ""]
    lines += ["| task | seeds of both arms at the budget | curve mean, robokoop - contrastive (paired, ± s.e.) | DrQ at 100k |",
              "| --- | --- | --- | --- |"]
    for task, row in out["per_task"].items():
        difference = "" if not row["seeds"] else f"{row['curve_mean_difference']:+.1f}" + (
            "" if row["standard_error"] is None else f" ± {row['standard_error']:.1f}")
        lines.append(f"| {task} | {len(row['seeds'])} | {difference} | {PUBLISHED_100K[task][aggregate.NORMALISER][0]} |")
    return "\n".join(lines) + "\n"


def write_benchmarks_md(out: Path | None = None) -> None:
    """Build the page from the committed result files and write it to ``out`` (default: the repository's BENCHMARKS.md),
    and the archive page of ablations to ``ARCHIVE_PAGE`` beside it."""
    from zoo_scripts.experiments import report_commands

    experiments = {name: data for name in ("sample_efficiency", "ladder", "init_ablation") if (data := _results(name))}
    pixels, ladder = experiments.get("sample_efficiency"), experiments.get("ladder")
    long_budget = _results("long_budget")
    parts = [HEADER, summary_section(pixels, ladder), targets_section(pixels, ladder, long_budget)]
    commands = report_commands()
    sections = [experiment_section(name, data, commands) for name, data in experiments.items()]
    parts += [current for current, _ in sections]
    parts += [other_tasks_section(), aggregate_section(), long_budget_section(), probe_section(), make_train_section(), compute_section(),
              eigenspectrum_section(), robustness_section(), retargeting_section(), OPEN_QUESTIONS,
              provenance_section({**experiments, **({"long_budget": long_budget} if long_budget else {})})]
    page = ROOT / "BENCHMARKS.md" if out is None else out
    page.write_text("\n".join(part for part in parts if part))
    archive = page.parent / ARCHIVE_PAGE
    archive.parent.mkdir(parents=True, exist_ok=True)
    archive.write_text("\n".join([ARCHIVE_HEADER, *(part for _, part in sections if part)]))


if __name__ == "__main__":
    write_benchmarks_md()
