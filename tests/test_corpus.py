"""The hostile-input corpus (``fuzz/corpus.py``): one test per case, each command of the case run as a
``python -m dqtool`` subprocess with a timeout (hang guard) and a 4 GiB address-space limit (kill guard), its
outcome held to the case's expectation: a one-line refusal naming the file and the object, a documented repair
with a valid output, or a run that finishes. Every run must also print no traceback, write nothing on refusal,
modify no input and open nothing outside the case's folder.

Cases that main does not handle yet are strict xfails (``fuzz.corpus.FAILS_ON_MAIN`` says what main does): the day
a reader fix makes one pass, the xfail turns red and its entry goes.
"""

from __future__ import annotations

import pytest

from fuzz.corpus import CASES, FAILS_ON_MAIN, run_case


def _param(case):
    marks = (
        [pytest.mark.xfail(strict=True, reason=f"known failure: {FAILS_ON_MAIN[case.name]}")]
        if case.name in FAILS_ON_MAIN
        else []
    )
    return pytest.param(case, id=f"{case.family}-{case.name}", marks=marks)


@pytest.mark.parametrize("case", [_param(case) for case in CASES])
def test_corpus_case(case, tmp_path):
    breaches = run_case(case, tmp_path)
    assert breaches == [], "\n".join(line.replace(str(tmp_path), "ROOT") for line in breaches)


def test_every_family_of_the_issue_has_cases():
    families = {case.family for case in CASES}
    assert families == {"paths", "hangs", "errors", "non-finite", "invalid", "usd"}
    assert len({case.name for case in CASES}) == len(CASES), "case names are unique"


def test_every_known_failure_names_a_case():
    assert set(FAILS_ON_MAIN) <= {case.name for case in CASES}
