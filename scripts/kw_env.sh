# Source this file (bash or zsh) to work in the project's environment:
#   source scripts/kw_env.sh
# It activates the venv made by scripts/setup, makes the venv the ament prefix, selects Fast DDS,
# and keeps DDS discovery on this host unless the caller already chose otherwise.
_kw_root=$(cd "$(dirname "${BASH_SOURCE[0]:-${(%):-%x}}")/.." && pwd)
_kw_venv="$_kw_root/ros2_ws/.venv"
if [ ! -x "$_kw_venv/bin/python" ]; then
    echo "kw_env.sh: no venv at ros2_ws/.venv; run scripts/setup first" >&2
    return 1 2>/dev/null || exit 1
fi
export VIRTUAL_ENV="$_kw_venv"
case ":$PATH:" in *":$_kw_venv/bin:"*) ;; *) export PATH="$_kw_venv/bin:$PATH" ;; esac
export AMENT_PREFIX_PATH="$_kw_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export PYTHONUNBUFFERED=1
unset _kw_root _kw_venv
