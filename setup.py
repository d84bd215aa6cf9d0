"""colcon's entry to the repository (package.xml: gvpwm_ros, build type ament_python); pip reads pyproject.toml.

Everything about the package itself (modules, package data, executables) is in pyproject.toml. This file adds what
an ament_python package installs besides (the package marker in the ament index and package.xml) and, since colcon
does not crawl into a package's subfolders, builds the interface package in msg_defs/ (gvpwm_msgs) into the same
install prefix. Wheels (pip install .) stage their install under a root and skip that step.

    cd WORKSPACE && colcon build && . install/setup.bash && ros2 run gvpwm_ros sim_node   # docs/ros.md
"""

import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.install import install

sys.path.insert(0, str(Path(__file__).resolve().parent / "scripts"))
import build_msgs  # noqa: E402


class InstallWithMessages(install):
    """`setup.py install --prefix P` (what colcon runs) also builds msg_defs/ into P."""

    def run(self) -> None:
        super().run()
        if self.root is None:  # a prefix install: colcon's (bdist_wheel installs under a staging root)
            build_base = Path(self.get_finalized_command("build").build_base)
            print(f"building msg_defs/ (gvpwm_msgs) into {self.prefix}", flush=True)
            build_msgs.build(prefix=Path(self.prefix).resolve(), build_dir=build_base.resolve() / "msg_defs")


setup(
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/gvpwm_ros"]),
        ("share/gvpwm_ros", ["package.xml"]),
    ],
    cmdclass={"install": InstallWithMessages},
)
