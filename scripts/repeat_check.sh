#!/usr/bin/env bash
# Same input, two builds: `ofsfuse smooth` and `ofsfuse online --deterministic` must write
# byte-identical outputs (issue 13: every loop and sum of the estimation core is ordered by state
# id, never by address, so neither the compiler nor the allocator may change a bit).
#   scripts/repeat_check.sh BIN_A BIN_B      e.g. build/ofsfuse build-asan/ofsfuse
# Simulates one phase2 run with BIN_A (60 s, seed 4, 1 Hz camera with 10 % outliers), runs both estimators
# with each binary (smoother with covariance and bias output) and compares every CSV with cmp.
# The .json sidecars hold timings and are not compared. Exit 0 when all match, 1 otherwise.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 BIN_A BIN_B" >&2; exit 2; }
A=$1
B=$2
for bin in "$A" "$B"; do
  [ -x "$bin" ] || { echo "repeat_check: $bin: no such program" >&2; exit 2; }
done
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
"$A" simulate --scenario phase2 --seed 4 --duration 60 --camera-rate 1 --camera-outliers 0.1 \
  --out "$dir/run" >/dev/null
in=(--rig "$dir/run/rig.yaml" --ofs "$dir/run/ofs.csv" --camera "$dir/run/camera.csv")
for which in A B; do
  bin=$A
  [ "$which" = B ] && bin=$B
  "$bin" smooth "${in[@]}" --covariance --quiet --out "$dir/smooth_$which.csv" \
    --bias-out "$dir/bias_$which.csv" 2>/dev/null
  "$bin" online "${in[@]}" --deterministic --out "$dir/online_$which.csv" \
    --final-out "$dir/final_$which.csv" 2>/dev/null
done
rc=0
for name in smooth bias online final; do
  if cmp -s "$dir/${name}_A.csv" "$dir/${name}_B.csv"; then
    echo "repeat_check: $name.csv identical ($(wc -l <"$dir/${name}_A.csv") lines)" >&2
  else
    echo "repeat_check: $name.csv DIFFERS between $A and $B:" >&2
    cmp "$dir/${name}_A.csv" "$dir/${name}_B.csv" >&2 || true
    rc=1
  fi
done
exit $rc
