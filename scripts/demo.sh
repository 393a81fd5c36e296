#!/usr/bin/env bash
# The main job on the bundled demo data: inspect every dataset, then plan grasps on the tabletop,
# double and metallic scenes with the hybrid gripper and evaluate them against the labels.
set -euo pipefail
cd "$(dirname "$0")/.."
demo=$(.venv/bin/python -c "import graspctl, pathlib; print(pathlib.Path(graspctl.__file__).parent / 'data' / 'demo')")
out=${DEMO_OUT:-out/demo}
for dataset in "$demo"/*/; do
  .venv/bin/graspctl inspect "$dataset"
done
for preset in tabletop double metallic; do
  .venv/bin/graspctl plan "$demo/$preset" --gt-detections --gripper hcg -o "$out/grasps/$preset" -q
  .venv/bin/graspctl evaluate "$out/grasps/$preset" --labels "$demo/$preset" -o "$out/reports/$preset"
done
