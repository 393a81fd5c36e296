#!/usr/bin/env bash
# The multimodal planner's acceptance run: 50 synthetic scenes of each preset (seed 7), planned with
# the hcg gripper from ground-truth and from `segment` detections (geometric, and on tabletop, dense and
# bin also the learned segmenter's, alone and refined by `estimate-poses` with the dataset's meshes, so
# that the planner takes its CAD path), plus the gripper comparison on tabletop; one evaluation report
# per run under $OUT (default out/multimodal-evaluation), each grasp also executed in MuJoCo (evaluate
# --physics): physical success beside geometric success. The detection reports (reports/*-detections)
# give each segmenter's instance recall and mask IoU, and the pose estimator's ADD-S.
#
# Usage: bash scripts/multimodal_evaluation.sh [OUT] [SCENES]
set -euo pipefail
OUT=${1:-out/multimodal-evaluation}
SCENES=${2:-50}
G=.venv/bin/graspctl
mkdir -p "$OUT"
for preset in tabletop dense bin double metallic; do
  data="$OUT/data/$preset"
  [ -d "$data" ] || $G synth --preset "$preset" --count "$SCENES" --seed 7 -o "$data" -q
  $G plan "$data" --gt-detections --gripper hcg -o "$OUT/grasps/$preset-gt" -q
  $G segment "$data" -o "$OUT/detections/$preset" -q
  $G plan "$data" --detections "$OUT/detections/$preset" --gripper hcg -o "$OUT/grasps/$preset-segment" -q
  $G evaluate "$OUT/grasps/$preset-gt" --labels "$data" -o "$OUT/reports/$preset-gt" --physics -j 2 > /dev/null
  $G evaluate "$OUT/grasps/$preset-segment" --labels "$data" -o "$OUT/reports/$preset-segment" --physics -j 2 \
    > /dev/null
  case $preset in tabletop | dense | bin) ;; *) continue ;; esac
  $G evaluate "$OUT/detections/$preset" --labels "$data" -o "$OUT/reports/$preset-segment-detections" > /dev/null
  $G segment "$data" --method net -o "$OUT/detections/$preset-net" -q
  $G estimate-poses "$data" --models "$data/meshes" --detections "$OUT/detections/$preset-net" \
    -o "$OUT/detections/$preset-poses" -q
  for stage in net poses; do
    $G plan "$data" --detections "$OUT/detections/$preset-$stage" --gripper hcg -o "$OUT/grasps/$preset-$stage" -q
    $G evaluate "$OUT/grasps/$preset-$stage" --labels "$data" -o "$OUT/reports/$preset-$stage" --physics -j 2 \
      > /dev/null
    $G evaluate "$OUT/detections/$preset-$stage" --labels "$data" -o "$OUT/reports/$preset-$stage-detections" \
      > /dev/null
  done
done
for gripper in panda schmalz; do
  $G plan "$OUT/data/tabletop" --gt-detections --gripper "$gripper" -o "$OUT/grasps/tabletop-$gripper" -q
  $G evaluate "$OUT/grasps/tabletop-$gripper" --labels "$OUT/data/tabletop" -o "$OUT/reports/tabletop-$gripper" \
    --physics -j 2 > /dev/null
done
.venv/bin/python - "$OUT/reports" <<'PY'
import json, sys
from pathlib import Path
detection_columns = ["instance_recall", "instance_mask_iou", "recall", "iou3d_mean", "pose_n", "pose_within_1cm_rate",
                     "adds_median_m", "time_median_s"]
columns = ["success_rate", "physics_success_rate", "physics_n", "physics_main_failure", "object_coverage", "time_median_s", "time_p95_s", "n_two_finger", "n_suction",
           "n_double_suction", "n_double_object_suction", "n_magnetic", "objects_magnetic", "no_grasp"]
def table(title, reports, kind, names):
    print(f"{title:22s} " + " ".join(f"{c[:12]:>12s}" for c in names))
    for report in reports:
        for row in json.loads(report.read_text())["rows"]:
            if row["kind"] == kind:
                cells = [row.get(c) for c in names]
                print(f"{report.parent.name:22s} " + " ".join(f"{v:12.3f}" if isinstance(v, float) else f"{v!s:>12s}" for v in cells))
folder = Path(sys.argv[1])
table("run", sorted(folder.glob("*/report.json")), "grasps", columns)
print()
table("detections", sorted(folder.glob("*-detections/report.json")), "detections", detection_columns)
PY
