"""Build script of lpre_controller: an ament_python package that also installs with pip."""

import xml.etree.ElementTree as ET
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "lpre_controller"
HERE = Path(__file__).resolve().parent
MANIFEST = ET.parse(HERE / "package.xml").getroot()
VERSION = MANIFEST.findtext("version").strip()

setup(
    name=PACKAGE,
    version=VERSION,
    description=" ".join(MANIFEST.findtext("description").split()),
    packages=find_packages(include=[PACKAGE, PACKAGE + ".*"]),
    package_data={PACKAGE: ["py.typed", "config/*.yaml", "config/scenarios/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", ["lpre_controller/config/controller.yaml"]),
    ],
    python_requires=">=3.11",
    # rclpy and the message packages are ROS wheels (ros-jazzy-*), pinned in
    # requirements.lock; only plain PyPI dependencies are listed here.
    install_requires=["numpy", "scipy", "casadi"],
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "controller_node = lpre_controller.controller_node:main",
            "throttle_node = lpre_controller.throttle_node:main",
        ],
    },
)
