"""Reliability: bad parameters stop the simulator and the controller at start-up, naming the parameter.

Each case is a params file (config/asoc_ugv.yaml with one change) given to both nodes,
started as a user starts them (``<node> --ros-args --params-file FILE``). A node must
exit non-zero within a bounded time, before it publishes anything, with a message that
names the parameter (or the file) and without a Python traceback (a start-up error is
the user's, not the program's). All cases start in parallel (each node start is about a
second of CPU), with a 120 s limit for all; a node still running then is a failure (it
accepted the file) and is stopped.

The validation rules themselves (every field, every rule) are tested without ROS in
test_params.py; this file checks that the nodes apply them and how they fail.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest
from conftest import CONFIG, executable
from reliability_common import write_params

NODES = ("simulator", "controller")

# case -> (how to make the file, text the message must contain)
CASES: dict[str, tuple[dict, str]] = {
    "negative_mass": ({"vehicle": {"chassis_mass": -1.98}}, "vehicle.chassis_mass"),
    "zero_caster_mass": ({"vehicle": {"caster_mass": 0.0}}, "vehicle.caster_mass"),
    "zero_inertia": ({"vehicle": {"chassis_inertia": 0.0}}, "vehicle.chassis_inertia"),
    "negative_caster_inertia": ({"vehicle": {"caster_inertia": -0.1577}}, "vehicle.caster_inertia"),
    "zero_radius": ({"vehicle": {"wheel_radius": 0.0}}, "vehicle.wheel_radius"),
    "negative_radius": ({"vehicle": {"wheel_radius": -0.08}}, "vehicle.wheel_radius"),
    "zero_offset": ({"vehicle": {"caster_offset": 0.0}}, "vehicle.caster_offset"),
    "negative_offset": ({"vehicle": {"caster_offset": -0.1425}}, "vehicle.caster_offset"),
    "one_caster": ({"vehicle": {"caster_mount_radius": [0.415], "caster_mount_angle": [0.0]}},
                   "vehicle.caster_mount_radius"),
    "no_caster": ({"vehicle": {"caster_mount_radius": [], "caster_mount_angle": []}}, "vehicle.caster_mount_radius"),
    "string_for_number": ({"vehicle": {"chassis_mass": "heavy"}}, "vehicle.chassis_mass"),
    "bool_for_number": ({"vehicle": {"wheel_radius": True}}, "vehicle.wheel_radius"),
    "missing_constant": ({"drop": ("wheel_split",)}, "vehicle.wheel_split"),
    "unknown_vehicle_key": ({"vehicle": {"chasis_mass": 2.0}}, "vehicle.chasis_mass"),
    "unknown_node_key": ({"sections": {"simulator": {"physics_rat": 500.0}, "controller": {"contol_rate": 50.0}}},
                         "{node_key}"),
    "missing_file": ({"file": "absent"}, "{file}"),
    "not_yaml": ({"file": "not_yaml"}, "{file}"),
    "binary_file": ({"file": "binary"}, "{file}"),
}
NODE_KEY = {"simulator": "physics_rat", "controller": "contol_rate"}


def _params_file(tmp: Path, case: str) -> Path:
    spec, _ = CASES[case]
    path = tmp / f"{case}.yaml"
    kind = spec.get("file")
    if kind == "absent":
        return tmp / "does_not_exist.yaml"
    if kind == "not_yaml":
        path.write_text("/**:\n  ros__parameters: [unclosed\n    vehicle: {chassis_mass: 1.98\n")
        return path
    if kind == "binary":
        path.write_bytes(bytes(range(256)) * 4)
        return path
    return write_params(path, vehicle=spec.get("vehicle"), drop=spec.get("drop", ()), sections=spec.get("sections"))


def _run_all(commands: dict[tuple[str, str], tuple[list[str], str]], tmp: Path, env: dict[str, str],
             ) -> dict[tuple[str, str], tuple[int | None, str, float, str]]:
    """Start every command at once and see how each ends (120 s limit; the running ones are then stopped).

    The limit is for the start-up of all of them at once (36 Python processes on 2 cores took
    over 30 s on a slow moment of the CI machine); a node that takes its file logs its start-up
    line and is counted as running as soon as it does.

    ``commands``: (case, node) -> (argv, params file). Returns (case, node) -> (exit code, or
    None if it started up or still runs after 120 s; output; seconds; params file).
    """
    procs = {}
    for key, (argv, path) in commands.items():
        log = tmp / f"{key[0]}_{key[1]}.log"
        with log.open("wb") as handle:
            procs[key] = (subprocess.Popen(
                argv, stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                start_new_session=True,
            ), time.monotonic(), log, path)
    out = {}
    deadline = time.monotonic() + 120.0
    # the start-up log line (logger `simulator` or `robot1.simulator`): the node accepted its parameters
    started = ("]: simulator: ", "]: controller: ")
    try:
        while len(out) < len(procs) and time.monotonic() < deadline:
            for key, (proc, t0, log, path) in procs.items():
                if key in out:
                    continue
                if proc.poll() is not None:
                    out[key] = (proc.returncode, "", time.monotonic() - t0, path)
                elif any(s in log.read_text(errors="replace") for s in started):
                    out[key] = (None, "", time.monotonic() - t0, path)  # running: it took the file
            time.sleep(0.1)
        for key, (proc, t0, _log, path) in procs.items():
            out.setdefault(key, (proc.poll(), "", time.monotonic() - t0, path))
    finally:
        for proc, *_ in procs.values():
            if proc.poll() is None:
                proc.send_signal(2)
        for proc, *_ in procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
    return {k: (c, procs[k][2].read_text(errors="replace"), s, p) for k, (c, _, s, p) in out.items()}


@pytest.fixture(scope="module")
def outcomes(
    tmp_path_factory: pytest.TempPathFactory, ros_env_module: dict[str, str]
) -> dict[tuple[str, str], tuple[int | None, str, float, str]]:
    """(case, node) -> (exit code, or None if it started up or still runs after 120 s; output; seconds; params file)."""
    tmp = tmp_path_factory.mktemp("params")
    commands = {}
    for case in CASES:
        path = _params_file(tmp, case)
        for node in NODES:
            commands[(case, node)] = ([executable(node), "--ros-args", "--params-file", str(path)], str(path))
    return _run_all(commands, tmp, ros_env_module)


@pytest.fixture(scope="module")
def ros_env_module() -> dict[str, str]:
    import os

    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("case", list(CASES))
def test_bad_parameter_stops_the_node_at_start_up_naming_it(
    outcomes: dict[tuple[str, str], tuple[int | None, str, float, str]], case: str, node: str
) -> None:
    code, output, _seconds, path = outcomes[(case, node)]
    expected = CASES[case][1].format(node_key=NODE_KEY[node], file=path)
    assert code is not None, f"{node} accepted the params file of case {case!r} and ran:\n{output[-1500:]}"
    assert code != 0, output
    assert expected in output, f"the message does not name {expected!r}:\n{output[-1500:]}"
    assert "Traceback" not in output, f"a traceback instead of a message:\n{output[-2500:]}"
    assert "publishing at" not in output and "controller: inverse_dynamics" not in output  # never started


# -- -p overrides: an unknown name stops the node; node-qualified ones apply under a namespace

TYPO = {"simulator": ("physics_rat", "physics_rate"), "controller": ("torqe_limit", "torque_limit")}
#: case -> (namespace or None, node-qualified?)
OVERRIDE_CASES = {
    "plain": (None, False),
    "qualified": (None, True),
    "plain_ns": ("/robot1", False),
    "qualified_ns": ("/robot1", True),
}
#: node -> (a correct node-qualified override, what its start-up log line then says)
GOOD = {"simulator": ("time_mode:=lockstep", "time mode lockstep"),
        "controller": ("controller_type:=kinematic", "controller: kinematic on the")}


@pytest.fixture(scope="module")
def override_outcomes(tmp_path_factory: pytest.TempPathFactory, ros_env_module: dict[str, str],
                      ) -> dict[tuple[str, str], tuple[int | None, str, float, str]]:
    """(case, node) -> as ``outcomes``, for the typo cases, the correct overrides and params-file sections."""
    tmp = tmp_path_factory.mktemp("overrides")
    config = str(CONFIG)
    commands: dict[tuple[str, str], tuple[list[str], str]] = {}
    for case, (namespace, qualified) in OVERRIDE_CASES.items():
        ns = ["-r", f"__ns:={namespace}"] if namespace else []
        for node in NODES:
            rule = f"{node}:{TYPO[node][0]}:=5.0" if qualified else f"{TYPO[node][0]}:=5.0"
            argv = [executable(node), "--ros-args", "--params-file", config, *ns, "-p", rule]
            commands[(case, node)] = (argv, config)
    for node in NODES:
        rule = GOOD[node][0]
        commands[("good_ns", node)] = ([executable(node), "--ros-args", "--params-file", config,
                                        "-r", "__ns:=/robot1", "-p", f"{node}:{rule}"], config)
        name, value = rule.split(":=")
        good = write_params(tmp / f"section_{node}.yaml", sections={f"/robot1/{node}": {name: value}})
        commands[("section_ns", node)] = ([executable(node), "--ros-args", "--params-file", str(good),
                                           "-r", "__ns:=/robot1"], str(good))
        bad = write_params(tmp / f"bad_section_{node}.yaml", sections={f"/robot1/{node}": {TYPO[node][0]: 5.0}})
        commands[("bad_section_ns", node)] = ([executable(node), "--ros-args", "--params-file", str(bad),
                                               "-r", "__ns:=/robot1"], str(bad))
    return _run_all(commands, tmp, ros_env_module)


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("case", list(OVERRIDE_CASES))
def test_override_of_an_unknown_parameter_stops_the_node_suggesting_the_nearest(
    override_outcomes: dict[tuple[str, str], tuple[int | None, str, float, str]], case: str, node: str
) -> None:
    """``-p controller:torqe_limit:=5.0`` (or plain, or under ``__ns``) is not ignored: exit code 2, the name."""
    code, output, _seconds, _path = override_outcomes[(case, node)]
    typo, meant = TYPO[node]
    assert code == 2, f"{node} {case}: exit code {code}:\n{output[-1500:]}"
    assert f"{node}: unknown parameter '{typo}' (did you mean '{meant}'?)" in output, output[-1500:]
    assert "Traceback" not in output, output[-2500:]
    assert "]: simulator: " not in output and "]: controller: " not in output  # never started


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("case", ["good_ns", "section_ns"])
def test_node_qualified_override_and_fqn_section_apply_under_a_namespace(
    override_outcomes: dict[tuple[str, str], tuple[int | None, str, float, str]], case: str, node: str
) -> None:
    """A node-qualified override applies under a namespace, as a ``/robot1/<node>:`` section does.

    ``-r __ns:=/robot1 -p simulator:time_mode:=lockstep``: rcl alone ignores it.
    """
    code, output, _seconds, _path = override_outcomes[(case, node)]
    assert code is None, f"{node} {case} did not start (exit code {code}):\n{output[-1500:]}"
    assert f"[robot1.{node}]: " in output, output[-1500:]
    assert GOOD[node][1] in output, f"{node} {case}: the override was not applied:\n{output[-1500:]}"


@pytest.mark.parametrize("node", NODES)
def test_unknown_key_in_the_fully_qualified_section_is_refused(
    override_outcomes: dict[tuple[str, str], tuple[int | None, str, float, str]], node: str
) -> None:
    code, output, _seconds, path = override_outcomes[("bad_section_ns", node)]
    assert code == 2, output[-1500:]
    assert f"{TYPO[node][0]}: unknown parameter in params file {path} (section '/robot1/{node}')" in output, output
