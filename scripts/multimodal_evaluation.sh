#!/usr/bin/env bash
# The multimodal planner's acceptance run: 50 synthetic scenes of each preset (seed 7), planned with
# the hcg gripper from ground-truth and from `segment` detections, plus the gripper comparison on
# tabletop; one evaluation report per run under $OUT (default out/multimodal-evaluation), each grasp also
# executed in MuJoCo (evaluate --physics): physical success beside geometric success.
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
done
for gripper in panda schmalz; do
  $G plan "$OUT/data/tabletop" --gt-detections --gripper "$gripper" -o "$OUT/grasps/tabletop-$gripper" -q
  $G evaluate "$OUT/grasps/tabletop-$gripper" --labels "$OUT/data/tabletop" -o "$OUT/reports/tabletop-$gripper" \
    --physics -j 2 > /dev/null
done
.venv/bin/python - "$OUT/reports" <<'PY'
import json, sys
from pathlib import Path
columns = ["success_rate", "physics_success_rate", "physics_n", "physics_main_failure", "object_coverage", "time_median_s", "time_p95_s", "n_two_finger", "n_suction",
           "n_double_suction", "n_double_object_suction", "n_magnetic", "objects_magnetic", "no_grasp"]
print(f"{'run':22s} " + " ".join(f"{c[:12]:>12s}" for c in columns))
for report in sorted(Path(sys.argv[1]).glob("*/report.json")):
    for row in json.loads(report.read_text())["rows"]:
        if row["kind"] == "grasps":
            cells = [row.get(c) for c in columns]
            print(f"{report.parent.name:22s} " + " ".join(f"{v:12.3f}" if isinstance(v, float) else f"{v!s:>12s}" for v in cells))
PY
