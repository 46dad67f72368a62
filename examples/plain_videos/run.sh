#!/usr/bin/env bash
# The worked example of examples/plain_videos/README.md: from Pose2Sim's demo as it ships (four
# videos and a Qualisys calibration, nothing else) to a recording, in two commands.
# Usage: bash examples/plain_videos/run.sh DEMO_DIR [OUT_DIR]
#   DEMO_DIR: Pose2Sim's Demo_SinglePerson (videos/cam01.mp4 ..., calibration/Calib.qca.txt)
set -euo pipefail
demo=$(cd "${1:?give the demo folder (videos/, calibration/Calib.qca.txt)}" && pwd)
out=${2:-/tmp/mvpose-plain}
rm -rf "$out"; mkdir -p "$out/demo"
# a copy of only what a user films and calibrates (the demo folder stays untouched)
cp -r "$demo/videos" "$demo/calibration" "$out/demo/"
# 1. person masks from the videos: demo/masks/<cam>/<frame>.png
mvpose masks "$out/demo" --frames 0:60
# 2. the whole pipeline on them
mvpose run --data "$out/demo" --frames 0:60 --save "$out/demo.rrd" --summary "$out/demo.json" \
  --trc "$out/demo.trc" --csv "$out/demo.csv" -q
python3 - "$out" <<'PY'
import json, sys
s = json.load(open(f"{sys.argv[1]}/demo.json"))
q = s["fit_quality"]
print(f"{s['frames']} frames of {', '.join(s['cameras'])}: fit self-check IoU mean {q['mean']} (min {q['min']}); "
      f"{s['seconds_per_frame']['total']} s/frame; open {sys.argv[1]}/demo.rrd with rerun")
PY
