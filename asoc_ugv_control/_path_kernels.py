"""Compiled point samples of the path bodies: :meth:`SplineBody.scalar` and :meth:`Polyline.scalar`.

A lock-step controller samples its reference once (twice with the hold) a period; in numpy
a sample is a dozen operations on 3-vectors, ~10 us. These kernels do the same operations
in the same order on each coordinate (the same floats; the tests compare them bit for bit).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["load", "polyline_at", "spline_at"]

_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}


@njit(**_OPTS)
def spline_at(x, c, s):
    """Cubic ``c`` (4, K - 1, 3) (highest power first) on breakpoints ``x`` (K,) at ``0 <= s <= x[-1]``."""
    i = np.searchsorted(x, s, side="right") - 1
    i = min(i, x.shape[0] - 2)
    d = s - x[i]
    pos, vel, acc = np.empty(3), np.empty(3), np.empty(3)
    for j in range(3):
        c0, c1, c2, c3 = c[0, i, j], c[1, i, j], c[2, i, j], c[3, i, j]
        pos[j] = ((c0 * d + c1) * d + c2) * d + c3
        vel[j] = (3.0 * c0 * d + 2.0 * c1) * d + c2
        acc[j] = 6.0 * c0 * d + 2.0 * c1
    return pos, vel, acc


@njit(**_OPTS)
def polyline_at(sk, p, v_out, dv, h, acc_k, s):
    """Straight segments through knots ``p`` (K, 3) at ``sk`` (K,) with parabolic blends (``Polyline``) at ``s``."""
    i = np.searchsorted(sk, s, side="right") - 1
    pos, vel, acc = np.empty(3), np.empty(3), np.zeros(3)
    if i < 0:
        for j in range(3):
            pos[j] = p[0, j]
            vel[j] = 0.0
        return pos, vel, acc
    ds = s - sk[i]
    for j in range(3):
        pos[j] = p[i, j] + v_out[i, j] * ds
        vel[j] = v_out[i, j]
    k = -1  # the knot whose blend s is in: i (just after it) or i + 1 (just before it)
    gap = 0.0
    if ds < h[i]:
        k = i
        gap = ds - h[i]
    elif i + 1 < sk.shape[0]:
        until = sk[i + 1] - s
        if until <= h[i + 1]:  # right-continuous: the ramp's acceleration from its first instant
            k = i + 1
            gap = h[i + 1] - until
    if k >= 0:
        q = gap * gap / (4.0 * h[k])
        r = gap / (2.0 * h[k])
        for j in range(3):
            pos[j] += dv[k, j] * q
            vel[j] += dv[k, j] * r
            acc[j] = acc_k[k, j]
    return pos, vel, acc


def load() -> None:
    """Load (compile or read from numba's cache) both kernels for the argument types the bodies pass.

    Seconds on a fresh install: the controller calls it at start-up, not at the first tick of
    its first path (which would stall the control loop).
    """
    x = np.arange(3.0)
    spline_at(x, np.zeros((4, 2, 3)), 0.5)
    k3 = np.zeros((3, 3))
    polyline_at(x, k3, k3, k3, np.zeros(3), k3, 0.5)
