"""``docs/design.md`` is the project's account of its conventions: every "DESIGN n" or
"DESIGN n.m" that a docstring or comment in ``src/`` cites is a heading there."""

from __future__ import annotations

import re

from assemlm.config import PROJECT_ROOT

CITATION = re.compile(r"DESIGN (\d+(?:\.\d+)?)")
HEADING = re.compile(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", re.MULTILINE)


def test_every_cited_design_section_is_in_the_repository():
    headings = set(HEADING.findall((PROJECT_ROOT / "docs" / "design.md").read_text()))
    cited = {
        (m, path.relative_to(PROJECT_ROOT))
        for path in (PROJECT_ROOT / "src" / "assemlm").rglob("*.py")
        for m in CITATION.findall(path.read_text())
    }
    assert len({c for c, _ in cited}) >= 10
    assert not sorted({(c, str(p)) for c, p in cited if c not in headings})
    assert {str(n) for n in range(1, 13)} <= headings
