#!/usr/bin/env bash
# The CI regression benchmark: plan the bundled demo scenes (fixed seed) with the hybrid gripper from
# ground-truth detections (tabletop, dense and bin are also segmented, geometrically and by the learned
# segmenter, with poses estimated on the latter's detections), the multi-cup bin with msc (ground-truth
# masks) and msc-net (RGB-D), and the three-view objects with the spheres planner (Panda and Allegro,
# registered inline), each grasp also executed in MuJoCo; then the real captures of ../shared/data
# (segment, multimodal with hcg, panda and schmalz, msc-net, msc-single and msc-footprint; the
# GraspNet-1Billion frame scored by its poses alone) and the real three-view objects with the spheres
# planner; each report is gated against its committed baseline in benchmarks/baselines.
# Exit 1 when a row lost more than 2 points of success rate or got more than 2x slower.
# Refresh the baselines (after an intended change): bash scripts/regression.sh --update
set -euo pipefail
cd "$(dirname "$0")/.."
G=.venv/bin/graspctl
demo=$(.venv/bin/python -c "import graspctl, pathlib; print(pathlib.Path(graspctl.__file__).parent / 'data' / 'demo')")
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
status=0
for preset in tabletop dense bin double metallic msc-bin single-3view; do
  if [ "$preset" = single-3view ]; then
    for gripper in panda allegro; do
      $G plan "$demo/$preset" --planner spheres --gripper $gripper -o "$out/$preset/grasps-$gripper" -q
    done
  elif [ "$preset" = msc-bin ]; then
    $G plan "$demo/$preset" --planner msc --gt-detections --gripper msc4 -o "$out/$preset/grasps-msc" -q
    $G plan "$demo/$preset" --planner msc-net --gripper msc4 -o "$out/$preset/grasps-msc-net" -q
  else
    $G plan "$demo/$preset" --gt-detections --gripper hcg -o "$out/$preset/grasps" -q
  fi
  if [ "$preset" = tabletop ] || [ "$preset" = dense ] || [ "$preset" = bin ]; then
    # perception rows: both segmenters' instance recall, and the poses estimated on the learned one's
    $G segment "$demo/$preset" -o "$out/$preset/detections" -q
    $G segment "$demo/$preset" --method net -o "$out/$preset/detections-net" -q
    $G estimate-poses "$demo/$preset" --models "$demo/$preset/meshes" --detections "$out/$preset/detections-net" \
      -o "$out/$preset/poses" -q
  fi
  # each rank-0 grasp is also executed in MuJoCo (--physics): the physical success rate is gated too
  if [ "${1:-}" = "--update" ]; then
    $G evaluate "$out/$preset" --labels "$demo/$preset" -o "$out/$preset/report" --physics > /dev/null
    cp "$out/$preset/report/report.json" "benchmarks/baselines/$preset.json"
  else
    $G evaluate "$out/$preset" --labels "$demo/$preset" -o "$out/$preset/report" --physics --json \
      --baseline "benchmarks/baselines/$preset.json" --max-drop 0.02 --max-slowdown 2.0 > /dev/null || status=1
  fi
done
# The real captures of ../shared/data (ground truth given as points): segment, then the multimodal planner
# with each gripper, msc-net on the RGB-D alone and the depth-only multi-cup baselines.
shared=../shared/data
for real in 6dof-graspnet ycb-video dexnet-clutter graspnet-example; do
  [ -d "$shared/$real" ] || { echo "regression: $shared/$real is missing" >&2; status=1; continue; }
  $G segment "$shared/$real" -o "$out/$real/detections" -q
  for gripper in hcg panda schmalz; do
    $G plan "$shared/$real" --planner multimodal --gripper $gripper --detections "$out/$real/detections" \
      -o "$out/$real/grasps-$gripper" -q
  done
  for planner in msc-net msc-single msc-footprint; do
    $G plan "$shared/$real" --planner $planner --gripper msc4 -o "$out/$real/grasps-$planner" -q
  done
  if [ "${1:-}" = "--update" ]; then
    $G evaluate "$out/$real" --labels "$shared/$real" -o "$out/$real/report" > /dev/null
    cp "$out/$real/report/report.json" "benchmarks/baselines/real-$real.json"
  else
    $G evaluate "$out/$real" --labels "$shared/$real" -o "$out/$real/report" --json \
      --baseline "benchmarks/baselines/real-$real.json" --max-drop 0.02 --max-slowdown 2.0 > /dev/null || status=1
  fi
done
# The real three-view objects of ../shared/data/sorour-3view: registered once, planned with both URDF
# grippers (the Allegro on a 1728-sample orientation grid, to keep the gate quick), and scored by the
# closing check against their own registered clouds.
views="$shared/sorour-3view"
if [ -d "$views" ]; then
  $G register-views "$views" -o "$out/sorour-registered" -q
  $G plan "$out/sorour-registered" --planner spheres --gripper panda -o "$out/sorour/grasps-panda" -q
  $G plan "$out/sorour-registered" --planner spheres --gripper allegro --param grid_steps=12 \
    -o "$out/sorour/grasps-allegro" -q
  if [ "${1:-}" = "--update" ]; then
    $G evaluate "$out/sorour" --labels "$out/sorour-registered" -o "$out/sorour/report" > /dev/null
    cp "$out/sorour/report/report.json" "benchmarks/baselines/real-sorour-3view.json"
  else
    $G evaluate "$out/sorour" --labels "$out/sorour-registered" -o "$out/sorour/report" --json \
      --baseline "benchmarks/baselines/real-sorour-3view.json" --max-drop 0.02 --max-slowdown 2.0 \
      > /dev/null || status=1
  fi
else
  echo "regression: $views is missing" >&2
  status=1
fi
exit $status
