"""A Kueue ``AdmissionCheck`` controller: the advisor's word at a Workload's start.

Kueue admits a Workload once its quota is reserved and every admission check of its
ClusterQueue is ``Ready`` (https://kueue.sigs.k8s.io/docs/concepts/admission_check/ and
``apis/kueue/v1beta1/workload_types.go``: ``AdmissionCheckState`` has ``name``, ``state`` one of
``Pending``, ``Ready``, ``Retry``, ``Rejected``, ``lastTransitionTime``, ``message``,
``requeueAfterSeconds`` (Kueue requeues a ``Retry`` no earlier than ``lastTransitionTime`` plus
it; KEP-3258), ``retryCount`` and ``podSetUpdates`` (additive labels, annotations, node selectors,
tolerations)). An ``AdmissionCheck`` object names its controller in ``spec.controllerName``; a
ClusterQueue whose check is not marked ``Active`` by its controller is inactive.

This controller (``controllerName: advisor.grid/admission``):

1. lists the ``AdmissionCheck`` objects of its controller name and sets their ``Active``
   condition ``True``;
2. lists (then watches) the Workloads, and for each whose check of those names is ``Pending``
   once ``QuotaReserved`` is ``True`` (the KEP's advice: do not race Kueue's own updates),
   reads the job it declares, asks the service, and patches
   ``status.admissionChecks[i]`` with a JSON Patch (``test`` of the name at ``i``, then ``replace``
   of ``state``, ``message``, ``lastTransitionTime``; ``requeueAfterSeconds`` on ``Retry``;
   ``podSetUpdates`` on ``Ready``);
3. releases the job (``DELETE``) when its Workload is ``Finished`` or deleted.

Where a Workload declares its job: the annotations of the Workload or of its first pod set's
template (:data:`advisor.integrations.declaration.ANNOTATIONS`); GPU count: ``advisor.grid/gpus``,
else the sum over pod sets of ``count`` times the template's ``nvidia.com/gpu`` (limits, else
requests); site: ``advisor.grid/site``, else the controller's ``default_site``. The job's name is
``<namespace>/<workload>``; the idempotency key ``kueue-<namespace>-<workload>-<uid>``, with
``-r<retryCount>`` after a retry, so that a retried Workload is screened again.

The answers:

- ``admit``: ``Ready``; ``podSetUpdates`` add the annotation ``advisor.grid/decision`` to every
  pod set.
- ``admit_changed`` of schedule only: ``Ready``, the pod sets' annotations
  ``advisor.grid/admitted-iteration-period-s`` and ``advisor.grid/admitted-duty`` added (a pod
  set update may only add keys, so the declared ones stay); the trainer reads them, e.g. through
  the downward API. Of size or site: the reservation is released and the check set ``Retry``
  with the instruction (Kueue cannot resize a Workload from a check).
- ``defer``: ``Retry`` with ``requeueAfterSeconds = retry_after_s`` and the reason.
- a declaration that is wrong: ``Rejected`` (it will not pass by waiting), naming the
  annotation. A Workload that declares nothing: ``Ready``, "not screened".
- the service does not answer (the client's timeout): ``on_no_answer="hold"`` (default)
  ``Retry`` after ``no_answer_retry_s`` with the reason; ``"admit"``: ``Ready``, saying so.
  A 409 (the job already runs): ``Ready``.

Run as ``python -m advisor.integrations.kueue`` (in-cluster, or ``KUBECONFIG``), with the
``ADVISOR_*`` settings of :mod:`advisor.integrations.client`.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import datetime, timezone
from typing import Any

from advisor.integrations.client import (
    AdvisorClient,
    NoAnswer,
    NoAnswerPolicy,
    ServiceRefused,
    Settings,
    change_text,
)
from advisor.integrations.declaration import DeclarationError, from_annotations
from advisor.integrations.kubernetes import GPU_RESOURCE

__all__ = [
    "CONTROLLER_NAME",
    "GROUP",
    "VERSION",
    "Controller",
    "workload_job",
]

CONTROLLER_NAME = "advisor.grid/admission"
GROUP = "kueue.x-k8s.io"
VERSION = "v1beta1"
#: Longest ``message`` of an ``AdmissionCheckState`` (workload_types.go: MaxLength=32768).
MESSAGE_MAX = 32768

log = logging.getLogger(__name__)

Admit = Callable[[dict[str, Any], str], dict[str, Any]]
Release = Callable[[str], Any]


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _condition(obj: Mapping[str, Any], kind: str) -> bool:
    for c in (obj.get("status") or {}).get("conditions") or []:
        if c.get("type") == kind:
            return c.get("status") == "True"
    return False


def _gpus_of(template: Mapping[str, Any]) -> int:
    total = 0
    for container in (template.get("spec") or {}).get("containers") or []:
        resources = container.get("resources") or {}
        value = (resources.get("limits") or {}).get(GPU_RESOURCE)
        if value is None:
            value = (resources.get("requests") or {}).get(GPU_RESOURCE)
        total += int(value) if value is not None else 0
    return total


def workload_job(
    workload: Mapping[str, Any], default_site: str | None = None, retry: int = 0
) -> tuple[dict[str, Any], str] | None:
    """The job a Workload declares, and its idempotency key.

    Returns
    -------
    (dict, str) or None
        The case-file job (name ``<namespace>/<workload>``) and its key; None when the Workload
        declares nothing.

    Raises
    ------
    DeclarationError
        A wrong or incomplete declaration, or no GPU count or site.
    """
    metadata = workload.get("metadata") or {}
    pod_sets = (workload.get("spec") or {}).get("podSets") or []
    annotations: dict[str, str] = {}
    if pod_sets:
        template_meta = (pod_sets[0].get("template") or {}).get("metadata") or {}
        annotations.update(template_meta.get("annotations") or {})
    annotations.update(metadata.get("annotations") or {})
    decl = from_annotations(annotations)
    if decl is None:
        return None
    gpus = sum(int(ps.get("count", 1)) * _gpus_of(ps.get("template") or {}) for ps in pod_sets)
    namespace = metadata.get("namespace") or "default"
    name = metadata["name"]
    job = decl.job(f"{namespace}/{name}", site=default_site, gpus=gpus or None)
    key = f"kueue-{namespace}-{name}-{metadata.get('uid', '')}"
    return job, (key if not retry else f"{key}-r{retry}")


class Controller:
    """The AdmissionCheck controller of :data:`CONTROLLER_NAME`.

    Parameters
    ----------
    api : kubernetes.client.CustomObjectsApi
        The API server's custom objects (Workloads, AdmissionChecks).
    admit, release : callable
        The service's admission and release (``AdvisorClient.admit`` / ``.release``, which
        carry the timeout).
    default_site : str, optional
        The cluster's site, for Workloads that do not declare one.
    on_no_answer : {"hold", "admit"}
        Without an answer: ``Retry`` later (default) or ``Ready`` unscreened.
    retry_after_s, no_answer_retry_s : int
        ``requeueAfterSeconds`` of a deferred Workload and of one held for want of an answer [s].
    """

    def __init__(
        self,
        api: Any,
        admit: Admit,
        release: Release,
        *,
        default_site: str | None = None,
        on_no_answer: NoAnswerPolicy = "hold",
        retry_after_s: int = 300,
        no_answer_retry_s: int = 60,
    ) -> None:
        self.api = api
        self.admit = admit
        self.release = release
        self.default_site = default_site
        self.on_no_answer = on_no_answer
        self.retry_after_s = retry_after_s
        self.no_answer_retry_s = no_answer_retry_s
        self._released: set[str] = set()

    # ------------------------------------------------------------------ AdmissionChecks
    def check_names(self) -> set[str]:
        """The AdmissionChecks of this controller, each marked ``Active``."""
        found = self.api.list_cluster_custom_object(GROUP, VERSION, "admissionchecks")
        names = set()
        for check in found.get("items") or []:
            if (check.get("spec") or {}).get("controllerName") != CONTROLLER_NAME:
                continue
            name = check["metadata"]["name"]
            names.add(name)
            if not _condition(check, "Active"):
                condition = {
                    "type": "Active",
                    "status": "True",
                    "reason": "Active",
                    "message": f"{CONTROLLER_NAME} is running",
                    "lastTransitionTime": _now(),
                }
                self.api.patch_cluster_custom_object_status(
                    GROUP, VERSION, "admissionchecks", name, {"status": {"conditions": [condition]}}
                )
        return names

    # ------------------------------------------------------------------ one Workload
    def decide(
        self, workload: Mapping[str, Any], check: Mapping[str, Any]
    ) -> tuple[str, str, int | None, list[dict[str, Any]] | None]:
        """The new state of ``check`` on ``workload``: (state, message, requeue [s], updates)."""
        status = workload.get("status") or {}
        retry = int(check.get("retryCount") or (status.get("requeueState") or {}).get("count") or 0)
        try:
            found = workload_job(workload, self.default_site, retry)
        except DeclarationError as exc:
            return "Rejected", f"advisor: {exc.message}", None, None
        if found is None:
            return "Ready", "advisor: the Workload declares no schedule: not screened", None, None
        job, key = found
        try:
            decision = self.admit(job, key)
        except NoAnswer as exc:
            if self.on_no_answer == "admit":
                return (
                    "Ready",
                    f"advisor: started unscreened (on_no_answer=admit): {exc}",
                    None,
                    None,
                )
            held = f"advisor: held (on_no_answer=hold): {exc}"
            return "Retry", held, self.no_answer_retry_s, None
        except ServiceRefused as exc:
            if exc.status == 409:
                return "Ready", f"advisor: {job['name']} already runs", None, None
            return "Retry", f"advisor: {exc}", self.no_answer_retry_s, None
        outcome = decision.get("outcome")
        reason = decision.get("reason") or ""
        pod_sets = [
            ps.get("name", "main") for ps in (workload.get("spec") or {}).get("podSets", [])
        ]
        decision_note = {"advisor.grid/decision": str(decision.get("decision_id"))}
        if outcome == "admit":
            updates = [{"name": n, "annotations": decision_note} for n in pod_sets]
            return "Ready", f"advisor: admitted: {reason}", None, updates
        if outcome == "defer":
            change = decision.get("change")
            extra = f"; the change that would fit: {change_text(change)}" if change else ""
            return "Retry", f"advisor: deferred: {reason}{extra}", self.retry_after_s, None
        if outcome != "admit_changed":
            return "Retry", f"advisor: unknown outcome {outcome!r}", self.no_answer_retry_s, None
        fixed = decision.get("job") or {}
        instruction = decision.get("instruction") or reason
        if fixed.get("gpus") != job["gpus"] or fixed.get("site") != job["site"]:
            try:
                self.release(job["name"])
            except (NoAnswer, ServiceRefused) as exc:
                log.warning("%s could not be released: %s", job["name"], exc)
            message = (
                f"advisor: admitted only as changed ({fixed.get('gpus')} GPUs at "
                f"{fixed.get('site')}), which a Workload cannot take from a check: {instruction}"
            )
            return "Retry", message, self.retry_after_s, None
        period = float(fixed["iteration_period_s"])
        notes = {
            **decision_note,
            "advisor.grid/admitted-iteration-period-s": f"{period:.12g}",
            "advisor.grid/admitted-duty": f"{float(fixed['duty']):.12g}",
        }
        updates = [{"name": n, "annotations": notes} for n in pod_sets]
        return "Ready", f"advisor: admitted as changed: {instruction}", None, updates

    def reconcile(self, workload: Mapping[str, Any], names: Iterable[str]) -> list[list[dict]]:
        """Act on one Workload: patch each Pending check of ours, or release a finished job.

        Returns
        -------
        list of list of dict
            The JSON Patches sent (one per check patched).
        """
        names = set(names)
        metadata = workload.get("metadata") or {}
        status = workload.get("status") or {}
        checks = status.get("admissionChecks") or []
        ours = [(i, c) for i, c in enumerate(checks) if c.get("name") in names]
        if not ours:
            return []
        job_id = f"{metadata.get('namespace') or 'default'}/{metadata.get('name')}"
        if _condition(workload, "Finished"):
            if any(c.get("state") == "Ready" for _, c in ours):
                self._release(job_id)
            return []
        if not _condition(workload, "QuotaReserved"):
            return []
        sent = []
        for i, check in ours:
            if check.get("state") != "Pending":
                continue
            state, message, requeue_s, updates = self.decide(workload, check)
            base = f"/status/admissionChecks/{i}"
            patch: list[dict[str, Any]] = [
                {"op": "test", "path": f"{base}/name", "value": check["name"]},
                {"op": "replace", "path": f"{base}/state", "value": state},
                {"op": "add", "path": f"{base}/message", "value": message[:MESSAGE_MAX]},
                {"op": "add", "path": f"{base}/lastTransitionTime", "value": _now()},
            ]
            if requeue_s is not None:
                patch.append(
                    {"op": "add", "path": f"{base}/requeueAfterSeconds", "value": int(requeue_s)}
                )
            if updates:
                patch.append({"op": "add", "path": f"{base}/podSetUpdates", "value": updates})
            self.api.patch_namespaced_custom_object_status(
                GROUP,
                VERSION,
                metadata.get("namespace") or "default",
                "workloads",
                metadata["name"],
                patch,
                _content_type="application/json-patch+json",
            )
            sent.append(patch)
        return sent

    def _release(self, job_id: str) -> None:
        if job_id in self._released:
            return
        try:
            self.release(job_id)
        except (NoAnswer, ServiceRefused) as exc:
            log.warning("%s could not be released (retried at the next event): %s", job_id, exc)
            return
        self._released.add(job_id)

    def deleted(self, workload: Mapping[str, Any], names: Iterable[str]) -> None:
        """A Workload was deleted: release its job if our check had let it start."""
        names = set(names)
        checks = (workload.get("status") or {}).get("admissionChecks") or []
        if any(c.get("name") in names and c.get("state") == "Ready" for c in checks):
            metadata = workload.get("metadata") or {}
            self._release(f"{metadata.get('namespace') or 'default'}/{metadata.get('name')}")

    # ------------------------------------------------------------------ the loop
    def reconcile_all(self) -> tuple[int, str | None]:
        """List every Workload and reconcile it.

        Returns
        -------
        (int, str or None)
            The number of checks patched, and the list's ``resourceVersion`` to watch from.
        """
        names = self.check_names()
        found = self.api.list_cluster_custom_object(GROUP, VERSION, "workloads")
        patched = sum(len(self.reconcile(w, names)) for w in found.get("items") or [])
        return patched, (found.get("metadata") or {}).get("resourceVersion")

    def run(self, stop: threading.Event, watch_timeout_s: int = 300) -> None:
        """List, then watch Workloads until ``stop`` is set; list again after each watch ends."""
        from kubernetes import watch

        while not stop.is_set():
            try:
                _, version = self.reconcile_all()
                names = self.check_names()
                stream = watch.Watch()
                for event in stream.stream(
                    self.api.list_cluster_custom_object,
                    GROUP,
                    VERSION,
                    "workloads",
                    resource_version=version,
                    timeout_seconds=watch_timeout_s,
                ):
                    if stop.is_set():
                        stream.stop()
                        break
                    obj = event.get("object") or {}
                    if event.get("type") == "DELETED":
                        self.deleted(obj, names)
                    elif event.get("type") in ("ADDED", "MODIFIED"):
                        self.reconcile(obj, names)
            except Exception as exc:  # the API server went away: list again after a pause
                log.warning("watch of Workloads ended: %s", exc)
                stop.wait(5)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the controller: in-cluster credentials, else ``KUBECONFIG``; ``ADVISOR_*`` settings."""
    del argv
    from kubernetes import client, config

    try:
        settings = Settings.from_env()
    except (ValueError, OSError) as exc:
        print(f"advisor kueue controller: {exc}", file=sys.stderr)
        return 2
    try:
        config.load_incluster_config()
    except config.ConfigException:
        config.load_kube_config()
    service = AdvisorClient(settings)
    controller = Controller(
        client.CustomObjectsApi(),
        service.admit,
        service.release,
        default_site=os.environ.get("ADVISOR_SITE"),
        on_no_answer=settings.on_no_answer,
    )
    logging.basicConfig(level=logging.INFO)
    controller.run(threading.Event())
    return 0


if __name__ == "__main__":
    sys.exit(main())
