"""Time a fresh clone's ``make setup`` and ``make train`` on this machine and record the result.

    python zoo_scripts/time_make_train.py                     # clone HEAD into a temporary folder, time both
    python zoo_scripts/time_make_train.py --log train.log --train-s 4004 --setup-s 74   # a run timed by hand

``make train`` is the newcomer's first command: RoboKoop on pixel cartpole-swingup with the CPU profile for
100k environment steps, evaluated every 10k. Its wall time depends mostly on whether the CPU computes bf16
natively (the profile then runs in bf16, otherwise in fp32), so each record names the CPU. Records go to
``benchmarks/make_train.json`` (one per CPU and commit; a new one replaces the old); BENCHMARKS.md shows them.
Run it on an otherwise idle machine: the wall time is the measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from zoo_scripts import registry, runner  # noqa: E402

RECORDS = ROOT / "benchmarks" / "make_train.json"
#: SB3's EvalCallback line, printed by the zoo at each evaluation.
EVAL_LINE = re.compile(r"Eval num_timesteps=(\d+), episode_reward=(-?[\d.]+) \+/- ([\d.]+)")
#: The action repeat of `make train`'s task: the evaluations are printed in agent steps.
ACTION_REPEAT = registry.ACTION_REPEAT["cartpole-swingup"]


def parse_evaluations(log_text: str) -> list[dict]:
    """Each evaluation ``make train`` printed, as environment steps and the mean and std of the episodes' returns."""
    return [{"env_steps": int(steps) * ACTION_REPEAT, "mean": float(mean), "std": float(std)}
            for steps, mean, std in EVAL_LINE.findall(log_text)]


def build_record(log_text: str, setup_s: float | None, train_s: float, load_1min: float, commit: str | None) -> dict:
    """One timing: the machine, the wall times, the evaluations, their last value and their mean (the curve's area)."""
    import torch as th

    from sb3_robokoop.precision import cpu_has_native_bf16, cpu_model_name

    evaluations = parse_evaluations(log_text)
    if not evaluations:
        raise ValueError("the log holds no 'Eval num_timesteps=...' line: pass the output of `make train`")
    seed = re.search(r"^Seed: (\d+)", log_text, re.MULTILINE)
    return {"cpu": cpu_model_name(), "cores": os.cpu_count(), "native_bf16": cpu_has_native_bf16()[0], "torch": th.__version__,
            "commit": commit, "load_1min_at_start": load_1min, "setup_s": setup_s, "train_s": round(train_s, 1),
            "train_min": round(train_s / 60, 1), "seed": int(seed.group(1)) if seed else None,
            "evaluations": evaluations, "final": evaluations[-1]["mean"],
            "curve_mean": round(sum(e["mean"] for e in evaluations) / len(evaluations), 1)}


def add_record(record: dict, path: Path = RECORDS) -> list[dict]:
    """Add ``record`` to the records in ``path``, replacing an earlier one of the same CPU and commit."""
    records = json.loads(path.read_text()) if path.exists() else []
    records = [r for r in records if (r["cpu"], r["commit"]) != (record["cpu"], record["commit"])] + [record]
    path.write_text(json.dumps(records, indent=1) + "\n")
    return records


def _timed(command: list[str], cwd: Path, log: Path) -> float:
    start = time.perf_counter()
    with open(log, "a") as out:
        subprocess.run(command, cwd=cwd, check=True, stdout=out, stderr=subprocess.STDOUT)
    return time.perf_counter() - start


def time_fresh_clone() -> dict:
    """Clone HEAD, then time ``make setup`` and ``make train`` in the clone; the log is kept beside the clone."""
    work = Path(tempfile.mkdtemp(prefix="robokoop-make-train-"))
    clone, log = work / "sb3-robokoop", work / "make_train.log"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    load = round(os.getloadavg()[0], 1)
    setup_s = _timed(["make", "setup"], clone, log)
    train_s = _timed(["make", "train"], clone, log)
    print(f"log: {log}")
    return build_record(log.read_text(errors="replace"), round(setup_s, 1), train_s, load, runner.current_commit(clone))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--log", type=Path, help="record this output of a `make train` timed by hand instead of running one")
    parser.add_argument("--train-s", type=float, help="with --log: the wall seconds `make train` took")
    parser.add_argument("--setup-s", type=float, help="with --log: the wall seconds `make setup` took, if timed")
    parser.add_argument("--load", type=float, help="with --log: the 1-minute load when it started")
    parser.add_argument("--commit", help="with --log: the commit it ran (default: this checkout's)")
    args = parser.parse_args()
    if args.log is None:
        record = time_fresh_clone()
    else:
        if args.train_s is None or args.train_s <= 0:
            parser.error("--log needs --train-s, the positive wall seconds of `make train`")
        record = build_record(args.log.read_text(errors="replace"), args.setup_s, args.train_s, args.load,
                              args.commit or runner.current_commit())
    add_record(record)
    print(json.dumps({k: v for k, v in record.items() if k != "evaluations"}, indent=1))


if __name__ == "__main__":
    main()
