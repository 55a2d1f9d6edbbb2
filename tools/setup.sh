#!/usr/bin/env bash
# Set up emrec in ./.venv on a fresh Debian 12 (or any machine with Python >= 3.10).
# Usage: tools/setup.sh [test|web|batch|ros2]   (an optional part; "test" installs them all, with
# Debian's chromium and ROS 1 for the browser and ROS 1 tests)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}

need_apt=()
command -v "$PYTHON" >/dev/null || need_apt+=(python3)
"$PYTHON" -c "import venv, ensurepip" 2>/dev/null || need_apt+=(python3-venv)
if [ "${1:-}" = "test" ]; then
  # Browser tests drive Debian's chromium through Playwright, whose bundled node needs libatomic
  # (not on a minimal Debian 12); the ROS 1 tests use Debian's ROS 1 (roscore, rospy).
  for pkg in chromium libatomic1 python3-rospy python3-roslaunch python3-rostopic python3-std-msgs python3-sensor-msgs; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
  done
fi
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]} with apt-get"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq "${need_apt[@]}"
fi
"$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else "emrec needs Python >= 3.10")'

[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
case "${1:-}" in
  test) extras="[test,web,batch,ros2]" ;;
  web) extras="[web]" ;;
  batch) extras="[batch]" ;;
  ros2) extras="[ros2]" ;;
  *) extras="" ;;
esac
.venv/bin/python -m pip install -q -e ".${extras}"
echo "setup: emrec installed in .venv ($(.venv/bin/emrec --version))"
