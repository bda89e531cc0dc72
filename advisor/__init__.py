"""advisor: will this training job's power swing resonate with the grid, and what makes it safe?

The library behind the ``advisor`` command. ``advisor.screen(case)`` screens every job of a case
against every mode at every observed area (the paper's criterion, harmonic-extended); the same
results come from ``advisor screen CASE``. ``advisor.optimize(case)`` plans the fleet: schedules
and sizes with the most throughput within every limit (``advisor optimize CASE``).
``advisor.verify(trace, case, job)`` checks a job's power trace against its declared schedule
and the modes (``advisor verify TRACE --case CASE --job NAME``).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

from .errors import CaseError

if TYPE_CHECKING:
    from .case import Case, load_case, packaged_cases
    from .optimizer import OptimizeResult, optimize
    from .screen import ScreenResult, screen
    from .verify import VerifyResult, verify

#: The package's names, each imported from its module when first used (PEP 562), so that
#: ``import advisor`` (and with it every ``advisor`` command, ``--help`` included) loads no
#: optimiser: ``advisor.optimizer`` brings cvxpy and its solvers, about 1.5 s of imports.
_LAZY = {
    "Case": "case",
    "load_case": "case",
    "packaged_cases": "case",
    "OptimizeResult": "optimizer",
    "optimize": "optimizer",
    "ScreenResult": "screen",
    "screen": "screen",
    "VerifyResult": "verify",
    "verify": "verify",
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


class _Package(types.ModuleType):
    """The package module: ``advisor.screen`` and ``advisor.verify`` stay the functions.

    Importing a submodule binds it as an attribute of its package, and two submodules share
    their function's name (``advisor/screen.py`` holds ``screen``). Imported eagerly, as this
    package once did, the function was bound last and won; imported lazily the submodule would
    be bound after it, so ``advisor.screen(case)`` would call a module. That binding is skipped.
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and name in ("screen", "verify"):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

__all__ = [
    "Case",
    "CaseError",
    "OptimizeResult",
    "ScreenResult",
    "VerifyResult",
    "__version__",
    "load_case",
    "optimize",
    "packaged_cases",
    "screen",
    "verify",
]

__version__ = "0.1.0"
