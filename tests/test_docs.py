"""The documents a reader meets first: a short README, links that resolve, runs dated by date and commit.

README.md stays a page a newcomer reads in minutes; the detail lives in docs/ and results/README.md,
reached by relative links that must point at files or folders of the repository. Runs and
measurements are dated by their date, commit and machine, never by a work period or a tracker
number, which mean nothing to a reader."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
LINKED = [README, *DOCS, ROOT / "results" / "README.md"]  # pages whose relative links must resolve
DATED = [README, *DOCS, ROOT / "results" / "README.md"]  # pages that must not date by work period or tracker

FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]*)>?(?:\s+\"[^\"]*\")?\s*\)")  # [text](target), ![alt](target)
REFERENCE = re.compile(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.M)  # [label]: target
EXTERNAL = re.compile(r"^([a-z][a-z0-9+.-]*:|//)", re.I)  # https:, mailto:, //host
TRACKER = re.compile(r"\b(?:sessions?|issues?)\s*#?\s*\d+|(?<![\w&/#])#\d+\b", re.I)


def relative_links(text):
    """The relative targets of markdown and image links, outside code (a link inside code is not one)."""
    prose = INLINE_CODE.sub("", FENCE.sub("", text))
    targets = LINK.findall(prose) + REFERENCE.findall(prose)
    return [t for t in targets if t and not t.startswith("#") and not EXTERNAL.match(t)]


def _name(page):
    return str(page.relative_to(ROOT))


def test_docs_folder_has_pages():
    assert DOCS, "docs/*.md: no pages"


def test_readme_is_at_most_200_lines():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines (at most 200); move detail into docs/"


def test_readme_names_make_test_as_the_test_command():
    """CI (.ci/run) runs `make test`; the README's Test section shows that command and only it."""
    text = README.read_text(encoding="utf-8")
    section = re.search(r"^## Test\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert section, "README.md: no '## Test' section"
    assert re.search(r"^```bash\nmake test\n```$", section.group(1), re.M), section.group(1)
    assert re.search(r"^make test$", (ROOT / ".ci" / "run").read_text(encoding="utf-8"), re.M)


@pytest.mark.parametrize("page", LINKED, ids=_name)
def test_relative_links_resolve(page):
    missing = []
    for target in relative_links(page.read_text(encoding="utf-8")):
        path = target.split("#", 1)[0].split("?", 1)[0]
        if not path:
            continue
        resolved = (page.parent / path).resolve()
        if not (resolved.is_relative_to(ROOT) and resolved.exists()):
            missing.append(target)
    assert not missing, f"{_name(page)}: links to nothing in the repository: {missing}"


@pytest.mark.parametrize("page", DATED, ids=_name)
def test_no_work_period_or_tracker_references(page):
    found = [f"line {number}: {m.group(0)!r}"
             for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1)
             for m in TRACKER.finditer(line)]
    assert not found, f"{_name(page)}: date runs by date, commit and machine instead: {found}"


def test_the_patterns_catch_what_they_should_and_only_that():
    text = ("![fig](results/hopper.png) [a](docs/x.md#part) [b](https://x.org) [c](#local) "
            "`[d](in/code)`\n```\n[e](in/fence)\n```\n[f]: ../g.md\n")
    assert relative_links(text) == ["results/hopper.png", "docs/x.md#part", "../g.md"]
    for bad in ("session 7", "Session 11", "issue 17", "(issue 3)", "sessions 7-8", "see #17", "issue #4"):
        assert TRACKER.search(bad), bad
    for fine in ("a Python session that stays up", "the project's goal", "seed 9",
                 "README.md#run-folder-contract", "step 10,031", "&#8212;"):
        assert not TRACKER.search(fine), fine
