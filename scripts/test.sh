#!/usr/bin/env bash
# Fresh machine -> dependencies installed, project built, every test run (what CI runs):
#   1. setup       scripts/setup.sh (Debian packages, silent when installed)
#   2. build       gcc build in build/ (BUILD_DIR), everything, Release at -O2 without debug
#                  info (a third less compile time than RelWithDebInfo; configure build/ with
#                  -DCMAKE_BUILD_TYPE=RelWithDebInfo to debug a failure)
#   3. ctest       the whole suite
#   4. sanitize    scripts/sanitize.sh: one clang build in build-asan/ (ASAN_BUILD_DIR) with
#                  ASan+UBSan of every test program and the libFuzzer targets, then ctest there
#   5. repeat      scripts/repeat_check.sh: the same input through `ofsfuse smooth` and `ofsfuse
#                  online --deterministic` of both builds (gcc -O2 and clang ASan -O1): every
#                  output byte-identical (the estimation core orders everything by state id)
#   6. fuzz        scripts/fuzz.sh FUZZ_SECONDS (10) per target on that same build
# Any failure (build error, failed test, sanitizer report, fuzz crash/leak/hang) stops the run
# with a non-zero exit. TEST_STAGES="build ctest" runs only the named stages (setup always runs).
# Stage headers and the time of each stage (wall, and CPU = user + sys of its processes) go to
# stderr; figures: docs/reliability.md.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${BUILD_DIR:-build}
export ASAN_BUILD_DIR=${ASAN_BUILD_DIR:-build-asan}
JOBS=${JOBS:-$(nproc)}
export JOBS
FUZZ_SECONDS=${FUZZ_SECONDS:-10}
STAGES=${TEST_STAGES:-build ctest sanitize repeat fuzz}
TIMEFORMAT='%R %U %S'
times_log=()

stage() {  # stage NAME COMMAND...: header, run, time; exit non-zero on failure
  local name=$1
  shift
  case " $STAGES " in *" $name "*) ;; *) [ "$name" = setup ] || return 0 ;; esac
  echo "=== test.sh: $name: $* ===" >&2
  local t rc=0
  # The command's stdout and stderr go where test.sh's go (fds 4, 3); only `time` is captured.
  exec 3>&2 4>&1
  t=$( { time "$@" 2>&3 1>&4; } 2>&1 ) || rc=$?
  exec 3>&- 4>&-
  times_log+=("$(echo "$name $t" | awk '{printf "%-9s wall %6.0f s  cpu %6.0f s", $1, $2, $3 + $4}')")
  echo "=== test.sh: $name done: ${times_log[-1]#"$name"} ===" >&2
  if [ "$rc" -ne 0 ]; then
    echo "=== test.sh: $name FAILED (exit $rc) ===" >&2
    printf '    %s\n' "${times_log[@]}" >&2
    exit "$rc"
  fi
}

stage setup scripts/setup.sh
stage build bash -c "cmake -S . -B '$BUILD' -DCMAKE_BUILD_TYPE=Release \
                       -DCMAKE_CXX_FLAGS_RELEASE='-O2 -DNDEBUG' >/dev/null &&
                     cmake --build '$BUILD' -j$JOBS"
stage ctest ctest --test-dir "$BUILD" --output-on-failure -j"$JOBS" --timeout 600
# No longer left out (issue 19): Ekf.DropoutOfAllSensorsInflatesCovarianceAndStaysConsistent
# (its fixed 10 mm bound failed in the clang -O1 build at 10.7 mm; it asserts against the
# filter's own covariance and against the same run with every sensor now).
# No longer left out (issue 19): TagPose.PropagatedCovarianceMatchesMonteCarlo (its 4 RANSAC
# inliers of 16 were a real bug, 12 of 20000 draws with gcc too: IPPE's closed form missed far
# corners by 4-5 px and the gate came before refinement; fixed in frontend/tag_pose.cc, 0 of
# 20000) and PlanarPnp.MoreAccurateThanSixDofWithConsistentCovariance (the per-frame comparison
# that sat at 1.489 vs 1.25 x 1.484 mm is now 0.22 vs 0.74 mm, same fix); both pass in the clang sanitizer
# ctest since (CI, 2026-12-18).
# Also left out, for time only: five tests that repeat code paths lighter tests run under the
# sanitizers, about 1000 smoother solves (model ranking), 200 rendered frames (renderer
# Monte Carlo) and 45 rendered chessboard views with 3 calibrations (38 s of CPU with gcc; the
# renderer runs under ASan in ChessboardRenderer.CornersAreWhereTheModelProjectsThem, calibration
# in the CalibrateCamera tests). And five more, each the slower twin of a test that runs the
# same code under ASan (seconds under ASan, 2026-12-23): LabRun.MotionBlurIsCentredOnTheStamp
# (150; the blur renders in LabRun.DefaultLabError*), TimeOffset.ZeroOffsetEstimatedAsNoise and
# WindowTimeOffset.ZeroOffsetEstimatedAsNoise (57, 71; the td states in their FiftyMilliseconds
# twins), RoiTracker.TheRoiPathFindsTheFullFrameTagsWithTheSameCorners (82; the ROI path in
# RoiTracker.ATagLostByAJump* and DetectLive.*), SimulateImagesCli.SigtermWhileRendering* (99; the
# renderer's staged outputs in FrameRenderer.SimulateImagesThenDetectEndToEnd, the signal cleanup
# of io/output_set in OutputSetCli.SigtermDuringSmooth* and CalibrateCameraCli.AFailedOrKilled*).
# Four more twins (seconds under ASan, CI of 2026-12-24): LabRun.Lighting*, LabRun.SurveyError*,
# LabRun.CalibrationError* (53, 31, 30; every lab error source is on in LabRun.DefaultLabError*)
# and MultiRobotDetect.OneFixPerRobot* (39; the per-robot detection in MultiRobotDetect.CrossCovariance*).
# And CountNoiseQuantised.NeesOverSeedsWithTheRelativeSqualRule (102; the NEES harness with the
# quantised model in CountNoiseQuantised.NeesOverSeedsMeetsTheBandWithSqualDrops, the relative SQUAL
# rule in every estimator in ModelSettings.RelativeSqualRule*).
SAN_SLOW='CrossValidation\.HeldOutNllPicks.*|FrameRenderer\.RenderedFramesGiveFixesConsistentWithPropagatedCovariance|ChessboardTruth\.DefaultDetectorIsUnbiasedOnRenderedViews'
SAN_SLOW+='|LabRun\.MotionBlurIsCentredOnTheStamp|TimeOffset\.ZeroOffsetEstimatedAsNoise'
SAN_SLOW+='|WindowTimeOffset\.ZeroOffsetEstimatedAsNoise|RoiTracker\.TheRoiPathFindsTheFullFrameTagsWithTheSameCorners'
SAN_SLOW+='|SimulateImagesCli\.SigtermWhileRenderingLeavesEveryStagedFileAsItWas'
SAN_SLOW+='|LabRun\.LightingChangesTheFramesNotTheFixes'
SAN_SLOW+='|LabRun\.SurveyErrorShiftsTheFixesAsTheGeometryPredicts|LabRun\.CalibrationErrorMovesTheFixes'
SAN_SLOW+='|MultiRobotDetect\.OneFixPerRobotPerFrameWithinTheCornerNoise'
SAN_SLOW+='|CountNoiseQuantised\.NeesOverSeedsWithTheRelativeSqualRule'
SAN_EXCLUDE=${SAN_EXCLUDE-"^($SAN_SLOW)\$"}
if [ -n "$SAN_EXCLUDE" ]; then
  stage sanitize scripts/sanitize.sh -E "$SAN_EXCLUDE"
else
  stage sanitize scripts/sanitize.sh
fi
stage repeat scripts/repeat_check.sh "$BUILD/ofsfuse" "$ASAN_BUILD_DIR/ofsfuse"
stage fuzz env FUZZ_REUSE_BUILD=1 FUZZ_BUILD_DIR="$ASAN_BUILD_DIR" scripts/fuzz.sh "$FUZZ_SECONDS"
echo "=== test.sh: all stages passed ===" >&2
printf '    %s\n' "${times_log[@]}" >&2
