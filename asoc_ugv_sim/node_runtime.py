"""The body of every node's ``main``: :func:`run_node` (arguments, ``rclpy.init``, signals, executor, exit code).

Every node (simulator, controller, recorder, replay) starts and stops the same way:

* ``-h``/``--help`` prints the usage without starting ROS; any other argument
  outside ``--ros-args`` is a usage error (exit code 2).
* Every ``--params-file`` is read before rcl does: a missing or non-YAML file is a
  one-line message (exit code 2), and the node gets the files' sections with its
  context (:class:`~asoc_ugv_sim.node_params.NodeContext`) to refuse unknown keys.
* The ``-p`` overrides meant for the node (plain ``-p name:=value`` and node-qualified
  ``-p <node>:name:=value``) go with the context too, so that a name the node does not
  declare stops it (exit code 2, the nearest declared name suggested). rcl matches a
  node-qualified override by ``/<node>`` against the node's fully qualified name, so under
  ``-r __ns:=/robot1`` the documented ``-p simulator:name:=value`` would be ignored (and rcl
  refuses ``-p /robot1/simulator:...``): :func:`rewrite_node_overrides` hands rcl each of them
  as a one-entry params file whose section is the fully qualified name, at the same place on
  the command line (same precedence).
* The node is built by ``factory(context=...)``. A bad value or input raises
  :class:`~asoc_ugv_sim.params.ParameterError` (printed as ``<prog>: bad parameter:
  ...``, exit code 2) or one of the node's own error classes given in ``errors``
  (printed as ``<prog>: ...`` with the exit code given for it); never ``SystemExit``.
* SIGINT and SIGTERM end the spin with the context still valid, so that a node can
  publish a last message (the controller's zero torque).

A node may have three hooks, all optional:

``done``
    a ``rclpy.task.Future``; the run ends when it completes (the replay at the end
    of its bag).
``on_exit()``
    runs after the spin while the context is still valid (a last message).
``on_shutdown()``
    runs after that in every case, before the node is destroyed (the recorder
    closes its bag, the replay its reader); an error of ``errors`` raised here is
    printed and gives the exit code (the recorder's failed bag write: 1).

This module imports rclpy only when a node is run, so that a tool's ``--help``
stays fast.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import tempfile
import textwrap
import time
import types
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .params import ParameterError, load_params_section

if TYPE_CHECKING:
    from .node_params import ParamsFileSection

__all__ = [
    "EXECUTOR_ENV",
    "ParamRule",
    "executor_kind",
    "freeze_startup_objects",
    "node_identity",
    "override_names",
    "param_rules",
    "params_file_sections",
    "rewrite_node_overrides",
    "run_node",
    "split_ros_args",
    "wants_help",
]


class _RefusedError(Exception):
    """The command line is refused before ROS starts; the message is the whole line to print."""


def wants_help(argv: Sequence[str]) -> bool:
    """Tell whether ``-h``/``--help`` is among the non-ROS arguments (``argv[0]`` is the program)."""
    for arg in argv[1:]:
        if arg == "--ros-args":
            return False
        if arg in ("-h", "--help"):
            return True
    return False


def split_ros_args(args: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split a command line (without program name) at ``--ros-args``: (own options, ROS arguments).

    For the nodes with an argparse front (recorder, replay): their options go to argparse,
    ``--ros-args ...`` (with the ``--ros-args`` itself) to :func:`run_node`.
    """
    argv = list(args)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def run_node(
    prog: str,
    usage: str,
    factory: Callable[..., Any],
    args: Sequence[str] | None = None,
    *,
    errors: Mapping[type[Exception], int] | None = None,
    executor: str | None = None,
    nodes: Sequence[str] = (),
) -> int:
    """Run one node: the body of a node's ``main``; returns the exit code (see the module docstring).

    Parameters
    ----------
    prog
        Program and node name (the params-file section checked, the prefix of every message).
    usage
        Printed for ``--help``.
    factory
        Builds the node: ``factory(context=context)`` (a node class taking ``Node`` kwargs will do).
    args
        As ``sys.argv`` (program name first); ``None``: ``sys.argv``.
    errors
        The node's own error classes -> exit code, for start-up (and ``on_shutdown``) errors
        that are the user's: printed in one line, no traceback.
    executor
        ``events`` or ``single``; ``None``: :func:`executor_kind` (from :data:`EXECUTOR_ENV`).
    nodes
        Several nodes in one process (a composition): the names of the nodes ``factory``
        builds on the one context, the node it returns first (its ``companions`` attribute
        holds the others, spun on the same executor). Each node reads the ``/**`` sections
        of the params files and its own, and the ``-p`` rules qualified with its name
        (``-p controller:kp:=2``: every node of that name, in any namespace); a plain
        ``-p name:=value`` must be declared by one of them. ``-r`` rules are refused (the
        nodes' names and namespaces are the factory's).

    Notes
    -----
    Why not rclpy's own signal handlers: they shut the context down before the
    spin returns, so nothing can be published any more. And why not a handler
    that raises KeyboardInterrupt: it may fire inside rclpy's conversion of a
    message (pybind11 then turns it into a RuntimeError and the node dies with a
    traceback). Here the handler completes a future and triggers a guard
    condition, which wakes the executor at once; the spin is a ``spin_once`` loop
    that ends when that future (or the node's ``done``) completes.
    """
    argv = list(sys.argv if args is None else args)
    if wants_help(argv):
        print(textwrap.dedent(usage).strip())
        return 0
    try:
        sections, events = _preflight(prog, argv, executor, tuple(nodes))
    except _RefusedError as exc:
        _say(str(exc))
        return 2
    return _run(prog, argv, factory, sections, events=events, errors=dict(errors or {}), nodes=tuple(nodes))


def _preflight(prog: str, argv: list[str], executor: str | None,
               nodes: tuple[str, ...] = ()) -> tuple[list[ParamsFileSection], bool]:
    """Check the command line before ROS starts: (params-file sections, events executor?)."""
    from rclpy.utilities import remove_ros_args  # noqa: PLC0415 (lazy: rclpy is slow to import)

    name, namespace = node_identity(argv, prog)
    if nodes and any(flag in _REMAP_FLAGS for flag, _, _ in _ros_arg_pairs(argv)):
        raise _RefusedError(f"{prog}: -r rules are not for {prog} (it names its nodes: {', '.join(nodes)})")
    try:
        if nodes:  # each file's /** once, then each node's own section
            sections = [sec for i, n in enumerate(nodes) for sec in params_file_sections(argv, n)
                        if i == 0 or sec[1] != "/**"]
        else:
            sections = params_file_sections(argv, name, _fqn(name, namespace))
    except ParameterError as exc:
        raise _RefusedError(f"{prog}: bad parameter: {exc}") from None
    try:
        extra = remove_ros_args(argv)[1:]
    except Exception as exc:  # noqa: BLE001  (rcl's argument errors: RCLInvalidROSArgsError)
        raise _RefusedError(f"{prog}: bad --ros-args: {exc}") from None
    if extra:
        raise _RefusedError(
            f"{prog}: unexpected argument(s) {' '.join(extra)}; parameters go after --ros-args "
            f"(-p name:=value, --params-file FILE); see {prog} --help"
        )
    try:
        kind = executor_kind() if executor is None else executor
    except ParameterError as exc:
        raise _RefusedError(f"{prog}: {exc}") from None
    if kind not in _EXECUTORS:
        msg = f"executor {kind!r}: must be one of {_EXECUTORS}"
        raise ValueError(msg)
    return sections, kind == "events"


def _run(
    prog: str,
    argv: list[str],
    factory: Callable[..., Any],
    sections: list[ParamsFileSection],
    *,
    events: bool,
    errors: dict[type[Exception], int],
    nodes: tuple[str, ...] = (),
) -> int:
    """Start ROS, build and spin the node (and its companions), wind down; returns the exit code."""
    import rclpy  # noqa: PLC0415 (lazy: rclpy is slow to import)
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415 (lazy: rclpy is slow to import)
    from rclpy.task import Future  # noqa: PLC0415 (lazy: rclpy is slow to import)

    from .node_params import UnknownParameterError  # noqa: PLC0415 (imports rclpy)

    stop = Future()
    wake: list[Any] = []  # the guard condition, once the node exists

    def on_signal(signum: int, frame: types.FrameType | None) -> None:
        if not wake:
            raise KeyboardInterrupt  # still starting up: nothing to wind down
        stop.set_result(signum)
        wake[0].trigger()

    name, _ = node_identity(argv, prog)
    context = _node_context(argv, name, sections, nodes)
    if not _init(prog, argv, context, nodes):
        return 2
    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    node = None
    code = 0
    try:
        try:
            node = factory(context=context)
            _check_plain_overrides(node, argv, nodes)
        except UnknownParameterError as exc:
            _say(f"{prog}: {exc}")
            return 2
        except ParameterError as exc:
            _say(f"{prog}: bad parameter: {exc}")
            return 2
        except tuple(errors) as exc:
            _say(f"{prog}: {exc}")
            return _code_of(exc, errors)
        wake.append(_wake_guard(node, events=events))
        freeze_startup_objects()
        with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
            _spin(node, stop, events=events)
        on_exit = getattr(node, "on_exit", None)
        if on_exit is not None and rclpy.ok(context=context):
            on_exit()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            code = _shut_down(prog, node, errors) or code
        rclpy.try_shutdown(context=context)
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return code


def _check_plain_overrides(node: Any, argv: list[str], nodes: tuple[str, ...]) -> None:
    """Refuse a ``-p`` no node of the process declares (raises UnknownParameterError).

    One node: every rule meant for it (nodes without a vehicle block, the recorder and the
    replay, are checked here only). Several: each checked its qualified rules as it was
    built; a plain one must be declared by one of them.
    """
    from .node_params import check_overrides  # noqa: PLC0415 (imports rclpy)

    if nodes:
        check_overrides(node, [r.name for r in param_rules(argv) if r.node is None], others=node.companions)
    else:
        check_overrides(node)


def _node_context(argv: list[str], name: str, sections: list[ParamsFileSection], nodes: tuple[str, ...]) -> Any:
    """The NodeContext of the command line: its sections and ``-p`` names, per node for several ``nodes``."""
    from .node_params import NodeContext  # noqa: PLC0415 (imports rclpy)

    rules = param_rules(argv)
    per_node = {n: ([sec for sec in sections if sec[1] in ("/**", n)], [r.name for r in rules if r.node == n])
                for n in nodes}
    return NodeContext(sections, override_names(argv, name), per_node=per_node)


def _init(prog: str, argv: list[str], context: Any, nodes: tuple[str, ...] = ()) -> bool:
    """``rclpy.init`` on ``context`` with the node-qualified overrides rewritten; False (said why) if rcl refuses.

    ``nodes`` (several in one process): each one's rules go to every node of that name, in
    any namespace (a section ``/**/<name>``).
    """
    import rclpy  # noqa: PLC0415 (lazy: rclpy is slow to import)
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

    name, namespace = node_identity(argv, prog)
    try:
        with tempfile.TemporaryDirectory(prefix=f"{prog}_overrides_") as tmp:  # rcl reads the files in init
            if nodes:
                rcl_argv = list(argv)
                for n in nodes:
                    (Path(tmp) / n).mkdir()
                    rcl_argv = rewrite_node_overrides(rcl_argv, n, f"/**/{n}", Path(tmp) / n)
            else:
                rcl_argv = rewrite_node_overrides(argv, name, _fqn(name, namespace), Path(tmp))
            rclpy.init(args=rcl_argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001  (rcl's argument/params-file errors are RuntimeErrors)
        _say(f"{prog}: cannot start: {exc}")
        return False
    return True


def _code_of(exc: Exception, errors: Mapping[type[Exception], int]) -> int:
    return next(code for cls, code in errors.items() if isinstance(exc, cls))


def _shut_down(prog: str, node: Any, errors: Mapping[type[Exception], int]) -> int:
    """Run the node's ``on_shutdown`` (if any) and destroy the node; returns the exit code."""
    code = 0
    try:
        on_shutdown = getattr(node, "on_shutdown", None)
        if on_shutdown is not None:
            on_shutdown()
    except tuple(errors) as exc:
        _say(f"{prog}: {exc}")
        code = _code_of(exc, errors)
    finally:
        node.destroy_node()
    return code


def _wake_guard(node: Any, *, events: bool) -> Any:
    """Make the guard condition the signal handler triggers to wake the executor at once."""
    if events:
        # The EventsExecutor refuses guard conditions: this one is not the node's (triggering
        # it is harmless); the spin loop sees the stop future within its 0.1 s timeout.
        from rclpy.guard_condition import GuardCondition  # noqa: PLC0415 (lazy: rclpy is slow to import)

        return GuardCondition(None, None, context=node.context)
    return node.create_guard_condition(lambda: None)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


#: Environment variable choosing run_node's executor: ``events`` (the default) or ``single``.
EXECUTOR_ENV = "ASOC_UGV_EXECUTOR"
_EXECUTORS = ("events", "single")


def executor_kind() -> str:
    """Return the executor :func:`run_node` spins with: ``events`` or ``single`` (from :data:`EXECUTOR_ENV`).

    ``events`` is rclpy's ``EventsExecutor`` (C++; about 6 us per callback against
    0.1-0.3 ms of Python for the ``SingleThreadedExecutor``, see docs/benchmarks.md);
    ``single`` is the ``SingleThreadedExecutor``, the fallback (and what the recorder and
    the replay use: their messages do not go through the executor).
    """
    kind = os.environ.get(EXECUTOR_ENV, "events").strip().lower() or "events"
    if kind not in _EXECUTORS:
        msg = f"{EXECUTOR_ENV}={kind!r}: must be one of {_EXECUTORS}"
        raise ParameterError(msg)
    return kind


_OK_PERIOD = 0.05  # [s] how often the spin loop asks whether the context still runs


def _spin(node: Any, stop: Any, *, events: bool = True) -> None:
    """Spin ``node`` until ``stop`` or the node's ``done`` future is done, or the context ends.

    With rclpy's ``EventsExecutor`` (``events``) or a ``SingleThreadedExecutor``, driven by
    ``spin_once`` with a 0.1 s timeout either way: in the Jazzy wheels the events executor's
    own ``spin()``/``spin_until_future_complete()`` busy-wait and do not see signals, and
    ``spin_until_future_complete`` of the single-threaded one adds a done-callback to the
    future at every spin (ros2/rclpy#1371: memory grows by ~700 B per control step).
    """
    import rclpy  # noqa: PLC0415 (lazy: rclpy is slow to import)
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 (lazy: rclpy is slow to import)
    from rclpy.experimental import EventsExecutor  # noqa: PLC0415 (lazy: rclpy is slow to import)

    done = getattr(node, "done", None)
    executor = (EventsExecutor if events else SingleThreadedExecutor)(context=node.context)
    executor.add_node(node)
    for other in getattr(node, "companions", ()):  # (several nodes in one process)
        executor.add_node(other)
    next_check = 0.0  # [s] monotonic time of the next context check (rclpy.ok costs 2 us; 3-5 callbacks a period)
    try:
        while not stop.done() and (done is None or not done.done()):
            now = time.monotonic()
            if now >= next_check:
                if not rclpy.ok(context=node.context):
                    break
                next_check = now + _OK_PERIOD
            executor.spin_once(timeout_sec=0.1)
    finally:
        for other in getattr(node, "companions", ()):
            executor.remove_node(other)
        executor.remove_node(node)
        executor.shutdown()


def freeze_startup_objects() -> int:
    """Exempt every object alive now from garbage collection; returns how many.

    Call once the node is built, before it spins. The imports (numba, numpy, rclpy) and
    the node leave some 70 000 long-lived objects; without this, every full collection
    traverses them all (about 22 ms on the 2-core test machine, a stall in the middle
    of a control period). Objects created later are collected as usual.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def params_file_sections(argv: Sequence[str], node_name: str, fqn: str | None = None) -> list[ParamsFileSection]:
    """Read every ``--params-file`` of ``argv`` before rcl does: (file, section, parameters).

    A missing, unreadable or non-YAML file is a :class:`ParameterError` naming the
    file (rcl would fail with a traceback). Sections are ``/**``, the node's own
    (``simulator`` or ``/simulator``) and, for a node in a namespace, the one of its fully
    qualified name ``fqn`` (``/robot1/simulator``), which is the one rcl applies there.
    """
    out: list[ParamsFileSection] = []
    args = list(argv)
    for i, arg in enumerate(args):
        if arg == "--params-file" and i + 1 < len(args):
            path = args[i + 1]
            out.append((path, "/**", load_params_section(path)))  # raises for a missing or non-YAML file
            out.append((path, node_name, load_params_section(path, node_name)))
            if fqn is not None and fqn.lstrip("/") != node_name:
                out.append((path, fqn, load_params_section(path, fqn)))
    return out


# -- the -p and -r rules of the command line (what rcl will see), read without rcl -------------

_PARAM_FLAGS = ("-p", "--param")
_REMAP_FLAGS = ("-r", "--remap")


@dataclass(frozen=True)
class ParamRule:
    """One ``-p [node:]name:=value`` rule of the command line.

    ``node`` is None for a plain rule (rcl applies it to every node of the process);
    ``value`` is the YAML text after ``:=``; ``index`` is the position of the rule's text in argv.
    """

    node: str | None
    name: str
    value: str
    index: int


def _ros_arg_pairs(argv: Sequence[str]) -> Iterator[tuple[str, str, int]]:
    """(flag, its argument, index of the argument) of every flag with an argument inside ``--ros-args``."""
    inside = False
    args = list(argv)
    i = 1
    while i < len(args):
        arg = args[i]
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg in (*_PARAM_FLAGS, *_REMAP_FLAGS, "--params-file", "--log-level", "--enclave",
                                "--log-config-file") and i + 1 < len(args):
            yield arg, args[i + 1], i + 1
            i += 1
        i += 1


def _split_rule(text: str) -> tuple[str | None, str, str] | None:
    """``[node:]name:=value`` -> (node or None, name, value); None if there is no ``:=``."""
    head, sep, value = text.partition(":=")
    if not sep:
        return None
    node, colon, name = head.rpartition(":")
    return (node if colon else None), name, value


def param_rules(argv: Sequence[str]) -> list[ParamRule]:
    """Every ``-p``/``--param`` rule of the ``--ros-args`` sections of ``argv`` (program name first)."""
    out = []
    for flag, text, index in _ros_arg_pairs(argv):
        if flag in _PARAM_FLAGS and (rule := _split_rule(text)) is not None:
            out.append(ParamRule(rule[0], rule[1], rule[2], index))
    return out


def node_identity(argv: Sequence[str], default_name: str) -> tuple[str, str]:
    """(node name, namespace) the node will have after the ``-r`` rules ``__node``/``__name`` and ``__ns``.

    A node-qualified remap (``-r simulator:__ns:=/robot1``) counts when it names the node's
    default name, as rcl applies it. The namespace is ``/`` without a rule.
    """
    name, namespace = default_name, "/"
    for flag, text, _ in _ros_arg_pairs(argv):
        rule = _split_rule(text) if flag in _REMAP_FLAGS else None
        if rule is None or rule[0] not in (None, default_name):
            continue
        if rule[1] in ("__node", "__name"):
            name = rule[2]
        elif rule[1] == "__ns":
            namespace = rule[2]
    return name, namespace


def _fqn(name: str, namespace: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def override_names(argv: Sequence[str], node_name: str) -> tuple[str, ...]:
    """Names the ``-p`` rules set for the node ``node_name``: plain ones and those qualified with its name."""
    return tuple(dict.fromkeys(r.name for r in param_rules(argv) if r.node in (None, node_name)))


def rewrite_node_overrides(argv: Sequence[str], node_name: str, fqn: str, directory: Path) -> list[str]:
    """Return ``argv`` with each ``-p <node_name>:name:=value`` replaced by ``--params-file FILE``.

    FILE (written in ``directory``) holds that one parameter, with its value text as given,
    in a section named ``fqn``: rcl applies it to the node whatever its namespace, and at the
    same place among the other rules and files (the later one wins, as before). Other rules
    are left as they are; a value over several lines is left to rcl.
    """
    out = list(argv)
    for k, rule in enumerate(param_rules(argv)):
        if rule.node != node_name or "\n" in rule.value:
            continue
        path = directory / f"override_{k}.yaml"
        path.write_text(f'"{fqn}":\n  ros__parameters:\n    "{rule.name}": {rule.value}\n', encoding="utf-8")
        out[rule.index - 1] = "--params-file"
        out[rule.index] = str(path)
    return out
