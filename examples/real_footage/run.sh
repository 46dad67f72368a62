#!/usr/bin/env bash
# The worked example of examples/real_footage/README.md: Pose2Sim's demo, a real 4-camera
# recording, frames 0-59, with the person masks it ships and its reference joints.
# Usage: bash examples/real_footage/run.sh DEMO_DIR [OUT_DIR]
set -euo pipefail
demo=$(cd "${1:?give the demo folder (videos/, calibration/Calib.qca.txt, masks/, reference/)}" && pwd)
out=${2:-/tmp/mvpose-real}
rm -rf "$out"; mkdir -p "$out"
# 1. the Qualisys calibration as a Pose2Sim / anipose TOML (converted as Pose2Sim does)
mvpose calib convert "$demo/calibration/Calib.qca.txt" "$out/calibration.toml"
# 2. the demo folder as it is (a Pose2Sim project: videos/, calibration/*.qca.txt, masks/),
#    scored against the MediaPipe reference
mvpose run --data "$demo" --frames 0:60 --reference "$demo/reference/joints.csv" \
  --save "$out/demo.rrd" --summary "$out/demo.json" --csv "$out/joints.csv" --trc "$out/joints.trc" -q
# 3. the same joints against Pose2Sim's own result (a Y-up TRC, OpenPose marker names)
mvpose run --data "$demo" --frames 1:60 --reference "$demo/reference/pose2sim_output_frames_0-59.trc" \
  --save "$out/vs_pose2sim.rrd" --summary "$out/vs_pose2sim.json" -q
# 4. three cameras only
mvpose run --data "$demo" --frames 0:60 --cameras cam01,cam02,cam03 --reference "$demo/reference/joints.csv" \
  --save "$out/cams3.rrd" --summary "$out/cams3.json" -q
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
for name, what in (("demo", "4 cameras vs MediaPipe reference"), ("vs_pose2sim", "4 cameras vs Pose2Sim's output"),
                   ("cams3", "cam01+cam02+cam03 vs MediaPipe reference")):
    s = json.load(open(f"{out}/{name}.json"))
    e = s["error_mm"]
    print(f"{what}: limb joints {e['limb_mean']} mm (all 15: {e['mean']} mm), {s['seconds_per_frame']['total']} s/frame")
PY
