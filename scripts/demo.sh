#!/usr/bin/env bash
# The main job on the bundled demo data. Until the planners land this is `inspect` on the demo captures.
set -euo pipefail
cd "$(dirname "$0")/.."
demo=$(.venv/bin/python -c "import graspctl, pathlib; print(pathlib.Path(graspctl.__file__).parent / 'data/demo/tabletop')")
.venv/bin/graspctl inspect "$demo"
