#!/usr/bin/env bash
# A throwaway PostgreSQL server for the service's tests (issue 19): Debian's postgresql package
# (installed here if missing), a new cluster in a temporary folder owned by the `postgres` user,
# listening on 127.0.0.1 only, trust authentication on loopback (a test server, never a
# deployment). Prints the SQLAlchemy URL on stdout; `.ci/postgres.sh stop DIR` stops it.
set -euo pipefail
if [[ "${1:-}" == "stop" ]]; then
  bin="$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)"
  runuser -u postgres -- "$bin/pg_ctl" -D "$2" -m fast stop >/dev/null
  exit 0
fi
if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2
  apt-get install -y -qq postgresql >/dev/null
fi
bin="$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)"
port="${ADVISOR_PG_PORT:-55432}"
dir="$(mktemp -d /tmp/advisor-pg.XXXXXX)"
chown postgres "$dir"
runuser -u postgres -- "$bin/initdb" -D "$dir/data" -A trust -U postgres >/dev/null
runuser -u postgres -- "$bin/pg_ctl" -D "$dir/data" -l "$dir/log" -w \
  -o "-c listen_addresses=127.0.0.1 -c port=$port -c unix_socket_directories=$dir -c max_connections=200 -c fsync=on" \
  start >/dev/null
runuser -u postgres -- "$bin/createdb" -h 127.0.0.1 -p "$port" -U postgres advisor
echo "$dir/data" > "$dir/datadir"
echo "postgresql+psycopg://postgres@127.0.0.1:$port/advisor"
