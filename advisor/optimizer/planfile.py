"""A plan written by ``advisor optimize --format json``, read back and checked against its case.

A planner optimises once and checks the plan later (``advisor validate --plan``): the plan file
is the optimiser's JSON (its ``plan`` list: one record per job, in the case's order, with
``job``, ``site``, ``n_gpu``, ``iteration_period_s`` and ``duty``). Every field is checked
against the case; a problem is a :class:`~advisor.errors.CaseError` naming the file, the field
path (``plan[2].site``) and the value.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from ..case import Case
from ..errors import CaseError, Problem

__all__ = ["read_plan"]


def read_plan(path: str | Path, case: Case) -> pd.DataFrame:
    """The plan table of an optimiser's JSON file, checked against ``case``.

    Returns
    -------
    pandas.DataFrame
        One row per job in the case's order: ``job``, ``site``, ``n_gpu``,
        ``iteration_period_s``, ``duty`` (the columns :func:`advisor.simulate.planned_case`
        reads).

    Raises
    ------
    CaseError
        No such file, not JSON, no ``plan`` list, a job missing or out of order, a site that is
        not among the job's candidates, a size outside [0, requested], a period or duty that is
        not a number in range.
    """
    source = str(path)
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise CaseError.single(source, "", f"cannot read the plan file ({err.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        where = f"line {err.lineno}, column {err.colno}"
        raise CaseError.single(source, "", f"not JSON ({err.msg} at {where})") from None
    plan = data.get("plan") if isinstance(data, dict) else None
    if not isinstance(plan, list) or not plan:
        msg = "needs the optimiser's `plan` list (advisor optimize CASE --format json)"
        raise CaseError.single(source, "plan", msg)
    if len(plan) != len(case.jobs):
        msg = f"holds {len(plan)} jobs where the case {case.source} has {len(case.jobs)}"
        raise CaseError.single(source, "plan", msg, len(plan))
    problems: list[Problem] = []
    rows = []
    for i, (job, rec) in enumerate(zip(case.jobs, plan, strict=True)):
        here = f"plan[{i}]"
        if not isinstance(rec, dict):
            problems.append(Problem(here, "must be a mapping of the job's fields", rec))
            continue
        if rec.get("job") != job.name:
            problems.append(
                Problem(f"{here}.job", f"must be {job.name!r}, as in the case", rec.get("job"))
            )
            continue
        site = rec.get("site", job.site)
        if site not in job.candidate_sites:
            known = ", ".join(job.candidate_sites)
            problems.append(
                Problem(f"{here}.site", f"not a site the job may run at ({known})", site)
            )
        n = rec.get("n_gpu")
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= job.gpus:
            problems.append(
                Problem(f"{here}.n_gpu", f"must be a whole number in [0, {job.gpus}]", n)
            )
        t = rec.get("iteration_period_s")
        if not _number(t) or t <= 0:
            problems.append(Problem(f"{here}.iteration_period_s", "must be a period > 0 s", t))
        d = rec.get("duty")
        if not _number(d) or not 0 < d < 1:
            problems.append(Problem(f"{here}.duty", "must be a duty in (0, 1)", d))
        rows.append({"job": job.name, "site": site, "n_gpu": n, "iteration_period_s": t, "duty": d})
    if problems:
        raise CaseError(source, problems)
    return pd.DataFrame(rows, columns=["job", "site", "n_gpu", "iteration_period_s", "duty"])


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
