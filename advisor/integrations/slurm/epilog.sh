#!/bin/sh
# advisor: the epilog of slurmctld. In slurm.conf:  EpilogSlurmctld=/etc/slurm/advisor-epilog.sh
# slurmctld gives prologs no search path (https://slurm.schedmd.com/prolog_epilog.html), so
# the interpreter is named in full. The settings (ADVISOR_URL, ADVISOR_TOKEN_FILE,
# ADVISOR_TIMEOUT_S, ADVISOR_ON_NO_ANSWER, ADVISOR_SITE...) are read from ADVISOR_ENV
# (default /etc/slurm/advisor.env), a file of VAR=value lines readable by SlurmctldUser only.
PATH=/usr/sbin:/usr/bin:/sbin:/bin
export PATH
env_file="${ADVISOR_ENV:-/etc/slurm/advisor.env}"
if [ -r "$env_file" ]; then
  set -a
  . "$env_file"
  set +a
fi
exec "${ADVISOR_PYTHON:-/opt/advisor/bin/python}" -m advisor.integrations.slurm.epilog
