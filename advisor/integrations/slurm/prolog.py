"""``PrologSlurmctld``: ask the advisor service when a Slurm job is about to start.

slurmctld runs ``PrologSlurmctld`` on the head node at job allocation, before the job starts
(https://slurm.schedmd.com/prolog_epilog.html, first table). Its exit code decides: 0 lets the
job start; non-zero makes Slurm requeue a batch job (it goes back to pending and is not
started) and cancel an interactive one (salloc, srun) (same page, "Failure Handling"). So:

- ``admit``: exit 0.
- ``admit_changed`` with the same GPU count and site (the change is of schedule: period or
  duty within the owner's knob): the job's declaration is rewritten to the schedule as it will
  run, by ``scontrol update JobId=<id> Comment=<...>`` (or ``Extra=``, where it was declared),
  then exit 0. The training launcher reads its schedule back from the job's comment
  (``scontrol show job $SLURM_JOB_ID``, ``Comment=advisor:T=...``); the instruction is printed on
  stdout for slurmctld's log.
- ``admit_changed`` with another size or site (an allocation made cannot be resized from here):
  the reservation is released (``DELETE``), the instruction is written on stderr, exit 1: held
  (requeued), and the owner resubmits as instructed.
- ``defer``: the reason (binding mode, area, margin; the change that would fit) on stderr, exit 1.
- the service does not answer within ``ADVISOR_TIMEOUT_S`` (or is unreachable, or fails):
  ``ADVISOR_ON_NO_ANSWER=hold`` (default) exits 1 with the reason; ``admit`` exits 0 and says the
  job starts unscreened.
- a 409 (a running job already has this name: the prolog of a job the service holds ran
  again): exit 0.

Where each field comes from (the variables of the page above, "available in PrologSlurmctld"):

- job id: ``SLURM_JOB_ID``; cluster: ``SLURM_CLUSTER_NAME``; restarts: ``SLURM_JOB_RESTART_COUNT``;
  partition: ``SLURM_JOB_PARTITION``.
- the declaration: ``SLURM_JOB_COMMENT`` and ``SLURM_JOB_EXTRA`` (``--comment``, ``--extra``).
- GPU count: the declaration's ``gpus=``, else ``gres/gpu`` of ``AllocTRES`` in
  ``scontrol show job -o <id>`` (the one Slurm command asked; the page advises prologs to call
  few, so declaring ``gpus=`` spares it).
- site: the declaration's ``site=``, else ``ADVISOR_SITE_MAP`` (``partition=site,...``) by the
  partition, else ``ADVISOR_SITE``. GPU model: ``gpu=``, else ``ADVISOR_GPU_MODEL``, else the
  case's default.

The job's name in the service (its ``job_id``) is ``slurm-<cluster>-<jobid>``, and so is the
idempotency key of the first start; a requeued job's later starts add ``-r<restarts>``, so
that a deferred job is screened again rather than answered the old decision.

A job without a declaration was let through by ``job_submit.lua`` (a CPU job): it starts, and
nothing is asked. Run as ``python -m advisor.integrations.slurm.prolog`` (``prolog.sh``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Mapping, Sequence
from typing import Any, TextIO

from advisor.integrations.client import (
    AdvisorClient,
    NoAnswer,
    ServiceRefused,
    Settings,
    change_text,
)
from advisor.integrations.declaration import (
    PREFIX,
    Declaration,
    DeclarationError,
    find_declaration,
)

__all__ = ["idempotency_key", "job_name", "main", "run"]

#: Exit codes: start the job / hold it (Slurm requeues it) / bad configuration (also held).
START, HOLD, BAD_SETUP = 0, 1, 2


def job_name(env: Mapping[str, str]) -> str:
    """``slurm-<cluster>-<jobid>``: the job's name (``job_id``) in the service."""
    cluster = env.get("SLURM_CLUSTER_NAME") or "cluster"
    return f"slurm-{cluster}-{env['SLURM_JOB_ID']}"


def idempotency_key(env: Mapping[str, str]) -> str:
    """The job's name, and ``-r<N>`` after N requeues (``SLURM_JOB_RESTART_COUNT``)."""
    restarts = env.get("SLURM_JOB_RESTART_COUNT", "0") or "0"
    key = job_name(env)
    return key if restarts in ("0", "") else f"{key}-r{restarts}"


def _scontrol(env: Mapping[str, str]) -> str:
    return env.get("ADVISOR_SCONTROL", "scontrol")


def gpus_from_scontrol(text: str) -> int | None:
    """The job's GPU count [GPUs] from ``scontrol show job -o`` output (``AllocTRES=...gres/gpu=N``;
    typed entries ``gres/gpu:h100=N`` are summed where no untyped total is given)."""
    for field in ("AllocTRES", "ReqTRES"):
        match = re.search(rf"\b{field}=(\S*)", text)
        if not match or not match.group(1) or match.group(1) == "(null)":
            continue
        entries = {}
        for item in match.group(1).split(","):
            key, _, value = item.partition("=")
            count = re.match(r"\d+", value)
            if count:
                entries[key] = int(count.group())
        if "gres/gpu" in entries:
            return entries["gres/gpu"]
        typed = [v for k, v in entries.items() if k.startswith("gres/gpu:")]
        if typed:
            return sum(typed)
    return None


def _site(decl: Declaration, env: Mapping[str, str]) -> str | None:
    if decl.site:
        return decl.site
    partition = env.get("SLURM_JOB_PARTITION", "")
    for item in filter(None, env.get("ADVISOR_SITE_MAP", "").split(",")):
        part, _, site = item.partition("=")
        if part.strip() == partition and site.strip():
            return site.strip()
    return env.get("ADVISOR_SITE") or None


def _declaration_text(job: Mapping[str, Any], decl: Declaration) -> str:
    """The declaration of ``job`` (the job as it will run), keeping the owner's other keys."""
    keys = dict(decl.raw)
    keys["T"] = f"{float(job['iteration_period_s']):.12g}"
    keys["d"] = f"{float(job['duty']):.12g}"
    return PREFIX + ",".join(f"{k}={v}" for k, v in keys.items())


def _rewrite(original: str, new_token: str) -> str:
    return re.sub(r"advisor:\S*", lambda _m: new_token, original, count=1)


def run(
    env: Mapping[str, str],
    *,
    stdout: TextIO = sys.stdout,
    stderr: TextIO = sys.stderr,
) -> int:
    """The prolog on ``env`` (Slurm's environment and the ``ADVISOR_*`` settings).

    Returns
    -------
    int
        0: start the job; 1: hold it (Slurm requeues it); 2: bad setup (also held).
    """

    def say(stream: TextIO, text: str) -> None:
        print(f"advisor prolog {env.get('SLURM_JOB_ID', '?')}: {text}", file=stream)

    if not env.get("SLURM_JOB_ID"):
        say(stderr, "SLURM_JOB_ID is not set: not run by slurmctld as PrologSlurmctld?")
        return BAD_SETUP
    fields = {"comment": env.get("SLURM_JOB_COMMENT"), "extra": env.get("SLURM_JOB_EXTRA")}
    if not any(text and PREFIX in text for text in fields.values()):
        say(stdout, "no advisor declaration (let through at submission): started unscreened")
        return START
    try:
        decl = find_declaration(fields)
    except DeclarationError as exc:
        say(stderr, f"held: the declaration is wrong: {exc.message}")
        return HOLD
    try:
        settings = Settings.from_env(env)
    except (ValueError, OSError) as exc:
        say(stderr, f"held: bad advisor settings: {exc}")
        return BAD_SETUP

    scontrol = _scontrol(env)
    gpus = decl.gpus
    if gpus is None:
        try:
            shown = subprocess.run(
                [scontrol, "show", "job", "-o", env["SLURM_JOB_ID"]],
                capture_output=True,
                text=True,
                timeout=settings.timeout_s,
                check=True,
            ).stdout
        except (OSError, subprocess.SubprocessError) as exc:
            say(stderr, f"held: the GPU count is not declared (gpus=) and scontrol failed: {exc}")
            return HOLD
        gpus = gpus_from_scontrol(shown)
        if gpus is None:
            say(stderr, "held: the GPU count is not declared (gpus=) nor in AllocTRES (gres/gpu)")
            return HOLD
    name = job_name(env)
    try:
        job = decl.job(
            name, site=_site(decl, env), gpus=gpus, gpu_model=env.get("ADVISOR_GPU_MODEL", "")
        )
    except DeclarationError as exc:
        say(stderr, f"held: {exc.message} (set ADVISOR_SITE or declare site=)")
        return HOLD

    with AdvisorClient(settings) as client:
        try:
            decision = client.admit(job, idempotency_key(env))
        except NoAnswer as exc:
            if settings.on_no_answer == "admit":
                say(stdout, f"started unscreened (ADVISOR_ON_NO_ANSWER=admit): {exc}")
                return START
            say(stderr, f"held (ADVISOR_ON_NO_ANSWER=hold): {exc}")
            return HOLD
        except ServiceRefused as exc:
            if exc.status == 409:
                say(stdout, f"the service already runs {name}: started ({exc.detail})")
                return START
            say(stderr, f"held: {exc}")
            return HOLD

        outcome = decision.get("outcome")
        reason = decision.get("reason", "")
        if outcome == "admit":
            say(stdout, f"admitted: {reason}")
            return START
        if outcome == "defer":
            change = decision.get("change")
            extra = f"; the change that would fit: {change_text(change)}" if change else ""
            say(stderr, f"deferred: {reason}{extra}")
            return HOLD
        if outcome != "admit_changed":
            say(stderr, f"held: the service answered an unknown outcome {outcome!r}")
            return HOLD

        fixed = decision.get("job") or {}
        instruction = decision.get("instruction") or ""
        if fixed.get("gpus") != job["gpus"] or fixed.get("site") != job["site"]:
            try:
                client.release(name)
            except (NoAnswer, ServiceRefused) as exc:
                say(stderr, f"the reservation of {name} could not be released: {exc}")
            say(
                stderr,
                f"held: admitted only as changed ({fixed.get('gpus')} GPUs at "
                f"{fixed.get('site')}), which an allocation made cannot take; resubmit so: "
                f"{instruction or reason}",
            )
            return HOLD
        where = decl.where if decl.where in ("comment", "extra") else "comment"
        new_text = _rewrite(fields[where] or "", _declaration_text(fixed, decl))
        try:
            subprocess.run(
                [scontrol, "update", f"JobId={env['SLURM_JOB_ID']}", f"{where.title()}={new_text}"],
                capture_output=True,
                text=True,
                timeout=settings.timeout_s,
                check=True,
            )
        except (OSError, subprocess.SubprocessError) as exc:
            try:
                client.release(name)
            except (NoAnswer, ServiceRefused) as rel:
                say(stderr, f"the reservation of {name} could not be released: {rel}")
            say(stderr, f"held: admitted as changed but the job could not be updated: {exc}")
            return HOLD
        say(stdout, f"admitted as changed ({where} now {new_text}): {instruction or reason}")
        return START


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``prolog.sh``; the environment is Slurm's."""
    del argv
    return run(os.environ)


if __name__ == "__main__":
    sys.exit(main())
