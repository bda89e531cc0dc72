"""advisor: will this training job's power swing resonate with the grid, and what makes it safe?

The library behind the ``advisor`` command. ``advisor.screen(case)`` screens every job of a case
against every mode at every observed area (the paper's criterion, harmonic-extended); the same
results come from ``advisor screen CASE``. ``advisor.optimize(case)`` plans the fleet: schedules
and sizes with the most throughput within every limit (``advisor optimize CASE``).
``advisor.verify(trace, case, job)`` checks a job's power trace against its declared schedule
and the modes (``advisor verify TRACE --case CASE --job NAME``).
"""

from __future__ import annotations

from .case import Case, load_case, packaged_cases
from .errors import CaseError
from .optimizer import OptimizeResult, optimize
from .screen import ScreenResult, screen
from .verify import VerifyResult, verify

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
