#!/usr/bin/env bash
# The whole test suite under AddressSanitizer (+ LeakSanitizer) and UndefinedBehaviorSanitizer:
#   scripts/sanitize.sh [CTEST_ARGS...]      e.g. scripts/sanitize.sh -R '^Ofs'
# Builds in build-asan (ASAN_BUILD_DIR) with the default compiler at -O1 -g, every sanitizer
# report fatal (-fno-sanitize-recover=undefined, halt_on_error), then runs ctest. Benchmarks are
# not built. With the top level's OFSFUSE_FUZZ hook the fuzz targets are built as replay programs
# and their corpora (tests/fuzz_corpus, tests/regression) run as tests too.
# Timing and the reasons for -O1: docs/reliability.md.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
BUILD=${ASAN_BUILD_DIR:-build-asan}
JOBS=${JOBS:-$(nproc)}
SAN="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined"
start=$(date +%s)
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS="$SAN" -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g -DNDEBUG" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DOFSFUSE_BUILD_BENCH=OFF -DOFSFUSE_FUZZ=ON --no-warn-unused-cli >/dev/null
cmake --build "$BUILD" -j"$JOBS"
built=$(date +%s)
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:halt_on_error=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
rc=0
ctest --test-dir "$BUILD" --output-on-failure -j"$JOBS" --timeout 1200 "$@" || rc=$?
end=$(date +%s)
echo "sanitize: build $((built - start)) s, tests $((end - built)) s" >&2
exit $rc
