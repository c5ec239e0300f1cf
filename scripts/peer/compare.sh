#!/usr/bin/env bash
# Side-by-side timing of a whole `stickslip fit` and the Python peer (peer.py:
# scipy Nelder-Mead on a numba simulator, summary features) on the same machine.
#
#   bash scripts/peer/compare.sh [CASE ...]      # default: 01 04 09
#
# Env: BIN (default target/release/stickslip; build it first with
#      cargo build --release -p stickslip-server --bin stickslip),
#      DATA (default tests/validation/data, the repo's copy of the validation set),
#      RUNS (stickslip runs per case, default 3), PEER_ARGS (extra peer.py flags).
# Makes scripts/peer/.venv from requirements.txt when it is missing.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
BIN="${BIN:-$ROOT/target/release/stickslip}"
DATA="${DATA:-$ROOT/tests/validation/data}"
RUNS="${RUNS:-3}"
PEER_ARGS="${PEER_ARGS:-}"
CASES=("$@")
[ ${#CASES[@]} -gt 0 ] || CASES=(01 04 09)

[ -x "$BIN" ] || { echo "compare.sh: no $BIN (cargo build --release -p stickslip-server --bin stickslip)" >&2; exit 2; }
[ -d "$DATA" ] || { echo "compare.sh: no validation data at $DATA (set DATA=...)" >&2; exit 2; }
[ -x /usr/bin/time ] || { echo "compare.sh: needs /usr/bin/time" >&2; exit 2; }

VENV="$HERE/.venv"
STAMP="$VENV/.requirements.txt"
if [ ! -x "$VENV/bin/python" ] || ! cmp -s "$HERE/requirements.txt" "$STAMP"; then
    echo "== making $VENV" >&2
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q -r "$HERE/requirements.txt"
    cp "$HERE/requirements.txt" "$STAMP"
fi
PY="$VENV/bin/python"

WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

echo "machine: $(nproc) cores, $(uname -sr), load average $(cut -d' ' -f1-3 /proc/loadavg)"
echo "stickslip: $BIN ($("$BIN" --version 2>/dev/null || echo '?'))"
echo "peer: $("$PY" -c 'import sys,numpy,scipy,numba;print("CPython",sys.version.split()[0],"numpy",numpy.__version__,"scipy",scipy.__version__,"numba",numba.__version__)')"
echo

for c in "${CASES[@]}"; do
    trace="$DATA/val_$c.csv"; meta="$DATA/val_$c.meta.json"; pd="$DATA/val_$c.pd.csv"
    [ -f "$trace" ] || { echo "compare.sh: no $trace" >&2; exit 2; }
    args=(fit --trace "$trace" --meta "$meta" --json -q)
    [ -f "$pd" ] && args+=(--sticking-limits "$pd")
    : > "$WORK/ss_$c.times"
    for r in $(seq 1 "$RUNS"); do
        /usr/bin/time -f '%e %U %S' -o "$WORK/t" "$BIN" "${args[@]}" > "$WORK/ss_$c.json" 2> "$WORK/ss_$c.err" \
            || { echo "stickslip fit failed on val_$c:" >&2; cat "$WORK/ss_$c.err" >&2; exit 1; }
        tail -n1 "$WORK/t" >> "$WORK/ss_$c.times"
        echo "val_$c stickslip run $r: wall user sys = $(tail -n1 "$WORK/t") s (load $(cut -d' ' -f1 /proc/loadavg))" >&2
    done
    # the peer: one run; peer.py compiles the jit on a tiny input first and times
    # the compile and the fit separately; /usr/bin/time gives the whole process
    # shellcheck disable=SC2086
    /usr/bin/time -f %e -o "$WORK/t" "$PY" "$HERE/peer.py" "$trace" "$meta" --json $PEER_ARGS \
        > "$WORK/peer_$c.json" 2> "$WORK/peer_$c.err" \
        || { echo "peer.py failed on val_$c:" >&2; cat "$WORK/peer_$c.err" >&2; exit 1; }
    tail -n1 "$WORK/t" > "$WORK/peer_$c.time"
    echo "val_$c peer: $(cat "$WORK/peer_$c.time") s (process wall; load $(cut -d' ' -f1 /proc/loadavg))" >&2
done

echo
"$PY" - "$WORK" "$DATA" "${CASES[@]}" <<'EOF'
import json, statistics, sys
work, data, cases = sys.argv[1], sys.argv[2], sys.argv[3:]
hdr = ("case", "stickslip wall s", "ss CPU s", "ss evals", "peer fit s",
       "peer fit CPU s", "peer jit s", "peer process s", "peer sims", "ratio", "CPU ratio")
rows = []
for c in cases:
    runs = [[float(v) for v in l.split()] for l in open(f"{work}/ss_{c}.times") if l.strip()]
    times = [r[0] for r in runs]
    cpu = statistics.median(r[1] + r[2] for r in runs)
    ss = json.load(open(f"{work}/ss_{c}.json"))
    pe = json.load(open(f"{work}/peer_{c}.json"))
    med = statistics.median(times)
    rows.append((f"val_{c}", f"{med:.2f} ({', '.join(f'{t:.2f}' for t in times)})",
                 f"{cpu:.2f}", str(ss.get("evaluations", "?")), f"{pe['fit_wall_s']:.2f}",
                 f"{pe['fit_cpu_s']:.2f}", f"{pe['jit_compile_s']:.2f}",
                 open(f"{work}/peer_{c}.time").read().strip(), str(pe["simulations"]),
                 f"{pe['fit_wall_s'] / med:.1f}x", f"{pe['fit_cpu_s'] / cpu:.1f}x"))
w = [max(len(r[i]) for r in rows + [hdr]) for i in range(len(hdr))]
for r in [hdr] + rows:
    print("  ".join(s.ljust(w[i]) for i, s in enumerate(r)))
print("stickslip wall: median of the runs (each run in brackets), the whole `fit` process"
      " (auto family, compensator design and verification included);")
print("ss CPU s: median user+sys of the runs. ratio = peer fit wall (jit compile excluded) /"
      " stickslip median wall; CPU ratio the same in CPU seconds.")

def levels(m):
    return [m["fs_plus_n"], m["fs_minus_n"], m["slip_plus"]["f0_n"], m["slip_minus"]["f0_n"]]

for c in cases:
    try:
        truth = json.load(open(f"{data}/val_{c}.truth.json"))
    except FileNotFoundError:
        continue
    t = levels(truth["model"])
    pm = json.load(open(f"{work}/peer_{c}.json"))["model"]
    sm = json.load(open(f"{work}/ss_{c}.json"))["model"]
    print(f"\nval_{c}: truth {truth['model']['family']}, peer {pm['family']}, stickslip {sm['family']}")
    print(f"  {'':6s} {'truth':>8s} {'peer':>8s} {'err':>7s} {'stickslip':>10s} {'err':>7s}")
    for name, tv, pv, sv in zip(("Fs+", "Fs-", "F_o+", "F_o-"), t, levels(pm), levels(sm)):
        print(f"  {name:6s} {tv:8.3f} {pv:8.3f} {100 * (pv - tv) / abs(tv):6.1f}% "
              f"{sv:10.3f} {100 * (sv - tv) / abs(tv):6.1f}%")
EOF
