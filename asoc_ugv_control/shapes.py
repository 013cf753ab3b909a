"""Named test paths: untimed (N, 3) pose arrays starting at the origin, for ``Trajectory.from_poses``.

Every path starts at ``(0, 0)`` and holds the vehicle's heading at ``heading``
[rad] (the vehicle is omnidirectional: it need not face where it goes). Sizes
are in metres.

``step``
    The paper's step trajectory (Fig. 8) as a staircase: ``steps`` times
    ``+size`` along X then ``+size`` along Y. Every corner turns the direction
    of travel by pi/2, alternately left and right.
``square``
    Counter-clockwise square of side ``size``, back to the start (four right-angle corners).
``circle``
    Counter-clockwise circle of radius ``size`` centred at ``(0, size)``, sampled
    every ``360 / (points - 1)`` degrees (smooth when timed with blends).
``figure_eight``
    Lemniscate of Gerono ``x = size sin s, y = size/2 sin 2s``, ``points`` samples.
``line``
    Straight line of length ``size`` along X.
``trajectory1``
    The reconstruction of the paper's trajectory 1 (Fig. 6 is not in the
    text; the paper says only that it is "discontinuous as a function of the
    path length"): a closed hexagon through ``size * (0, 0), (2, 0), (3, 1),
    (3, 2), (1.5, 3), (0, 2)`` and back to the origin, 10.0 ``size`` long,
    whose five corners turn the direction of travel by 45, 45, 56, 67 and 56
    degrees: straight segments joined by corners of different sharpness.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SHAPES", "ShapeError", "make_path"]

SHAPES: tuple[str, ...] = ("step", "square", "circle", "figure_eight", "trajectory1", "line")

_MIN_POINTS = 5  # fewer points do not make a closed curved shape
_TRAJECTORY1 = ((0.0, 0.0), (2.0, 0.0), (3.0, 1.0), (3.0, 2.0), (1.5, 3.0), (0.0, 2.0), (0.0, 0.0))


class ShapeError(ValueError):
    """Unknown shape or bad shape parameter."""


def _with_heading(xy: np.ndarray, heading: float) -> np.ndarray:
    return np.column_stack((xy, np.full(xy.shape[0], float(heading))))


def make_path(shape: str, *, size: float = 1.0, heading: float = 0.0, steps: int = 3, points: int = 73) -> np.ndarray:
    """Poses (N, 3) ``x [m], y [m], yaw [rad]`` of a named path, starting at the origin; untimed.

    Parameters
    ----------
    shape : str
        One of :data:`SHAPES`.
    size : float
        Characteristic length [m] (step length, side, radius, ...); > 0.
    heading : float
        Yaw of every pose [rad].
    steps : int
        ``step`` only: number of stairs (each one X move and one Y move); >= 1.
    points : int
        ``circle`` and ``figure_eight`` only: number of samples including both ends; >= 5.
    """
    if shape not in SHAPES:
        raise ShapeError(f"unknown shape {shape!r}; known: {', '.join(SHAPES)}")
    size = float(size)
    if not (math.isfinite(size) and size > 0.0):
        raise ShapeError(f"size [m] must be finite and > 0, got {size!r}")
    if not math.isfinite(float(heading)):
        raise ShapeError(f"heading [rad] must be finite, got {heading!r}")
    if shape == "step":
        if int(steps) < 1:
            raise ShapeError(f"steps must be >= 1, got {steps!r}")
        k = np.arange(2 * int(steps) + 1)
        xy = size * np.column_stack(((k + 1) // 2, k // 2)).astype(float)
    elif shape == "square":
        xy = size * np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)])
    elif shape == "line":
        xy = np.array([(0.0, 0.0), (size, 0.0)])
    elif shape == "trajectory1":
        xy = size * np.array(_TRAJECTORY1)
    else:
        if int(points) < _MIN_POINTS:
            raise ShapeError(f"points must be >= {_MIN_POINTS}, got {points!r}")
        s = np.linspace(0.0, 2.0 * math.pi, int(points))
        if shape == "circle":
            xy = size * np.column_stack((np.sin(s), 1.0 - np.cos(s)))
        else:
            xy = size * np.column_stack((np.sin(s), 0.5 * np.sin(2.0 * s)))
        xy[-1] = xy[0]  # close exactly
    return _with_heading(xy, heading)
