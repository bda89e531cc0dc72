"""Kubernetes admission webhooks: a pod that declares its training schedule is screened when it
is created, and ``admit_changed`` is applied to it as a JSONPatch.

``make_router(admit)`` gives a FastAPI router with ``POST /k8s/validate`` (for a
``ValidatingWebhookConfiguration``) and ``POST /k8s/mutate`` (for a
``MutatingWebhookConfiguration``), which ``advisor serve`` includes (its ``--tls-cert`` /
``--tls-key`` serve them over HTTPS, which the API server requires). ``admit(body, actor)`` is
the service's admission: ``body`` the contract's ``POST /v1/admissions`` body
(``{"idempotency_key", "job"}``), ``actor`` who asked, the answer the decision, as plain dicts;
a refusal is an exception with an HTTP ``status`` (and ``detail``). :func:`client_admit` makes
one that asks a service over HTTP instead.

The format (kube-apiserver Admission v1, https://kubernetes.io/docs/reference/config-api/
apiserver-admission.v1/, and "Dynamic Admission Control", https://kubernetes.io/docs/reference/
access-authn-authz/extensible-admission-controllers/): the API server POSTs an
``AdmissionReview`` (``apiVersion: admission.k8s.io/v1``) whose ``request`` carries ``uid``,
``kind``, ``namespace``, ``name``, ``operation``, ``object``, ``oldObject``, ``dryRun``; the webhook
answers an ``AdmissionReview`` whose ``response`` carries the same ``uid``, ``allowed``,
``status: {code, message}`` when refused, ``warnings``, and for a mutation ``patchType:
"JSONPatch"`` with ``patch`` the base64 of a JSON Patch (RFC 6902) document.

Where a pod declares its job: annotations (:data:`advisor.integrations.declaration.ANNOTATIONS`),
``advisor.grid/iteration-period-s`` and ``advisor.grid/duty`` (required once any
``advisor.grid/`` annotation is there), optionally ``advisor.grid/gpus`` (the job's total; else the
pod's own ``resources.limits["nvidia.com/gpu"]`` summed over its containers),
``advisor.grid/min-gpus``, ``advisor.grid/knob`` (``pad:<s>``), ``advisor.grid/site`` (else the
router's ``default_site``), ``advisor.grid/gpu-model``, ``advisor.grid/job`` (the job's name
when several pods make one job: they share one decision; else the pod is the job). The job's
name in the service is ``<namespace>/<job>``. Its idempotency key is
``k8s-<namespace>-<job>-<request uid>``, made by the mutating webhook and written on the pod as
``advisor.grid/admission-key`` (overwriting any the owner set), so that the validating webhook
asks under the same key and sees the same decision, while a pod created again under an old name
(a StatefulSet's, a manifest applied again) is screened afresh: a replayed key reserves nothing.
The other pods of a job of several pods find its name running (409) and are allowed.

A pod that declares nothing is allowed and left untouched; so is any object not a pod.

What the answers do:

- ``admit``: allowed; the mutating webhook adds the annotation ``advisor.grid/decision`` (the
  decision's id, for the compliance file).
- ``admit_changed``: the mutating webhook patches the pod to the job as it will run: the
  annotations ``advisor.grid/iteration-period-s`` and ``advisor.grid/duty``, the environment
  ``ADVISOR_ITERATION_PERIOD_S`` and ``ADVISOR_DUTY`` of the training container (the one named by
  ``advisor.grid/container``, else the first asking for ``nvidia.com/gpu``, else the first), and,
  when the size changed and the pod is the whole job, ``resources.limits["nvidia.com/gpu"]`` (and
  its request, if set) of that container. A change it cannot apply to one pod (another site, the
  size of a job of several pods) is refused with the instruction. The validating webhook allows
  a pod only as it will run: a pod that still differs (no mutating webhook ran) is refused with
  the instruction.
- ``defer``: refused (``allowed: false``, ``status.code`` 403, ``status.message`` the reason and
  the change that would fit).
- no answer within ``timeout_s`` (or :class:`~advisor.integrations.client.NoAnswer`):
  ``on_no_answer="hold"`` (default) refuses the pod with the reason; ``"admit"`` allows it with a
  warning that it was not screened. The API server's own ``timeoutSeconds`` (at most 30 s) and
  ``failurePolicy: Fail`` hold the pod when the webhook itself does not answer.
- ``dryRun`` requests reserve nothing (the webhook is declared ``sideEffects: NoneOnDryRun``):
  allowed, with a warning that a dry run is not screened.
- ``DELETE`` of a pod that is its own job (its size its own: no ``advisor.grid/gpus``) releases
  it, if the router was given ``release``.
- a pod of ``generateName`` has no name at admission: its job is named
  ``<generateName><8 characters of the request uid>``, and the mutating webhook writes that name
  as ``advisor.grid/job`` on the pod, so that the validating webhook and the pod's ``DELETE``
  find the same job.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import anyio
from fastapi import APIRouter, Body, HTTPException

from advisor.integrations.client import (
    DEFAULT_TIMEOUT_S,
    AdvisorClient,
    NoAnswer,
    NoAnswerPolicy,
    change_text,
)
from advisor.integrations.declaration import ANNOTATIONS, DeclarationError, from_annotations

__all__ = [
    "ADMISSION_API_VERSION",
    "GPU_RESOURCE",
    "admission_job",
    "client_admit",
    "make_router",
    "mutation_patch",
]

ADMISSION_API_VERSION = "admission.k8s.io/v1"
#: The extended resource of NVIDIA's device plugin [GPUs].
GPU_RESOURCE = "nvidia.com/gpu"
JOB_ANNOTATION = "advisor.grid/job"
CONTAINER_ANNOTATION = "advisor.grid/container"
DECISION_ANNOTATION = "advisor.grid/decision"
KEY_ANNOTATION = "advisor.grid/admission-key"
ENV_PERIOD = "ADVISOR_ITERATION_PERIOD_S"
ENV_DUTY = "ADVISOR_DUTY"

#: ``admit(body, actor) -> decision``: ``body`` is ``POST /v1/admissions``'s (``idempotency_key``,
#: ``job``), ``actor`` the name recorded as who asked (``k8s-webhook:<the pod's creator>``)
Admit = Callable[[dict[str, Any], str], dict[str, Any]]
Release = Callable[[str], Any]


class _Refuse(Exception):
    """Refuse the request with this message (and the reservation, if any, released)."""


def _pointer(*parts: str | int) -> str:
    """A JSON Pointer (RFC 6901): ``~`` as ``~0`` and ``/`` as ``~1`` in each part."""
    return "".join("/" + str(p).replace("~", "~0").replace("/", "~1") for p in parts)


def _gpus_of(container: Mapping[str, Any]) -> int:
    resources = container.get("resources") or {}
    value = (resources.get("limits") or {}).get(GPU_RESOURCE)
    if value is None:
        value = (resources.get("requests") or {}).get(GPU_RESOURCE)
    return int(value) if value is not None else 0


def _training_container(pod: Mapping[str, Any]) -> int:
    """Index of the training container: named by annotation, else the first with GPUs, else 0."""
    containers = (pod.get("spec") or {}).get("containers") or []
    wanted = ((pod.get("metadata") or {}).get("annotations") or {}).get(CONTAINER_ANNOTATION)
    for i, c in enumerate(containers):
        if wanted is not None and c.get("name") == wanted:
            return i
    if wanted is not None:
        msg = f"annotation {CONTAINER_ANNOTATION}: no container named {wanted!r}"
        raise DeclarationError(CONTAINER_ANNOTATION, "", msg)
    for i, c in enumerate(containers):
        if _gpus_of(c) > 0:
            return i
    return 0


def admission_job(
    request: Mapping[str, Any], default_site: str | None = None
) -> tuple[dict[str, Any], str] | None:
    """The job a pod's admission request declares, and its idempotency key.

    Returns
    -------
    (dict, str) or None
        The case-file job (its ``name`` is ``<namespace>/<job>``) and the idempotency key:
        the pod's ``advisor.grid/admission-key`` if it carries one, else
        ``k8s-<namespace>-<job>-<request uid>``;
        None for an object that is not a pod or a pod that declares nothing.

    Raises
    ------
    DeclarationError
        A declaration that is wrong, incomplete, or without a GPU count or site.
    """
    kind = (request.get("kind") or {}).get("kind")
    pod = request.get("object") or request.get("oldObject") or {}
    if kind != "Pod" or not isinstance(pod, Mapping):
        return None
    metadata = pod.get("metadata") or {}
    decl = from_annotations(metadata.get("annotations"))
    if decl is None:
        return None
    namespace = request.get("namespace") or metadata.get("namespace") or "default"
    pod_name = request.get("name") or metadata.get("name")
    if not pod_name:
        prefix = metadata.get("generateName") or "pod-"
        pod_name = f"{prefix}{str(request.get('uid', ''))[:8]}"
    job = (metadata.get("annotations") or {}).get(JOB_ANNOTATION) or pod_name
    containers = (pod.get("spec") or {}).get("containers") or []
    gpus = sum(_gpus_of(c) for c in containers) or None
    out = decl.job(f"{namespace}/{job}", site=default_site, gpus=gpus)
    key = (metadata.get("annotations") or {}).get(KEY_ANNOTATION)
    return out, key or f"k8s-{namespace}-{job}-{request.get('uid', '')}"


def mutation_patch(
    pod: Mapping[str, Any], asked: Mapping[str, Any], fixed: Mapping[str, Any], decision_id: Any
) -> list[dict[str, Any]]:
    """The JSON Patch that turns ``pod`` into the job as it will run (``fixed``).

    Raises
    ------
    _Refuse
        A change one pod cannot take: another site, or a new size of a job of several pods (its
        size declared by ``advisor.grid/gpus``).
    """
    metadata = pod.get("metadata") or {}
    annotations = metadata.get("annotations") or {}
    ops: list[dict[str, Any]] = []
    if fixed.get("site") != asked.get("site"):
        msg = f"the advisor would admit it only at site {fixed.get('site')}"
        raise _Refuse(msg)
    period = float(fixed["iteration_period_s"])
    duty = float(fixed["duty"])
    for key, value in (("T", period), ("d", duty)):
        ops.append(
            {
                "op": "replace",
                "path": _pointer("metadata", "annotations", ANNOTATIONS[key]),
                "value": f"{value:.12g}",
            }
        )
    i = _training_container(pod)
    container = ((pod.get("spec") or {}).get("containers") or [{}])[i]
    env = container.get("env")
    wanted = {ENV_PERIOD: f"{period:.12g}", ENV_DUTY: f"{duty:.12g}"}
    if env is None:
        ops.append(
            {
                "op": "add",
                "path": _pointer("spec", "containers", i, "env"),
                "value": [{"name": k, "value": v} for k, v in wanted.items()],
            }
        )
    else:
        for name, value in wanted.items():
            at = next((j for j, e in enumerate(env) if e.get("name") == name), None)
            if at is None:
                ops.append(
                    {
                        "op": "add",
                        "path": _pointer("spec", "containers", i, "env", "-"),
                        "value": {"name": name, "value": value},
                    }
                )
            else:
                ops.append(
                    {
                        "op": "replace",
                        "path": _pointer("spec", "containers", i, "env", at),
                        "value": {"name": name, "value": value},
                    }
                )
    if int(fixed["gpus"]) != int(asked["gpus"]):
        if ANNOTATIONS["gpus"] in annotations:
            msg = f"the advisor would admit the job only on {fixed['gpus']} GPUs in all"
            raise _Refuse(msg)
        resources = container.get("resources") or {}
        for part in ("limits", "requests"):
            if GPU_RESOURCE in (resources.get(part) or {}):
                ops.append(
                    {
                        "op": "replace",
                        "path": _pointer("spec", "containers", i, "resources", part, GPU_RESOURCE),
                        "value": str(int(fixed["gpus"])),
                    }
                )
    ops.append(
        {
            "op": "add",
            "path": _pointer("metadata", "annotations", DECISION_ANNOTATION),
            "value": str(decision_id),
        }
    )
    return ops


def _matches(asked: Mapping[str, Any], fixed: Mapping[str, Any]) -> bool:
    """Whether the pod as asked is the job as it will run (period, duty, size, site)."""
    return (
        abs(float(asked["iteration_period_s"]) - float(fixed["iteration_period_s"])) <= 1e-9
        and abs(float(asked["duty"]) - float(fixed["duty"])) <= 1e-9
        and int(asked["gpus"]) == int(fixed["gpus"])
        and asked["site"] == fixed["site"]
    )


def client_admit(client: AdvisorClient) -> tuple[Admit, Release]:
    """``admit`` and ``release`` that ask a service over HTTP through ``client`` (the webhook in
    its own process; the actor is then the token's, and the argument dropped). The caller
    closes ``client``."""

    def admit(body: dict[str, Any], actor: str) -> dict[str, Any]:
        del actor
        return client.admit(body["job"], body["idempotency_key"])

    return admit, client.release


def _review(uid: str, allowed: bool, **fields: Any) -> dict[str, Any]:
    response: dict[str, Any] = {"uid": uid, "allowed": allowed}
    response.update({k: v for k, v in fields.items() if v})
    return {"apiVersion": ADMISSION_API_VERSION, "kind": "AdmissionReview", "response": response}


def _refused(uid: str, message: str) -> dict[str, Any]:
    return _review(uid, False, status={"code": 403, "message": message})


def make_router(
    admit: Admit,
    *,
    release: Release | None = None,
    default_site: str | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    on_no_answer: NoAnswerPolicy = "hold",
    dependencies: Sequence[Any] | None = None,
) -> APIRouter:
    """The webhooks' router: ``POST /k8s/validate`` and ``POST /k8s/mutate``.

    Parameters
    ----------
    admit : callable
        ``admit(body, actor) -> decision`` (the contract's ``POST /v1/admissions`` body and
        answer; a refusal raised with an HTTP ``status``).
    release : callable, optional
        ``release(job_id)``, called on the ``DELETE`` of a pod that is its own job.
    default_site : str, optional
        The cluster's site, for pods that do not declare ``advisor.grid/site``.
    timeout_s : float
        The longest wait for ``admit`` [s]; after it the no-answer policy applies.
    on_no_answer : {"hold", "admit"}
        Refuse the pod (default) or allow it unscreened, when ``admit`` does not answer.
    dependencies : sequence, optional
        FastAPI dependencies of both routes (the service's scheduler-role authentication).
    """
    router = APIRouter(dependencies=list(dependencies or []))

    async def decide(
        job: dict[str, Any], key: str, actor: str
    ) -> tuple[dict[str, Any] | None, str]:
        """The decision, or None and why there was no answer.

        A decision that comes after the timeout is kept by the service under ``key``."""
        try:
            with anyio.fail_after(timeout_s):
                body = {"idempotency_key": key, "job": job}
                answer = await anyio.to_thread.run_sync(admit, body, actor, abandon_on_cancel=True)
        except TimeoutError:
            return None, f"the admission service did not answer within {timeout_s:g} s"
        except NoAnswer as exc:
            return None, str(exc)
        return answer, ""

    async def free(name: str) -> str | None:
        """Release ``name``; None when done (or no ``release``), else what went wrong."""
        if release is None:
            return None
        try:
            with anyio.fail_after(timeout_s):
                await anyio.to_thread.run_sync(release, name, abandon_on_cancel=True)
        except (TimeoutError, NoAnswer) as exc:
            return f"advisor: {name} could not be released, its lines stay reserved: {exc}"
        except Exception as exc:  # a refusal with an HTTP status (404: nothing held)
            status = getattr(exc, "status", None)
            if not isinstance(status, int):
                raise
            if status != 404:
                return f"advisor: {name} could not be released ({status}): {exc}"
        return None

    def _request_of(review: Any) -> dict[str, Any]:
        if (
            not isinstance(review, dict)
            or review.get("apiVersion") != ADMISSION_API_VERSION
            or review.get("kind") != "AdmissionReview"
            or not isinstance(review.get("request"), dict)
            or not review["request"].get("uid")
        ):
            raise HTTPException(
                status_code=400,
                detail=f"expected an AdmissionReview of {ADMISSION_API_VERSION} with a request.uid",
            )
        return review["request"]

    async def handle(review: Any, mutate: bool) -> dict[str, Any]:
        request = _request_of(review)
        uid = str(request["uid"])
        operation = request.get("operation")
        if operation not in ("CREATE", "DELETE"):
            return _review(uid, True)
        try:
            found = admission_job(request, default_site)
        except DeclarationError as exc:
            if operation == "DELETE":  # a deletion is never refused
                return _review(uid, True)
            return _refused(uid, f"advisor: {exc.message}")
        if found is None:
            return _review(uid, True)
        job, key = found
        if mutate and operation == "CREATE":
            key = f"k8s-{job['name'].replace('/', '-', 1)}-{uid}"
        if operation == "DELETE":
            # a pod is its own job when its size is its own (no job total declared)
            own = ANNOTATIONS["gpus"] not in (
                ((request.get("oldObject") or {}).get("metadata") or {}).get("annotations") or {}
            )
            if own and not request.get("dryRun"):
                note = await free(job["name"])
                return _review(uid, True, warnings=[note] if note else None)
            return _review(uid, True)
        if request.get("dryRun"):
            return _review(uid, True, warnings=["advisor: a dry run is not screened"])
        try:
            user = (request.get("userInfo") or {}).get("username")
            decision, why = await decide(job, key, f"k8s-webhook:{user}" if user else "k8s-webhook")
        except Exception as exc:
            # the service's refusals (ServiceRefused over HTTP; the service's own AdmitError in
            # process) carry an HTTP status; a 409 is a decision already made for this job or
            # key: the job's name running (another pod of its job), or this request's key
            # asked again by the validating webhook with the pod as the mutation made it
            status = getattr(exc, "status", None)
            if not isinstance(status, int):
                raise
            detail = getattr(exc, "detail", exc)
            if status == 409:
                return _review(uid, True, warnings=[f"advisor: already decided: {detail}"])
            return _refused(uid, f"advisor: the service refused the request ({status}): {detail}")
        if decision is None:
            note = f"advisor: {why}"
            if on_no_answer == "admit":
                return _review(uid, True, warnings=[f"{note}; started unscreened"])
            return _refused(uid, f"{note}; held (on_no_answer=hold)")
        outcome = decision.get("outcome")
        reason = decision.get("reason") or ""
        if outcome == "defer":
            change = decision.get("change")
            extra = f"; the change that would fit: {change_text(change)}" if change else ""
            return _refused(uid, f"advisor: deferred: {reason}{extra}")
        if outcome not in ("admit", "admit_changed"):
            return _refused(uid, f"advisor: unknown outcome {outcome!r}")
        fixed = decision.get("job") or job
        instruction = decision.get("instruction") or reason
        if not mutate:
            if outcome == "admit_changed" and not _matches(job, fixed):
                return _refused(uid, f"advisor: admitted only as changed: {instruction}")
            return _review(uid, True)
        pod = request.get("object") or {}
        try:
            if outcome == "admit_changed":
                ops = mutation_patch(pod, job, fixed, decision.get("decision_id"))
            else:
                ops = [
                    {
                        "op": "add",
                        "path": _pointer("metadata", "annotations", DECISION_ANNOTATION),
                        "value": str(decision.get("decision_id")),
                    }
                ]
        except _Refuse as exc:
            note = await free(job["name"])
            extra = f" ({note})" if note else ""
            return _refused(uid, f"advisor: {exc}; {instruction}{extra}")
        ops.append(
            {"op": "add", "path": _pointer("metadata", "annotations", KEY_ANNOTATION), "value": key}
        )
        metadata = pod.get("metadata") or {}
        if not (request.get("name") or metadata.get("name")) and JOB_ANNOTATION not in (
            metadata.get("annotations") or {}
        ):
            # a pod of generateName has no name yet: its job's name is written on it, so that
            # the validating webhook (and the pod's DELETE) find the same job
            ops.append(
                {
                    "op": "add",
                    "path": _pointer("metadata", "annotations", JOB_ANNOTATION),
                    "value": job["name"].split("/", 1)[1],
                }
            )
        patch = base64.b64encode(json.dumps(ops).encode()).decode()
        return _review(uid, True, patchType="JSONPatch", patch=patch)

    @router.post("/k8s/validate", summary="Validating admission webhook (AdmissionReview v1)")
    async def validate(review: Any = Body(...)) -> dict[str, Any]:  # noqa: B008
        return await handle(review, mutate=False)

    @router.post("/k8s/mutate", summary="Mutating admission webhook (AdmissionReview v1)")
    async def mutate(review: Any = Body(...)) -> dict[str, Any]:  # noqa: B008
        return await handle(review, mutate=True)

    return router
