#!/usr/bin/env bash
# The whole test suite under AddressSanitizer (+ LeakSanitizer) and UndefinedBehaviorSanitizer:
#   scripts/sanitize.sh [CTEST_ARGS...]      e.g. scripts/sanitize.sh -R '^Ofs'
# Builds in build-asan (ASAN_BUILD_DIR) with the default compiler at -O1 -g, every sanitizer
# report fatal (-fno-sanitize-recover=undefined, halt_on_error), then runs ctest. Benchmarks are
# not built. With the top level's OFSFUSE_FUZZ hook the fuzz targets are built as replay programs
# and their corpora (tests/fuzz_corpus, tests/regression) run as tests too.
# SANITIZE_FOLDERS="core io frontend" builds and runs only the test programs of those folders
# (tests/<folder>/, leaving out those that run the ofsfuse CLI) and the fuzz replays; default:
# everything.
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
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:halt_on_error=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
rc=0
ctest --test-dir "$BUILD" --output-on-failure -j"$JOBS" --timeout 1200 "${ctest_filter[@]}" "$@" ||
  rc=$?
end=$(date +%s)
echo "sanitize: build $((built - start)) s, tests $((end - built)) s" >&2
exit $rc
