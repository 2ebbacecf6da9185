# Sourced by the run_* scripts: the venv, the source tree on PYTHONPATH, and the DDS settings
# loadshare_ros runs with (Fast DDS shared memory for large clouds; discovery on this host).
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${LOADSHARE_VENV:-$root/.venv}
export PATH="$venv/bin:$PATH"
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$root/config/fastdds_shm.xml}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
