#!/usr/bin/env bash
# Fuzzes every reader (fuzz/, docs/reliability.md) with libFuzzer + ASan + UBSan.
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]      (default 30 s, every target)
# Configures a clang build in build-fuzz (FUZZ_BUILD_DIR), builds fuzz_all, replays the
# regression inputs of tests/regression/<target>/, then runs each target for the given time,
# JOBS targets at a time, starting from tests/fuzz_corpus/<target>/ (new corpus units go to
# build-fuzz/corpus/<target>/, not into the repository). A crash, uncaught exception, leak, UB
# report or timeout (-timeout=10 s per input) is a failure: its input is saved to
# tests/regression/<target>/ and the script exits 1 after the other targets have run.
# Environment: FUZZ_CXX (clang++-14), JOBS (2), FUZZ_TIMEOUT (10 s per input),
# FUZZ_MAX_LEN (8192 bytes), FUZZ_REUSE_BUILD=1: FUZZ_BUILD_DIR is an existing clang build with
# OFSFUSE_FUZZ=ON (scripts/sanitize.sh's build-asan, as scripts/test.sh does): no configure,
# only `fuzz_all` brought up to date. A target that does not stop within its time + 60 s
# (a hang libFuzzer's own -timeout did not catch) is killed and counted as failed.
# FUZZ_SUMMARY=FILE also writes the per-target lines (target, status, executions, seconds,
# edges) as TSV to FILE. FUZZ_RUNS=N stops each target after N executions instead (SECONDS is then
# only the cap), for the long runs of docs/reliability.md that must reach a count.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
SECONDS_PER_TARGET=${1:-30}
[ $# -gt 0 ] && shift
BUILD=${FUZZ_BUILD_DIR:-build-fuzz}
CXX=${FUZZ_CXX:-clang++-14}
JOBS=${JOBS:-2}
TIMEOUT=${FUZZ_TIMEOUT:-10}
MAX_LEN=${FUZZ_MAX_LEN:-8192}
ALL_TARGETS=(ofs_csv ofs_csv_stream camera_csv trajectory_csv pose_csv_stream bias_csv rig_yaml
             markers_yaml camera_yaml robot_camera_csv camera_frames_csv)
if [ $# -gt 0 ]; then TARGETS=("$@"); else TARGETS=("${ALL_TARGETS[@]}"); fi

command -v "$CXX" >/dev/null || { echo "fuzz: $CXX not found (scripts/setup.sh installs it)" >&2; exit 2; }
mkdir -p "$BUILD"
BUILD=$(cd "$BUILD" && pwd)

# The top level adds fuzz/ when OFSFUSE_FUZZ is ON. Until it does, a two-line wrapper project
# adds the repository and fuzz/ side by side, so the script works on either tree.
SRC=$ROOT
if ! grep -q 'add_subdirectory(fuzz)' CMakeLists.txt; then
  SRC=$BUILD/_wrapper
  mkdir -p "$SRC"
  cat > "$SRC/CMakeLists.txt" <<WRAP
cmake_minimum_required(VERSION 3.18)
project(ofsfuse_fuzz_wrapper CXX)
add_subdirectory("$ROOT" ofsfuse)
add_subdirectory("$ROOT/fuzz" fuzz)
WRAP
fi
if [ -z "${FUZZ_REUSE_BUILD:-}" ]; then
  echo "fuzz: configuring $BUILD ($CXX)" >&2
  cmake -S "$SRC" -B "$BUILD" -DCMAKE_CXX_COMPILER="$CXX" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DOFSFUSE_FUZZ=ON -DOFSFUSE_BUILD_TESTS=OFF -DOFSFUSE_BUILD_BENCH=OFF --no-warn-unused-cli \
    >"$BUILD/configure.log"
fi
echo "fuzz: building fuzz_all in $BUILD" >&2
cmake --build "$BUILD" -j"$JOBS" --target fuzz_all >"$BUILD/fuzz_build.log" 2>&1 ||
  { tail -40 "$BUILD/fuzz_build.log" >&2; exit 2; }
BIN=$(dirname "$(find "$BUILD" -name fuzz_ofs_csv -type f -perm -u+x | head -1)")

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:symbolize=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
LOGS=$BUILD/logs
mkdir -p "$LOGS"
# fuzz_one TARGET: replays its regression inputs, fuzzes it, and writes three lines to
# $LOGS/TARGET.result: the summary line, the TSV line, and "ok" or the failure labels.
fuzz_one() {
  local t=$1 exe=$BIN/fuzz_$1 seeds=$ROOT/tests/fuzz_corpus/$1 regress=$ROOT/tests/regression/$1
  local bad=() rc=0 t0=$SECONDS runs=() took execs cov found summary tsv
  if [ -d "$regress" ] && [ -n "$(ls -A "$regress")" ]; then
    if ! "$exe" -runs=0 "$regress" >"$LOGS/$t.regression.log" 2>&1; then
      echo "fuzz: $t: a regression input fails again (see $LOGS/$t.regression.log)" >&2
      bad+=("$t(regression)")
    fi
  fi
  local work=$BUILD/corpus/$t
  mkdir -p "$work" "$regress"
  echo "fuzz: $t for ${SECONDS_PER_TARGET}s" >&2
  [ -n "${FUZZ_RUNS:-}" ] && runs=(-runs="$FUZZ_RUNS")
  timeout -k 10 $((SECONDS_PER_TARGET + 60)) \
  "$exe" "$work" "$seeds" -max_total_time="$SECONDS_PER_TARGET" -timeout="$TIMEOUT" \
    -max_len="$MAX_LEN" -rss_limit_mb=2048 -print_final_stats=1 "${runs[@]}" \
    -artifact_prefix="$regress/" >"$LOGS/$t.log" 2>&1 || rc=$?
  took=$((SECONDS - t0))
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$LOGS/$t.log" | tail -1)
  cov=$(grep -oE 'cov: [0-9]+' "$LOGS/$t.log" | tail -1 | cut -d' ' -f2)
  if [ "$rc" -ne 0 ]; then
    bad+=("$t")
    found=$(ls -t "$regress" 2>/dev/null | head -1)
    summary=$(printf '%-16s FAILED (exit %d) after %s executions; input: tests/regression/%s/%s; log: %s' \
      "$t" "$rc" "${execs:-?}" "$t" "$found" "$LOGS/$t.log")
    tsv=$(printf '%s\tFAILED(exit %d)\t%s\t%s\t%s' "$t" "$rc" "${execs:-?}" "$took" "${cov:-?}")
  else
    summary=$(printf '%-16s ok  %10s executions in %ss, coverage %s edges' "$t" "${execs:-?}" \
      "$took" "${cov:-?}")
    tsv=$(printf '%s\tok\t%s\t%s\t%s' "$t" "${execs:-?}" "$took" "${cov:-?}")
  fi
  rmdir "$regress" 2>/dev/null || true  # leave no empty folder behind
  printf '%s\n%s\n%s\n' "$summary" "$tsv" "${bad[*]:-ok}" >"$LOGS/$t.result"
}

# JOBS targets at a time (each libFuzzer process is single-threaded); the summary keeps the
# order of TARGETS.
for t in "${TARGETS[@]}"; do
  [ -x "$BIN/fuzz_$t" ] || { echo "fuzz: no target '$t' (known: ${ALL_TARGETS[*]})" >&2; exit 2; }
done
for t in "${TARGETS[@]}"; do
  rm -f "$LOGS/$t.result"
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n || true; done
  fuzz_one "$t" &
done
wait
failed=()
summary=()
tsv=()
for t in "${TARGETS[@]}"; do
  [ -f "$LOGS/$t.result" ] || { failed+=("$t(no result)"); continue; }
  mapfile -t r <"$LOGS/$t.result"
  summary+=("${r[0]}")
  tsv+=("${r[1]}")
  [ "${r[2]}" = ok ] || failed+=(${r[2]})
done

echo
printf '%s\n' "${summary[@]}"
[ -n "${FUZZ_SUMMARY:-}" ] && printf '%s\n' "${tsv[@]}" >"$FUZZ_SUMMARY"
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzz: FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "fuzz: all ${#TARGETS[@]} targets ok"
