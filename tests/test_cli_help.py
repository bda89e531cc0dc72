"""Every command's ``--help`` reads right in a terminal (issue 13, item 6).

The help went through rich's markup: ``[network]`` in ``pip install 'advisor[network]'`` was
taken for a style tag and dropped (the command then named an unrelated package), docstring
markup (double backticks) showed raw, a docstring's hard line breaks broke sentences in two,
flags showed ``<bool>``, the command list cut "Draw the resonance map (Fig." at its first full
stop. Each test here renders the help of every command (``CliRunner`` at fixed terminal widths,
and once a real process) and looks for the text a reader must see whole, and for the damage.
"""

from __future__ import annotations

import inspect
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from advisor.cli import app

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = [info.name for info in app.registered_commands]
WIDTHS = [60, 80, 200]
#: Text that shows markup or a type placeholder leaking into the help.
DAMAGE = ["<bool>", "<str>", "<int", "<float", "<list", "``", ":func:", ":class:", "[/", "[bold"]
#: The commands whose help names the network extra.
NEEDS_NETWORK = ["screen", "modes", "validate"]

runner = CliRunner()


def _help(args: list[str], width: int) -> str:
    result = runner.invoke(app, [*args, "--help"], terminal_width=width)
    assert result.exit_code == 0, result.output
    return result.stdout


def _first_paragraph(command: str) -> str:
    """The first paragraph of a command's docstring, joined into one line."""
    info = next(i for i in app.registered_commands if i.name == command)
    return " ".join(inspect.cleandoc(info.callback.__doc__).split("\n\n")[0].split())


def test_every_command_is_listed():
    assert set(COMMANDS) >= {"screen", "optimize", "verify", "sweep", "cases", "modes"}


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_help_shows_no_markup_and_no_type_placeholders(command, width):
    text = _help([command] if command else [], width)
    for bad in DAMAGE:
        assert bad not in text, f"{bad!r} in the help of {command or 'advisor'}:\n{text}"
    assert "\x08" not in text  # click's no-rewrap marker is consumed, not printed
    assert "Usage: " in text


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("command", NEEDS_NETWORK)
def test_install_line_of_the_network_extra_is_intact(command, width):
    text = _help([command], width)
    assert any(line.strip() == "pip install 'advisor[network]'" for line in text.splitlines()), text
    # the same words without the extra must not appear on their own (the old, eaten form)
    assert "pip install 'advisor'" not in text
    assert re.search(r"extra advisor\b(?!\[)", text) is None


def test_extras_named_in_help_exist_in_pyproject():
    """Every ``advisor[X]`` any help names is an extra that pyproject.toml declares."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"][
        "optional-dependencies"
    ]
    named = set()
    for command in ["", *COMMANDS]:
        named |= set(re.findall(r"advisor\[(\w+)\]", _help([command] if command else [], 200)))
    assert named, "no help names an extra"
    assert named <= set(extras), named - set(extras)


@pytest.mark.parametrize("command", COMMANDS)
def test_command_list_shows_each_first_paragraph_whole(command):
    """At 200 columns a command's line in ``advisor --help`` holds its first paragraph whole:
    not cut at the first full stop ("Fig. 3"), not at 45 characters with "...", not broken at
    the docstring's own line ends."""
    lines = _help([], 200).splitlines()
    line = next(x for x in lines if x.split()[:1] == [command])
    assert line.split(None, 1)[1] == _first_paragraph(command)


@pytest.mark.parametrize("command", COMMANDS)
def test_command_help_keeps_sentences_on_one_line_when_wide(command):
    """At 200 columns the command's own first paragraph is one line (rich kept the docstring's
    line ends, which broke "... and / with --optimize ..." mid-sentence)."""
    text = _help([command], 200)
    assert _first_paragraph(command) in [x.strip() for x in text.splitlines()]


def test_flags_show_no_value_placeholder():
    text = _help(["screen"], 100)
    check = next(x for x in text.splitlines() if x.strip().startswith("--check"))
    assert check.split()[:2] == ["--check", "Exit"]
    fmt = next(x for x in text.splitlines() if "--format" in x)
    assert "[table|json|csv]" in fmt


def test_arguments_show_their_names():
    text = _help(["verify"], 100)
    assert "Usage: " in text
    assert "[OPTIONS] TRACE" in text
    assert re.search(r"^\s+TRACE\s+Power trace", text, flags=re.MULTILINE), text


def _advisor_exe() -> str:
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    exe = shutil.which("advisor", path=search)
    assert exe is not None, "the advisor console script is not installed"
    return exe


def test_real_process_help_of_modes():
    env = {**os.environ, "COLUMNS": "80", "TERM": "xterm-256color"}
    proc = subprocess.run(
        [_advisor_exe(), "modes", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("Usage: advisor modes [OPTIONS] CASE")
    assert any(x.strip() == "pip install 'advisor[network]'" for x in proc.stdout.splitlines())
    for bad in DAMAGE:
        assert bad not in proc.stdout
    assert max(len(x) for x in proc.stdout.splitlines()) <= 80
