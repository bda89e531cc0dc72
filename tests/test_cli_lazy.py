"""A sub-app registered by name (``advisor.cli.add_lazy_typer``) is imported only when run.

``advisor serve`` needs the web extra; ``advisor --help`` and every other command must not import
it. The sub-app here is a module written into ``tmp_path``, so that whether it was imported is
read from ``sys.modules``.
"""

from __future__ import annotations

import re
import sys

import pytest
from typer.testing import CliRunner

from advisor.cli import app
from advisor.cli.common import LAZY_APPS, add_lazy_typer

MODULE = "advisor_lazy_demo_app"
SOURCE = '''
import typer

demo_app = typer.Typer(help="A demo sub-app.", no_args_is_help=True)


@demo_app.command("hello")
def hello(name: str = typer.Option("world", "--name")) -> None:
    """Greet someone."""
    print(f"hello {name}")


@demo_app.command("bye")
def bye() -> None:
    """Say goodbye."""
    print("bye")
'''

runner = CliRunner()


@pytest.fixture
def demo(tmp_path, monkeypatch):
    (tmp_path / f"{MODULE}.py").write_text(SOURCE, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr("advisor.cli.common.LAZY_APPS", {**LAZY_APPS})
    add_lazy_typer("demo", f"{MODULE}:demo_app", "A demo sub-app, imported when run.")
    sys.modules.pop(MODULE, None)
    yield
    sys.modules.pop(MODULE, None)


def test_help_lists_the_sub_app_without_importing_it(demo):
    result = runner.invoke(app, ["--help"], terminal_width=100)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    rows = [line for line in lines[lines.index("Commands:") + 1 :] if re.match(r"  \S", line)]
    # after the commands and the sub-apps registered before it (advisor serve)
    assert [row.split()[0] for row in rows][-3:] == ["cases", "serve", "demo"]
    assert " ".join(rows[-1].split()[1:]) == "A demo sub-app, imported when run."
    assert MODULE not in sys.modules
    assert runner.invoke(app, ["cases"]).exit_code == 0  # another command: still not imported
    assert MODULE not in sys.modules


def test_running_the_sub_app_imports_it_and_runs_its_commands(demo):
    result = runner.invoke(app, ["demo", "hello", "--name", "grid"])
    assert result.exit_code == 0, result.output
    assert result.stdout == "hello grid\n"
    assert MODULE in sys.modules
    assert runner.invoke(app, ["demo", "bye"]).stdout == "bye\n"


def test_the_sub_app_help_is_its_own(demo):
    result = runner.invoke(app, ["demo", "-h"], terminal_width=100)  # -h inherited from advisor
    assert result.exit_code == 0, result.output
    assert "A demo sub-app." in result.stdout
    assert "hello" in result.stdout
    assert "bye" in result.stdout


def test_a_target_without_its_attribute_is_refused():
    with pytest.raises(ValueError, match="module:attribute"):
        add_lazy_typer("demo", MODULE, "no attribute named")
