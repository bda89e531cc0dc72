"""``EpilogSlurmctld``: release a Slurm job from the advisor service when it ends.

slurmctld runs ``EpilogSlurmctld`` on the head node at job termination; a non-zero exit is only
logged (https://slurm.schedmd.com/prolog_epilog.html, "Failure Handling"), so the exit code
reports, it decides nothing. The job's name is the prolog's (``slurm-<cluster>-<jobid>`` from
``SLURM_CLUSTER_NAME`` and ``SLURM_JOB_ID``); ``DELETE /v1/jobs/{name}`` releases it, and a 404
(a job the prolog let through unscreened, deferred, or released already) is no error.

Without an answer within ``ADVISOR_TIMEOUT_S`` the release is tried ``ADVISOR_RELEASE_TRIES``
times in all (default 3); if none is answered the job's lines stay reserved, and the message on
stderr (slurmctld's log) gives the ``curl -X DELETE`` that releases them. Run as
``python -m advisor.integrations.slurm.epilog`` (``epilog.sh``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from typing import TextIO

from advisor.integrations.client import AdvisorClient, NoAnswer, ServiceRefused, Settings
from advisor.integrations.slurm.prolog import job_name

__all__ = ["main", "run"]


def run(env: Mapping[str, str], *, stdout: TextIO = sys.stdout, stderr: TextIO = sys.stderr) -> int:
    """The epilog on ``env``. Returns 0 when released (or unknown to the service), else 1."""
    if not env.get("SLURM_JOB_ID"):
        print("advisor epilog: SLURM_JOB_ID is not set", file=stderr)
        return 2
    name = job_name(env)
    try:
        settings = Settings.from_env(env)
        tries = int(env.get("ADVISOR_RELEASE_TRIES", "3"))
    except (ValueError, OSError) as exc:
        print(f"advisor epilog {name}: bad advisor settings: {exc}", file=stderr)
        return 2
    last: Exception | None = None
    with AdvisorClient(settings) as client:
        for _ in range(max(tries, 1)):
            try:
                released = client.release(name)
            except NoAnswer as exc:
                last = exc
                continue
            except ServiceRefused as exc:
                last = exc
                break
            state = "released" if released else "not held by the service (nothing to release)"
            print(f"advisor epilog {name}: {state}", file=stdout)
            return 0
    print(
        f"advisor epilog {name}: NOT released, its lines stay reserved: {last}; release it with "
        f"curl -X DELETE -H 'Authorization: Bearer ...' {settings.url.rstrip('/')}/v1/jobs/{name}",
        file=stderr,
    )
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``epilog.sh``; the environment is Slurm's."""
    del argv
    return run(os.environ)


if __name__ == "__main__":
    sys.exit(main())
