#!/usr/bin/env bash
# The demo: qp_postplanner ranks the grasps of the bundled example scene and prints the ranking.
#   ./scripts/run_demo.sh
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
"$here/setup_env.sh"
source "$here/env.sh"
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42}
cd "$root"
python -m loadshare_ros.demo "$@"
