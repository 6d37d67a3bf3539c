#!/usr/bin/env bash
# Check that the repository builds with colcon against the pip-installed ROS 2
# underlay (.venv), as a ROS developer would build it:
#
#   colcon build --paths . msg_defs --cmake-args -DPython3_EXECUTABLE=$(which python)
#
# in a temporary copy of the checkout (the checkout itself is not touched),
# then, after `source install/setup.bash`: the generated messages and the
# package import from install/, the console scripts are in
# install/cone_manipulator/lib/cone_manipulator/ (where `ros2 run` looks) and
# `cone-manipulator --help` runs, and the ament index finds the package's
# share folder with its config.
#
# Runs tools/setup.sh first (fast when nothing changed). Environment:
# CONE_COLCON_KEEP=1 keeps the temporary folder; CONE_VENV as in setup.sh.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${CONE_VENV:-$ROOT/.venv}"

fail() {
    printf '\ncolcon_check: FAILED: %s\n\n' "$*" >&2
    exit 1
}

bash "$ROOT/tools/setup.sh"

WORK="$(mktemp -d "${TMPDIR:-/tmp}/cone-colcon-check.XXXXXX")"
if [ "${CONE_COLCON_KEEP:-0}" = 1 ]; then
    echo "colcon_check: keeping $WORK" >&2
else
    trap 'rm -rf "$WORK"' EXIT
fi

# A copy of the checkout without its venv, builds and caches.
mkdir -p "$WORK/ws"
tar -C "$ROOT" --exclude=./.venv --exclude=./build --exclude=./install --exclude=./log --exclude=./.git \
    --exclude='*/__pycache__' --exclude=./.pytest_cache --exclude=./.hypothesis -cf - . | tar -C "$WORK/ws" -xf -
cd "$WORK/ws"

# The pip underlay, as tools/setup.sh uses it; nothing from a calling process.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE LD_LIBRARY_PATH PYTHONPATH COLCON_PREFIX_PATH VIRTUAL_ENV || true
export PATH="$VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export COLCON_HOME="$WORK/colcon_home"  # no user-wide colcon defaults
command -v colcon >/dev/null || fail "colcon is not installed in $VENV (requirements/requirements.txt installs it)"

start=$(date +%s)
colcon --log-base "$WORK/ws/log" build --paths . msg_defs \
    --event-handlers console_direct- summary+ \
    --cmake-args -DPython3_EXECUTABLE="$(command -v python)" -DBUILD_TESTING=OFF \
    || fail "colcon build failed (logs: $WORK/ws/log; CONE_COLCON_KEEP=1 keeps them)"
echo "colcon_check: colcon build took $(($(date +%s) - start)) s" >&2

set +u  # setup.bash reads unset variables
# shellcheck disable=SC1091
source install/setup.bash
set -u

scripts="install/cone_manipulator/lib/cone_manipulator"
for script in cone-manipulator cone_planner cone_driver; do
    [ -x "$scripts/$script" ] || fail "$scripts/$script is missing"
done

(cd / && python -c '
import os, sys
import rclpy
import cone_manipulator
import cone_manipulator_msgs
from cone_manipulator_msgs.srv import Reorient
from cone_manipulator_msgs.action import ReorientPart
from ament_index_python.packages import get_package_share_directory
install = os.path.join(sys.argv[1], "install")
for module in (cone_manipulator, cone_manipulator_msgs):
    assert module.__file__.startswith(install), "%s imports from %s, not from install/" % (module.__name__, module.__file__)
package_dir = os.path.dirname(cone_manipulator.__file__)
source_dir = os.path.join(sys.argv[1], "cone_manipulator")
for folder, _, files in os.walk(source_dir):
    for name in files:
        if name.endswith(".py"):
            relative = os.path.relpath(os.path.join(folder, name), source_dir)
            assert os.path.exists(os.path.join(package_dir, relative)), "%s was not installed" % relative
share = get_package_share_directory("cone_manipulator")
assert share.startswith(install), share
for name in ("package.xml", "config/parts.yaml"):
    assert os.path.exists(os.path.join(share, name)), "%s missing in %s" % (name, share)
assert get_package_share_directory("cone_manipulator_msgs").startswith(install)
print("colcon_check: imports and ament index OK:", share)
' "$WORK/ws") || fail "the colcon install does not import or index as expected"

if [ -f cone_manipulator/cli.py ]; then
    "$scripts/cone-manipulator" --help >"$WORK/help.txt" 2>&1 \
        || { cat "$WORK/help.txt" >&2; fail "$scripts/cone-manipulator --help failed"; }
    head -n 3 "$WORK/help.txt"
fi
echo "colcon_check: OK" >&2
