"""``import advisor`` and the commands that do not plan load no solver (issue 13, item 7).

``advisor/__init__.py`` imported the optimiser, and with it cvxpy and its solvers, so that every
command (``--help`` included) spent 1.5-2 s in imports before doing anything. The package's names
are now imported when first used, and each command imports what it runs. Each test runs a fresh
interpreter, since this test session has long imported everything. Timings are not tested here
(the machine is shared); ``benchmarks/bench_startup.py`` measures them.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

#: What a command that does not plan, draw, simulate ANDES or run dask must not import.
HEAVY = ("cvxpy", "casadi", "highspy", "clarabel", "matplotlib", "andes", "dask")


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )


def _loaded_after(code: str) -> set[str]:
    """The top-level packages in ``sys.modules`` after ``code`` runs in a fresh interpreter."""
    show = "import json, sys\nprint(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    proc = _python(f"{code}\n{show}")
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.splitlines()[-1]))


def _advisor_exe() -> str:
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    exe = shutil.which("advisor", path=search)
    assert exe is not None, "the advisor console script is not installed"
    return exe


def _imported_by_command(*args: str, tmp_path: Path) -> set[str]:
    """Every module the real ``advisor ARGS`` process imports (from ``python -X importtime``)."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", _advisor_exe(), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = re.findall(r"^import time:\s+\d+ \|\s+\d+ \|\s*(\S+)$", proc.stderr, flags=re.M)
    assert "advisor.cli" in names  # the listing was read
    return set(names)


def test_import_advisor_and_its_command_load_no_solver():
    loaded = _loaded_after("import advisor\nimport advisor.cli")
    assert "advisor" in loaded
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))


def test_the_names_still_resolve_and_load_the_optimiser_only_when_asked():
    """The package's names are the same objects as before, reached from the package."""
    code = """
import sys
import advisor
assert "cvxpy" not in sys.modules
plan = advisor.optimize  # the first use imports the optimiser
assert "cvxpy" in sys.modules
from advisor.optimizer import optimize
from advisor.screen import ScreenResult
assert plan is optimize
assert advisor.ScreenResult is ScreenResult
import advisor.verify, advisor.report  # importing the submodules keeps the functions bound
assert callable(advisor.screen) and advisor.screen.__module__ == "advisor.screen"
assert callable(advisor.verify) and advisor.verify.__module__ == "advisor.verify"
from advisor import *  # noqa: F403
assert set(advisor.__all__) <= set(dir(advisor))
for name in advisor.__all__:
    getattr(advisor, name)
try:
    advisor.no_such_name
except AttributeError as err:
    assert "no_such_name" in str(err)
else:
    raise AssertionError("no AttributeError")
print("ok")
"""
    proc = _python(code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_screen_function_is_callable_after_its_module_is_imported_first():
    """``import advisor.screen`` first (as the command does), then the library call."""
    proc = _python(
        "import advisor.screen\nimport advisor\n"
        "r = advisor.screen(advisor.load_case('three-area'))\nprint(type(r).__name__)"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ScreenResult"


@pytest.mark.parametrize(
    "args", [("--help",), ("screen",), ("screen", "fleet"), ("cases",), ("screen", "--help")]
)
def test_command_imports_no_solver(args, tmp_path):
    names = _imported_by_command(*args, tmp_path=tmp_path)
    top = {n.split(".")[0] for n in names}
    assert top.isdisjoint(HEAVY), sorted(top & set(HEAVY))


@pytest.mark.parametrize("case", ["ieee39", "fleet"])
def test_screen_of_a_packaged_case_imports_no_scipy_optimize(case, tmp_path):
    """scipy.optimize (about 0.2 s of imports) is imported where a band edge is refined, and
    scipy.sparse where the sweep's fleet sums need it; the packaged cases' screens need
    neither."""
    names = _imported_by_command("screen", case, tmp_path=tmp_path)
    assert "scipy.optimize" not in names
    assert "scipy.sparse" not in names


def test_help_imports_neither_pandas_nor_the_screen(tmp_path):
    """``advisor --help`` prints text: the screen and pandas are imported by the commands that
    run them."""
    names = _imported_by_command("--help", tmp_path=tmp_path)
    assert "advisor.screen" not in names
    assert "pandas" not in names
