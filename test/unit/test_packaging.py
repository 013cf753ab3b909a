"""The package's dependencies as a real ROS 2 Jazzy install resolves them.

There, rosdep installs the keys of package.xml (apt) and pip installs
``requirements-ros-install.txt`` into a venv with ``--system-site-packages`` (README). So:
that file holds no ``ros-jazzy-*`` wheel (it would shadow the system's rclpy) and no numpy
(the system's messages are built against its ABI); every third-party import of the
package's modules (the ast of every module, and the launch file) resolves to a package.xml
key or to a line of that file; its pins equal requirements.txt's.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ROS_INSTALL = REPO / "requirements-ros-install.txt"
OWN = {"asoc_ugv_sim", "asoc_ugv_control"}
#: Imported module -> rosdep key, for what is not a ROS package of the same name.
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "lxml": "python3-lxml",
    "scipy": "python3-scipy",
    "PIL": "python3-pil",
    "psutil": "python3-psutil",
    "pytest": "python3-pytest",
}
#: Imported module -> pip distribution, where the names differ.
PIP_NAMES = {"mcap_ros2": "mcap-ros2-support", "foxglove": "foxglove-sdk"}
#: ROS packages: the module is the package (rclpy, nav_msgs, ...), its key is its name.
ROS_PACKAGE = re.compile(r"^(rclpy|launch|launch_ros|ament_index_python|[a-z0-9_]+_(msgs|srvs|interfaces))$")


def requirement_lines(path: Path) -> dict[str, str]:
    """Distribution name (lower case) -> pinned version of a requirements file."""
    out = {}
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            out[name.split("[", 1)[0].strip().lower()] = version.strip()
    return out


def package_keys() -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()  # noqa: S314 (our own file)
    tags = ("depend", "exec_depend", "test_depend")
    return {element.text.strip() for tag in tags for element in root.iter(tag) if element.text}


def third_party_imports(paths: list[Path]) -> dict[str, set[str]]:
    """Top-level module -> files importing it, for every absolute import that is neither stdlib nor ours."""
    found: dict[str, set[str]] = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".", 1)[0]
                if top not in sys.stdlib_module_names and top not in OWN and top != "__future__":
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def package_modules() -> list[Path]:
    files = [p for package in sorted(OWN) for p in (REPO / package).rglob("*.py")]
    return files + sorted((REPO / "launch").glob("*.py"))


def test_ros_install_requirements_hold_no_ros_wheel_and_no_numpy() -> None:
    lines = requirement_lines(ROS_INSTALL)
    assert lines, "requirements-ros-install.txt is empty"
    assert not [name for name in lines if name.startswith("ros-")]
    assert "numpy" not in lines
    assert all(version for version in lines.values()), "every line is pinned (==)"


def test_ros_install_pins_equal_requirements() -> None:
    pinned = requirement_lines(REPO / "requirements.txt")
    for name, version in requirement_lines(ROS_INSTALL).items():
        assert pinned.get(name) == version, name


def test_every_import_resolves_to_a_rosdep_key_or_a_pip_line() -> None:
    keys = package_keys()
    pip = requirement_lines(ROS_INSTALL)
    imports = third_party_imports(package_modules())
    assert {"rclpy", "numpy", "numba", "rosbags", "tf2_msgs"} <= set(imports)  # the walk sees the package
    unresolved = {}
    for module, files in imports.items():
        if ROS_PACKAGE.match(module):
            resolved = module in keys
        elif module in ROSDEP_KEYS:
            resolved = ROSDEP_KEYS[module] in keys
        else:
            resolved = PIP_NAMES.get(module, module).lower() in pip
        if not resolved:
            unresolved[module] = sorted(files)
    assert not unresolved, f"imports with no package.xml key nor requirements-ros-install.txt line: {unresolved}"


@pytest.mark.parametrize("key", ["tf2_msgs", "nav2_msgs"])
def test_interfaces_built_here_are_declared_for_a_real_install(key: str) -> None:
    assert key in package_keys()
    assert (REPO / "interfaces" / key / "package.xml").is_file()
