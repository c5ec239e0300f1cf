#!/usr/bin/env bash
# Load benchmark: a release build on SQLite (or the PostgreSQL database
# given), 64 concurrent clients uploading (1) a 1920-row trace, (2) Table
# 3.1's sticking limits. Reports uploads/s and p50/p99 latency. Targets only
# 127.0.0.1; every run is bounded in time.
#
#   bash scripts/load/run.sh [--database-url postgres://...] [CLIENTS=64] [SECONDS=15]
#
# On PostgreSQL the run gets a schema of its own in that database (dropped
# at the end), so that it starts empty and leaves nothing behind.
set -euo pipefail
cd "$(dirname "$0")/../.."
DATABASE_URL_ARG=""
if [ "${1:-}" = "--database-url" ]; then
    DATABASE_URL_ARG="${2:?--database-url needs a URL}"
    shift 2
fi
CLIENTS="${1:-64}"
SECONDS_PER_RUN="${2:-15}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}"

cargo build --release -q -p stickslip-server --bin stickslip --example load
BIN="$CARGO_TARGET_DIR/release/stickslip"
LOAD="$CARGO_TARGET_DIR/release/examples/load"

WORK="$(mktemp -d)"
SERVER_PID=""
PG_SCHEMA=""
cleanup() {
    if [ -n "$SERVER_PID" ]; then kill -TERM "$SERVER_PID" 2>/dev/null || true; wait "$SERVER_PID" 2>/dev/null || true; fi
    if [ -n "$PG_SCHEMA" ]; then psql "$DATABASE_URL_ARG" -qc "DROP SCHEMA IF EXISTS $PG_SCHEMA CASCADE" >/dev/null 2>&1 || true; fi
    rm -rf "$WORK"
}
trap cleanup EXIT

case "$DATABASE_URL_ARG" in
    "")
        DB="sqlite://$WORK/load.sqlite"
        BACKEND="SQLite WAL"
        ;;
    postgres://* | postgresql://*)
        PG_SCHEMA="load_$$_$(date +%s)"
        psql "$DATABASE_URL_ARG" -qc "CREATE SCHEMA $PG_SCHEMA" >/dev/null
        case "$DATABASE_URL_ARG" in *\?*) SEP='&' ;; *) SEP='?' ;; esac
        DB="${DATABASE_URL_ARG}${SEP}options=-c%20search_path%3D${PG_SCHEMA}"
        BACKEND="PostgreSQL, schema $PG_SCHEMA"
        ;;
    *)
        DB="$DATABASE_URL_ARG"
        BACKEND="SQLite $DB"
        ;;
esac
TOKEN="$("$BIN" token create --lab load --database-url "$DB" 2>/dev/null | tail -1)"
STICKSLIP_LOG_FORMAT=json RUST_LOG=warn "$BIN" serve --bind 127.0.0.1:0 --database-url "$DB" >"$WORK/out" 2>"$WORK/err" &
SERVER_PID=$!
for _ in $(seq 1 100); do grep -q '^listening on ' "$WORK/out" 2>/dev/null && break; sleep 0.1; done
BASE="$(sed -n 's/^listening on //p' "$WORK/out" | head -1)"
[ -n "$BASE" ] || { echo "server did not start" >&2; cat "$WORK/err" >&2; exit 1; }

RIG="$(curl -sf -X POST "$BASE/v1/rigs" -H "Authorization: Bearer $TOKEN" -H 'content-type: application/json' \
    --data-binary @- <<'JSON' | sed -n 's/.*"id":"\([^"]*\)".*/\1/p'
{"name":"load","mass_kg":1.375,
 "controller":{"law":"pid","implementation":"sampled","kp":20.0,"kd":0.5,"ki":40.0,"rate_hz":200.0,
               "position_filter_samples":0,"derivative_filter_samples":0,"force_limit_n":7.6},
 "quantization":{"position_m":0.000245,"force_n":0.0037,"force_rounding":"floor"}}
JSON
)"
[ -n "$RIG" ] || { echo "could not create a rig" >&2; exit 1; }

# Server CPU time (user+system, clock ticks) so far.
cpu_ticks() { awk '{print $14 + $15}' "/proc/$SERVER_PID/stat"; }
TICK_HZ="$(getconf CLK_TCK)"
run() { # label url file
    local before after out
    before="$(cpu_ticks)"
    out="$("$LOAD" "$2" "$TOKEN" "$3" text/csv "$CLIENTS" "$SECONDS_PER_RUN")"
    after="$(cpu_ticks)"
    local n
    n="$(echo "$out" | sed -n 's/.*requests=\([0-9]*\).*/\1/p')"
    printf '%-34s %s server_cpu_ms_per_request=%s\n' "$1" "$out" \
        "$(awk -v a="$after" -v b="$before" -v n="$n" -v hz="$TICK_HZ" 'BEGIN { printf "%.2f", (a - b) * 1000 / hz / (n > 0 ? n : 1) }')"
}

TRACE=examples/trace-rig-8hz.csv
ROWS=$(( $(grep -cv '^\s*$' "$TRACE") - 1 ))
echo "server $BASE ($BACKEND), $CLIENTS clients, ${SECONDS_PER_RUN}s per run, $(nproc) cores"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg) (other work on the machine skews the figures)"
run "trace uploads ($ROWS rows):" "$BASE/v1/rigs/$RIG/traces" "$TRACE"
run "sticking-limit uploads (10 rows):" "$BASE/v1/rigs/$RIG/sticking-limits" examples/table-3-1.csv
