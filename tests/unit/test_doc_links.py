"""The docs point at pages and sections that exist: every relative Markdown link (its anchor too),
and every section named in prose of the benchmark pages (``BENCHMARKS.md, "Reply first"``), which
moves when a dated section goes to docs/history/."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\]\(([^)#\s]*\.md)?(?:#([^)\s]+))?\)")
# BENCHMARKS.md, "Section" / BENCHMARKS.md ("Section" / docs/history/x.md "Section"
PROSE = re.compile(r"((?:BENCHMARKS|docs/history/[\w.-]+)\.md),? \(?\"([^\"]+)\"")


def pages() -> list[Path]:
    found = [*REPO.glob("*.md"), *(REPO / "docs").rglob("*.md"), *(REPO / "krl").rglob("*.md")]
    return sorted(found)


def headings(page: Path) -> list[str]:
    return [m.group(1).strip() for m in re.finditer(r"^#+\s+(.*)$", page.read_text(encoding="utf-8"), re.M)]


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading.

    >>> anchor("Cycle: reply latency as the robot sees it (`rtctl bench cycle`)")
    'cycle-reply-latency-as-the-robot-sees-it-rtctl-bench-cycle'
    """
    return re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def test_every_relative_link_reaches_a_page_and_its_heading() -> None:
    broken = []
    for page in pages():
        for m in LINK.finditer(page.read_text(encoding="utf-8")):
            target, frag = m.group(1), m.group(2)
            if target is None and frag is None:
                continue
            dest = (page.parent / target).resolve() if target else page
            if not dest.is_file():
                broken.append(f"{page.relative_to(REPO)}: {m.group(0)}: no such page")
            elif frag and frag not in {anchor(h) for h in headings(dest)}:
                broken.append(f"{page.relative_to(REPO)}: {m.group(0)}: no such heading")
    assert not broken, "\n".join(broken)


def test_every_benchmark_section_named_in_prose_exists() -> None:
    named, broken = 0, []
    sources = [*pages(), *(REPO / "rtctl").rglob("*.py"), *(REPO / "tests").rglob("*.py")]
    for page in (p for p in sources if p != Path(__file__).resolve()):  # this file's are examples
        for m in PROSE.finditer(page.read_text(encoding="utf-8")):
            named += 1
            dest = REPO / m.group(1)
            if not dest.is_file() or not any(m.group(2).lower() in h.lower() for h in headings(dest)):
                broken.append(f"{page.relative_to(REPO)}: {m.group(0)}")
    assert not broken, "\n".join(broken)
    assert named >= 3  # docs/control.md, RELIABILITY.md and docs/estimator.md name some today
