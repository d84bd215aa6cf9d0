"""Build msg_defs/ (the gvpwm_msgs interface package) with CMake into a prefix, on the ROS 2 wheels of this Python.

Two callers: scripts/setup.sh builds it into the project's venv, and setup.py builds it into the install prefix when
colcon builds this repository (colcon stops crawling at the root package, so it never finds msg_defs/ by itself).
The ROS wheels' exported CMake files name their builder's Python and numpy include directories; they are pointed at
this interpreter's own first (docs/ros2-on-pip.md), or the configure step fails.

    python scripts/build_msgs.py --prefix .venv --build-dir build/msg_defs
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MSG_SRC = ROOT / "msg_defs"
BUILDER_PY_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILDER_NP_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def fix_wheel_cmake_paths(ros_prefix: Path) -> int:
    """Point the wheels' CMake files under ros_prefix/share/*/cmake at this interpreter's include dirs; the count."""
    fixed = 0
    for path in sorted(ros_prefix.glob("share/*/cmake/*.cmake")):
        text = path.read_text()
        if "/opt/python/cp311-cp311" not in text:
            continue
        import numpy  # only when a file needs it

        replacements = {BUILDER_NP_INCLUDE: numpy.get_include(), BUILDER_PY_INCLUDE: sysconfig.get_paths()["include"]}
        for old, new in replacements.items():
            text = text.replace(old, new)
        if "/opt/python/cp311-cp311" in text:
            raise RuntimeError(f"{path}: builder paths left after the fix (a new numpy layout?)")
        path.write_text(text)
        fixed += 1
    return fixed


def _run(cmd: list[str], log: Path, env: dict[str, str]) -> None:
    with open(log, "w") as out:
        done = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
    if done.returncode != 0:
        tail = "\n".join(log.read_text().splitlines()[-40:])
        raise RuntimeError(f"{' '.join(cmd[:2])} failed (exit {done.returncode}); the end of {log}:\n{tail}")


def python_prefix() -> Path:
    """The prefix of this Python environment, where the ROS wheels install: sys.prefix, or the prefix it had before
    colcon's sitecustomize pointed it at the package's install folder (sys.real_prefix)."""
    return Path(getattr(sys, "real_prefix", sys.prefix))


def build(prefix: Path, build_dir: Path, ros_prefix: Path | None = None) -> None:
    """Configure, build and install gvpwm_msgs into prefix (its Python module, libraries and ament index entry)."""
    ros_prefix = ros_prefix or python_prefix()
    if not (ros_prefix / "share" / "rosidl_default_generators").is_dir():
        raise RuntimeError(f"no rosidl_default_generators under {ros_prefix}: install the ROS 2 wheels of "
                           f"requirements.txt into this Python environment (make setup)")
    fixed = fix_wheel_cmake_paths(ros_prefix)
    if fixed:
        print(f"build_msgs: pointed {fixed} wheel CMake files at this interpreter's include dirs", flush=True)
    build_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    # the ROS wheels' prefix first (rosidl_typesupport_c is found through it), then whatever is sourced already
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(p for p in (str(ros_prefix), env.get("AMENT_PREFIX_PATH", "")) if p)
    _run(["cmake", "-S", str(MSG_SRC), "-B", str(build_dir), f"-DCMAKE_PREFIX_PATH={ros_prefix}",
          f"-DCMAKE_INSTALL_PREFIX={prefix}", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
         build_dir / "configure.log", env)
    _run(["cmake", "--build", str(build_dir), "-j", str(os.cpu_count() or 1)], build_dir / "build.log", env)
    _run(["cmake", "--install", str(build_dir)], build_dir / "install.log", env)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", type=Path, required=True, help="install prefix (a venv, a colcon install)")
    parser.add_argument("--build-dir", type=Path, required=True, help="CMake build folder (logs go there too)")
    args = parser.parse_args(argv)
    try:
        build(args.prefix.resolve(), args.build_dir.resolve())
    except RuntimeError as exc:
        print(f"build_msgs: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
