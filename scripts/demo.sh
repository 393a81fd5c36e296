#!/usr/bin/env bash
# The main job on the bundled demo data. Until the planners land: inspect every bundled demo dataset.
set -euo pipefail
cd "$(dirname "$0")/.."
demo=$(.venv/bin/python -c "import graspctl, pathlib; print(pathlib.Path(graspctl.__file__).parent / 'data' / 'demo')")
for dataset in "$demo"/*/; do
  .venv/bin/graspctl inspect "$dataset"
done
