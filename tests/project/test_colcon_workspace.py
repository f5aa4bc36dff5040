"""ros2_ws/ is a working colcon workspace over src/, and the packages are consistent."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path

import pytest

from lpre_plant.graph import contract

PACKAGES = ("lpre_plant", "lpre_preproc", "lpre_controller")
COLCON = [sys.executable, "-m", "colcon"]


def colcon_env(tmp_path: Path) -> dict[str, str]:
    """This environment without traces of any other sourced workspace."""
    env = dict(os.environ)
    for key in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        env.pop(key, None)
    env["COLCON_HOME"] = str(tmp_path / "colcon_home")
    return env


def test_ros2_ws_src_is_a_symlink_to_src(repo_root):
    link = repo_root / "ros2_ws" / "src"
    assert link.is_symlink()
    assert os.readlink(link) == "../src"
    assert link.resolve() == (repo_root / "src").resolve()


@pytest.mark.parametrize("package", PACKAGES)
def test_package_metadata_is_consistent(repo_root, package):
    root = repo_root / "src" / package
    manifest = ET.parse(root / "package.xml").getroot()
    module = __import__(package)

    assert manifest.get("format") == "3"
    assert manifest.findtext("name") == package
    assert manifest.findtext("export/build_type") == "ament_python"
    assert module.__version__ == manifest.findtext("version")
    assert metadata.version(package) == module.__version__
    assert (root / "resource" / package).is_file()
    assert (root / package / "py.typed").is_file()
    assert "rclpy" in {dep.text for dep in manifest.iter("exec_depend")}


@pytest.mark.parametrize("package", PACKAGES)
def test_package_init_stays_light(package):
    code = (
        f"import sys, {package};"
        "heavy = [m for m in ('rclpy', 'casadi', 'numpy', 'scipy') if m in sys.modules];"
        "sys.exit(f'{package} imports {heavy}' if heavy else 0)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_console_scripts_are_declared():
    scripts = {ep.name: ep.value for ep in metadata.entry_points(group="console_scripts")}
    assert {
        "plant_node": "lpre_plant.plant_node:main",
        "actuator_node": "lpre_plant.actuator_node:main",
        "conversion_node": "lpre_plant.conversion_node:main",
        "lpre-info": "lpre_plant.version_cli:main",
        "preproc_node": "lpre_preproc.preproc_node:main",
        "controller_node": "lpre_controller.controller_node:main",
        "throttle_node": "lpre_controller.throttle_node:main",
    }.items() <= scripts.items()


def test_colcon_finds_the_three_packages_through_the_symlink(repo_root, tmp_path):
    listing = subprocess.run(
        [*COLCON, "--log-base", os.devnull, "list"],
        cwd=repo_root / "ros2_ws",
        env=colcon_env(tmp_path),
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = {line.split("\t")[0]: line.split("\t")[2] for line in listing.splitlines()}
    assert rows == dict.fromkeys(PACKAGES, "(ros.ament_python)")


@pytest.mark.slow
def test_colcon_build_installs_a_working_lpre_info(repo_root, tmp_path):
    source = repo_root / "ros2_ws" / "src"
    before = sorted(p.relative_to(repo_root) for p in (repo_root / "src").rglob("*.egg-info"))
    subprocess.run(
        [
            *COLCON, "--log-base", tmp_path / "log", "build",
            "--base-paths", source,
            "--build-base", tmp_path / "build",
            "--install-base", tmp_path / "install",
            "--event-handlers", "console_direct-",
        ],
        cwd=tmp_path,
        env=colcon_env(tmp_path),
        capture_output=True,
        text=True,
        check=True,
    )  # fmt: skip
    install = tmp_path / "install"
    for package in PACKAGES:
        assert (install / package / "share" / package / "package.xml").is_file()
        marker = install / package / "share/ament_index/resource_index/packages" / package
        assert marker.is_file()
    script = install / "lpre_plant" / "lib" / "lpre_plant" / "lpre-info"
    assert script.is_file()

    # As a user would: source the install space, run the script ros2 run would find.
    run = subprocess.run(
        ["bash", "-c", 'source "$1/setup.bash" && "$2"', "bash", install, script],
        cwd=tmp_path,
        env=colcon_env(tmp_path),
        capture_output=True,
        text=True,
        check=True,
    )
    first, *rest = run.stdout.splitlines()
    assert first.startswith("lpre_plant 0.1.0 (")
    assert str(install) in first, "lpre-info ran from outside the install space"
    listed = [line.strip() for line in rest]
    for entry in contract.VECTOR_TOPICS.values():
        assert ", ".join(entry.names) in listed
    after = sorted(p.relative_to(repo_root) for p in (repo_root / "src").rglob("*.egg-info"))
    assert after == before, "colcon build wrote into the source tree"
