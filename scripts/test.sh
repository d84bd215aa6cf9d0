#!/usr/bin/env bash
# Run the test suite in the project's venv (make test runs make setup first).
# Extra arguments go to pytest, e.g. scripts/test.sh -k convert -x, or scripts/test.sh tests/test_cli.py -x:
# without a path pytest runs tests/ (testpaths in pyproject.toml), with one only what it names.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

# ROS traffic stays on this machine; every test picks its own ROS_DOMAIN_ID
# (tests/conftest.py), this only covers anything that does not.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_LOCALHOST_ONLY
export ROS_LOG_DIR="$ROOT/build/ros_logs"
mkdir -p "$ROS_LOG_DIR"

# exec: the script's exit code is pytest's.
exec "$ROOT/.venv/bin/python" -m pytest -q --timeout=300 "$@"
