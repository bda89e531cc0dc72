"""The exceptions the library raises for bad input.

Every problem with a user's input is raised as :class:`CaseError`, which carries the file, the
field path (``jobs[2].duty``) and the offending value, so that the command line can print one
clear message and exit with code 2 without a traceback.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["CaseError", "Problem"]

_NO_VALUE = object()


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input.

    Parameters
    ----------
    field : str
        Field path inside the file, e.g. ``jobs[2].duty``; empty for the file as a whole.
    message : str
        What is wrong, in words.
    value : Any
        The offending value, if there is one.
    """

    field: str
    message: str
    value: Any = field(default=_NO_VALUE)

    def render(self, source: str) -> str:
        """Return ``source: field: message (got value)``."""
        parts = [source]
        if self.field:
            parts.append(self.field)
        text = ": ".join(parts) + ": " + self.message
        if self.value is not _NO_VALUE:
            text += f" (got {_show(self.value)})"
        return text


def _show(value: Any) -> str:
    if isinstance(value, np.generic):  # 1.5, not np.float64(1.5)
        value = value.item()
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class CaseError(ValueError):
    """Bad input: a case file or argument that cannot be used.

    Parameters
    ----------
    source : str
        The file (or argument) the problems were found in.
    problems : list of Problem
        Everything found wrong, in the order found.
    """

    def __init__(self, source: str, problems: list[Problem]) -> None:
        self.source = str(source)
        self.problems = list(problems)
        super().__init__("\n".join(p.render(self.source) for p in self.problems))

    @classmethod
    def single(cls, source: str, field: str, message: str, value: Any = _NO_VALUE) -> CaseError:
        """Build an error holding one problem."""
        return cls(source, [Problem(field, message, value)])
