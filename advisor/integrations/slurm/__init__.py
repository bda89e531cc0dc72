"""Slurm: ``job_submit.lua`` (submission), ``PrologSlurmctld`` and ``EpilogSlurmctld`` (start, end).

See ``docs/integrations.md`` for the ``slurm.conf`` lines.
"""
