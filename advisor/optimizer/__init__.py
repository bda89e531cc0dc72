"""The fleet optimiser: schedules and sizes for many jobs, bounds, instructions, safe windows.

``advisor.optimize(case)`` and ``advisor optimize CASE`` are the same thing; see
:func:`advisor.optimizer.plan.optimize`.
"""

from __future__ import annotations

from .plan import OptimizeResult, optimize

__all__ = ["OptimizeResult", "optimize"]
