# Source this (bash): `. tools/env.sh` -- puts the repository's .venv (made by
# tools/setup-env) on PATH and sets the environment every ROS process here
# needs. ./run sources it; an interactive shell may too.

_acbb_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export VIRTUAL_ENV="$_acbb_root/.venv"
case ":$PATH:" in
    *":$VIRTUAL_ENV/bin:"*) ;;
    *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;;
esac
unset PYTHONHOME

# Nothing else sets it, and ament_index_python needs it.
export AMENT_PREFIX_PATH="$VIRTUAL_ENV"

# Network rule: DDS stays on loopback, and no static peers off the machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_STATIC_PEERS

# ros-wheels-bootstrapper re-executes each venv Python once with its own
# LD_LIBRARY_PATH unless _ROS_WHEELS_BOOTSTRAP_COMPLETE is set. Inherited from
# some other venv's Python (a shell or tool started by one), the guard would
# skip that and the other venv's ROS libraries would be loaded, so drop the
# guard and any ROS-wheel library folders of other venvs.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
if [[ -n ${LD_LIBRARY_PATH:-} ]]; then
    _acbb_kept=()
    IFS=: read -ra _acbb_parts <<< "$LD_LIBRARY_PATH"
    for _acbb_part in "${_acbb_parts[@]}"; do
        case $_acbb_part in
            '' | */site-packages/ros_*.libs) continue ;;
            */lib) [[ -f ${_acbb_part%/lib}/pyvenv.cfg ]] && continue ;;
        esac
        _acbb_kept+=("$_acbb_part")
    done
    if ((${#_acbb_kept[@]})); then
        LD_LIBRARY_PATH=$(IFS=:; echo "${_acbb_kept[*]}")
        export LD_LIBRARY_PATH
    else
        unset LD_LIBRARY_PATH
    fi
    unset _acbb_kept _acbb_parts _acbb_part
fi
unset _acbb_root
