#!/usr/bin/env bash
# Starts a throw-away PostgreSQL cluster from Debian's postgresql package, runs a command
# with COOPSIM_TEST_DATABASE_URL (and PGURL) set to its maintenance database, and stops
# and removes the cluster at the end, however the command ended. PostgreSQL refuses to
# run as root, so as root the cluster runs as the unprivileged `postgres` user (created
# by the package). It listens on a free loopback port and a Unix socket in its folder.
# Fails loudly when PostgreSQL cannot start (the PostgreSQL tests never skip).
# Usage: bash scripts/pg.sh COMMAND [ARGS...]     e.g. bash scripts/pg.sh cargo test -p coopsim
set -euo pipefail
[ $# -gt 0 ] || { echo "usage: $0 COMMAND [ARGS...]" >&2; exit 2; }
PGBIN=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1)
if [ -z "$PGBIN" ] || [ ! -x "$PGBIN/initdb" ]; then
  echo "pg.sh: PostgreSQL is not installed (apt-get install -y postgresql, or bash scripts/setup.sh test)" >&2
  exit 1
fi
D=$(mktemp -d /tmp/coopsim-pg.XXXXXX)
AS=()
if [ "$(id -u)" = 0 ]; then
  chown postgres:postgres "$D"
  AS=(runuser -u postgres --)
fi
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
stop() {
  "${AS[@]}" "$PGBIN/pg_ctl" -D "$D/data" -m fast -w stop >/dev/null 2>&1 || true
  rm -rf "$D"
}
trap stop EXIT
"${AS[@]}" "$PGBIN/initdb" -D "$D/data" -A trust -U postgres -E UTF8 --no-sync >"$D/initdb.log" 2>&1 \
  || { echo "pg.sh: initdb failed:" >&2; cat "$D/initdb.log" >&2; exit 1; }
"${AS[@]}" "$PGBIN/pg_ctl" -D "$D/data" -l "$D/pg.log" -w \
  -o "-p $PORT -k $D -c listen_addresses=127.0.0.1 -c max_connections=300" start >/dev/null \
  || { echo "pg.sh: PostgreSQL did not start:" >&2; cat "$D/pg.log" >&2; exit 1; }
export COOPSIM_TEST_DATABASE_URL="postgres://postgres@127.0.0.1:$PORT/postgres"
export PGURL="$COOPSIM_TEST_DATABASE_URL"
echo "pg.sh: PostgreSQL $("$PGBIN/postgres" --version | awk '{print $3}') at $PGURL (data in $D)" >&2
set +e
"$@"
rc=$?
set -e
exit $rc
