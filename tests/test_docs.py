"""The documentation cannot drift from the measurements, and its links lead somewhere.

What `bench.run` writes between the markers of README.md and docs/RESULTS.md (bench/report.py
`generated_parts`) must be what it would write from docs/results/results.json, so a rerun of the
benchmark updates the docs instead of failing them. The README's other figures must be among
the results pages' (RESULTS.md and the study pages under docs/studies/). Every relative link and
image in the docs must name an existing file, and an anchor
must name a heading of the file it points into. No training, no env.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from bench.report import generated_in, generated_parts, write_generated

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS_MD = ROOT / "docs" / "RESULTS.md"
RESULTS_JSON = ROOT / "docs" / "results" / "results.json"
USAGE_MD = ROOT / "docs" / "USAGE.md"
DOCS_FOLDER = (ROOT / "docs").resolve()
STUDIES = tuple(sorted((ROOT / "docs" / "studies").glob("*.md")))
RESULTS_PAGES = (RESULTS_MD, *STUDIES)
DOCS = (README, USAGE_MD, *RESULTS_PAGES)

FENCE = re.compile(r"^```.*?^```[^\n]*$", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`]+`")  # a code span may continue on the next line
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)


def _results_text() -> str:
    """The summary and every study page, one after the other."""
    return "\n".join(page.read_text() for page in RESULTS_PAGES)


def _results_links() -> set[str]:
    """What the results pages link to, as paths under docs/."""
    links = set()
    for page in RESULTS_PAGES:
        for target in LINK.findall(_prose(page.read_text())):
            path = (page.parent / target.partition("#")[0]).resolve()
            if path.is_relative_to(DOCS_FOLDER):
                links.add(path.relative_to(DOCS_FOLDER).as_posix())
    return links


def _results() -> dict[str, Any]:
    return json.loads(RESULTS_JSON.read_text())["tasks"]


def _prose(text: str) -> str:
    """The text without code blocks, with each inline code span replaced by its content's placeholder."""
    return INLINE_CODE.sub("code", FENCE.sub("", text))


def test_results_json_has_every_task_the_docs_report():
    assert set(_results()) >= {"path2d", "franka_pick"}


@pytest.mark.parametrize("doc", (README, RESULTS_MD), ids=lambda p: p.name)
def test_the_generated_parts_of_the_docs_are_what_bench_run_writes_from_results_json(doc):
    parts = generated_parts(json.loads(RESULTS_JSON.read_text()))
    kind = "table" if doc == README else "summary"
    wanted = {key: part for key, part in parts.items() if key.startswith(f"results {kind} ")}
    assert set(wanted) == {f"results {kind} {name}" for name in _results()}
    for key, part in wanted.items():
        assert generated_in(doc, key) == part, f"{doc.name}: rerun bench.run, or its {key!r} is out of date"


def test_a_rerun_rewrites_only_between_the_markers(tmp_path):
    begin, end = "<!-- bench.run: results table t -->", "<!-- end of results table t -->"
    doc = tmp_path / "doc.md"
    doc.write_text("before\n<!-- bench.run: results table t -->\nold\n<!-- end of results table t -->\nafter\n")
    write_generated(doc, {"results table t": "| new |", "results table other": "| unused |"})
    assert (
        doc.read_text()
        == "before\n<!-- bench.run: results table t -->\n| new |\n<!-- end of results table t -->\nafter\n"
    )
    assert generated_in(doc, "results table t") == "| new |" and generated_in(doc, "results table other") is None
    doc.write_text(f"{end}\n{begin}\n")  # an end before its beginning marks nothing
    write_generated(doc, {"results table t": "| new |"})
    assert doc.read_text() == f"{end}\n{begin}\n" and generated_in(doc, "results table t") is None


@pytest.mark.parametrize("name", sorted(_results()))
def test_the_results_pages_show_every_figure_the_bench_wrote(name):
    links = _results_links()
    for figure in _results()[name]["figures"]:
        assert (RESULTS_JSON.parent / figure).is_file(), f"docs/results/{figure} is missing"
        assert f"results/{figure}" in links, f"no results page shows results/{figure}"


def test_readme_figures_are_among_the_results_pages():
    """Every k/n count and percentage the README gives is on a results page, where it is explained."""
    readme, results = _prose(README.read_text()), _results_text()
    figures = set(re.findall(r"(?<![\w./])\d+/\d+(?![\w/])|\d+(?:\.\d+)?%", readme))
    assert figures, "the README states no results"
    missing = sorted(f for f in figures if not _contains(results, f))
    assert not missing, f"README.md states figures that no results page does: {missing}"


@pytest.mark.parametrize("path", sorted(ROOT.glob("docs/*.json")), ids=lambda p: p.name)
def test_replay_outputs_in_docs_are_linked_with_their_counts(path):
    result = json.loads(path.read_text())
    text = _results_text()
    assert path.name in _results_links(), f"no results page links {path.name}"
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
