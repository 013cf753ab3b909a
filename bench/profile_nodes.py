"""Where the nodes spend their time: the simulator, controller and recorder under a sampling profiler.

Run: ``.venv/bin/python bench/profile_nodes.py`` (about 1.5 minutes; ``--only wall`` etc. for one part).
Needs ``pyinstrument`` (``.venv/bin/pip install pyinstrument==5.1.3``; not a runtime dependency).

Each node runs as its console script under ``python -m pyinstrument`` (a
sampling profiler: 1 ms samples of the Python stack, wall-clock time, so the
time a node waits in the executor for work shows as such), in three scenes:

* ``wall``: simulator (wall, 1 kHz) + controller (200 Hz timer) tracking a path;
* ``lockstep``: simulator (lockstep, 5 ms periods) + controller (``lockstep:=true``), as fast as they go;
* ``recorder``: the recorder under a load generator at ``--load-rate`` msg/s (``bench_recorder.py``'s).

For each profiled process it prints the functions with the most self time
(flat view, every frame including rclpy's) and the call tree of the
application's frames, as percentages of the process's wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import print_header
from _ros import BIN, CONFIG, Procs, ros_env

SCRIPT_DIR = Path(__file__).resolve().parent


def _profiled(out: Path, argv: list[str]) -> list[str]:
    return [sys.executable, "-m", "pyinstrument", "-r", "pyisession", "-o", str(out), "-i", "0.001", *argv]


def _node(name: str, ns: str, params: list[str]) -> list[str]:
    argv = [str(BIN / name), "--ros-args", "--params-file", str(CONFIG), "-r", f"__ns:={ns}"]
    for p in params:
        argv += ["-p", p]
    return argv


def _wait_exit(procs: Procs, name: str, timeout: float) -> int | None:
    proc = procs.procs[name]
    try:
        return proc.wait(timeout=timeout)
    except Exception:  # noqa: BLE001  (subprocess.TimeoutExpired)
        return None


def _find(frame: Any, names: tuple[str, ...]) -> Any:
    if frame.function in names:
        return frame
    for child in frame.children:
        found = _find(child, names)
        if found is not None:
            return found
    return None


def _category(function: str, path: str) -> str:  # noqa: PLR0911 (one return per category, first match wins)
    if function in ("_spin", "_spin_events"):
        # its own time is the EventsExecutor's spin_once, C++ that the sampler cannot see into
        return "EventsExecutor spin_once, C++ (idle wait, take, deserialize, dispatch)"
    if "asoc_ugv" in path:
        return "our Python code (asoc_ugv_*)"
    if path == "<built-in>":
        if function.endswith(".wait"):
            return "rmw wait (idle, waiting for work)"
        if function.endswith(".publish"):
            return "publish (serialize + DDS write)"
        if function.endswith(".take_message") or function.endswith(".take"):
            return "take (DDS read + deserialize)"
        return "other built-ins (C: numba kernels, numpy, ...)"
    if path.startswith("rclpy/") or path.startswith("contextlib") or path.startswith("threading"):
        return "rclpy executor and entity machinery (Python)"
    if path.startswith("numpy/"):
        return "numpy (Python layer)"
    if path.startswith("numba/"):
        return "numba dispatch (Python layer)"
    return "other Python"


def _self_times(frame: Any, out: dict[tuple[str, str], float]) -> None:
    if frame.function == "[self]" and frame.parent is not None:
        key = (frame.parent.function, frame.parent.file_path_short or "")
    else:
        key = (frame.function, frame.file_path_short or "")
    own = frame.time - sum(child.time for child in frame.children)  # exact self time: sums to the root's time
    out[key] = out.get(key, 0.0) + own
    for child in frame.children:
        _self_times(child, out)


def _app_tree(frame: Any, total: float, threshold: float, depth: int, lines: list[str]) -> None:
    """Application frames only (library frames are skipped, their children kept), >= threshold of total."""
    for child in sorted(frame.children, key=lambda c: -c.time):
        if child.time < threshold * total:
            continue
        if "asoc_ugv" in (child.file_path_short or ""):
            lines.append(f"{'  ' * depth}{100.0 * child.time / total:5.1f}%  {child.function}  "
                         f"{(child.file_path_short or '').split('asoc_ugv', 1)[-1].lstrip('_')}:{child.line_no}")
            _app_tree(child, total, threshold, depth + 1, lines)
        else:
            _app_tree(child, total, threshold, depth, lines)


def render(path: Path, top: int, threshold: float) -> str:
    """Steady-state profile of one saved session: the time inside the executor's spin.

    Start-up (imports, numba cache loading, node construction) is left out: only the
    subtree of the spin call counts, as percentages of its wall time.
    """
    from pyinstrument.renderers import ConsoleRenderer
    from pyinstrument.session import Session

    if not path.exists():
        return f"(no profile written: {path.name})"
    session = Session.load(str(path))
    root = ConsoleRenderer(show_all=True, processor_options={"filter_threshold": 0.0}).preprocess(session.root_frame())
    spin_names = ("_spin", "_spin_events", "spin_until_future_complete", "spin", "spin_once")
    spin = _find(root, spin_names) if root is not None else None
    if spin is None:
        return "(no spin frame in the profile)"
    total = spin.time
    lines = [f"process: {session.duration:.1f} s wall, {session.cpu_time:.1f} s CPU, {session.sample_count} samples; "
             f"in the executor's spin: {total:.1f} s wall (the rest is start-up and shutdown)"]
    selfs: dict[tuple[str, str], float] = {}
    _self_times(spin, selfs)
    cats: dict[str, float] = {}
    for (fn, fp), t in selfs.items():
        c = _category(fn, fp)
        cats[c] = cats.get(c, 0.0) + t
    lines.append("where the spin's wall time goes:")
    lines += [f"  {100.0 * t / total:5.1f}%  {c}" for c, t in sorted(cats.items(), key=lambda kv: -kv[1])]
    lines.append(f"functions with the most self time (top {top}, % of the spin):")
    for (fn, fp), t in sorted(selfs.items(), key=lambda kv: -kv[1])[:top]:
        short = fn.rsplit(".", 1)[-1] if fn.startswith("pybind11_") else fn
        lines.append(f"  {100.0 * t / total:5.1f}%  {short}  {fp}")
    lines.append(f"our code inside the spin (total time incl. callees, >= {100 * threshold:g} %):")
    tree: list[str] = []
    _app_tree(spin, total, threshold, 1, tree)
    lines += tree or ["  (none above the threshold)"]
    return "\n".join(lines)


def scene_wall(env: dict[str, str], ns: str, out: Path, seconds: float) -> dict[str, Path]:
    """Profile simulator and controller in real time; returns the session files."""
    files = {"simulator": out / "wall_simulator.pyisession", "controller": out / "wall_controller.pyisession"}
    with Procs(out / "wall", env) as procs:
        procs.start("simulator", _profiled(files["simulator"], _node("simulator", ns, ["time_mode:=wall"])))
        procs.start("controller", _profiled(files["controller"], _node("controller", ns, ["control_rate:=200.0"])))
        procs.start("send_path", [str(BIN / "send_path"), "--shape", "figure_eight", "--size", "1.5", "--wait", "30",
                                  "--ros-args", "-r", f"__ns:={ns}"])
        _wait_exit(procs, "send_path", 45.0)
        time.sleep(seconds)
        for name in ("controller", "simulator"):
            procs.stop(name)
    return files


def scene_lockstep(env: dict[str, str], ns: str, out: Path, seconds: float) -> dict[str, Path]:
    """Profile simulator and controller in lock-step; returns the session files."""
    files = {"simulator": out / "lockstep_simulator.pyisession", "controller": out / "lockstep_controller.pyisession"}
    with Procs(out / "lockstep", env) as procs:
        procs.start("simulator", _profiled(files["simulator"], _node("simulator", ns, ["time_mode:=lockstep"])))
        procs.start("controller", _profiled(files["controller"], _node(
            "controller", ns, ["lockstep:=true", "use_sim_time:=true"])))
        procs.start("send_path", [str(BIN / "send_path"), "--shape", "figure_eight", "--size", "1.5", "--wait", "30",
                                  "--ros-args", "-r", f"__ns:={ns}"])
        _wait_exit(procs, "send_path", 45.0)
        time.sleep(seconds)
        for name in ("controller", "simulator"):
            procs.stop(name)
    return files


def scene_recorder(env: dict[str, str], ns: str, out: Path, seconds: float, rate: float) -> dict[str, Path]:
    """Profile the recorder under a load of ``rate`` [Hz]; returns the session file."""
    files = {"recorder": out / "recorder.pyisession"}
    topic = f"{ns}/load"
    with Procs(out / "recorder", env) as procs:
        rec = procs.start("recorder", _profiled(files["recorder"], [
            str(BIN / "recorder"), "-o", str(out / "recorder_bag"), "--status-period", "0", topic]))
        procs.start("generator", [sys.executable, str(SCRIPT_DIR / "bench_recorder.py"), "--role", "generator",
                                  "--topic", topic, "--peer-pid", str(rec.pid), "--result", str(out / "gen.json"),
                                  "--phase-duration", str(seconds), "--pause", "0.5", "--rates", str(rate)])
        _wait_exit(procs, "generator", seconds + 60.0)
        procs.stop("recorder")
    return files


def main(argv: list[str] | None = None) -> int:
    """Run the profiles; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", choices=("wall", "lockstep", "recorder"), action="append", help="scenes to run")
    p.add_argument("--seconds", type=float, default=20.0, help="profiled time per scene [s] (default 20)")
    p.add_argument("--load-rate", type=float, default=4000.0, help="recorder scene: messages per second (default 4000)")
    p.add_argument("--top", type=int, default=15, help="entries of the flat list (default 15)")
    p.add_argument("--threshold", type=float, default=0.01, help="tree: hide frames below this fraction (default 0.01)")
    p.add_argument("--keep", type=Path, default=None, help="keep the sessions (.pyisession) in this new directory")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: from the process id)")
    args = p.parse_args(argv)
    try:
        import pyinstrument
    except ImportError:
        print("profile_nodes: needs pyinstrument: .venv/bin/pip install pyinstrument==5.1.3", file=sys.stderr)
        return 2
    scenes = args.only or ["wall", "lockstep", "recorder"]
    domain_id = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 100
    env = ros_env(domain_id)
    ns = f"/bench_profile_{os.getpid()}"
    print_header("profile_nodes: where the nodes spend their time (pyinstrument, wall-clock samples)",
                 modules=("numpy", "numba", "rclpy", "pyinstrument"),
                 extra=[f"ros     : ROS_DOMAIN_ID {domain_id}, namespace {ns}; {args.seconds:g} s per scene"])
    del pyinstrument
    with tempfile.TemporaryDirectory(prefix="bench_profile_") as tmp:
        out = Path(tmp) if args.keep is None else args.keep
        out.mkdir(parents=True, exist_ok=args.keep is None)
        for scene in scenes:
            if scene == "wall":
                files = scene_wall(env, ns + "_wall", out, args.seconds)
                title = "wall: simulator (wall, 1 kHz physics, 100 Hz publishing) + controller (200 Hz timer)"
            elif scene == "lockstep":
                files = scene_lockstep(env, ns + "_lockstep", out, args.seconds)
                title = "lockstep: simulator (lockstep, 5 ms) + controller (lockstep:=true)"
            else:
                files = scene_recorder(env, ns + "_rec", out, args.seconds, args.load_rate)
                title = f"recorder under {args.load_rate:g} msg/s of Float64MultiArray(8)"
            for name, path in files.items():
                print(f"## {title}: {name}")
                print(render(path, args.top, args.threshold))
                print()
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
