"""The repository's files: no build machine's paths, no narrative of the work, figures that agree with their results."""

import json
import re
import subprocess

import numpy as np
import pytest

from tests.helpers import ROOT

#: An absolute work, temp or home folder of some machine (``/work/<x>``, ``/tmp/<x>``, ``/home/<x>``, ``/root/<x>``),
#: not a part of a longer relative path or URL.
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:w" r"ork|t" r"mp|h" r"ome|r" r"oot)/[\w.-]")
#: How the work went, rather than what the software does.
NARRATIVE = re.compile(r"\b(?:[Tt]his|[Ll]ast|[Ee]arlier|[Pp]revious) stop\b|\b\d+(?:st|nd|rd|th) stop\b")


#: Files whose fixtures must hold such strings: this test's own examples of what the patterns find.
FIXTURES = {"tests/test_repository.py"}


def _tracked_text_files():
    names = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    for name in filter(None, names):
        if name.decode() in FIXTURES:
            continue
        path = ROOT / name.decode()
        if path.is_symlink() or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" not in data[:8192]:
            yield path, data.decode("utf-8", errors="replace")


def test_no_tracked_text_names_a_machine_path_or_narrates_the_work():
    hits = [f"{path.relative_to(ROOT)}:{text[:m.start()].count(chr(10)) + 1}: {m.group(0)}"
            for path, text in _tracked_text_files() for pattern in (MACHINE_PATH, NARRATIVE) for m in pattern.finditer(text)]
    assert not hits, "\n".join(hits[:20])


@pytest.mark.parametrize("text,found", [("cd /work/main && make", True), ("python /tmp/x.py", True), ("/home/u/", True),
                                        ("see /root/.cache", True), ("benchmarks/runs/x/seed0", False),
                                        ("https://example.org/tmp/x", False), ("a/tmp/b", False),
                                        ("noted in this stop", True), ("the 8th stop", True), ("a stop at 50k", False)])
def test_the_patterns_find_what_they_are_for(text, found):
    assert bool(MACHINE_PATH.search(text) or NARRATIVE.search(text)) == found


def test_documents_keep_their_size_and_hyperparams_has_one_source():
    assert (ROOT / "README.md").stat().st_size <= 12 * 1024
    assert (ROOT / "BENCHMARKS.md").stat().st_size <= 25 * 1024
    for name in ("CHANGELOG.md", "LICENSE", "CITATION.cff"):
        assert (ROOT / name).is_file()
    top, package = ROOT / "hyperparams", ROOT / "sb3_robokoop" / "hyperparams"
    assert top.resolve() == package.resolve() and (package / "robokoop_cpu.yml").is_file()


def _duplicate_keys(text: str) -> list[str]:
    """Keys written twice in one mapping of a YAML text: PyYAML keeps the last silently, so a reader sees one value
    and the loader uses another. A merge key (``<<``) is not a duplicate: an entry's own keys override the merged ones."""
    import yaml

    found = []

    def walk(node):
        if isinstance(node, yaml.MappingNode):
            keys = [key.value for key, _ in node.value if key.value != "<<"]
            found.extend(sorted({key for key in keys if keys.count(key) > 1}))
            for _, value in node.value:
                walk(value)
        elif isinstance(node, yaml.SequenceNode):
            for value in node.value:
                walk(value)

    for document in yaml.compose_all(text, Loader=yaml.SafeLoader):
        walk(document)
    return found


def test_no_hyperparameter_file_sets_a_key_twice():
    assert _duplicate_keys("a: &x {b: 1}\nc:\n  <<: *x\n  b: 2\n  d: 3\n") == []
    assert _duplicate_keys("c:\n  b: 2\n  b: 3\n") == ["b"]
    for path in sorted((ROOT / "sb3_robokoop" / "hyperparams").glob("*.yml")):
        assert _duplicate_keys(path.read_text()) == [], path.name


def _results(experiment: str, task: str = "cartpole-swingup") -> dict:
    path = ROOT / "benchmarks" / f"{experiment}_{task}.json"
    return json.loads(path.read_text())["results"] if path.exists() else {}


#: The README's arms in backticks and the result-file arm each stands for.
README_ARMS = {"robokoop": "robokoop", "contrastive": "contrastive", "sac": "sac",
               "self_predictive=False": "strides-2211-n-step-3", "spr-mlp": "spr-mlp"}


def _quoted(row: dict | None) -> str:
    """How the README quotes an arm: mean ± population std over the seeds that reached 100k, and their count."""
    from zoo_scripts.report_cells import finals

    finished = finals(row, 100_000)[0] if row else []
    if not finished:
        return "-"
    return (f"{np.mean(finished):.1f} ± {np.std(finished):.1f} ({len(finished)})" if len(finished) > 1
            else f"{finished[0]:.1f} (1)")


def test_readme_results_agree_with_the_result_files():
    """The README's five-task table against its sources: each arm's cell is its task's result file (the seeds that
    reached 100k: mean, population std, count; "-" where none has), each published cell the figure experiments.py
    holds for that paper; the cartpole line beside it quotes its arms' files and the random-returns file."""
    from zoo_scripts import registry

    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Results at a glance"):].split("\n## ")[0]
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in section.splitlines()
            if line.startswith("| ") and not line.startswith(("| task", "| ---"))]
    assert [row[0] for row in rows] == list(registry.PAPER_100K)
    for task, robokoop, contrastive, paper, curl, drq in rows:
        results = _results("sample_efficiency", task)
        assert robokoop == _quoted(results.get("robokoop")), task
        assert contrastive == _quoted(results.get("contrastive")), task
        assert float(paper) == registry.PAPER_100K[task]["RoboKoop (paper)"][0], task
        assert float(curl) == registry.PAPER_100K[task]["CURL (paper)"][0], task
        assert float(drq) == registry.PUBLISHED_100K[task]["DrQ (its paper)"][0], task
    line = section[section.index("On cartpole, beside them"):]
    pixels, states = " ".join(line.split()).split("from states")
    quoted = r"\(`([^`]+)`\) ([\d.]+(?: ± [\d.]+)? \(\d+\))"
    pixel_arms, state_arms = re.findall(quoted, pixels), re.findall(quoted, states)
    assert [arm for arm, _ in pixel_arms] == ["self_predictive=False", "spr-mlp", "sac"]
    assert [arm for arm, _ in state_arms] == ["robokoop", "sac"]
    for experiment, arms in (("sample_efficiency", pixel_arms), ("ladder", state_arms)):
        for arm, cell in arms:
            assert cell == _quoted(_results(experiment)[README_ARMS[arm]]), (experiment, arm)
    random = json.loads((ROOT / "benchmarks" / "random_returns.json").read_text())["cartpole-swingup/10"]
    assert f"random actions {random['mean']:.1f}" in pixels


def test_benchmarks_summary_agrees_with_the_result_files():
    """The summary table of BENCHMARKS.md against the JSON files (a stale page fails)."""
    text = (ROOT / "BENCHMARKS.md").read_text()
    summary = text[text.index("## Summary"):text.index("## Targets")]
    for label, experiment, arms in (("pixels, CPU profile", "sample_efficiency", ("robokoop", "contrastive", "sac")),
                                    ("states", "ladder", ("robokoop", "sac"))):
        for arm in arms:
            row = _results(experiment)[arm]
            score = f"{row['final_mean']:.1f} ± {row['final_std']:.1f}" if len(row["seeds"]) > 1 else f"{row['final_mean']:.1f} (1 seed)"
            assert f"| {label} | {arm} | {len(row['seeds'])} | {score} |" in summary, (label, arm)


def test_a_missing_precondition_skips_here_and_fails_under_ci(monkeypatch):
    from tests.helpers import skip_unless_ci

    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match=r"no server.*CI=true"):
        skip_unless_ci("no server")
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="no server"):
        skip_unless_ci("no server")


def _commits_masked(page: str) -> str:
    """The archive page with the provenance table's "last commit" cells blanked: they name commits of the checkout."""
    head, _, provenance = page.partition("## Provenance")
    rows = [re.sub(r"^(\|[^|]*\|[^|]*\|)[^|]*\|", r"\1 <commit> |", line) if line.startswith("| ") else line
            for line in provenance.splitlines()]
    return head + "## Provenance" + "\n".join(rows)


def test_benchmarks_md_is_what_the_report_builds_from_the_committed_results(tmp_path):
    """`experiments.py report` rebuilt into a temporary folder gives the committed page and the committed archive page,
    its provenance's commit cells aside: a result file changed without the pages, or a page edited by hand, fails."""
    from zoo_scripts.benchmarks_md import ARCHIVE_PAGE, write_benchmarks_md

    rebuilt = tmp_path / "BENCHMARKS.md"
    write_benchmarks_md(rebuilt)
    assert rebuilt.read_text() == (ROOT / "BENCHMARKS.md").read_text()
    committed = (ROOT / ARCHIVE_PAGE).read_text()
    assert "## Provenance" in committed
    assert _commits_masked((tmp_path / ARCHIVE_PAGE).read_text()) == _commits_masked(committed)


def test_a_score_averages_only_the_seeds_that_reached_the_budget():
    """Two seeds at 100k and one stopped at 60k: the score is the two's mean ± population std (by hand: 675.0 ± 25.0),
    the stopped seed shown apart with the steps it reached; with none at the budget, only the stopped ones."""
    from zoo_scripts.report_cells import iqm_cell, score

    def curve(steps, last):
        return {"env_steps": [10_000, steps], "mean_return": [50.0, last]}

    row = {"seeds": [0, 1, 2], "curves": [curve(100_000, 700.0), curve(100_000, 650.0), curve(60_000, 400.0)]}
    assert score(row, 100_000) == "675.0 ± 25.0; stopped: 400.0 at 60k"
    assert iqm_cell(row, 100_000).startswith("675.0")
    assert score({"seeds": [2], "curves": [curve(60_000, 400.0)]}, 100_000) == "stopped: 400.0 at 60k"
    assert score({"seeds": [0], "curves": [curve(100_000, 700.0)]}, 100_000) == "700.0 (1 seed)"


def test_every_figure_is_linked_from_a_page():
    pages = "\n".join(path.read_text() for path in [ROOT / "README.md", ROOT / "BENCHMARKS.md", *(ROOT / "docs").glob("*.md")])
    unlinked = [path.name for path in sorted((ROOT / "benchmarks").glob("*.png")) if f"benchmarks/{path.name})" not in pages]
    assert unlinked == []


#: A markdown link to a page of this repository: its target file and its anchor, if any (not a URL, not a mail address).
LOCAL_LINK = re.compile(r"\]\((?!https?:|mailto:)([^)#\s]*)(?:#([^)\s]+))?\)")


def github_anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives a page's headings: each heading's (``_anchor``, the report's own), a repeated one
    numbered -1, -2, ..."""
    from zoo_scripts.benchmarks_md import _anchor

    anchors, seen = set(), {}
    in_code = False
    for line in markdown.splitlines():
        if line.startswith("```"):
            in_code = not in_code
        if in_code or not re.match(r"#{1,6} ", line):
            continue
        slug = _anchor(line)
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchors.add(slug if count == 0 else f"{slug}-{count}")
    return anchors


def test_github_anchors_follow_githubs_rules():
    page = "# Benchmarks\n## Sample efficiency: cartpole-swingup\n## `make train` (`python x.py`)\n## Sample efficiency: cartpole-swingup\n"
    assert github_anchors(page) == {"benchmarks", "sample-efficiency-cartpole-swingup", "make-train-python-xpy",
                                    "sample-efficiency-cartpole-swingup-1"}


def test_every_link_between_pages_finds_its_file_and_heading():
    """A relative link in a tracked markdown page names a file that exists and, after '#', a heading of that page."""
    pages = [path for path, _ in _tracked_text_files() if path.suffix == ".md"]
    broken = []
    for page in pages:
        for target, anchor in LOCAL_LINK.findall(page.read_text()):
            path = (page.parent / target).resolve() if target else page
            if not path.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
            elif anchor and path.suffix == ".md" and anchor not in github_anchors(path.read_text()):
                broken.append(f"{page.relative_to(ROOT)}: {target}#{anchor}")
    assert broken == []
