"""RESULTS.md holds one section per benchmark; each benchmark replaces only its own."""

from __future__ import annotations

import re
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def replace_section(document: str, section: str, heading: str) -> str:
    """``document`` with its ``heading`` section (up to the next ``## `` heading) replaced, or appended.

    ``section`` is the whole new section, its ``heading`` line included.
    """
    pattern = re.compile(rf"^{re.escape(heading)}\s*$.*?(?=^## |\Z)", re.MULTILINE | re.DOTALL)
    if pattern.search(document):
        return pattern.sub(lambda _: section.rstrip("\n") + "\n\n", document, count=1).rstrip("\n") + "\n"
    base = document.rstrip("\n") or "# Benchmark results"
    return f"{base}\n\n{section.rstrip()}\n"


def write_section(section: str, heading: str, path: Path = RESULTS) -> None:
    """Replace (or append) one section of RESULTS.md, leaving every other section alone."""
    existing = path.read_text(encoding="utf-8") if path.exists() else ""
    path.write_text(replace_section(existing, section, heading), encoding="utf-8")
