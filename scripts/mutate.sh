#!/usr/bin/env bash
# Mutation check, by hand (docs/testing.md): one mutation at a time (a flipped sign or a scaled
# constant in the count model, the camera factor, the marginalization and the thesis KF), rebuild
# only the test programs that cover that code in a separate build folder, run them, restore the
# file (always: on success, failure, Ctrl-C), and print a table mutation -> tests that fail.
# A mutation must make at least one test fail that passes on the unmutated code (the baseline
# run first records the tests that already fail, e.g. known failures, and they do not count).
#
#   scripts/mutate.sh                 every mutation
#   scripts/mutate.sh NAME...         the named ones (scripts/mutate.sh --list)
# Env: MUTATE_BUILD_DIR (build-mutate), JOBS (2), MUTATE_TIMEOUT per test program (600 s).
# Exit 0 when every mutation was caught, 1 when one survived or did not compile.
set -uo pipefail
cd "$(dirname "$0")/.."
BUILD=${MUTATE_BUILD_DIR:-build-mutate}
JOBS=${JOBS:-2}
TIMEOUT=${MUTATE_TIMEOUT:-600}

# name | file | exact text (one line, must occur once) | replacement | test programs (space-separated)
# The factor mutations hit the analytic OfsCountCostFunction the smoothers use (Create), not the
# autodiff reference (CreateAutoDiff), which only the factor tests evaluate.
MUTATIONS=(
  "marg-prior-r0-sign|graph/solver/marginalization.cc|  r = prior_.r0;|  r = -prior_.r0;|test_solver_marginalization_test test_graph_sliding_window_smoother_test"
  "marg-schur-half|graph/solver/marginalization.cc|      H.bottomRightCorner(dim_k, dim_k) - Hkm * Hmm_pinv * Hkm.transpose();|      H.bottomRightCorner(dim_k, dim_k) - 0.5 * Hkm * Hmm_pinv * Hkm.transpose();|test_solver_marginalization_test test_graph_sliding_window_smoother_test"
  "kf-yaw-sign|baseline/thesis_kf.cc|      pose_ = SE2d(pose_.translation() + pose_.rotation() * (f * dS.head<2>()),|      pose_ = SE2d(pose_.translation() + pose_.rotation().transpose() * (f * dS.head<2>()),|test_baseline_thesis_kf_test"
  "kf-gain-sign|baseline/thesis_kf.cc|    x_ += K * innov;|    x_ -= K * innov;|test_baseline_thesis_kf_test"
  "kf-cv-dt-double|baseline/thesis_kf.cc|    F.topRightCorner<3, 3>() = dt * Eigen::Matrix3d::Identity();|    F.topRightCorner<3, 3>() = 2.0 * dt * Eigen::Matrix3d::Identity();|test_baseline_thesis_kf_test"
  "count-lever-sign|core/rig.h|const Vec2<T> Jp(-p_B.y(), p_B.x());|const Vec2<T> Jp(p_B.y(), p_B.x());|test_core_rig_test test_factors_ofs_count_factor_test test_baseline_thesis_kf_test"
  "count-scale-2pc|core/rig.h|(rho + xi(2) * Jp) / scale_m_per_count;|(rho + xi(2) * Jp) / (1.02 * scale_m_per_count);|test_core_rig_test test_factors_ofs_count_factor_test test_baseline_thesis_kf_test"
  "factor-scale-bias-sign|factors/ofs_count_factor.h|      gain << 1.0 + s[0], 1.0 + s[1];|      gain << 1.0 - s[0], 1.0 + s[1];|test_factors_ofs_count_factor_test test_graph_batch_smoother_sim_test"
  "factor-additive-bias-sign|factors/ofs_count_factor.h|    if (b != nullptr) pred += dt_s_ * Eigen::Vector2d(b[0], b[1]);|    if (b != nullptr) pred -= dt_s_ * Eigen::Vector2d(b[0], b[1]);|test_factors_ofs_count_factor_test test_graph_batch_smoother_test"
  "camera-interp-reversed|factors/interpolated_camera_pose_factor.h|        Interpolate(SE2<T>::FromArray(pose_k), SE2<T>::FromArray(pose_k1), T(s_));|        Interpolate(SE2<T>::FromArray(pose_k), SE2<T>::FromArray(pose_k1), T(1.0 - s_));|test_factors_interpolated_camera_pose_factor_test test_graph_batch_smoother_test"
  "camera-y-sign|factors/interpolated_camera_pose_factor.h|    e(1) = T_pred.y() - T(z_GB_(1));|    e(1) = T_pred.y() + T(z_GB_(1));|test_factors_interpolated_camera_pose_factor_test test_graph_batch_smoother_test"
)

field() { echo "$1" | awk -F'|' -v i="$2" '{print $i}'; }

if [ "${1:-}" = "--list" ]; then
  for m in "${MUTATIONS[@]}"; do printf '%-26s %s\n' "$(field "$m" 1)" "$(field "$m" 2)"; done
  exit 0
fi
SELECTED=("$@")

BACKUP_DIR=$(mktemp -d)
# The original of the file under mutation is also kept in $BUILD/mutate_restore/ (with its path
# in `path`) until it is restored, so that a run killed with SIGKILL is repaired by the next run.
RESTORE=$BUILD/mutate_restore
if [ -f "$RESTORE/path" ]; then
  cp "$RESTORE/orig" "$(cat "$RESTORE/path")" &&
    echo "mutate.sh: restored $(cat "$RESTORE/path") left mutated by an earlier run" >&2
  rm -rf "$RESTORE"
fi
CURRENT_FILE=""
restore() {
  if [ -n "$CURRENT_FILE" ] && [ -f "$BACKUP_DIR/orig" ]; then
    # A fresh mtime (no -p): make must rebuild what was compiled from the mutated file.
    cp "$BACKUP_DIR/orig" "$CURRENT_FILE"
    CURRENT_FILE=""
    rm -rf "$RESTORE"
  fi
}
trap 'restore; rm -rf "$BACKUP_DIR"' EXIT
trap 'echo "mutate.sh: interrupted, file restored" >&2; exit 130' INT TERM

if [ ! -f "$BUILD/CMakeCache.txt" ]; then
  cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE='-O2 -DNDEBUG' \
    >/dev/null || exit 1
fi

# Runs the test programs; prints the failing tests (Suite.Name), one a line.
run_tests() {
  local t
  for t in "$@"; do
    local log="$BACKUP_DIR/$t.log"
    timeout "$TIMEOUT" "$BUILD/tests/$t" --gtest_brief=1 >"$log" 2>&1
    local rc=$?
    grep -E '^\[  FAILED  \] [A-Za-z0-9_]+\.[A-Za-z0-9_/]+( |$)' "$log" | awk '{print $4}' | sort -u
    if [ "$rc" -ne 0 ] && ! grep -q '^\[  FAILED  \]' "$log"; then echo "$t:crashed-or-timeout(rc=$rc)"; fi
  done
}

all_tests() {
  local m
  for m in "${MUTATIONS[@]}"; do field "$m" 5; done | tr ' ' '\n' | sort -u
}

# Baseline: build and run every test program once on the unmutated code.
mapfile -t TESTS < <(all_tests)
echo "mutate.sh: baseline build of ${#TESTS[@]} test programs in $BUILD" >&2
cmake --build "$BUILD" -j"$JOBS" --target "${TESTS[@]}" >"$BACKUP_DIR/build.log" 2>&1 ||
  { tail -20 "$BACKUP_DIR/build.log" >&2; exit 1; }
run_tests "${TESTS[@]}" >"$BACKUP_DIR/baseline_failures"
echo "mutate.sh: failing before any mutation (not counted): $(tr '\n' ' ' <"$BACKUP_DIR/baseline_failures")" >&2

survived=0
rows=()
for m in "${MUTATIONS[@]}"; do
  name=$(field "$m" 1) file=$(field "$m" 2) from=$(field "$m" 3) to=$(field "$m" 4)
  read -r -a targets <<<"$(field "$m" 5)"
  if [ ${#SELECTED[@]} -gt 0 ] && [[ ! " ${SELECTED[*]} " == *" $name "* ]]; then continue; fi
  n=$(grep -cF -- "$from" "$file")
  if [ "$n" -ne 1 ]; then
    rows+=("| $name | $file | - | pattern found $n times: update the mutation |")
    survived=1
    continue
  fi
  cp -p "$file" "$BACKUP_DIR/orig"
  mkdir -p "$RESTORE" && cp -p "$file" "$RESTORE/orig" && echo "$file" >"$RESTORE/path"
  CURRENT_FILE=$file
  FROM="$from" TO="$to" /usr/bin/python3 - "$file" <<'EOF'
import os, sys
p = sys.argv[1]
s = open(p).read()
open(p, "w").write(s.replace(os.environ["FROM"], os.environ["TO"], 1))
EOF
  echo "mutate.sh: $name ($file): building ${targets[*]}" >&2
  start=$(date +%s)
  if ! cmake --build "$BUILD" -j"$JOBS" --target "${targets[@]}" >"$BACKUP_DIR/build.log" 2>&1; then
    restore
    rows+=("| $name | $file | ${targets[*]} | did not compile |")
    survived=1
    continue
  fi
  failing=$(run_tests "${targets[@]}" | grep -vxF -f "$BACKUP_DIR/baseline_failures" | tr '\n' ' ')
  restore
  secs=$(( $(date +%s) - start ))
  if [ -z "${failing// /}" ]; then
    rows+=("| $name | $file | ${targets[*]} | **SURVIVED** (${secs} s) |")
    survived=1
  else
    nfail=$(echo "$failing" | wc -w)
    rows+=("| $name | $file | ${targets[*]} | $nfail: ${failing% } (${secs} s) |")
  fi
  echo "mutate.sh: $name done: ${rows[-1]}" >&2
done
# Leave the build folder on the restored sources (a later run starts from a clean build).
cmake --build "$BUILD" -j"$JOBS" --target "${TESTS[@]}" >/dev/null 2>&1

echo "| mutation | file | test programs run | failing tests (not failing before) |"
echo "|---|---|---|---|"
printf '%s\n' "${rows[@]}"
exit $survived
