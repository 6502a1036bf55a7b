#!/usr/bin/env bash
# The whole test suite under AddressSanitizer (+ LeakSanitizer) and UndefinedBehaviorSanitizer,
# and the libFuzzer targets, from ONE clang build:
#   scripts/sanitize.sh [CTEST_ARGS...]      e.g. scripts/sanitize.sh -R '^Ofs'
# Builds ASAN_BUILD_DIR (build-asan) with clang++-14 (SAN_CXX) at -O1 -gline-tables-only,
# -fsanitize=address,undefined, every report fatal (-fno-sanitize-recover=all), benchmarks off,
# OFSFUSE_FUZZ on: the libraries the fuzz targets exercise are also compiled with
# -fsanitize=fuzzer-no-link (fuzz/CMakeLists.txt), so the same objects serve the test programs
# (linked with the ASan/UBSan runtimes only) and the fuzz_<name> programs (linked with
# libFuzzer); scripts/fuzz.sh then runs them without another build (FUZZ_REUSE_BUILD=1).
# Then ctest (LeakSanitizer on, halt_on_error, 1200 s per test). The fuzz seeds and regression
# inputs are replayed as ctest tests fuzz_<name>_corpus.
# SANITIZE_FOLDERS="core io frontend" builds and runs only the test programs of those folders
# (tests/<folder>/, leaving out those that run the ofsfuse CLI) and the fuzz replays; default:
# everything. SANITIZE_BUILD_ONLY=1: build, run nothing.
# Timing: docs/reliability.md.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
BUILD=${ASAN_BUILD_DIR:-build-asan}
CXX=${SAN_CXX:-clang++-14}
JOBS=${JOBS:-$(nproc)}
SAN="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"
if [ -f "$BUILD/CMakeCache.txt" ] &&
   ! grep -q "^CMAKE_CXX_COMPILER:[A-Z]*=.*$(basename "$CXX")\$" "$BUILD/CMakeCache.txt"; then
  echo "sanitize: $BUILD was configured with another compiler; remove it or set ASAN_BUILD_DIR" >&2
  exit 2
fi
start=$(date +%s)
mkdir -p "$BUILD"
cmake -S . -B "$BUILD" -DCMAKE_CXX_COMPILER="$CXX" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS="$SAN" -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -gline-tables-only -DNDEBUG" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DOFSFUSE_BUILD_TESTS=ON -DOFSFUSE_BUILD_BENCH=OFF -DOFSFUSE_FUZZ=ON --no-warn-unused-cli \
  >"$BUILD/configure.log" 2>&1 || { cat "$BUILD/configure.log" >&2; exit 2; }
ctest_filter=()
if [ -n "${SANITIZE_FOLDERS:-}" ]; then
  pattern="^(test_($(echo $SANITIZE_FOLDERS | tr ' ' '|'))_[a-z0-9_]+_test|fuzz_[a-z_]+)\$"
  targets=$(cmake --build "$BUILD" --target help | sed -n 's/^\.\.\. //p' | grep -E "$pattern" || true)
  # Programs that run the ofsfuse CLI would need all of it built: the subset leaves them out.
  kept=()
  for t in $targets; do
    src=$(echo "$t" | sed -E 's/^test_([a-z]+)_(.*)$/tests\/\1\/\2.cc/')
    [[ $t == test_* ]] && grep -q OFSFUSE_BINARY "$src" 2>/dev/null && continue
    kept+=("$t")
  done
  targets=${kept[*]:-}
  [ -n "$targets" ] || { echo "sanitize: no test programs for '$SANITIZE_FOLDERS'" >&2; exit 2; }
  echo "sanitize: building $targets" >&2
  # shellcheck disable=SC2086
  cmake --build "$BUILD" -j"$JOBS" --target $targets
  # Programs not built register one placeholder test each (gtest_discover_tests): skip those.
  ctest_filter=(-E '_NOT_BUILT$')
else
  cmake --build "$BUILD" -j"$JOBS"
fi
built=$(date +%s)
echo "sanitize: build $((built - start)) s" >&2
[ -n "${SANITIZE_BUILD_ONLY:-}" ] && exit 0
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:halt_on_error=1:abort_on_error=1:strict_string_checks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
rc=0
ctest --test-dir "$BUILD" --output-on-failure -j"$JOBS" --timeout 1200 "${ctest_filter[@]}" "$@" ||
  rc=$?
end=$(date +%s)
echo "sanitize: build $((built - start)) s, tests $((end - built)) s" >&2
exit $rc
