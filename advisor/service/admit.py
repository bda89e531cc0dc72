"""A decision inside one transaction: the fleet locked, the request screened against the fleet
running now, the job reserved and the decision recorded, or nothing.

:func:`admit` (``POST /v1/admissions``), :func:`resize` (``PATCH /v1/jobs/{id}``),
:func:`release` (``DELETE``) and :func:`set_scenario` (``PUT /v1/grid/scenario``) are the only
writers of the fleet. Each takes the fleet's lock first (:func:`advisor.service.db.lock_fleet`)
and reads the running fleet inside it (as of the fleet row's state, :func:`fleet_jobs`), so two
requests racing for the last margin are screened one after the other: margins of lines at
different frequencies do not simply add, so nothing short of a screen of the whole fleet with the
new job in it can say whether it fits.

The physics is the library's (:mod:`advisor.admission`); this module only keeps the books.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import bindparam, delete, insert, select, update
from sqlalchemy.orm import Session

from .. import __version__
from ..case import Case, Job
from ..errors import _NO_VALUE, CaseError
from ..jsonable import jsonable
from . import audit
from .auth import Actor
from .db import DecisionRow, JobRow, Refusal, lock_fleet, utc_now

__all__ = [
    "AdmitError",
    "admit",
    "checked_job",
    "release",
    "resize",
    "running_jobs",
    "running_rows",
    "scenario_case",
    "set_scenario",
]


@dataclass
class AdmitError(Refusal):
    """A request that cannot be decided: ``status`` is the HTTP status (404, 409, 422) and
    ``detail`` FastAPI's error body (a string, or a list of ``{"loc", "msg", "type"}``).

    The writers raise it only before they have written anything (a :class:`Refusal`: the other
    writes of its batch stand)."""

    status: int
    detail: Any = field(default="")

    def __str__(self) -> str:
        return f"{self.status}: {self.detail}"


# ---- the library's admission (one place) ------------------------------------------------------
def _library():
    """The library's admission (:mod:`advisor.admission`): ``decide``, ``fleet_margins``,
    ``fixed_job``, ``case_hash``, ``validate_request``, ``with_scenario``."""
    from .. import admission

    return admission


# ---- the case and the jobs as data ---------------------------------------------------------------
def job_data(job: Job) -> dict[str, Any]:
    """A job as the plain data of a case file."""
    return job.model_dump(mode="json", exclude_none=True)


_PATH_PART = re.compile(r"\.?([^.\[\]]+)|\[(\d+)\]")


def _loc(field_path: str, prefix: tuple[str, ...]) -> list[str | int]:
    """A request error's field path (``job.schedule.steps``, as
    :func:`advisor.admission.validate_request` names it) as FastAPI's ``loc`` under ``prefix``
    (``("body", "job")``)."""
    path = field_path.removeprefix("job")
    out: list[str | int] = list(prefix)
    for name, index in _PATH_PART.findall(path):
        out.append(int(index) if index else name)
    return out


def case_error_detail(err: CaseError, prefix: tuple[str, ...]) -> list[dict[str, Any]]:
    """A :class:`CaseError` as FastAPI's 422 ``detail``: one entry per problem, with its path."""
    out = []
    for p in err.problems:
        if p.field.startswith("values."):  # a scenario column: its name holds a dot
            loc: list[str | int] = [*prefix, "values", p.field.removeprefix("values.")]
        else:
            loc = _loc(p.field, prefix)
        entry: dict[str, Any] = {"loc": loc, "msg": p.message, "type": "value_error"}
        if p.value is not _NO_VALUE:
            entry["input"] = jsonable(p.value) if _plain(p.value) else repr(p.value)
        out.append(entry)
    return out


def _plain(value: Any) -> bool:
    try:
        json.dumps(jsonable(value))
    except (TypeError, ValueError):
        return False
    return True


def checked_job(case: Case, job: dict[str, Any], prefix: tuple[str, ...] = ("body", "job")) -> Job:
    """A job checked as a case file's job is (:func:`advisor.admission.validate_request`: the
    schema, its site, sites and GPU model in the case, its schedule fields against its knob).

    Raises
    ------
    AdmitError
        422, naming each field under ``prefix``.
    """
    try:
        return _library().validate_request(case, job, source="request", field="job")
    except CaseError as err:
        raise AdmitError(422, case_error_detail(err, prefix)) from None


def running_rows(session: Session) -> list[JobRow]:
    """The running fleet's rows, in the order admitted (for listing: no job validated)."""
    query = select(JobRow).order_by(JobRow.admitted_at, JobRow.job_id)
    return list(session.execute(query).scalars())


def running_jobs(session: Session) -> list[tuple[JobRow, Job]]:
    """The running fleet: each row with its job, in the order admitted."""
    return [(row, Job.model_validate(row.job)) for row in running_rows(session)]


_JOBS_TABLE = JobRow.__table__

#: Cases at a scenario, kept by (case, values): the library keeps its per-case work (the grid,
#: each job's lines) by the case object, so the same hour must give the same object.
_SCENARIO_CASES: OrderedDict[tuple[int, str], tuple[Case, Case]] = OrderedDict()
_SCENARIO_CASES_KEPT = 4


#: The running fleet's jobs as of one state of the fleet row (the database's URL, the row's
#: version and time, read under the lock), so an admission does not re-read and re-validate
#: every running job: any change of the fleet bumps the version in the same transaction.
_FLEET_JOBS: dict[str, tuple[tuple[int, Any], list[Job]]] = {}


#: Each running job last read from a database, with the stored data it was validated from
#: (by the database's URL, then the job's id): a job whose stored data is unchanged is the same
#: Job, so a process that finds the fleet changed by another (a second worker, a replica)
#: validates only the jobs that changed.
_FLEET_SOURCES: dict[str, dict[str, tuple[dict[str, Any], Job]]] = {}

_RUNNING = select(_JOBS_TABLE.c.job_id, _JOBS_TABLE.c.job).order_by(
    _JOBS_TABLE.c.admitted_at, _JOBS_TABLE.c.job_id
)


def fleet_jobs(session: Session, fleet) -> list[Job]:
    """The running jobs at the locked ``fleet`` row's state, in the order admitted.

    Kept per state of the fleet row; at a new state (another process wrote) the jobs are read
    again, and each one's stored data compared with what its Job was validated from: equal
    data, the same Job (validation is a function of the data); other data, validated anew.
    """
    where = str(session.get_bind().url)
    state = (fleet.version, fleet.updated_at)
    kept = _FLEET_JOBS.get(where)
    if kept is not None and kept[0] == state:
        return list(kept[1])
    known = _FLEET_SOURCES.get(where, {})
    jobs: list[Job] = []
    sources: dict[str, tuple[dict[str, Any], Job]] = {}
    for job_id, data in session.connection().execute(_RUNNING):
        got = known.get(job_id)
        job = got[1] if got is not None and got[0] == data else Job.model_validate(data)
        jobs.append(job)
        sources[job_id] = (data, job)
    _FLEET_SOURCES[where] = sources
    _FLEET_JOBS[where] = (state, jobs)
    return list(jobs)


def scenario_case(case: Case, scenario: dict[str, Any]) -> Case:
    """The case at the grid's hour of now (``with_scenario``), or the case itself; the same
    object for the same values (the last few kept).

    Raises
    ------
    CaseError
        For a column the case has no mode or area for, or a value out of range.
    """
    values = (scenario or {}).get("values") or {}
    if not values:
        return case
    key = (id(case), json.dumps(values, sort_keys=True))
    kept = _SCENARIO_CASES.get(key)
    if kept is not None and kept[0] is case:
        _SCENARIO_CASES.move_to_end(key)
        return kept[1]
    out = _library().with_scenario(case, values)
    _SCENARIO_CASES[key] = (case, out)
    while len(_SCENARIO_CASES) > _SCENARIO_CASES_KEPT:
        _SCENARIO_CASES.popitem(last=False)
    return out


def request_sha256(body: dict[str, Any]) -> str:
    """SHA-256 of a request body's canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _response(row: DecisionRow, replayed: bool) -> dict[str, Any]:
    """A recorded decision's response body as first given: the stored response with the row's
    id and time put back in their places (:func:`_record`; rows written before kept them in
    the response itself, the same values)."""
    return {
        "decision_id": row.id,
        **row.response,
        "created_at": audit.iso(row.created_at),
        "replayed": replayed,
    }


def _decision_body(decision, case_hash: str, scenario: dict[str, Any]) -> dict[str, Any]:
    d = decision.to_json()
    job = d.get("job")
    return {
        "outcome": d["outcome"],
        "job_id": job["name"] if job else None,
        "job": job,
        "instruction": d.get("instruction"),
        "reason": d.get("reason", ""),
        "margins": d.get("margins", []),
        "binding": d.get("binding"),
        "safe_windows_s": d.get("safe_windows_s", []),
        "change": d.get("change"),
        "case_hash": case_hash,
        "advisor_version": __version__,
        "scenario": scenario or {},  # the grid's hour it was decided at (empty: the case's)
    }


_DECISIONS = DecisionRow.__table__
_JOBS = JobRow.__table__

# The hot statements, built once (SQLAlchemy then neither builds them nor their cache key per
# request); their values are bound at execution.
_SEEN_KEY = select(_DECISIONS.c.id, _DECISIONS.c.request_sha256).where(
    _DECISIONS.c.idempotency_key == bindparam("b_key")
)
_INSERT_DECISION = insert(_DECISIONS).returning(_DECISIONS.c.id)
_INSERT_JOB = insert(_JOBS)
_DELETE_JOB = delete(_JOBS).where(_JOBS.c.job_id == bindparam("b_job_id"))


def _record(
    session: Session,
    kind: str,
    body: dict[str, Any],
    response: dict[str, Any],
    actor: Actor,
    key: str | None = None,
) -> dict[str, Any]:
    """Insert the decision's row (one Core ``INSERT ... RETURNING``, no ORM object); its
    response body, with its id and time.

    The row keeps the response as given less its ``decision_id`` and ``created_at``, which are
    the row's own ``id`` and ``created_at`` columns (:func:`_response` puts them back in their
    places), so the row is written once, its id unknown until then.
    """
    now = utc_now()
    decision_id = (
        session.connection()
        .execute(
            _INSERT_DECISION,
            {
                "kind": kind,
                "idempotency_key": key,
                "request_sha256": request_sha256(body),
                "request": body,
                "job_id": response.get("job_id"),
                "outcome": response["outcome"],
                "response": response,
                "margins": response.get("margins", []),
                "case_hash": response["case_hash"],
                "advisor_version": response["advisor_version"],
                "actor": actor.name,
                "created_at": now,
            },
        )
        .scalar_one()
    )
    out = {"decision_id": decision_id, **response, "created_at": audit.iso(now)}
    return {**out, "_at": now}


def _refresh_margins(
    session: Session,
    fleet,
    case: Case,
    jobs: list[Job],
    margins: list[dict[str, Any]] | None = None,
) -> None:
    """The fleet row after a change: the margins of ``jobs`` (the fleet as it now runs; or
    ``margins`` when the decision already screened exactly that fleet), a new version; ``jobs``
    kept for the next write under the new state (a state that is never committed is never read
    back, so never hit). The row is written when the transaction flushes (once for a batch)."""
    if margins is None:
        margins = jsonable(_library().fleet_margins(case, jobs))
    fleet.margins = margins
    fleet.version += 1
    fleet.updated_at = utc_now()
    _FLEET_JOBS[str(session.get_bind().url)] = ((fleet.version, fleet.updated_at), list(jobs))


def _answer(recorded: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in recorded.items() if k != "_at"}
    out["replayed"] = False
    return out


def _running(running: list[Job], job_id: str) -> Job:
    """The running job named ``job_id`` (a running job's row is keyed by its name)."""
    for job in running:
        if job.name == job_id:
            return job
    raise AdmitError(404, f"no running job {job_id!r}")


# ---- the writers ---------------------------------------------------------------------------------
def admit(
    session: Session,
    case: Case,
    request: dict[str, Any],
    actor: Actor,
    job: Job | None = None,
) -> dict[str, Any]:
    """Decide a job's admission against the fleet running now, and reserve it if admitted.

    Parameters
    ----------
    session : Session
        A writing transaction (:meth:`advisor.service.db.Database.write`); committed by the
        caller.
    case : Case
        The service's case: the grid, the sites, the limit (its own ``jobs`` are not the fleet).
    request : dict
        ``{"idempotency_key": str, "job": {case-file job}}`` as posted.
    actor : Actor
        Who asked (recorded).
    job : Job, optional
        ``request["job"]`` as :func:`checked_job` gave it, when the caller checked it before
        taking the fleet's lock (checked here otherwise).

    Returns
    -------
    dict
        The decision's response body (``replayed`` true when the key was seen before).

    Raises
    ------
    AdmitError
        409 for a key seen with another body or a job name already running, 422 for a job the
        case's schema refuses.
    """
    key = request["idempotency_key"]
    if job is None:
        job = checked_job(case, request["job"])
    fleet = lock_fleet(session)
    seen = session.connection().execute(_SEEN_KEY, {"b_key": key}).first()
    if seen is not None:
        if seen.request_sha256 != request_sha256(request):
            raise AdmitError(
                409,
                f"idempotency_key {key!r} was used with another request body "
                f"(decision {seen.id}); use a new key for a new request",
            )
        return _response(session.get(DecisionRow, seen.id), replayed=True)
    running = fleet_jobs(session, fleet)
    if any(j.name == job.name for j in running):
        raise AdmitError(409, f"job {job.name!r} is already running; release it first")
    lib = _library()
    now_case = scenario_case(case, fleet.scenario)
    decision = lib.decide(now_case, running, job)
    response = _decision_body(decision, lib.case_hash(case), fleet.scenario)
    recorded = _record(session, "admission", request, response, actor, key)
    if decision.job is not None:
        session.connection().execute(
            _INSERT_JOB,
            {
                "job_id": decision.job.name,
                "job": response["job"],
                "request": request["job"],
                "decision_id": recorded["decision_id"],
                "admitted_at": recorded["_at"],
            },
        )
        # the decision screened the fleet with the job in it: its rows are the fleet's now
        _refresh_margins(
            session, fleet, now_case, [*running, decision.job], margins=response["margins"]
        )
    return _answer(recorded)


def resize(
    session: Session,
    case: Case,
    job_id: str,
    gpus: int,
    actor: Actor,
    key: str | None = None,
) -> dict[str, Any]:
    """Screen a running job at a new size against the rest of the fleet; resize it if it fits,
    else leave it as it is (``defer``).

    Parameters
    ----------
    session : Session
        A writing transaction (:meth:`advisor.service.db.Database.write`); committed by the
        caller.
    case : Case
        The service's case.
    job_id : str
        The running job's name.
    gpus : int
        The new size [GPUs].
    actor : Actor
        Who asked (recorded).
    key : str, optional
        The client's idempotency key. With it, the same key returns the resize decision it
        made (``replayed`` true, nothing changed), whether or not the job still runs. The key
        shares the decisions' unique ``idempotency_key`` column with the admissions; a key
        is the same request only if the row it names is a ``resize`` whose request hash is
        this one's. The hash (:func:`request_sha256`) is of the body recorded,
        ``{"idempotency_key", "job_id", "gpus"}``: the job id is in it, so the same key for
        another job or size is another request, and an admission's body
        (``{"idempotency_key", "job"}``) never hashes the same; the row's ``kind`` is
        compared as well, so a key an admission used is refused by its kind, not only by its
        hash. Without it, every resize is decided and recorded (a retry decides again).

    Returns
    -------
    dict
        The decision's response body.

    Raises
    ------
    AdmitError
        404 for a job not running, 409 for a key seen with another request (its decision
        named), 422 for a size the schema refuses.
    """
    fleet = lock_fleet(session)
    body: dict[str, Any] = {"job_id": job_id, "gpus": gpus}
    if key is not None:
        body["idempotency_key"] = key
        seen = _seen_resize(session, key, body)
        if seen is not None:
            return seen
    running = fleet_jobs(session, fleet)
    asked = job_data(_running(running, job_id))
    asked["gpus"] = gpus
    asked.pop("min_gpus", None)
    resized = checked_job(case, asked, prefix=("body",))
    others = [j for j in running if j.name != job_id]
    lib = _library()
    now_case = scenario_case(case, fleet.scenario)
    decision = lib.decide(now_case, others, lib.fixed_job(resized))
    response = _decision_body(decision, lib.case_hash(case), fleet.scenario)
    response["job_id"] = job_id
    recorded = _record(session, "resize", body, response, actor, key)
    if decision.job is not None:
        session.connection().execute(
            update(_JOBS)
            .where(_JOBS.c.job_id == job_id)
            .values(job=job_data(decision.job), decision_id=recorded["decision_id"])
        )
        now_running = [decision.job if j.name == job_id else j for j in running]
        _refresh_margins(session, fleet, now_case, now_running, margins=response["margins"])
    return _answer(recorded)


#: A key's decision with its kind and job (built once; the value bound at execution).
_SEEN_KEY_OF = select(
    _DECISIONS.c.id, _DECISIONS.c.kind, _DECISIONS.c.job_id, _DECISIONS.c.request_sha256
).where(_DECISIONS.c.idempotency_key == bindparam("b_key"))


def _seen_resize(session: Session, key: str, body: dict[str, Any]) -> dict[str, Any] | None:
    """The recorded response of a resize keyed ``key`` with this ``body`` (``replayed``), or
    None for a key not seen; read inside the fleet's lock, so racing retries decide once.

    Raises
    ------
    AdmitError
        409 for a key seen with another request: another job or size, or an admission's key.
    """
    seen = session.connection().execute(_SEEN_KEY_OF, {"b_key": key}).first()
    if seen is None:
        return None
    if seen.kind != "resize" or seen.request_sha256 != request_sha256(body):
        what = f"{'an' if seen.kind == 'admission' else 'a'} {seen.kind}"
        if seen.job_id is not None:  # a deferred admission's row names no job
            what += f" of job {seen.job_id!r}"
        raise AdmitError(
            409,
            f"idempotency_key {key!r} was used with another request body (decision {seen.id}, "
            f"{what}); use a new key for a new request",
        )
    return _response(session.get(DecisionRow, seen.id), replayed=True)


def release(session: Session, case: Case, job_id: str, actor: Actor) -> dict[str, Any]:
    """Release a running job (its lines no longer reserved); recorded as a ``released``
    decision.

    Raises
    ------
    AdmitError
        404 for a job not running.
    """
    fleet = lock_fleet(session)
    running = fleet_jobs(session, fleet)
    _running(running, job_id)
    session.connection().execute(_DELETE_JOB, {"b_job_id": job_id})
    rest = [j for j in running if j.name != job_id]
    lib = _library()
    now_case = scenario_case(case, fleet.scenario)
    _refresh_margins(session, fleet, now_case, rest)
    response = {
        "outcome": "released",
        "job_id": job_id,
        "margins": fleet.margins,
        "case_hash": lib.case_hash(case),
        "advisor_version": __version__,
    }
    _record(session, "release", {"job_id": job_id}, response, actor)
    return {"job_id": job_id, "released": True}


def set_scenario(
    session: Session, case: Case, body: dict[str, Any], actor: Actor
) -> dict[str, Any]:
    """Set the grid's hour of now (``{"hour": str|None, "values": {column: float}}``); the
    running fleet's margins are re-screened at it. Admissions after it screen against it.

    Raises
    ------
    AdmitError
        422 for a column the case has no mode or area for, or a value its schema refuses.
    """
    fleet = lock_fleet(session)
    scenario = {"hour": body.get("hour"), "values": dict(body.get("values") or {})}
    try:
        now_case = scenario_case(case, scenario)
    except CaseError as err:
        raise AdmitError(422, case_error_detail(err, ("body",))) from None
    fleet.scenario = scenario
    _refresh_margins(session, fleet, now_case, [j for _, j in running_jobs(session)])
    return {"scenario": scenario, "margins": fleet.margins, "set_by": actor.name}
