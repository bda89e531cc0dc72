"""The schedulers' side of ``advisor serve``: what Slurm, Kubernetes and Kueue run to ask the
admission service before a job starts, and to release it when it ends.

- :mod:`advisor.integrations.declaration`: the job's declaration (``advisor:T=2.4,d=0.8``) read
  from a Slurm comment or from Kubernetes annotations, into a case-file job.
- :mod:`advisor.integrations.client`: the HTTP client of the service's contract (``POST
  /v1/admissions``, ``DELETE /v1/jobs/{id}``) with its timeout and the policy when the service
  does not answer (default: hold the job, do not start it).
- ``slurm/job_submit.lua``: the submission-time check of the declaration (Lua, in slurmctld).
- :mod:`advisor.integrations.slurm.prolog` / :mod:`~advisor.integrations.slurm.epilog`:
  ``PrologSlurmctld`` / ``EpilogSlurmctld``.
- :mod:`advisor.integrations.kubernetes`: validating and mutating admission webhooks
  (``AdmissionReview`` v1) as a FastAPI router.
- :mod:`advisor.integrations.kueue`: an ``AdmissionCheck`` controller.

Everything here needs the ``advisor[serve]`` extra (httpx; fastapi for the webhooks; the
Kubernetes client for Kueue); the rest of the package never imports it.
"""
