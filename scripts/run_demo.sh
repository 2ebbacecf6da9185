#!/usr/bin/env bash
# The demo: plays bags/table_pose1 through the whole graph (five nodes, each in its own process),
# prints the decision and writes demo_report.png (and demo_decision.json).
#   ./scripts/run_demo.sh [loadshare_graph args]
# The recording plays at 0.2x, as in the end-to-end tests: the replay is lossless while no node
# falls 8 frames behind, which a slower or busier machine than the 2-core one of docs/benchmarks.md's
# figures (every frame kept at 30 Hz) must not risk; the detector needs the object-alone frames.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
"$here/setup_env.sh"
source "$here/env.sh"
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42}
cd "$root"
python -m loadshare_ros.graph --bag bags/table_pose1 --rate 0.2 --timeout 90 \
  --report demo_report.png --json demo_decision.json "$@"
