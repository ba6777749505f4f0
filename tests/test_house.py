"""The house rules a reviewer would otherwise check by hand: code and docs say what they do, not who asked."""

from __future__ import annotations

import re
import subprocess

from conftest import REPO

TRACKER_CITATION = re.compile(r"\b(issue|deliverable)s? ?#?\d+", re.IGNORECASE)
"""A reference to a tracker item (the word issue or deliverable, then a number): it says who asked, not what the
code does, and means nothing to a reader without the tracker.  Links to other projects' issues are URLs, and pass."""


def tracked_text_files() -> list[str]:
    listed = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return [name for name in listed.splitlines() if name.endswith((".py", ".md", ".toml", ".yaml", ".yml"))]


def test_code_and_docs_cite_no_tracker_items():
    citations = []
    for name in tracked_text_files():
        path = REPO / name
        if not path.exists():
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if TRACKER_CITATION.search(line) and "://" not in line:
                citations.append(f"{name}:{number}: {line.strip()[:100]}")
    assert not citations, "\n".join(citations)
