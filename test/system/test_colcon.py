"""The package builds with colcon as a ROS 2 user builds it, and its install works.

A temporary workspace gets a copy of the package in ``src/asoc_ugv`` (the files a
source checkout ships: package.xml, setup.py, setup.cfg, resource/, config/, both
Python packages, launch/ if present), and ``colcon build --base-paths src`` runs for
real (the colcon of this environment). Then, in a fresh bash that sources
``install/setup.bash`` (the chain colcon-core / colcon-bash generate: it prepends
``install/asoc_ugv`` to AMENT_PREFIX_PATH through the package's ament_prefix_path hook
and ``lib/python3.11/site-packages`` to PYTHONPATH), the test checks what ``ros2 run``
and ``ros2 launch`` rely on: the ament index finds ``asoc_ugv``, its share/ holds
package.xml and the config, and every console script of setup.py is installed to
``lib/asoc_ugv`` and answers ``--help`` with exit code 0. A script whose module does not
exist yet fails here (it is a declared entry point that ``ros2 run`` would crash on).

package.xml is also checked against the format 3 basics (REP 149) with xml.etree.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = "asoc_ugv"
PYTHON = f"python{sys.version_info.major}.{sys.version_info.minor}"
COPIED = ("package.xml", "setup.py", "setup.cfg", "resource", "config", "urdf", "asoc_ugv_sim", "asoc_ugv_control",
          "launch")
BUILD_TIMEOUT = 300.0  # [s] a build takes ~2 s here; generous for a loaded 2-core machine
HELP_TIMEOUT = 120.0  # [s] for all --help runs together (in parallel; each imports numpy/rclpy)


def _setup_call() -> tuple[ast.Call, dict[str, object]]:
    """setup.py's setup(...) call and its module-level string constants (PACKAGE = "...")."""
    tree = ast.parse((REPO / "setup.py").read_text(encoding="utf-8"))
    constants: dict[str, object] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    constants[target.id] = node.value.value
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "setup":
            return node, constants
    raise AssertionError("setup.py has no setup(...) call")


def _setup_keyword(name: str) -> object:
    call, constants = _setup_call()
    for kw in call.keywords:
        if kw.arg == name:
            if isinstance(kw.value, ast.Name) and kw.value.id in constants:
                return constants[kw.value.id]
            return ast.literal_eval(kw.value)
    raise AssertionError(f"setup.py: setup() has no {name}=")


def declared_console_scripts() -> list[str]:
    """Names of the console scripts declared in setup.py, read with ast (nothing imported)."""
    entry_points = _setup_keyword("entry_points")
    assert isinstance(entry_points, dict)
    return [spec.split("=", 1)[0].strip() for spec in entry_points["console_scripts"]]


SCRIPTS = declared_console_scripts()


@dataclass
class Workspace:
    root: Path
    returncode: int
    output: str
    seconds: float

    @property
    def prefix(self) -> Path:
        return self.root / "install" / PACKAGE


def _ignore(directory: str, names: list[str]) -> set[str]:
    return {n for n in names if n == "__pycache__" or n.endswith((".pyc", ".nbi", ".nbc")) or n.endswith(".egg-info")}


def sourced(ws: Workspace, argv: list[str], env: dict[str, str], timeout: float) -> subprocess.CompletedProcess[str]:
    """Run argv in a bash that has sourced the workspace's install/setup.bash."""
    script = 'source "$1/install/setup.bash" || exit 97; shift; exec "$@"'
    return subprocess.run(
        ["bash", "-c", script, "bash", str(ws.root), *argv],
        env=env,
        cwd=ws.root,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        pytest.fail(f"colcon not found at {colcon}: run scripts/setup.sh (colcon-common-extensions)")
    root = tmp_path_factory.mktemp("colcon_ws")
    src = root / "src" / PACKAGE
    src.mkdir(parents=True)
    for name in COPIED:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=_ignore)
        elif path.exists():
            shutil.copy2(path, src / name)
        elif name != "launch":
            pytest.fail(f"{name} is missing from the package")
    env = dict(os.environ)
    env["COLCON_HOME"] = str(root / ".colcon_home")  # no user-level colcon defaults
    env.pop("COLCON_DEFAULTS_FILE", None)
    start = time.monotonic()
    try:
        proc = subprocess.run(
            [str(colcon), "build", "--base-paths", "src", "--event-handlers", "console_direct+"],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            timeout=BUILD_TIMEOUT,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"colcon build did not finish in {BUILD_TIMEOUT} s:\n{exc.stdout}\n{exc.stderr}")
    return Workspace(root, proc.returncode, proc.stdout + proc.stderr, time.monotonic() - start)


def test_colcon_build_succeeds(workspace: Workspace) -> None:
    assert workspace.returncode == 0, workspace.output
    assert f"Finished <<< {PACKAGE}" in workspace.output, workspace.output
    assert "1 package finished" in workspace.output, workspace.output
    assert "Failed" not in workspace.output, workspace.output
    # the source checkout is untouched: colcon builds out of tree
    assert not (workspace.root / "src" / PACKAGE / "build").exists()


def test_install_layout(workspace: Workspace) -> None:
    prefix = workspace.prefix
    share = prefix / "share" / PACKAGE
    # what ament_index_python and `ros2 launch`/`--params-file $(ros2 pkg prefix ...)` read
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (share / "package.xml").read_bytes() == (REPO / "package.xml").read_bytes()
    assert (share / "config" / "asoc_ugv.yaml").read_bytes() == (REPO / "config" / "asoc_ugv.yaml").read_bytes()
    assert (share / "urdf" / "asoc_ugv.urdf").read_bytes() == (REPO / "urdf" / "asoc_ugv.urdf").read_bytes()
    # the hooks of the generated environment
    assert (share / "package.bash").is_file()
    assert (share / "hook" / "ament_prefix_path.dsv").is_file()
    site = prefix / "lib" / PYTHON / "site-packages"
    for module in ("asoc_ugv_sim/model.py", "asoc_ugv_sim/_kernels.py", "asoc_ugv_control/__init__.py"):
        assert (site / module).is_file(), module
    if (REPO / "launch").is_dir():
        for launch_file in (REPO / "launch").glob("*.py"):
            assert (share / "launch" / launch_file.name).is_file(), launch_file.name


_INDEX_PROBE = """
import importlib.metadata, json, os
from ament_index_python.packages import get_package_prefix, get_package_share_directory, get_packages_with_prefixes
import asoc_ugv_sim
from asoc_ugv_sim.params import load_vehicle_params, VehicleParams
share = get_package_share_directory("asoc_ugv")
print(json.dumps({
    "ament_prefix_path": os.environ.get("AMENT_PREFIX_PATH", ""),
    "prefix": get_package_prefix("asoc_ugv"),
    "share": share,
    "packages": sorted(get_packages_with_prefixes()),
    "module": asoc_ugv_sim.__file__,
    "distribution": str(importlib.metadata.distribution("asoc_ugv").locate_file("")),
    "config_is_table2": load_vehicle_params(os.path.join(share, "config", "asoc_ugv.yaml")) == VehicleParams.table2(),
}))
"""


def test_ament_index_finds_the_installed_package(workspace: Workspace, ros_env: dict[str, str]) -> None:
    assert workspace.returncode == 0, workspace.output
    proc = sourced(workspace, [sys.executable, "-c", _INDEX_PROBE], ros_env, timeout=120.0)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    found = json.loads(proc.stdout.strip().splitlines()[-1])
    prefix = workspace.prefix.resolve()
    assert str(prefix) in [str(Path(p).resolve()) for p in found["ament_prefix_path"].split(os.pathsep) if p]
    assert Path(found["prefix"]).resolve() == prefix
    assert Path(found["share"]).resolve() == prefix / "share" / PACKAGE
    assert PACKAGE in found["packages"]
    # the installed copy, not the source tree (the editable install would also import)
    assert Path(found["module"]).resolve().is_relative_to(prefix), found["module"]
    # and the console scripts' entry points resolve to the installed distribution too
    assert Path(found["distribution"]).resolve().is_relative_to(prefix), found["distribution"]
    assert found["config_is_table2"] is True


@pytest.fixture(scope="module")
def help_runs(workspace: Workspace) -> dict[str, tuple[int | None, str]]:
    """Run every installed console script with --help, all at once; (exit code or None, output)."""
    if workspace.returncode != 0:
        return {}
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    procs: dict[str, subprocess.Popen[str]] = {}
    logs: dict[str, Path] = {}
    for name in SCRIPTS:
        exe = workspace.prefix / "lib" / PACKAGE / name
        if not exe.is_file():
            continue
        logs[name] = workspace.root / f"help_{name}.log"
        with logs[name].open("w") as handle:
            procs[name] = subprocess.Popen(
                [
                    "bash",
                    "-c",
                    'source "$1/install/setup.bash" || exit 97; shift; exec "$@"',
                    "bash",
                    str(workspace.root),
                    str(exe),
                    "--help",
                ],
                env=env,
                cwd=workspace.root,
                stdout=handle,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                text=True,
                start_new_session=True,
            )
    deadline = time.monotonic() + HELP_TIMEOUT
    results: dict[str, tuple[int | None, str]] = {}
    for name, proc in procs.items():
        try:
            code: int | None = proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            code = None
            for sig in (signal.SIGINT, signal.SIGKILL):
                try:
                    os.killpg(proc.pid, sig)
                    proc.wait(timeout=5.0)
                    break
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    continue
        results[name] = (code, logs[name].read_text(errors="replace"))
    return results


def test_setup_py_declares_the_expected_scripts() -> None:
    # docs/architecture.md lists these; a rename in setup.py must be a conscious change of the contract.
    expected = {
        "simulator",
        "controller",
        "lockstep",
        "send_path",
        "recorder",
        "replay",
        "analyze",
        "reproduce",
        "simulate",
        "run_demo",
        "viewer",
        "sweep",
    }
    assert set(SCRIPTS) == expected
    assert len(SCRIPTS) == len(set(SCRIPTS))


@pytest.mark.parametrize("name", SCRIPTS)
def test_console_script_installed_and_answers_help(
    workspace: Workspace, help_runs: dict[str, tuple[int | None, str]], name: str
) -> None:
    assert workspace.returncode == 0, workspace.output
    exe = workspace.prefix / "lib" / PACKAGE / name
    assert exe.is_file(), f"{exe} not installed (setup.cfg install_scripts / script_dir must be $base/lib/{PACKAGE})"
    assert os.access(exe, os.X_OK), f"{exe} is not executable"
    # the script runs the environment's interpreter (the one colcon built with)
    assert exe.read_text(encoding="utf-8").splitlines()[0].startswith("#!"), exe
    code, output = help_runs[name]
    assert code is not None, (
        f"{name} --help did not exit within {HELP_TIMEOUT} s (does it spin instead of parsing --help?):\n{output}"
    )
    assert code == 0, f"{name} --help exited with {code}:\n{output[-3000:]}"
    assert output.strip(), f"{name} --help printed nothing"
    assert "Traceback" not in output, output


# -- package.xml ---------------------------------------------------------------------------

#: dependency tags of format 3 (REP 149)
DEPEND_TAGS = (
    "depend",
    "build_depend",
    "build_export_depend",
    "buildtool_depend",
    "buildtool_export_depend",
    "exec_depend",
    "test_depend",
    "doc_depend",
    "conflict",
    "replace",
    "group_depend",
    "member_of_group",
)
#: Python modules that have a rosdep key of another name.
def _package_xml() -> ET.Element:
    return ET.parse(REPO / "package.xml").getroot()  # noqa: S314 (our own file)


def test_package_xml_format3_basics() -> None:
    root = _package_xml()
    assert root.tag == "package"
    assert root.get("format") == "3"
    children = [c.tag for c in root if isinstance(c.tag, str)]
    # REP 149: name, version, description come first, in this order
    assert children[:3] == ["name", "version", "description"], children
    allowed = {"name", "version", "description", "maintainer", "license", "url", "author", "export", *DEPEND_TAGS}
    assert set(children) <= allowed, set(children) - allowed
    for tag in ("name", "version", "description"):
        assert children.count(tag) == 1, tag

    name = root.findtext("name", "").strip()
    assert name == PACKAGE == _setup_keyword("name")
    assert re.fullmatch(r"[a-z][a-z0-9_]*", name)  # REP 144
    assert (REPO / "resource" / name).is_file()  # the ament index marker that setup.py installs

    version = root.findtext("version", "").strip()
    assert re.fullmatch(r"\d+\.\d+\.\d+", version), version
    assert version == _setup_keyword("version")
    init = (REPO / "asoc_ugv_sim" / "__init__.py").read_text(encoding="utf-8")
    assert f'__version__ = "{version}"' in init

    assert len(root.findtext("description", "").split()) >= 5

    maintainers = root.findall("maintainer")
    assert maintainers
    for maintainer in maintainers:
        assert (maintainer.text or "").strip()
        assert re.fullmatch(r"[^@\s]+@[^@\s]+\.[a-z]{2,}", maintainer.get("email", "")), maintainer.attrib
    assert maintainers[0].get("email") == _setup_keyword("maintainer_email")

    licenses = [(lic.text or "").strip() for lic in root.findall("license")]
    assert licenses and all(licenses)
    assert licenses[0] == _setup_keyword("license")

    exports = root.findall("export")
    assert len(exports) == 1
    assert [e.text.strip() for e in exports[0].findall("build_type") if e.text] == ["ament_python"]

    for tag in DEPEND_TAGS:
        values = [(d.text or "").strip() for d in root.findall(tag)]
        assert all(values), f"empty <{tag}>"
        assert len(values) == len(set(values)), f"duplicate <{tag}>: {values}"
    # ament_python needs no <buildtool_depend> (ros2 pkg create --build-type ament_python
    # writes none: colcon-ros reads <build_type>); any that is declared must be a name.
    assert "rclpy" in [d.text for d in root.findall("exec_depend")] + [d.text for d in root.findall("depend")]
    assert "python3-pytest" in [d.text for d in root.findall("test_depend")]
