"""colcon build of this repository in a fresh workspace, as a ROS 2 user does it: the interface package and the
executables land in the install prefix, and after sourcing it the graph runs from the installed executables
(lib/gvpwm_ros/<name>, where `ros2 run gvpwm_ros <name>` looks) through one lockstep episode that succeeds."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
EXECUTABLES = ["sim_node", "planner_node", "video_node", "recorder", "gvpwm"]


def _copy_repository(dest: Path) -> None:
    """The checkout's files (tracked and untracked, not ignored): what a clone into src/ would hold."""
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=REPO, check=True,
                            capture_output=True, text=True).stdout
    for name in filter(None, listed.split("\0")):
        if (REPO / name).is_file():  # a deleted file not yet committed is listed too
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, dest / name)


def _sourced(workspace: Path, command: str, env: dict[str, str], timeout: float) -> subprocess.CompletedProcess:
    """Run a shell command after `. install/setup.bash`, as a user's terminal would."""
    script = f". {shlex.quote(str(workspace / 'install' / 'setup.bash'))} && {command}"
    return subprocess.run(["bash", "-c", script], cwd=workspace, env=env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("colcon_ws")
    _copy_repository(ws / "src" / "gvpwm_ros")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT_", "COLCON_", "CMAKE_PREFIX"))}
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    build = subprocess.run(["colcon", "build", "--event-handlers", "console_direct-"], cwd=ws, env=env,
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-4000:] + build.stderr[-4000:]
    assert "1 package finished" in build.stdout
    return ws


def test_colcon_build_installs_the_interfaces_and_the_executables(workspace):
    prefix = workspace / "install" / "gvpwm_ros"
    for name in EXECUTABLES:
        assert os.access(prefix / "lib" / "gvpwm_ros" / name, os.X_OK), name
    index = prefix / "share" / "ament_index" / "resource_index"
    assert (index / "packages" / "gvpwm_ros").exists() and (index / "packages" / "gvpwm_msgs").exists()
    assert (index / "rosidl_interfaces" / "gvpwm_msgs").read_text().count(".msg") == 6
    assert (prefix / "share" / "gvpwm_ros" / "package.xml").exists()
    assert (prefix / "lib" / "python3.11" / "site-packages" / "gvpwm_ros" / "checkpoints" / "pusht_wm.pt").exists()


def test_after_sourcing_the_graph_runs_from_the_installed_executables(workspace, ros_env, tmp_path):
    site = workspace / "install" / "gvpwm_ros" / "lib" / "python3.11" / "site-packages"
    where = _sourced(workspace, f"{sys.executable} -c 'import gvpwm_ros, gvpwm_msgs.msg as m; m.VideoPlan(); "
                                "print(gvpwm_ros.__file__); print(m.__file__)'", ros_env, 60)
    assert where.returncode == 0, where.stderr
    assert all(line.startswith(str(site)) for line in where.stdout.split()), where.stdout

    gvpwm = workspace / "install" / "gvpwm_ros" / "lib" / "gvpwm_ros" / "gvpwm"
    bag = tmp_path / "bag"
    check = _sourced(workspace, f"{gvpwm} launch pusht_demo --record {bag} --check", ros_env, 60)
    assert check.returncode == 0, check.stderr
    for name in ("sim_node", "video_node", "planner_node", "recorder"):
        assert f"{name}: {workspace / 'install' / 'gvpwm_ros' / 'lib' / 'gvpwm_ros' / name} --ros-args" in check.stdout

    run = _sourced(workspace, f"{gvpwm} launch pusht_demo --record {bag}", ros_env, 300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "done: success True, 25 steps" in run.stdout
    assert (bag / "metadata.yaml").exists()
