"""``analyze --animate``: the animation of an analysed bag (the bag side of :mod:`asoc_ugv_control.animate`).

The series come from :func:`asoc_ugv_control.analyze.analyze_bag` (odometry, reference, error,
caster headings, in the tracking window); this module adds what only the bag holds: the last
``/path`` message and the vehicle, stored by ``run_demo`` in the bag's ``custom_data`` as one
entry per parameter, ``vehicle.<name>`` (:func:`vehicle_metadata`; lists as ``[a, b, ...]``).
A bag without them is drawn as the Table II vehicle (and says so).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from asoc_ugv_sim import interface
from asoc_ugv_sim.bag import BagError, BagReader
from asoc_ugv_sim.params import ParameterError, VehicleParams
from asoc_ugv_sim.path_codec import PathConversionError, decode_path

from .animate import AnimationError, AnimationInfo, RunArrays, write_animation

if TYPE_CHECKING:
    from .analyze import BagAnalysis

__all__ = [
    "VEHICLE_PREFIX",
    "add_animation_arguments",
    "read_path_xy",
    "run_arrays",
    "vehicle_from_custom_data",
    "vehicle_metadata",
    "write_animations",
]

VEHICLE_PREFIX = "vehicle."  # custom_data key of a vehicle parameter: vehicle.<name>


def vehicle_metadata(params: VehicleParams) -> dict[str, str]:
    """Return the ``custom_data`` entries that store ``params`` (inverse of :func:`vehicle_from_custom_data`)."""
    out = {}
    for key, value in params.to_mapping().items():
        text = "[" + ", ".join(repr(float(v)) for v in value) + "]" if isinstance(value, list) else repr(float(value))
        out[VEHICLE_PREFIX + key] = text
    return out


def vehicle_from_custom_data(custom: Mapping[str, str]) -> VehicleParams | None:
    """Read the vehicle from a bag's ``custom_data`` (``vehicle.<name>`` entries); None if it has none.

    Raises
    ------
    ParameterError
        The entries are there but do not make a valid vehicle (the message names the parameter).
    """
    known = {f.name for f in fields(VehicleParams)}
    values = {}
    for key, text in custom.items():
        name = key.removeprefix("asoc_ugv.").removeprefix(VEHICLE_PREFIX)
        if key.removeprefix("asoc_ugv.").startswith(VEHICLE_PREFIX) and name in known:
            try:
                values[name] = yaml.safe_load(text)
            except yaml.YAMLError:
                msg = f"bag metadata {key}: not a number or a list of numbers: {text!r}"
                raise ParameterError(msg) from None
    return VehicleParams.from_mapping(values) if values else None


def read_path_xy(reader: BagReader) -> np.ndarray | None:
    """Return the points (P, 2) [m] of the last ``/path`` message of an open bag, or None if it has none."""
    info = reader.topics.get(interface.PATH_TOPIC)
    if info is None or info.message_count == 0:
        return None
    last = None
    for message in reader.messages([interface.PATH_TOPIC]):
        last = message
    try:
        decoded = decode_path(last.data) if last is not None else None
    except PathConversionError:
        return None
    return None if decoded is None or not len(decoded.poses) else np.asarray(decoded.poses)[:, :2]


def run_arrays(result: BagAnalysis, notes: list[str] | None = None) -> RunArrays:
    """Gather the arrays of an analysed bag's animation: its series, /path and vehicle (``notes``: what was missing).

    Raises
    ------
    BagError
        The bag cannot be read again, or its vehicle metadata is invalid.
    """
    notes = notes if notes is not None else []
    with BagReader(result.path) as reader:
        path_xy = read_path_xy(reader)
        try:
            params = vehicle_from_custom_data(reader.custom_data)
        except ParameterError as exc:
            msg = f"{result.path}: {exc}"
            raise BagError(msg) from None
    if params is None:
        notes.append("no vehicle in the bag's metadata: drawn as the Table II vehicle")
        params = VehicleParams.table2()
    if path_xy is None:
        notes.append(f"no {interface.PATH_TOPIC} in the bag: no path drawn")
    s = result.series
    alpha = s.get("alpha")
    if alpha is not None and alpha.shape[1] != params.n_casters:
        notes.append(f"{alpha.shape[1]} caster headings for {params.n_casters} casters: casters drawn along the body")
        alpha = None
    return RunArrays(s["t"], s["pose"], s["pose_d"], s["error"], params, alpha=alpha, path_xy=path_xy,
                     title=result.label)  # fmt: skip


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        msg = f"must be > 0, got {text}"
        raise argparse.ArgumentTypeError(msg)
    return value


def _gif_path(text: str) -> str:
    if text and Path(text).suffix.lower() != ".gif":
        msg = f"the animation is a GIF (a path ending in .gif), got {text}"
        raise argparse.ArgumentTypeError(msg)
    return text


def add_animation_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--animate [PATH]``, ``--fps`` and ``--speedup`` / ``--duration`` to the analyze parser."""
    p.add_argument("--animate", nargs="?", const="", metavar="PATH", type=_gif_path, default=None,
                   help="write a GIF of each run seen from above (default PATH: OUT/animation.gif, else "
                        "./animation.gif; several bags: one file per bag, NAME_LABEL.gif)")  # fmt: skip
    p.add_argument("--fps", type=_positive, default=10.0, help="animation frames per second (default: 10)")
    timing = p.add_mutually_exclusive_group()
    timing.add_argument("--speedup", type=_positive, help="animation: run seconds per second of GIF (default: 1)")
    timing.add_argument("--duration", type=_positive, help="animation: length of the GIF [s] (sets the speedup)")


def write_animations(results: list[BagAnalysis], args: argparse.Namespace) -> int:
    """Write the animation of each result if ``--animate`` asks; print the paths; return the exit code (0, 1)."""
    if args.animate is None:
        return 0
    base = Path(args.animate) if args.animate else (args.out or Path()) / "animation.gif"
    for r in results:
        target = base if len(results) == 1 else base.with_name(f"{base.stem}_{r.label}{base.suffix}")
        target.parent.mkdir(parents=True, exist_ok=True)
        notes: list[str] = []
        try:
            info: AnimationInfo = write_animation(
                run_arrays(r, notes), target, fps=args.fps, speedup=args.speedup, duration=args.duration
            )
        except (AnimationError, BagError) as exc:
            print(f"analyze: animation of {r.label}: {exc}", file=sys.stderr)
            return 1
        for note in notes:
            print(f"note [{r.label}]: {note}")
        print(f"animation: {info.path} ({info.frame_times.size} frames at {info.fps:g} fps)")
    return 0
