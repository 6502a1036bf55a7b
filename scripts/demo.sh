#!/usr/bin/env bash
# Fresh machine -> dependencies, Release build, a simulated phase-2 run, every estimator
# (thesis KF baseline, EKF, factor-graph batch smoother, online smoother), the error table, and plots.
#   scripts/demo.sh [OUT_DIR]     (default: demo-out)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
OUT=${1:-demo-out}
BUILD=${BUILD_DIR:-build-release}
SEED=${SEED:-1}
echo "== build (Release, $BUILD)" >&2
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DOFSFUSE_BUILD_TESTS=OFF >/dev/null
cmake --build "$BUILD" -j"$(nproc)" --target ofsfuse >/dev/null
BIN="$BUILD/ofsfuse"
RUN="$OUT/run"
mkdir -p "$RUN"

echo "== simulate phase2, seed $SEED -> $RUN" >&2
"$BIN" simulate --scenario phase2 --seed "$SEED" --out "$RUN"

ests=()
echo "== thesis KF (baseline)" >&2
"$BIN" kf --rig "$RUN/rig.yaml" --ofs "$RUN/ofs.csv" --camera "$RUN/camera.csv" --out "$OUT/kf.csv"
ests+=("$OUT/kf.csv")
if "$BIN" ekf --help >/dev/null 2>&1; then
  echo "== EKF with bias states (+RTS)" >&2
  "$BIN" ekf --rig "$RUN/rig.yaml" --ofs "$RUN/ofs.csv" --camera "$RUN/camera.csv" --out "$OUT/ekf.csv" --rts \
    --bias-out "$OUT/ekf_bias.csv" --tum "$OUT/ekf.tum"
  ests+=("$OUT/ekf.csv")
fi
if "$BIN" smooth --help >/dev/null 2>&1; then
  echo "== batch smoother (factor graph, sparse LM)" >&2
  "$BIN" smooth --rig "$RUN/rig.yaml" --ofs "$RUN/ofs.csv" --camera "$RUN/camera.csv" \
    --out "$OUT/smooth.csv" --bias-out "$OUT/smooth_bias.csv" --tum "$OUT/smooth.tum" --covariance \
    2> "$OUT/smooth.log" || { cat "$OUT/smooth.log" >&2; exit 1; }
  tail -n 4 "$OUT/smooth.log" >&2  # the summary; the per-iteration progress stays in the log
  ests+=("$OUT/smooth.csv")
fi
if "$BIN" online --help >/dev/null 2>&1; then
  echo "== online sliding-window smoother (10 s window): published = real time, final = lagged" >&2
  "$BIN" online --rig "$RUN/rig.yaml" --ofs "$RUN/ofs.csv" --camera "$RUN/camera.csv" \
    --out "$OUT/online_published.csv" --final-out "$OUT/online_final.csv" --rate max \
    2>"$OUT/online.log" || { cat "$OUT/online.log" >&2; exit 1; }
  ests+=("$OUT/online_published.csv" "$OUT/online_final.csv")
  # In the table only: its first epochs carry the 1 m start prior, whose 3-sigma band would set
  # the scale of errors.png.
  plot_skip="$OUT/online_published.csv"
fi

echo "== error table vs truth" >&2
est_flags=()
for e in "${ests[@]}"; do est_flags+=(--est "$e"); done
"$BIN" evaluate --truth "$RUN/truth.csv" "${est_flags[@]}" | tee "$OUT/errors.txt"

echo "== plots" >&2
plot_flags=()
for e in "${ests[@]}"; do
  [ "$e" = "${plot_skip:-}" ] && continue
  plot_flags+=(--est "$(basename "${e%.csv}")=$e")
done
[ -f "$OUT/smooth_bias.csv" ] && plot_flags+=(--bias "smoother=$OUT/smooth_bias.csv")
[ -f "$OUT/ekf_bias.csv" ] && plot_flags+=(--bias "ekf=$OUT/ekf_bias.csv")
# PNG for the screen; --format pdf (or svg) writes vector figures for a paper.
/usr/bin/python3 scripts/plot.py --out "$OUT/plots" --truth "$RUN/truth.csv" \
  --camera "$RUN/camera.csv" --title "phase2 seed $SEED" "${plot_flags[@]}" >/dev/null
echo "== the same error table from the TUM files (as evo reads them)" >&2
"$BIN" evaluate --truth "$RUN/truth.tum" --est "$OUT/smooth.tum" --est "$OUT/ekf.tum"
echo "== one command per run: rendered frames -> fixes -> smoother -> report" >&2
LAB="$OUT/lab_run"
rm -rf "$LAB"
"$BIN" simulate --scenario phase2 --seed "$SEED" --duration 60 --camera-rate 0.5 --images --out "$LAB"
rm "$LAB/camera.csv"   # make `run` detect the fixes from the rendered frames
"$BIN" run "$LAB" | tee "$OUT/run_table.txt"

echo "demo: error table in $OUT/errors.txt, plots in $OUT/plots/ (xy.png, pose.png, errors.png, bias.png),"
echo "      report of the rendered run in $LAB/out/report.html (open it in a browser)"
