"""Plain JSON values from results: numpy scalars to Python, non-finite numbers to None."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(value: Any) -> Any:
    """``value`` with every dict, list and tuple walked: numpy booleans, integers and floats as
    Python's, ``inf`` and ``nan`` as None (JSON has no such numbers)."""
    kind = type(value)
    if kind is float:  # the common leaves first, by exact type (a bool is not an int here)
        return value if math.isfinite(value) else None
    if kind is str or kind is int or value is None:
        return value
    if kind is dict:
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value
