"""Training the experiments' runs through the zoo's train command: one run, resumed from its checkpoint where one is
on disk and skipped where it finished, with where each part was trained recorded beside it; and a set of runs,
``jobs`` at a time on this machine or each as a task on an existing Ray cluster.

On Ray a worker trains its run in a scratch folder of its own (the repository reaches it as the task's working
directory) and sends back the run folder without its checkpoints, which the driver writes where a local run writes
it: the result files are those of a local run. A replay buffer is hundreds of MB, so a Ray run that stops part-way
starts again from its first step.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path

from zoo_scripts import paths
from zoo_scripts.registry import ACTION_REPEAT, env_id, load_entry, same_run, variant_config
from zoo_scripts.run_results import evaluations, experiment_runs, run_dir

#: The most environment steps between two checkpoints of a run, however far apart its evaluations are: an
#: interrupted run loses at most this much training.
CHECKPOINT_EVERY_ENV_STEPS = 10_000
#: The experiment whose final checkpoint of the same arm and seed a long-budget run starts from, where it is on disk.
LONG_BUDGET_SOURCE = "sample_efficiency"


def start_from_source_checkpoint(experiment: str, variant: str, seed: int, task: str, profile: str, agent_steps: int) -> bool:
    """Copy the final checkpoint of ``LONG_BUDGET_SOURCE``'s run of the same variant and seed into this run's checkpoint
    folder, for the zoo to resume from, if that run finished within ``agent_steps`` and this run has no checkpoint yet.

    Records the source in ``continued_from.json``; returns whether the run starts from it.
    """
    log = run_dir(experiment, variant, seed, task, profile)
    source_log = run_dir(LONG_BUDGET_SOURCE, variant, seed, task, profile)
    manifest_path = source_log / "checkpoints" / "latest.json"
    if (log / "checkpoints" / "latest.json").exists() or not manifest_path.exists():
        return False
    manifest = json.loads(manifest_path.read_text())
    done = evaluations(LONG_BUDGET_SOURCE, variant, seed, task, profile)
    if manifest["num_timesteps"] > agent_steps or done is None or done["timesteps"].max() < manifest["num_timesteps"]:
        return False
    (log / "checkpoints").mkdir(parents=True, exist_ok=True)
    for key in ("model", "replay_buffer", "training_state"):
        shutil.copy2(source_log / "checkpoints" / manifest[key], log / "checkpoints" / manifest[key])
    (log / "continued_from.json").write_text(json.dumps({"experiment": LONG_BUDGET_SOURCE, "variant": variant, "seed": seed,
                                                          "agent_steps": manifest["num_timesteps"]}, indent=1))
    shutil.copy2(manifest_path, log / "checkpoints" / "latest.json")  # last: a copy cut short leaves no manifest
    return True


#: Where a run's folder keeps the earlier parts it can no longer continue, one numbered folder each (out of git).
SET_ASIDE = "restarted"


def set_aside_earlier_part(log: Path) -> Path | None:
    """Move what earlier parts of a run left in its folder (zoo folders, TensorBoard logs, ``train.log``, provenance)
    into ``<run>/restarted/<k>/``, and return that folder; None where the folder holds nothing of the kind.

    For a run that starts again from its first step: its checkpoint is gone (another machine, a fresh clone of a run
    committed part-way) or it trained elsewhere from scratch (a Ray task). Left in place, the earlier part's
    evaluations and training time would be joined with those of the new trajectory as if they were one run's.
    """
    earlier = sorted(p for p in log.iterdir() if p.name not in ("checkpoints", SET_ASIDE)) if log.exists() else []
    if not earlier:
        return None
    aside = log / SET_ASIDE / str(len(list((log / SET_ASIDE).glob("*"))) + 1)  # glob of a missing folder: nothing
    aside.mkdir(parents=True)
    for path in earlier:
        shutil.move(path, aside / path.name)
    return aside


def finished(experiment: str, variant: str, seed: int, task: str, profile: str, env_steps: int) -> bool:
    """Whether the run has an evaluation at ``env_steps`` (its budget) or later."""
    done = evaluations(experiment, variant, seed, task, profile)
    return done is not None and done["timesteps"].max() >= env_steps // ACTION_REPEAT[task]


def train(experiment: str, variant: str, task: str, seed: int, env_steps: int, profile: str, eval_every_env_steps: int,
          eval_episodes: int, threads: int = -1) -> None:
    """Train one run through the zoo unless it already finished; an arm that another run stands for (``same_run``)
    trains (or resumes) that run."""
    if other := same_run(experiment, variant, task):
        print(f"[same run] {experiment}/{variant} is {'/'.join(other)}")
        return train(*other, task, seed, env_steps, profile, eval_every_env_steps, eval_episodes, threads)
    repeat = ACTION_REPEAT[task]
    agent_steps = env_steps // repeat
    if finished(experiment, variant, seed, task, profile, env_steps):
        print(f"[skip] {experiment}/{variant}/seed{seed}: finished")
        return
    algo, config = variant_config(variant, task, profile, experiment_runs(experiment, task, profile) / "configs")
    log = run_dir(experiment, variant, seed, task, profile)
    log.mkdir(parents=True, exist_ok=True)
    if not (log / "checkpoints" / "latest.json").exists() and (aside := set_aside_earlier_part(log)):
        print(f"[restart] {experiment}/{variant}/seed{seed} has no checkpoint to resume from: it trains from its first "
              f"step, and its earlier part is set aside in {paths.shown(aside)}", flush=True)
    if experiment == "long_budget" and start_from_source_checkpoint(experiment, variant, seed, task, profile, agent_steps):
        print(f"[continue] {experiment}/{variant}/seed{seed} from {LONG_BUDGET_SOURCE}'s final checkpoint", flush=True)
    # run from the repository root with relative paths, so the logs and configs the zoo writes name no machine's folders
    # (a run outside the repository, as in the tests, keeps its absolute paths)
    cmd = ["python", "zoo_scripts/train.py", "--algo", algo, "--env", env_id(task, profile), "-conf", paths.shown(config),
           "-n", str(agent_steps), "--seed", str(seed), "-f", paths.shown(log), "--eval-freq", str(eval_every_env_steps // repeat),
           "--eval-episodes", str(eval_episodes), "-tb", paths.shown(log / "tb"), "--num-threads", str(threads),
           "--checkpoint-dir", paths.shown(log / "checkpoints"),
           "--checkpoint-freq", str(min(eval_every_env_steps, CHECKPOINT_EVERY_ENV_STEPS) // repeat)]
    print("[train]", " ".join(cmd), flush=True)
    record_provenance(log, threads, load_entry(config, task, profile).get("bf16", False))
    with open(log / "train.log", "a") as out:  # an interrupted run resumes exactly from its last checkpoint
        # this Python, relative where it lies inside the repository: the zoo writes its command line into command.txt
        subprocess.run([paths.shown(Path(sys.executable)), *cmd[1:]], check=True, stdout=out, stderr=subprocess.STDOUT, cwd=paths.ROOT)


def current_commit(repository: Path = paths.ROOT) -> str | None:
    """The short hash of ``repository``'s HEAD, None outside a git checkout."""
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repository, capture_output=True, text=True)
    return out.stdout.strip() or None


def record_provenance(log: Path, threads: int, bf16: bool | str = False) -> None:
    """Append to ``<run>/provenance.json`` where this part of the run is trained: commit, CPU, whether it has native
    bf16, the precision the run's ``bf16`` setting gives on it, torch, threads and the machine's load when it starts
    (a resumed run adds one entry per part)."""
    import os

    import torch as th

    from sb3_robokoop.precision import cpu_has_native_bf16, cpu_model_name, resolve_bf16

    path = log / "provenance.json"
    parts = json.loads(path.read_text()) if path.exists() else []
    parts.append({"commit": current_commit(), "cpu": cpu_model_name(), "native_bf16": cpu_has_native_bf16()[0],
                  "bf16": resolve_bf16(bf16, th.device("cpu"))[0],
                  "torch": th.__version__, "threads": threads, "load_1min": round(os.getloadavg()[0], 1)})
    path.write_text(json.dumps(parts, indent=1))




@dataclass(frozen=True)
class Run:
    """One run of an experiment: an arm (``variant``) and seed on a task and profile, to a budget in environment
    steps, evaluated every ``eval_every_env_steps`` over ``eval_episodes`` episodes, at ``threads`` torch threads."""

    experiment: str
    variant: str
    task: str
    seed: int
    env_steps: int
    profile: str
    eval_every_env_steps: int
    eval_episodes: int
    threads: int = 1

    @property
    def name(self) -> str:
        return f"{self.experiment}/{self.variant}/seed{self.seed}"

    def train(self) -> None:
        train(**asdict(self))

    def finished(self) -> bool:
        return finished(self.experiment, self.variant, self.seed, self.task, self.profile, self.env_steps)


def planned_runs(experiment: str, variants: list[str], seeds: list[int], **protocol) -> list[Run]:
    """The runs of ``variants`` x ``seeds`` (seed by seed), each arm that another run stands for (``same_run``) as that
    run, and each run once."""
    runs = []
    for seed in seeds:
        for variant in variants:
            run = Run(*(same_run(experiment, variant, protocol["task"]) or (experiment, variant)), seed=seed, **protocol)
            if run not in runs:
                runs.append(run)
    return runs


def train_runs(runs: list[Run], jobs: int = 1, ray_address: str | None = None,
               on_finished: Callable[[Run], None] = lambda run: None) -> None:
    """Train ``runs``: ``jobs`` at a time on this machine (each a zoo process), or each as a task of the Ray cluster
    at ``ray_address`` (``"auto"``: the one this machine belongs to). ``on_finished`` is called here, one run at a
    time, as each run ends, and once for the runs that had finished before. A run that fails does not stop the
    others; the failures are raised together at the end.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    pending = [run for run in runs if not run.finished()]
    done = [run for run in runs if run not in pending]
    for run in done:
        print(f"[skip] {run.name}: finished")
    if done:  # published once for all of them: each publication redraws every figure
        on_finished(done[-1])
    failures = []
    if ray_address is not None:
        failures = _train_on_ray(pending, ray_address, on_finished)
    else:
        with ThreadPoolExecutor(max_workers=jobs) as pool:  # threads: each run is a process of its own
            running = {pool.submit(run.train): run for run in pending}
            while running:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    run = running.pop(future)
                    if future.exception() is not None:
                        failures.append(f"{run.name}: {future.exception()}")
                    else:
                        on_finished(run)
    if failures:
        raise RuntimeError("runs failed:\n" + "\n".join(failures))


#: What the repository sends to a Ray worker as the task's working directory: not the runs, the venv or git.
RAY_WORKING_DIR_EXCLUDES = [".git", ".venv", "benchmarks/runs", "logs", "runs", "checkpoints", "**/__pycache__"]


def _train_on_ray(runs: list[Run], ray_address: str, on_finished: Callable[[Run], None]) -> list[str]:
    import ray

    ray.init(address=ray_address, runtime_env={"working_dir": str(paths.ROOT), "excludes": RAY_WORKING_DIR_EXCLUDES},
             log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(train_in_scratch_folder)
        running = {remote.remote(run): run for run in runs}
        failures = []
        while running:
            [ref], _ = ray.wait(list(running), num_returns=1)
            run = running.pop(ref)
            try:
                archive = ray.get(ref)
            except Exception as error:  # the task's error, raised again here
                failures.append(f"{run.name}: {error}")
                continue
            unpack_run(run, archive)
            on_finished(run)
        return failures
    finally:
        ray.shutdown()


def train_in_scratch_folder(run: Run) -> bytes:
    """Train ``run`` with a scratch folder as the runs' root and return its run folder, without checkpoints, as a
    gzipped tar: what a Ray worker does."""
    with tempfile.TemporaryDirectory() as scratch:
        paths.RUNS = Path(scratch)
        run.train()
        folder = run_dir(run.experiment, run.variant, run.seed, run.task, run.profile)
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w:gz") as archive:
            archive.add(folder, arcname=".", filter=lambda member: None if "/checkpoints" in member.name else member)
        return buffer.getvalue()


def unpack_run(run: Run, archive: bytes) -> None:
    """Write a run folder sent back by ``train_in_scratch_folder`` where a local run writes it, with the experiment's
    config as a local run writes it."""
    variant_config(run.variant, run.task, run.profile, experiment_runs(run.experiment, run.task, run.profile) / "configs")
    folder = run_dir(run.experiment, run.variant, run.seed, run.task, run.profile)
    folder.mkdir(parents=True, exist_ok=True)
    set_aside_earlier_part(folder)  # the Ray task trained from its first step: what was here is another trajectory
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as files:
        files.extractall(folder, filter="data")
