#!/usr/bin/env bash
# The main job on the bundled demo data: what each dataset holds, then `graspctl demo` (segment, plan,
# evaluate; it prints where the grasp files and the HTML reports are).
set -euo pipefail
cd "$(dirname "$0")/.."
demo=$(.venv/bin/python -c "import graspctl, pathlib; print(pathlib.Path(graspctl.__file__).parent / 'data' / 'demo')")
for dataset in "$demo"/*/; do
  .venv/bin/graspctl inspect "$dataset"
done
.venv/bin/graspctl demo -o "${DEMO_OUT:-out/demo}"
