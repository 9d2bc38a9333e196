"""The experiment runner: runs side by side (``--jobs``), on a Ray cluster (``--ray-address``), and the harness's
module structure (one-way imports, no module over about 400 lines)."""

import ast
import secrets
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from tests.helpers import skip_unless_ci  # noqa: E402
from zoo_scripts import experiments, paths, run_results, runner  # noqa: E402

#: The experiment harness: the CLI and the modules it is built from.
HARNESS = ("experiments", "paths", "registry", "runner", "run_results", "run_statistics", "model_evaluation", "aggregate",
           "benchmarks_md", "report_cells", "report_sections")


def _zoo_script_imports(module: str) -> set[str]:
    """The ``zoo_scripts`` modules ``module`` imports, at its top or inside a function."""
    tree = ast.parse((ROOT / "zoo_scripts" / f"{module}.py").read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "zoo_scripts":
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("zoo_scripts."):
            found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found |= {alias.name.split(".")[1] for alias in node.names if alias.name.startswith("zoo_scripts.")}
    return found


def test_the_harness_imports_one_way_and_nothing_imports_the_cli():
    modules = sorted(path.stem for path in (ROOT / "zoo_scripts").glob("*.py") if path.stem != "__init__")
    graph = {module: _zoo_script_imports(module) for module in modules}
    assert all("experiments" not in imported for imported in graph.values())
    state = {}

    def visit(module, trail):  # depth-first: a module met again on the current trail closes a circle
        if state.get(module) == "open":
            raise AssertionError(f"import circle: {' -> '.join([*trail, module])}")
        if state.get(module) != "done":
            state[module] = "open"
            for imported in graph.get(module, ()):
                visit(imported, [*trail, module])
            state[module] = "done"

    for module in modules:
        visit(module, [])


def test_the_circle_check_finds_a_circle(monkeypatch):
    """The check above, fed a graph in which the report imports the registry and the registry the report, fails."""
    real = _zoo_script_imports
    monkeypatch.setitem(globals(), "_zoo_script_imports",
                        lambda module: real(module) | ({"benchmarks_md"} if module == "registry" else set()))
    with pytest.raises(AssertionError, match="import circle"):
        test_the_harness_imports_one_way_and_nothing_imports_the_cli()


@pytest.mark.parametrize("module", HARNESS)
def test_no_harness_module_is_over_400_lines(module):
    assert len((ROOT / "zoo_scripts" / f"{module}.py").read_text().splitlines()) <= 400


def _protocol(**changes):
    return {"task": "cartpole-swingup", "env_steps": 1600, "profile": "state", "eval_every_env_steps": 800,
            "eval_episodes": 1, "threads": 1, **changes}


def test_planned_runs_train_an_arm_another_run_stands_for_once():
    runs = runner.planned_runs("sample_efficiency", ["robokoop", "strides-2211-n-step-3-self-predictive", "sac"], [0, 1],
                               **_protocol(profile="cpu"))
    assert [(run.variant, run.seed) for run in runs] == [("strides-2211-n-step-3-self-predictive", 0), ("sac", 0),
                                                         ("strides-2211-n-step-3-self-predictive", 1), ("sac", 1)]


def test_jobs_train_that_many_runs_at_a_time_and_publish_each_here(tmp_path, monkeypatch):
    """Four runs at --jobs 2: two train at once, never three; each finished run is published on the calling thread;
    a failed run does not stop the others and is named in the error raised at the end."""
    monkeypatch.setattr(paths, "RUNS", tmp_path)
    lock, running, peak, published = threading.Lock(), [0], [0], []

    def fake_train(run):
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        time.sleep(0.2)
        with lock:
            running[0] -= 1
        if run.seed == 2:
            raise subprocess.CalledProcessError(1, "train.py")

    monkeypatch.setattr(runner.Run, "train", fake_train)
    runs = runner.planned_runs("ladder", ["sac"], [0, 1, 2, 3], **_protocol())
    caller = threading.get_ident()
    with pytest.raises(RuntimeError, match="ladder/sac/seed2"):
        runner.train_runs(runs, jobs=2, on_finished=lambda run: published.append((run.seed, threading.get_ident())))
    assert peak[0] == 2
    assert sorted(published) == [(0, caller), (1, caller), (3, caller)]
    with pytest.raises(ValueError, match="jobs"):
        runner.train_runs(runs, jobs=0)


def test_the_cli_gives_each_of_several_jobs_one_thread(tmp_path, monkeypatch):
    seen = {}
    monkeypatch.setattr(runner, "train_runs", lambda runs, jobs, ray_address, on_finished: seen.update(runs=runs, jobs=jobs))
    experiments.main(["ladder", "--variants", "sac", "robokoop", "--seeds", "0", "--jobs", "2"])
    assert seen["jobs"] == 2 and {run.threads for run in seen["runs"]} == {1}
    experiments.main(["ladder", "--variants", "sac", "--seeds", "0"])
    assert {run.threads for run in seen["runs"]} == {-1}
    with pytest.raises(SystemExit):
        experiments.main(["ladder", "--jobs", "0"])


def _run_files(runs_root: Path) -> dict[str, dict]:
    """Each run's evaluations and the experiment's published curves under ``runs_root``."""
    out = {}
    for npz in sorted(runs_root.glob("ladder/*/seed*/*/*/evaluations.npz")):
        data = np.load(npz)
        out[str(npz.relative_to(runs_root))] = {"timesteps": data["timesteps"].tolist(), "results": data["results"].tolist()}
    return out


@pytest.fixture
def ray_cluster(tmp_path, monkeypatch):
    """A one-node Ray cluster started as a user starts one (``ray start --head``, with Ray's token authentication and
    a token of its own), stopped afterwards."""
    try:
        import ray
    except ImportError:
        skip_unless_ci("Ray is not installed (the 'ray' extra)")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    token = tmp_path / "ray_auth_token"
    token.write_text(secrets.token_hex(32))
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))  # the cluster's processes and this driver read the same token
    ray = str(Path(sys.executable).parent / "ray")
    subprocess.run([ray, "start", "--head", f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
                    "--disable-usage-stats"], check=True, capture_output=True)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([ray, "stop", "--force"], capture_output=True)


def test_runs_on_ray_write_the_result_files_of_local_runs(tmp_path, monkeypatch, ray_cluster):
    """Two tiny state runs (RoboKoop and SB3 SAC, 200 agent steps, evaluated twice), trained locally at --jobs 2 and
    as Ray tasks of a cluster: the same evaluation files, the same published curves, and no checkpoint copied back."""
    import argparse

    monkeypatch.setattr(run_results, "random_action_return", lambda task, episodes: {"mean": 1.0, "std": 0.0})
    monkeypatch.setattr(run_results, "plot_curves", lambda *a, **k: None)
    runs = runner.planned_runs("ladder", ["robokoop", "sac"], [0], **_protocol())
    args = argparse.Namespace(env="cartpole-swingup", profile="state", env_steps=1600, eval_every=800, eval_episodes=1,
                              seeds=[0])
    published = {}
    for route, options in (("local", {"jobs": 2}), ("ray", {"ray_address": ray_cluster})):
        monkeypatch.setattr(paths, "RUNS", tmp_path / route / "runs")
        monkeypatch.setattr(paths, "BENCH", tmp_path / route)
        runner.train_runs(runs, **options)
        published[route] = run_results.collect("ladder", ["robokoop", "sac"], [0], "cartpole-swingup", "state")
        experiments.summarise("ladder", ["robokoop", "sac"], args)
    local, on_ray = _run_files(tmp_path / "local" / "runs"), _run_files(tmp_path / "ray" / "runs")
    assert len(local) == 2 and local == on_ray
    assert published["local"] == published["ray"] and published["ray"]["sac"]["final_env_steps"] == [1600]
    assert not list((tmp_path / "ray" / "runs").glob("**/checkpoints/*"))
    assert (tmp_path / "ray" / "runs" / "ladder" / "configs").exists()


def test_runs_finished_before_are_published_once_and_not_trained(monkeypatch):
    trained, published = [], []
    monkeypatch.setattr(runner.Run, "finished", lambda run: run.seed < 2)
    monkeypatch.setattr(runner.Run, "train", lambda run: trained.append(run.seed))
    runner.train_runs(runner.planned_runs("ladder", ["sac"], [0, 1, 2], **_protocol()), jobs=2,
                      on_finished=lambda run: published.append(run.seed))
    assert trained == [2] and sorted(published) == [1, 2]  # the two finished ones once, then the one trained
