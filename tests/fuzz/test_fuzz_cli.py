"""Every bad input of the corpus is refused by ``python -m evocad`` in one line, exit 2, nothing written.

The corpus (``_corpus.py``) runs once per session, a few processes at a time; each case is one test."""

import pytest
from _corpus import ALL
from _fuzz import assert_refused, run_cases


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    return run_cases(ALL, tmp_path_factory.mktemp("fuzz"))


@pytest.mark.parametrize("case_id", [c.id for c in ALL])
def test_refused_in_one_line_nothing_written(outcomes, case_id):
    assert_refused(outcomes[case_id])


def test_expression_never_ran(outcomes):
    assert not (outcomes["expr-import"].work / "pwned").exists()


def test_profile_content_never_echoed(outcomes):
    assert "hunter2" not in outcomes["profile-not-toml-relative"].stderr
