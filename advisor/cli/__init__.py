"""The ``advisor`` command: a thin layer over the library, one command per library function.

Bad input (a :class:`~advisor.errors.CaseError`) prints one message naming the file, the field and
the value, and exits with code 2, without a traceback.

One module per command or family of commands (:mod:`.screen`, :mod:`.optimize`, ...), what they
share in :mod:`.common`; the commands are registered here, in the order ``advisor --help`` lists
them. A sub-app whose dependencies are an extra is registered by name and imported only when run
(:func:`.common.add_lazy_typer`), so that no other command imports them.
"""

from __future__ import annotations

from . import (
    cases,
    modes,
    optimize,
    plot,
    report,
    screen,
    simulate,
    sweep,
    synth,
    validate,
    verify,
)
from .common import _Command, add_lazy_typer, app

# what the tests import from here, where it lived before the split
from .optimize import _print_optimize_table as _print_optimize_table
from .screen import _bands_text as _bands_text
from .sweep import CHEAP_TASKS_FOR_A_CLUSTER as CHEAP_TASKS_FOR_A_CLUSTER
from .sweep import SWEEP_TABLES as SWEEP_TABLES
from .sweep import _Engine as _Engine
from .sweep import _plans_sentence as _plans_sentence
from .validate import _write_validated_case as _write_validated_case

__all__ = ["add_lazy_typer", "app", "main"]

#: The commands by name, in the order ``advisor --help`` lists them.
COMMANDS = (
    ("screen", screen.screen_command),
    ("optimize", optimize.optimize_command),
    ("simulate", simulate.simulate_command),
    ("plot", plot.plot_command),
    ("report", report.report_command),
    ("synth", synth.synth_command),
    ("verify", verify.verify_command),
    ("modes", modes.modes_command),
    ("validate", validate.validate_command),
    ("sweep", sweep.sweep_command),
    ("cases", cases.cases_command),
)

# every command's help through _Command (plain text, see there)
for _name, _callback in COMMANDS:
    app.command(_name, cls=_Command)(_callback)

# Sub-apps whose dependencies are an extra, imported only when run (listed after the commands):
add_lazy_typer(
    "serve",
    "advisor.service.cli:serve_app",
    "The admission service schedulers ask before a job starts (extra advisor[serve]).",
)


def main() -> None:
    """Entry point of the ``advisor`` command."""
    app()
