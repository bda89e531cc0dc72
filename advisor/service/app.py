"""The FastAPI application of ``advisor serve`` (the HTTP contract of issue 19).

:func:`create_app` builds it from a case and a database URL; :func:`app_from_env` is the
factory uvicorn's workers call (``--workers N``), reading the same settings from the
environment. The application holds no state outside the database: several workers or replicas
may share one PostgreSQL.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import tempfile
import time
from collections.abc import Awaitable, Callable
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, HTTPException, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select, text
from sqlalchemy.exc import OperationalError

from .. import __version__
from ..case import Case, Job, case_from_dict, load_case
from ..errors import CaseError
from . import admit as admission
from . import audit, migrations
from .auth import Actor, TokenCache, may, verify_token
from .db import DEFAULT_DB_URL, Database, JobRow, fleet_row, json_bytes, lock_fleet
from .metrics import Metrics
from .status import render_status, status_data

__all__ = ["AdmissionRequest", "ResizeRequest", "ScenarioRequest", "app_from_env", "create_app"]

log = logging.getLogger("advisor.service")

#: Environment variables :func:`app_from_env` reads (``advisor serve`` sets them).
ENV_CASE = "ADVISOR_SERVE_CASE"
ENV_DB = "ADVISOR_SERVE_DB"
ENV_PRIVATE = "ADVISOR_SERVE_PRIVATE"
ENV_K8S_OPEN = "ADVISOR_SERVE_K8S_WEBHOOK_OPEN"


#: Wall-time limit of the mixed-integer solve of ``GET /v1/plan`` [s]: past it the best plan
#: found is returned as ``feasible`` with its gap (a request is not held for long).
PLAN_TIME_LIMIT_S = 30.0


class AdmissionRequest(BaseModel):
    """``POST /v1/admissions``: a job as a case file declares it, and the client's key."""

    model_config = ConfigDict(extra="forbid")

    idempotency_key: str = Field(
        min_length=1,
        max_length=255,
        description="The client's key: the same key returns the same decision (a retry).",
    )
    job: Job = Field(description="The job as a case file's `jobs:` entry declares it.")


class ResizeRequest(BaseModel):
    """``PATCH /v1/jobs/{job_id}``: the job's new size, and the client's key if it has one."""

    model_config = ConfigDict(extra="forbid", strict=True)

    gpus: int = Field(ge=1, le=10**9, description="The new size [GPUs].")
    idempotency_key: str | None = Field(
        None,
        min_length=1,
        max_length=255,
        description="The client's key, optional: the same key returns the same decision (a "
        "retry); keys are shared with the admissions'. Without it every resize is decided.",
    )


class ScenarioRequest(BaseModel):
    """``PUT /v1/grid/scenario``: the grid's hour of now, as the sweep's scenario columns."""

    model_config = ConfigDict(extra="forbid")

    hour: str | None = Field(None, description="The hour's label (as in a scenario table).")
    values: dict[str, float] = Field(
        default_factory=dict,
        description="`<mode>.frequency_hz` [Hz], `<mode>.damping_ratio` [-], "
        "`<area>.kinetic_energy_gws` [GW s]; empty: the case's own modes.",
    )


#: The route whose body's ``job`` is a case file's job: its 422 answers carry the case loader's
#: messages (:func:`validation_detail`).
ADMISSIONS_PATH = "/v1/admissions"
_JOB_LOC = ("body", "job")


def validation_detail(
    case: Case, route_path: str | None, err: RequestValidationError
) -> list[dict[str, Any]]:
    """A 422 ``detail``: FastAPI's own, except that under ``POST /v1/admissions`` the errors of
    the body's ``job`` are the case loader's (:func:`advisor.service.admit.checked_job`, the
    messages ``advisor screen`` gives for a case file's job, with their hints: a duty of 80 is
    "a fraction, so 80 % is 0.8", an unknown key is "not in the case schema").

    FastAPI validates the body before the route runs, so without this its raw pydantic messages
    would be the answer. Each loader entry keeps ``loc`` (under ``["body", "job"]``), ``msg``
    and ``input``; its ``type`` is pydantic's where FastAPI's error has the same ``loc``
    (``less_than``, ``extra_forbidden``), ``value_error`` otherwise. The body's other errors
    (``idempotency_key``, a body that is no JSON object, a body without a ``job``) stay
    FastAPI's, and so do the job's if the loader takes the job (not seen: the schema is the
    same model).
    """
    errors = jsonable_encoder(err.errors())
    body = err.body
    on_job = [e for e in errors if tuple(e.get("loc", ())[:2]) == _JOB_LOC]
    if route_path != ADMISSIONS_PATH or not on_job or not isinstance(body, dict):
        return errors
    if "job" not in body:  # no job at all: FastAPI's "Field required" says it
        return errors
    try:
        admission.checked_job(case, body["job"])
    except admission.AdmitError as refused:
        loader = refused.detail
    else:
        return errors
    types = {tuple(e["loc"]): e["type"] for e in on_job}
    rest = [e for e in errors if tuple(e.get("loc", ())[:2]) != _JOB_LOC]
    return rest + [{**e, "type": types.get(tuple(e["loc"]), e["type"])} for e in loader]


_bearer = HTTPBearer(auto_error=False, description="A token from `advisor serve token create`.")


def _json(body: Any, status_code: int = 200) -> Response:
    """A decision's answer as JSON (:func:`advisor.service.db.json_bytes`: orjson; its values
    are plain JSON already, ``jsonable``'s, non-finite numbers as null)."""
    return Response(json_bytes(body), status_code=status_code, media_type="application/json")


def _case_with_jobs(case: Case, jobs: list[dict[str, Any]]) -> Case:
    data = case.model_dump(mode="json", exclude_none=True)
    data["jobs"] = jobs
    return case_from_dict(data, source=f"{case.source} (running fleet)")


def _log_decision(out: dict[str, Any], actor: Actor) -> None:
    """One line per decision (its id, outcome, job and who asked; never a token)."""
    binding = out.get("binding") or {}
    margin = binding.get("margin_mhz")
    log.info(
        "decision %s%s: %s %s by %s (binding %s at %s, margin %s mHz)",
        out.get("decision_id"),
        " (replayed)" if out.get("replayed") else "",
        out.get("outcome"),
        out.get("job_id") or "-",
        actor.name,
        binding.get("mode"),
        binding.get("area"),
        "-" if margin is None else f"{margin:.4g}",
    )


def _planned(row: JobRow) -> dict[str, Any]:
    """A running job as the optimiser re-plans it: its request (the owner's knob, candidate
    sites) at the size it runs at (a resize moves it), its ``min_gpus`` no larger."""
    job = dict(row.request)
    gpus = row.job["gpus"]
    job["gpus"] = gpus
    if job.get("min_gpus") is not None:
        job["min_gpus"] = min(job["min_gpus"], gpus)
    return job


def _check_running(case: Case, jobs: list[dict[str, Any]]) -> None:
    """The running jobs in the database still fit the case (their sites and GPU models exist):
    a service restarted on another case must not screen jobs it cannot place.

    Raises
    ------
    CaseError
        Naming the case and each running job it refuses.
    """
    problems = []
    for job in jobs:
        try:
            admission._library().validate_request(case, job, source="database", field="job")
        except CaseError as err:
            name = job.get("name", "?")
            problems += [replace(p, field=f"running job {name!r}: {p.field}") for p in err.problems]
    if problems:
        raise CaseError(case.source, problems)


def create_app(
    case: Case | str | Path,
    db_url: str = DEFAULT_DB_URL,
    *,
    private: bool = False,
    k8s_webhook_open: bool = False,
    migrate: bool = True,
) -> FastAPI:
    """The service's application.

    Parameters
    ----------
    case : Case, str or pathlib.Path
        The grid, sites and limit (a case file, packaged name or loaded case). Its own ``jobs``
        are not the running fleet: the service starts from the database's fleet.
    db_url : str
        SQLAlchemy URL of the database (SQLite file by default, ``postgresql+psycopg://...``).
    private : bool
        The status page at ``/`` asks for a viewer token too (public read-only otherwise).
    k8s_webhook_open : bool
        The Kubernetes webhooks take requests without a token (the API server presents none).
    migrate : bool
        Migrate the database to the head revision first (Alembic).

    Raises
    ------
    CaseError
        For a case that cannot be loaded.
    """
    case = load_case(case)
    lib = admission._library()
    case_hash = lib.case_hash(case)
    db = Database(db_url)
    if migrate:
        migrations.upgrade(db.engine)
    with db.write() as s:  # the margins of the fleet as it stands, under this case
        fleet = lock_fleet(s)
        running = admission.running_jobs(s)
        _check_running(case, [row.job for row, _ in running])
        admission._refresh_margins(
            s, fleet, admission.scenario_case(case, fleet.scenario), [j for _, j in running]
        )
    metrics = Metrics(db)

    app = FastAPI(
        title="advisor serve",
        version=__version__,
        description="Admission of AI training jobs against the grid's electromechanical modes: "
        f"case {case.name!r} ({case_hash[:12]}).",
    )
    app.state.db = db
    app.state.case = case
    app.state.metrics = metrics

    def read_token(token: str) -> Actor | None:
        with db.read() as s:
            return verify_token(s, token)

    tokens = TokenCache(read_token)  # a token found is trusted for TOKEN_CACHE_S (10 s)

    async def actor_of(creds: HTTPAuthorizationCredentials | None) -> Actor:
        if creds is None or creds.scheme.lower() != "bearer" or not creds.credentials:
            raise HTTPException(
                401, "a bearer token is required", headers={"WWW-Authenticate": "Bearer"}
            )
        # a token kept is checked on the event loop; one to read, in the thread pool
        actor = tokens.kept(creds.credentials)
        if actor is None:
            actor = await run_in_threadpool(tokens.actor, creds.credentials)
        if actor is None:
            raise HTTPException(401, "invalid token", headers={"WWW-Authenticate": "Bearer"})
        return actor

    def needs(right: str) -> Callable[..., Any]:
        async def dependency(
            creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
        ) -> Actor:
            actor = await actor_of(creds)
            if not may(actor.role, right):
                raise HTTPException(403, f"role {actor.role!r} may not {right}")
            return actor

        return dependency

    reader = Depends(needs("read"))
    scheduler = Depends(needs("schedule"))
    admin = Depends(needs("admin"))

    @app.exception_handler(admission.AdmitError)
    def _admit_error(request: Request, err: admission.AdmitError) -> JSONResponse:
        return JSONResponse({"detail": err.detail}, status_code=err.status)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, err: RequestValidationError) -> JSONResponse:
        route = getattr(request.scope.get("route"), "path", None)
        # the loader re-checks the job against the whole case (0.05-0.2 ms here): off the loop
        detail = await run_in_threadpool(validation_detail, case, route, err)
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(OperationalError)
    def _db_error(request: Request, err: OperationalError) -> JSONResponse:
        log.warning("database unavailable: %s", type(err.orig).__name__)
        return JSONResponse(
            {"detail": "the database is unavailable or busy; retry with the same key"},
            status_code=503,
        )

    def timed(kind: str, fn: Callable[[], dict[str, Any]]) -> Any:
        """``fn()``'s body as the response, its time observed; the body is plain JSON already
        (the decision's), so it is sent as it is, not re-validated against the route's
        ``dict[str, Any]``."""
        start = time.perf_counter()
        try:
            return _json(fn())
        finally:
            metrics.latency_s.labels(kind).observe(time.perf_counter() - start)

    def admit_op(body: dict[str, Any], actor: Actor) -> Callable[[Any], dict[str, Any]]:
        """The admission's write, its job checked against the schema first (before the
        fleet's lock: it reads no fleet)."""
        job = admission.checked_job(case, body["job"])
        return lambda s: admission.admit(s, case, body, actor, job=job)

    def do_admit(body: dict[str, Any], actor: Actor) -> dict[str, Any]:
        out = db.batched(admit_op(body, actor))
        _log_decision(out, actor)
        return out

    async def timed_async(kind: str, fn: Callable[[], Awaitable[dict[str, Any]]]) -> Any:
        """:func:`timed` for a coroutine's body."""
        start = time.perf_counter()
        try:
            return _json(await fn())
        finally:
            metrics.latency_s.labels(kind).observe(time.perf_counter() - start)

    # ---- admissions and the running fleet ---------------------------------------------------
    # The two writes a scheduler makes most run on the event loop and wait for their batch's
    # commit without a thread each (Database.abatched); the screen runs in the writer thread.
    @app.post("/v1/admissions", tags=["admission"])
    async def post_admission(body: AdmissionRequest, actor: Actor = scheduler) -> dict[str, Any]:
        """Decide a job's admission now: admit, admit_changed or defer; reserved if admitted."""
        data = {
            "idempotency_key": body.idempotency_key,
            "job": body.job.model_dump(mode="json", exclude_unset=True),
        }

        async def run() -> dict[str, Any]:
            out = await db.abatched(admit_op(data, actor))
            _log_decision(out, actor)
            return out

        return await timed_async("admission", run)

    @app.delete("/v1/jobs/{job_id:path}", tags=["admission"])
    async def delete_job(job_id: str, actor: Actor = scheduler) -> dict[str, Any]:
        """Release a running job."""

        async def run() -> dict[str, Any]:
            out = await db.abatched(lambda s: admission.release(s, case, job_id, actor))
            log.info("released %s by %s", job_id, actor.name)
            return out

        return await timed_async("release", run)

    @app.patch("/v1/jobs/{job_id:path}", tags=["admission"])
    def patch_job(job_id: str, body: ResizeRequest, actor: Actor = scheduler) -> dict[str, Any]:
        """Resize a running job if the fleet holds it at the new size (else it stays); with an
        ``idempotency_key``, a retry returns the decision made (``replayed``)."""
        key = body.idempotency_key

        def run() -> dict[str, Any]:
            out = db.batched(lambda s: admission.resize(s, case, job_id, body.gpus, actor, key))
            _log_decision(out, actor)
            return out

        return timed("resize", run)

    def job_json(row: JobRow) -> dict[str, Any]:
        return {
            "job_id": row.job_id,
            "job": row.job,
            "request": row.request,
            "decision_id": row.decision_id,
            "admitted_at": audit.iso(row.admitted_at),
        }

    @app.get("/v1/jobs", tags=["fleet"])
    def get_jobs(actor: Actor = reader) -> list[dict[str, Any]]:
        """The running jobs, as they run."""
        with db.read() as s:
            return [job_json(row) for row in admission.running_rows(s)]

    @app.get("/v1/jobs/{job_id:path}", tags=["fleet"])
    def get_job(job_id: str, actor: Actor = reader) -> dict[str, Any]:
        """One running job."""
        with db.read() as s:
            row = s.execute(select(JobRow).where(JobRow.job_id == job_id)).scalar()
            if row is None:
                raise HTTPException(404, f"no running job {job_id!r}")
            return job_json(row)

    @app.get("/v1/fleet", tags=["fleet"])
    def get_fleet(actor: Actor = reader) -> dict[str, Any]:
        """The screen of the running fleet: margins per mode and area, jobs, the scenario."""
        with db.read() as s:
            fleet = fleet_row(s)
            return {
                "margins": fleet.margins,
                "jobs": [job_json(row) for row in admission.running_rows(s)],
                "scenario": fleet.scenario or {},
                "version": fleet.version,
                "case_hash": case_hash,
            }

    def fleet_case(use_requests: bool) -> Case:
        with db.read() as s:
            fleet = fleet_row(s)
            rows = admission.running_rows(s)
            scenario = fleet.scenario
        if not rows:
            raise HTTPException(409, "no job is running: nothing to plan or report")
        now_case = admission.scenario_case(case, scenario)
        return _case_with_jobs(now_case, [_planned(r) if use_requests else r.job for r in rows])

    @app.get("/v1/plan", tags=["fleet"])
    def get_plan(actor: Actor = reader) -> dict[str, Any]:
        """The optimiser's re-plan of the running fleet (each job with its owner's knob), its
        mixed-integer solve within ``PLAN_TIME_LIMIT_S`` (30 s)."""
        from ..optimizer import optimize

        return optimize(fleet_case(use_requests=True), time_limit_s=PLAN_TIME_LIMIT_S).to_dict()

    @app.get("/v1/report", tags=["fleet"], response_class=HTMLResponse)
    def get_report(actor: Actor = reader) -> HTMLResponse:
        """The compliance report of the running fleet as it stands (HTML)."""
        from ..report import report

        placed = fleet_case(use_requests=False)
        with tempfile.TemporaryDirectory(prefix="advisor-report-") as tmp:
            out = report(placed, Path(tmp) / "report")
            return HTMLResponse((out / "report.html").read_text("utf-8"))

    @app.put("/v1/grid/scenario", tags=["grid"])
    def put_scenario(body: ScenarioRequest, actor: Actor = admin) -> dict[str, Any]:
        """Set the grid's hour of now; admissions after it screen against its modes."""
        with db.write() as s:
            return admission.set_scenario(s, case, body.model_dump(mode="json"), actor)

    @app.get("/v1/decisions", tags=["audit"])
    def get_decisions(
        since: Annotated[str | None, Query(description="ISO 8601 time (UTC if no zone)")] = None,
        actor: Actor = reader,
    ) -> list[dict[str, Any]]:
        """Every decision at or after ``since``: inputs, case hash, version, margins, actor."""
        try:
            when = audit.parse_since(since)
        except CaseError as err:
            raise RequestValidationError(
                [{"loc": ("query", "since"), "msg": err.problems[0].message, "type": "value"}]
            ) from None
        with db.read() as s:
            return audit.decisions(s, when)

    # ---- operations --------------------------------------------------------------------------
    @app.get("/healthz", tags=["operations"])
    def healthz() -> dict[str, str]:
        """The process answers."""
        return {"status": "ok"}

    @app.get("/readyz", tags=["operations"])
    def readyz() -> JSONResponse:
        """The database answers and its schema is at the head migration."""
        try:
            with db.read() as s:
                s.execute(text("SELECT 1"))
            current = migrations.current_revision(db.engine)
        except OperationalError as err:
            return JSONResponse(
                {"status": "unavailable", "detail": f"database: {type(err.orig).__name__}"}, 503
            )
        head = migrations.head_revision(db.engine)
        body = {"status": "ready", "revision": current, "head": head}
        if current != head:
            body["status"] = "migrations behind"
            return JSONResponse(body, 503)
        return JSONResponse(body)

    @app.get("/metrics", tags=["operations"])
    def get_metrics() -> Response:
        """Prometheus metrics."""
        return Response(metrics.render(), media_type=CONTENT_TYPE_LATEST)

    page_deps = [reader] if private else []

    @app.get("/", tags=["operations"], response_class=HTMLResponse, dependencies=page_deps)
    def status_page() -> HTMLResponse:
        """The status page: margins per mode and area, the jobs, the last decisions."""
        return HTMLResponse(render_status(status_data(db, case.name, case_hash)))

    _include_k8s(app, db, case, do_admit, scheduler, open_=k8s_webhook_open)
    return app


def _include_k8s(app: FastAPI, db: Database, case: Case, do_admit, scheduler, open_: bool) -> None:
    """The Kubernetes webhooks (``advisor.integrations.kubernetes``, where it is installed):
    ``make_router(admit, release=..., dependencies=...)`` with ``admit(body, actor)`` (``body``
    as ``POST /v1/admissions``'s, ``actor`` the name recorded as who asked) and
    ``release(job_id)``; refusals raise :class:`advisor.service.admit.AdmitError` (``status``,
    ``detail``). The scheduler role's token is asked unless ``open_``."""
    if (
        importlib.util.find_spec("advisor.integrations") is None
        or importlib.util.find_spec("advisor.integrations.kubernetes") is None
    ):
        return
    from ..integrations.kubernetes import make_router

    def admit(body: dict[str, Any], actor: str) -> dict[str, Any]:
        return do_admit(body, Actor(actor, "scheduler"))

    def release(job_id: str) -> dict[str, Any]:
        actor = Actor("k8s-webhook", "scheduler")
        return db.batched(lambda s: admission.release(s, case, job_id, actor))

    deps = [] if open_ else [scheduler]
    app.include_router(make_router(admit, release=release, dependencies=deps))


def _flag(name: str) -> bool:
    return os.environ.get(name, "") not in ("", "0")


def app_from_env() -> FastAPI:
    """The application of the settings ``advisor serve`` puts in the environment (a factory
    for uvicorn's workers); its decisions logged at INFO on stderr beside uvicorn's lines."""
    if not log.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s:     %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
    return create_app(
        os.environ[ENV_CASE],
        os.environ.get(ENV_DB, DEFAULT_DB_URL),
        private=_flag(ENV_PRIVATE),
        k8s_webhook_open=_flag(ENV_K8S_OPEN),
        migrate=False,  # the command migrated before starting the workers
    )
