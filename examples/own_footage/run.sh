#!/usr/bin/env bash
# The worked example of examples/own_footage/README.md, end to end.
set -euo pipefail
out=${1:-/tmp/mvpose-example}
rm -rf "$out"; mkdir -p "$out"
mvpose synth "$out/capture" --cameras 4 --size 960x540 --frames 30:42 -q
mvpose calib check "$out/capture"
mvpose run --data "$out/capture" --save "$out/capture.rrd" --summary "$out/capture.json" \
  --csv "$out/joints.csv" --trc "$out/joints.trc" -q
mvpose calib convert "$out/capture/calibration.toml" "$out/easymocap"
mvpose run --data "$out/capture" --calibration "$out/easymocap" --save "$out/easymocap.rrd" \
  --csv "$out/joints_easymocap.csv" -q
mvpose run --data "$out/capture" --cameras cam1,cam3 --frames 30:40:2 --save "$out/subset.rrd" -q
mvpose inspect "$out/capture.rrd"
python3 - "$out" <<'PY'
import csv, sys
out = sys.argv[1]
a = list(csv.reader(open(f"{out}/joints.csv")))[1:]
b = list(csv.reader(open(f"{out}/joints_easymocap.csv")))[1:]
d = max(abs(float(x) - float(y)) for ra, rb in zip(a, b) for x, y in zip(ra[2:], rb[2:]))
print(f"TOML vs EasyMocap calibration: joints differ by at most {d * 1000:.3f} mm")
PY
