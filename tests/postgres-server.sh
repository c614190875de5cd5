#!/usr/bin/env bash
# A throwaway PostgreSQL server for the tests, on 127.0.0.1 and a free port, tuned for speed
# (no fsync: its data is not meant to survive a crash).
#
#   tests/postgres-server.sh start DIR   # initdb + start; writes the base URL to DIR/url
#   tests/postgres-server.sh stop DIR    # stops it (-m fast) and removes DIR and its data
#
# DIR/url holds postgresql://postgres@127.0.0.1:PORT/postgres (the superuser "postgres", trust
# authentication, so no password). The cluster itself lives in a fresh directory under /tmp
# (named in DIR/datadir), so that DIR may be anywhere, e.g. inside a build tree the postgres user
# cannot traverse. PostgreSQL refuses to run as root: as root the cluster belongs to the postgres
# user and every server command runs as that user (runuser); otherwise it runs as the caller.
#
# Environment: TAPLAB_PG_BIN, the directory of initdb and pg_ctl (default: the newest
# /usr/lib/postgresql/*/bin, else initdb found on PATH); TAPLAB_PG_DURABLE=1 keeps PostgreSQL's
# own durability settings (fsync, synchronous commits), as a benchmark of the queue needs.
set -euo pipefail

usage() {
  echo "usage: $0 start|stop DIR" >&2
  exit 2
}
[[ $# -eq 2 ]] || usage
command=$1
dir=$2
[[ -n $dir ]] || usage

fail() {
  echo "postgres-server.sh: $*" >&2
  exit 1
}

find_bin() {
  if [[ -n ${TAPLAB_PG_BIN:-} ]]; then
    echo "$TAPLAB_PG_BIN"
    return
  fi
  local candidate best=""
  for candidate in /usr/lib/postgresql/*/bin; do
    [[ -x $candidate/initdb && -x $candidate/pg_ctl ]] && best=$candidate
  done
  if [[ -z $best ]] && command -v initdb >/dev/null 2>&1; then
    best=$(dirname "$(readlink -f "$(command -v initdb)")")
  fi
  echo "$best"
}

# Runs a server command as the user that owns the cluster, from a directory that user can read.
as_owner() {
  if [[ $(id -u) -eq 0 ]]; then
    (cd / && runuser -u postgres -- "$@")
  else
    (cd / && "$@")
  fi
}

# A port nothing listens on now (bash's /dev/tcp: a refused connection means a free port).
# Another process may still take it before the server binds; start() retries then.
free_port() {
  local port tries
  for ((tries = 0; tries < 200; tries++)); do
    port=$((20000 + RANDOM % 40000))
    if ! (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
      echo "$port"
      return
    fi
  done
  fail "no free port found on 127.0.0.1"
}

stop() {
  local data=""
  [[ -f $dir/datadir ]] && data=$(<"$dir/datadir")
  if [[ -n $data && -d $data ]]; then
    local bin
    bin=$(find_bin)
    if [[ -f $data/postmaster.pid ]]; then
      as_owner "$bin/pg_ctl" -D "$data" -m fast -w -t 60 stop >/dev/null ||
        echo "postgres-server.sh: pg_ctl stop failed for $data" >&2
    fi
    rm -rf -- "$data"
  fi
  rm -rf -- "$dir"
}

start() {
  local bin
  bin=$(find_bin)
  [[ -n $bin && -x $bin/initdb && -x $bin/pg_ctl ]] ||
    fail "PostgreSQL's initdb and pg_ctl not found (looked in ${TAPLAB_PG_BIN:-/usr/lib/postgresql/*/bin and PATH}): install the postgresql package (Debian: apt-get install postgresql)"
  if [[ $(id -u) -eq 0 ]]; then
    id -u postgres >/dev/null 2>&1 ||
      fail "running as root, but there is no 'postgres' user to run the server as (PostgreSQL refuses to run as root): install the postgresql package or run as another user"
    command -v runuser >/dev/null 2>&1 || fail "running as root, but runuser (util-linux) is missing"
  fi

  # A server left by an earlier run that was not stopped (a killed ctest): stop it first.
  [[ -e $dir ]] && stop
  mkdir -p -- "$dir"
  local data
  data=$(mktemp -d /tmp/taplab-pg-XXXXXX)
  echo "$data" >"$dir/datadir"
  if [[ $(id -u) -eq 0 ]]; then
    chown postgres: "$data"
  fi
  chmod 700 "$data"

  if ! as_owner "$bin/initdb" -D "$data" -A trust -U postgres -E UTF8 --locale=C \
    --no-sync >"$dir/initdb.log" 2>&1; then
    cat "$dir/initdb.log" >&2
    fail "initdb failed (log above)"
  fi

  local port attempt speed="-c fsync=off -c synchronous_commit=off -c full_page_writes=off"
  if [[ ${TAPLAB_PG_DURABLE:-0} == 1 ]]; then speed=""; fi
  for ((attempt = 1; ; attempt++)); do
    port=$(free_port)
    # -k: the Unix socket (and its lock file) in the cluster's directory, not /var/run/postgresql.
    if as_owner "$bin/pg_ctl" -D "$data" -l "$data/server.log" -w -t 60 \
      -o "-c listen_addresses=127.0.0.1 -p $port -k $data $speed -c max_connections=300" \
      start >/dev/null; then
      break
    fi
    if ((attempt >= 5)) || ! grep -q "could not bind\|Address already in use" "$data/server.log" 2>/dev/null; then
      cat "$data/server.log" >&2 2>/dev/null || true
      fail "the server did not start (log above)"
    fi
    echo "postgres-server.sh: port $port was taken meanwhile; another one" >&2
    : >"$data/server.log"
  done

  echo "$port" >"$dir/port"
  # Written last and atomically: a reader that sees the url file sees a server that is ready.
  echo "postgresql://postgres@127.0.0.1:$port/postgres" >"$dir/url.tmp"
  mv -f "$dir/url.tmp" "$dir/url"
  echo "PostgreSQL ready: $(<"$dir/url") (data in $data)"
}

case $command in
  start) start ;;
  stop) stop ;;
  *) usage ;;
esac
