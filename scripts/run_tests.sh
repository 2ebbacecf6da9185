#!/usr/bin/env bash
# The whole test suite (unit, ROS nodes over DDS, end to end), ruff (lint and format) and mypy of
# the core, in the project's venv.
#   ./scripts/run_tests.sh [pytest args]
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
"$here/setup_env.sh"
source "$here/env.sh"
cd "$root"
ruff check .
ruff format --check .
mypy --ignore-missing-imports loadshare_ros/core
python -m pytest "$@"
