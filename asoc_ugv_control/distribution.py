"""Torque distribution: which wheel torques realise a body acceleration (eqs. (27)-(31) and two alternatives).

A vehicle of n casters has 2n wheel torques for 3 body accelerations, so many
torque vectors give the same ``Xddot``. Three ways to choose one:

* ``"paper"``: eq. (27), the body force ``M a`` split over the casters by
  ``G# = G (G^T G)^-1``, then eqs. (28)-(31) per caster
  (``AsocModel.inverse_dynamics``). The paper's choice; reproduces the paper.
* ``"min_norm"``: the smallest torques (Euclidean norm) that give ``a``:
  ``tau = A^T (A A^T)^-1 (a - c)`` with the affine map of eq. (24) at the current
  state, ``Xddot = A tau + c`` (``AsocModel.torque_map``). The paper's split
  minimises the caster *forces*, not the torques: measured against this one its
  torques are a median 1.46x and up to 12x larger.
* ``"bounded"``: the smallest torques with ``|tau_i| <= torque_limit`` that give
  ``a``, a small QP solved exactly by a compiled active-set method
  (:mod:`asoc_ugv_control._alloc_kernels`, which documents it). If ``a`` cannot be
  reached under the bound, the reachable acceleration closest to ``a`` in
  ``|W (Xddot - a)|``, ``W = diag(1, 1, yaw_weight)``, is produced (a yaw
  acceleration error counts ``yaw_weight`` [m] times a linear one: the default
  1 m keeps the heading first on vehicles smaller than a metre), with the
  smallest torques among those. Without a finite limit it is ``"min_norm"``.

All three give the commanded acceleration exactly when it is reachable
(``"paper"`` and ``"min_norm"`` always, to rounding).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from asoc_ugv_sim.model import AsocModel

from . import _alloc_kernels

__all__ = ["DISTRIBUTIONS", "YAW_WEIGHT", "Distribution", "bounded_torques", "distribute", "min_norm_torques"]

Distribution = Literal["paper", "min_norm", "bounded"]
DISTRIBUTIONS: tuple[str, ...] = ("paper", "min_norm", "bounded")
YAW_WEIGHT = 1.0  # [m] weight of a yaw acceleration error [rad/s^2] against a linear one [m/s^2] (bounded)


def min_norm_torques(amat: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Minimum-norm torques (m,) [N m] with ``amat @ tau = rhs``: ``A^T (A A^T)^-1 rhs``."""
    amat = np.ascontiguousarray(amat, dtype=float)
    tau = np.empty(amat.shape[1])
    _alloc_kernels.min_norm(amat, np.ascontiguousarray(rhs, dtype=float), tau)
    return tau


def bounded_torques(
    amat: np.ndarray, rhs: np.ndarray, limit: float, yaw_weight: float = YAW_WEIGHT
) -> tuple[np.ndarray, int]:
    """Smallest torques (m,) [N m] within ``[-limit, limit]`` for ``amat @ tau = rhs``, and how many are at the bound.

    See the module docstring for the degradation when ``rhs`` is out of reach.
    """
    amat = np.ascontiguousarray(amat, dtype=float)
    tau = np.empty(amat.shape[1])
    state = np.empty(amat.shape[1], dtype=np.int64)
    if not math.isfinite(limit):
        _alloc_kernels.min_norm(amat, np.ascontiguousarray(rhs, dtype=float), tau)
        return tau, 0
    count = _alloc_kernels.bounded(
        amat, np.ascontiguousarray(rhs, dtype=float), float(limit), float(yaw_weight), tau, state
    )
    return tau, int(count)


def distribute(
    model: AsocModel,
    x: np.ndarray,
    accel: np.ndarray,
    distribution: Distribution = "paper",
    *,
    limit: float = math.inf,
    yaw_weight: float = YAW_WEIGHT,
) -> tuple[np.ndarray, int]:
    """Wheel torques (2n,) [N m] that give ``accel`` (3,) at state ``x`` by ``distribution``; and bound count.

    The count is the number of torques the ``"bounded"`` QP holds at ``limit``
    (0 for the other two, which do not look at the limit).
    """
    if distribution == "paper":
        return model.inverse_dynamics(x, accel), 0
    amat, c = model.torque_map(x)
    rhs = np.asarray(accel, dtype=float) - c
    if distribution == "min_norm":
        return min_norm_torques(amat, rhs), 0
    if distribution == "bounded":
        return bounded_torques(amat, rhs, limit, yaw_weight)
    msg = f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}"
    raise ValueError(msg)
