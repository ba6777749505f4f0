"""``dqtool validate`` on the hostile corpus (``fuzz/lenient.py``): its lenient read keeps every guarantee of the
corpus (no hang, kill, traceback, outside read, changed input or multi-line error) and reports what the strict
reader refuses as findings: a parseable glTF the reader refuses gives exit 1 and a schema-valid SARIF log with at
least one result; an unparseable one exit 2, one line, and a SARIF log (and JUnit file) naming the failure."""

from __future__ import annotations

import pytest

from fuzz.lenient import breach_lines, gltf_cases, lenient_breaches


@pytest.mark.parametrize("case", [pytest.param(c, id=f"{c.family}-{c.name}") for c in gltf_cases()])
def test_validate_reads_the_corpus_case_leniently(case, tmp_path):
    found = lenient_breaches(case, tmp_path)
    assert found == [], breach_lines(found, tmp_path)
