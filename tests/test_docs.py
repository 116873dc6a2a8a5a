"""The documentation cannot drift from the measurements, and its links lead somewhere.

docs/RESULTS.md must print each task's `bench.run` summary exactly as the bench prints it from
docs/results/results.json, and hold the key figures (successes per seed, beta sweep rates)
computed here from the JSON independently. The README's figures must be among RESULTS.md's.
Every relative link and image in README.md and docs/RESULTS.md must name an existing file, and
an anchor must name a heading of the file it points into. No training, no env.
"""

from __future__ import annotations

import importlib
import json
import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS_MD = ROOT / "docs" / "RESULTS.md"
RESULTS_JSON = ROOT / "docs" / "results" / "results.json"
DOCS = (README, RESULTS_MD)

FENCE = re.compile(r"^```.*?^```[^\n]*$", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`]+`")  # a code span may continue on the next line
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)


def _results() -> dict[str, Any]:
    return json.loads(RESULTS_JSON.read_text())["tasks"]


def _fenced_blocks(text: str) -> list[str]:
    """The contents of every ``` block, without the fence lines."""
    return ["\n".join(block.split("\n")[1:-1]) for block in FENCE.findall(text)]


def _prose(text: str) -> str:
    """The text without code blocks, with each inline code span replaced by its content's placeholder."""
    return INLINE_CODE.sub("code", FENCE.sub("", text))


def _summary_function():
    """bench's summary(results) -> str, from whichever bench module defines it."""
    for path in sorted((ROOT / "bench").glob("*.py")):
        if re.search(r"^def summary\(", path.read_text(), re.M):
            return importlib.import_module(f"bench.{path.stem}").summary
    pytest.fail("no bench module defines summary(results); the printed blocks in docs/RESULTS.md cannot be checked")


def _per_seed(method: dict[str, Any]) -> list[dict[str, Any]]:
    return method.get("seeds", [method])


def _counts(method: dict[str, Any]) -> str:
    """Successes per training seed as the bench prints them: '185/200 180/200 192/200'."""
    return " ".join(f"{s['successes']}/{s['episodes']}" for s in _per_seed(method))


def _rate(method: dict[str, Any]) -> str:
    if "success_rate_mean" not in method:
        return f"{method['success_rate']:.3f}"
    std = method["success_rate_std"]
    return f"{method['success_rate_mean']:.3f}" + ("" if std is None else f" +- {std:.3f}")


def test_results_json_has_every_task_the_docs_report():
    assert set(_results()) >= {"path2d", "franka_pick"}


@pytest.mark.parametrize("name", sorted(_results()))
def test_results_md_prints_the_bench_summary_of_results_json(name):
    block = _summary_function()({"tasks": {name: _results()[name]}}).strip("\n")
    blocks = _fenced_blocks(RESULTS_MD.read_text())
    assert block in blocks, (
        f"docs/RESULTS.md has no code block equal to what bench prints for {name} from "
        f"docs/results/results.json; it should read:\n{block}"
    )


@pytest.mark.parametrize("name", sorted(_results()))
def test_results_md_holds_the_key_figures_of_results_json(name):
    entry, text = _results()[name], RESULTS_MD.read_text()
    expected = [
        f"{name}: {entry['test_seeds'][1] + 1} test episodes (seeds {entry['test_seeds'][0]}-{entry['test_seeds'][1]})"
    ]
    for method_name, method in entry["methods"].items():
        low, high = method.get("pooled_wilson95", method.get("wilson95"))
        expected.append(f"{method_name:<14} {_counts(method):<24} {_rate(method):<18} [{low:.3f}, {high:.3f}]")
    for method_name, v in entry["dagger_vs_bc"].items():
        expected.append(f"{method_name} - bc: {v['difference']:+.3f}")
    sweep = ", ".join(f"b={s['beta_base']:g} {_rate(s)}" for s in entry["beta_sweep"])
    expected.append(f"beta sweep, best.pth: {sweep}")
    missing = [line for line in expected if line not in text]
    assert not missing, f"docs/RESULTS.md lacks these figures of results.json's {name} entry: {missing}"


@pytest.mark.parametrize("name", sorted(_results()))
def test_readme_quotes_the_per_seed_successes_of_results_json(name):
    text = README.read_text()
    for method_name in ("bc", "dagger_blend", "dagger_switch"):
        method = _results()[name]["methods"][method_name]
        figure = f"{_counts(method)} ({_rate(method)})"
        assert figure in text, f"README.md lacks {name} {method_name}'s {figure!r} (docs/results/results.json)"


@pytest.mark.parametrize("name", sorted(_results()))
def test_results_md_shows_every_figure_the_bench_wrote(name):
    links = set(LINK.findall(_prose(RESULTS_MD.read_text())))
    for figure in _results()[name]["figures"]:
        assert (RESULTS_JSON.parent / figure).is_file(), f"docs/results/{figure} is missing"
        assert f"results/{figure}" in links, f"docs/RESULTS.md does not show results/{figure}"


def test_readme_figures_are_among_results_mds():
    """Every k/n count and percentage the README gives is in docs/RESULTS.md, where it is explained."""
    readme, results = _prose(README.read_text()), RESULTS_MD.read_text()
    figures = set(re.findall(r"(?<![\w./])\d+/\d+(?![\w/])|\d+(?:\.\d+)?%", readme))
    assert figures, "the README states no results"
    missing = sorted(f for f in figures if not _contains(results, f))
    assert not missing, f"README.md states figures that docs/RESULTS.md does not: {missing}"


@pytest.mark.parametrize("path", sorted(ROOT.glob("docs/*.json")), ids=lambda p: p.name)
def test_replay_outputs_in_docs_are_linked_with_their_counts(path):
    result = json.loads(path.read_text())
    text = RESULTS_MD.read_text()
    assert f"({path.name})" in text, f"docs/RESULTS.md does not link {path.name}"
    assert _contains(text, f"{result['successes']}/{result['episodes']}")


def _contains(text: str, figure: str) -> bool:
    """Whether `figure` occurs in `text` as a whole figure (3/200 is not in 193/200, nor 7.5% in 97.5%)."""
    return re.search(r"(?<![\w./])" + re.escape(figure) + r"(?![\w/])", text) is not None


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: markup dropped, lower case, punctuation removed, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).replace("`", "")
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    anchors = set()
    for _, title in HEADING.findall(FENCE.sub("", path.read_text())):
        slug = _slug(title)
        anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_relative_links_and_images_point_to_existing_files(doc):
    targets = LINK.findall(_prose(doc.read_text()))
    assert targets, f"{doc.name} has no links"
    broken = []
    for target in targets:
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto: and the like
            continue
        file, _, anchor = target.partition("#")
        dest = (doc.parent / file).resolve() if file else doc
        if not dest.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target} (no heading with that anchor)")
    assert not broken, f"{doc.name}: broken links: {broken}"


def test_the_link_check_sees_links_and_images():
    text = 'see [a](x.md#b) and ![pic](docs/p.png "title") but not `[c](y.md)`\n```\n[d](z.md)\n```\n'
    assert LINK.findall(_prose(text)) == ["x.md#b", "docs/p.png"]
    assert _slug("path2d: expert, behaviour cloning and DAgger (`bench.run`)") == (
        "path2d-expert-behaviour-cloning-and-dagger-benchrun"
    )
