#!/usr/bin/env bash
# Produces the fault table of docs/reliability.md from real runs and writes it there (between
# the "fault-table" markers):
#   scripts/fault_table.sh [--no-live] [SEED]         (default seed 1)
# 1. Estimator faults: bench_fault_matrix --markdown --seed SEED (bench/fault_matrix.cc: every
#    fault of sim::StandardFaults through the smoother, EKF+RTS and thesis KF, phase2 120 s,
#    camera 1 Hz).
# 2. Live mode (unless --no-live): `ofsfuse online` on a simulated phase2 run, replayed at
#    realtime from a pipe: SIGINT and SIGTERM after 3 s, and EOF (the writer stops) after 3 s;
#    then the output must have one row per epoch received and pass ../shared/tools/check_run.py
#    (when ../shared is there). A malformed line in the middle of the stream: the process must
#    not crash (exit 0 with a warning, or exit 2 naming the line).
# Builds bench_fault_matrix and ofsfuse in BUILD_DIR (build; benchmarks on); OFSFUSE_BIN=PATH
# uses that ofsfuse instead. The table also goes
# to stdout.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
BUILD=${BUILD_DIR:-build}
JOBS=${JOBS:-2}
LIVE=1
SEED=1
for a in "$@"; do
  case $a in
    --no-live) LIVE= ;;
    *) SEED=$a ;;
  esac
done
cmake -S . -B "$BUILD" -DOFSFUSE_BUILD_BENCH=ON >/dev/null
targets=(bench_fault_matrix)
# OFSFUSE_BIN: an ofsfuse already built (e.g. build-asan/ofsfuse, the sanitized one) instead.
[ -n "$LIVE" ] && [ -z "${OFSFUSE_BIN:-}" ] && targets+=(ofsfuse)
echo "fault_table: building ${targets[*]} in $BUILD" >&2
cmake --build "$BUILD" -j"$JOBS" --target "${targets[@]}" >"$BUILD/fault_table_build.log" 2>&1 ||
  { tail -30 "$BUILD/fault_table_build.log" >&2; exit 2; }
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
TABLE=$OUT/table.md
{
  echo "Estimator faults (\`scripts/fault_table.sh\`, seed $SEED, $(date -u +%Y-%m-%d)):"
  echo
  "$BUILD/bench/bench_fault_matrix" --markdown --seed "$SEED"
} >"$TABLE"

if [ -n "$LIVE" ]; then
  trap '' PIPE
  OFS=${OFSFUSE_BIN:-$BUILD/ofsfuse}
  RUN=$OUT/run
  "$OFS" simulate --scenario phase2 --seed "$SEED" --duration 20 --out "$RUN" 2>/dev/null
  rows_in() { tail -n +2 "$RUN/ofs.csv" | wc -l; }
  # One live case: feed the first N rows of ofs.csv (header included) through a pipe at 100
  # rows/s, then do $2 (a signal to ofsfuse, or close the pipe), check the output.
  live_case() {
    local name=$1 how=$2 feed=$OUT/feed_$2.csv out=$OUT/live_$2.csv err=$OUT/live_$2.err
    head -n 301 "$RUN/ofs.csv" >"$feed"  # header + 3 s at 100 Hz
    [ "$how" = malformed ] && sed -i '150s/.*/0.1.2,abc,,,/' "$feed"
    local fifo=$OUT/fifo_$how
    mkfifo "$fifo"
    "$OFS" online --rig "$RUN/rig.yaml" --ofs - --camera "$RUN/camera.csv" --out "$out" \
      --rate max <"$fifo" 2>"$err" &
    local pid=$!
    exec 5>"$fifo"
    # The reader may stop early (exit 2 at a malformed line): a write to the closed pipe then
    # fails (SIGPIPE is ignored below) and feeding stops.
    while IFS= read -r line; do printf '%s\n' "$line" >&5 2>/dev/null || break; sleep 0.005; done <"$feed"
    local rc=0
    case $how in
      SIGINT|SIGTERM)
        sleep 1
        kill -s "$how" "$pid"
        wait "$pid" || rc=$?
        exec 5>&-
        ;;
      *)
        exec 5>&-
        wait "$pid" || rc=$?
        ;;
    esac
    rm -f "$fifo"
    local sent=$(($(wc -l <"$feed") - 1))
    [ "$how" = malformed ] && sent=$((sent - 1))
    local got=0
    [ -f "$out" ] && got=$(($(wc -l <"$out") - 1))
    local check="n/a (../shared absent)"
    if [ -f ../shared/tools/check_run.py ] && [ -f "$out" ]; then
      if /usr/bin/python3 ../shared/tools/check_run.py --kind traj "$out" >"$out.chk" 2>&1; then
        check="ok"
      else
        check="FAILED: $(tail -1 "$out.chk" | tr '|' '/')"
      fi
    fi
    local crashed=no
    [ "$rc" -ge 128 ] && crashed="yes (signal $((rc - 128)))"
    local last
    last=$(tail -1 "$err" | cut -c1-160 | tr '|' '/')
    echo "| $name | $rc | $crashed | $sent | $got | $check | $last |" >>"$TABLE"
  }
  {
    echo
    echo "Live mode (\`ofsfuse online --ofs - --rate max\`, 300 epochs of a simulated phase2 run"
    echo "fed through a pipe at ~200 rows/s):"
    echo
    echo "| case | exit | crashed | epochs sent | rows written | check_run.py | last stderr line |"
    echo "| --- | ---: | --- | ---: | ---: | --- | --- |"
  } >>"$TABLE"
  live_case "SIGINT mid-stream (1 s after the last row)" SIGINT
  live_case "SIGTERM mid-stream (1 s after the last row)" SIGTERM
  live_case "EOF (writer closes the pipe)" EOF
  live_case "malformed line (row 150 replaced)" malformed
fi

cat "$TABLE"
DOC=docs/reliability.md
if grep -q '<!-- fault-table:begin -->' "$DOC"; then
  /usr/bin/python3 - "$DOC" "$TABLE" <<'PY'
import sys
doc, table = sys.argv[1], open(sys.argv[2]).read()
s = open(doc).read()
a = s.index('<!-- fault-table:begin -->') + len('<!-- fault-table:begin -->')
b = s.index('<!-- fault-table:end -->')
open(doc + '.tmp', 'w').write(s[:a] + '\n' + table + '\n' + s[b:])
PY
  mv "$DOC.tmp" "$DOC"
  echo "fault_table: written into $DOC" >&2
fi
