"""The suite's own guards: under CI (``ADVISOR_NO_SKIP=1``, set by .ci/run) a skip is a failure."""

from __future__ import annotations

from pathlib import Path

import pytest

CONFTEST = Path(__file__).with_name("conftest.py")

MISSING_AT_IMPORT = """
import pytest
pytest.importorskip("no_such_module_of_advisor")
def test_a():
    pass
"""
MISSING_IN_A_TEST = """
import pytest
def test_b():
    pytest.importorskip("no_such_module_of_advisor")
def test_c():
    pass
"""


@pytest.mark.parametrize("no_skip", ["1", ""])
def test_a_missing_extra_fails_under_ci_and_skips_elsewhere(pytester, monkeypatch, no_skip):
    pytester.makeconftest(CONFTEST.read_text(encoding="utf-8"))
    pytester.makepyfile(test_one=MISSING_AT_IMPORT, test_two=MISSING_IN_A_TEST)
    monkeypatch.setenv("ADVISOR_NO_SKIP", no_skip)
    result = pytester.runpytest_subprocess(
        "-p", "no:cacheprovider", "--continue-on-collection-errors"
    )
    if no_skip:
        # the module-level skip fails its collection, the skip inside a test fails that test
        result.assert_outcomes(passed=1, failed=1, errors=1)
        result.stdout.fnmatch_lines(["*ADVISOR_NO_SKIP forbids skips*no_such_module_of_advisor*"])
        assert result.ret != 0
    else:
        result.assert_outcomes(passed=1, skipped=2)
        assert result.ret == 0
