"""The user-facing documents: the README's size, and every relative link resolving in a clone."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from assemlm.config import PROJECT_ROOT

README_LIMIT = 10_500  # "about 10,000 characters at most"
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
DOCUMENTS = ("README.md", "docs/design.md", "docs/results.md", "models/released/README.md")
#: Written by `dvc repro` (DVC outputs), so absent from a fresh clone.
PIPELINE_OUTPUTS = ("models/release/",)


def relative_links(path: Path) -> list[str]:
    links = [m.group(1).split("#", 1)[0] for m in LINK.finditer(path.read_text())]
    return [link for link in links if link and not re.match(r"[a-z]+:", link)]


def test_readme_is_short():
    size = len((PROJECT_ROOT / "README.md").read_text())
    assert size <= README_LIMIT, f"README.md is {size} characters (limit {README_LIMIT}): move detail to docs/"


@pytest.mark.parametrize("document", DOCUMENTS)
def test_relative_links_resolve(document: str):
    path = PROJECT_ROOT / document
    broken = []
    for link in relative_links(path):
        target = (path.parent / link).resolve()
        in_repo = target.relative_to(PROJECT_ROOT).as_posix() if target.is_relative_to(PROJECT_ROOT) else link
        if not target.exists() and not in_repo.startswith(PIPELINE_OUTPUTS):
            broken.append(link)
    assert not broken, f"{document}: links to nothing: {broken}"


def test_the_link_check_sees_a_broken_link(tmp_path: Path):
    page = tmp_path / "page.md"
    page.write_text("[a](missing.md) [b](https://example.org) [c](#here) [d](page.md#top)")
    assert relative_links(page) == ["missing.md", "page.md"]
