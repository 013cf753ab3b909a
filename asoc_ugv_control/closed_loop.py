"""Compiled closed loop for N vehicles: inverse-dynamics control, torque distribution and RK4 plant in one kernel.

``reproduce.simulate`` runs one vehicle with the controller in Python, a call
per tick. :func:`simulate_batch` runs the same loop for N vehicles in compiled
code, each vehicle with its own parameters (plant and controller model), gains,
torque limit and reference, in parallel threads (``prange`` over vehicles):

* controller: eqs. (32)-(34) at ``control_rate`` [Hz] (default 200), as
  ``InverseDynamicsController.compute`` (same operations, same order), with the
  zero-order-hold compensation if ``hold_compensation`` and the torque
  distribution ``"paper"``, ``"min_norm"`` or ``"bounded"``
  (:mod:`asoc_ugv_control.distribution`);
* plant: the torque held over ``physics_rate / control_rate`` RK4 steps at
  ``physics_rate`` [Hz] (default 1000), ``AsocModel.step``'s kernel;
* references: sampled at the control ticks beforehand
  (``Trajectory.sample_many``; with hold compensation the acceleration is the
  hold average, as ``Trajectory.sample(t, hold=T)``).

For one vehicle the logged run equals ``reproduce.simulate`` with the same
controller to rounding (``test_closed_loop.py``: 1e-12).

Example::

    from asoc_ugv_control.closed_loop import simulate_batch
    run = simulate_batch([traj] * 1000, params, t_end=traj.duration, log=False)
    print(run.rms_position_error())          # (1000,) [m]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from asoc_ugv_sim.model import AsocModel, ModelVariant
from asoc_ugv_sim.params import VehicleParams

from . import _loop_kernels
from .distribution import DISTRIBUTIONS, YAW_WEIGHT, Distribution
from .reproduce import aligned_headings
from .trajectory import Trajectory

__all__ = ["BatchRun", "ClosedLoopError", "simulate_batch"]

_CODES = {"paper": _loop_kernels.DIST_PAPER, "min_norm": _loop_kernels.DIST_MIN_NORM,
          "bounded": _loop_kernels.DIST_BOUNDED}
_INTEGER_TOL = 1e-9  # a rate ratio this close to an integer is that integer


class ClosedLoopError(ValueError):
    """An argument of :func:`simulate_batch` is invalid (shapes, rates, distribution)."""


@dataclass(frozen=True)
class BatchRun:
    """Results of N closed-loop runs of T control ticks each."""

    t: np.ndarray  # (T,) [s] control ticks
    final_state: np.ndarray  # (N, 6 + 3n) after the last tick's hold
    saturation_count: np.ndarray  # (N,) torques clipped or held at the limit, over the run
    sum_sq_position_error: np.ndarray  # (N,) [m^2] sum over ticks of |(X, Y) - (X_d, Y_d)|^2
    max_position_error: np.ndarray  # (N,) [m]
    peak_torque: np.ndarray  # (N,) [N m] largest |tau_i|
    state: np.ndarray | None  # (N, T, 6 + 3n) at each tick, before its hold (log=True)
    tau: np.ndarray | None  # (N, T, 2n) [N m] commanded at each tick (log=True)

    def rms_position_error(self) -> np.ndarray:
        """RMS position error (N,) [m] over the ticks."""
        return np.sqrt(self.sum_sq_position_error / self.t.shape[0])


def _per_vehicle(name: str, value: float | Sequence[float] | np.ndarray, nv: int, width: int) -> np.ndarray:
    """``value`` broadcast to (nv, width) (or (nv,) if width is 0), finite, C-contiguous."""
    shape = (nv, width) if width else (nv,)
    try:
        out = np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), shape))
    except ValueError:
        raise ClosedLoopError(f"{name} must broadcast to {shape}, got shape {np.shape(value)}") from None
    return out


def _vehicle_arrays(params: Sequence[VehicleParams], nv: int) -> tuple[np.ndarray, np.ndarray, int]:
    if len(params) not in (1, nv):
        raise ClosedLoopError(f"give 1 or {nv} VehicleParams, got {len(params)}")
    models = [AsocModel(p) for p in params]
    n = models[0].n
    if any(m.n != n for m in models):
        raise ClosedLoopError("every vehicle must have the same number of casters")
    prm = np.ascontiguousarray(np.stack([m._prm for m in models]))
    pts = np.ascontiguousarray(np.stack([m._pts for m in models]))
    if len(params) == 1:
        prm = np.ascontiguousarray(np.broadcast_to(prm, (nv, *prm.shape[1:])))
        pts = np.ascontiguousarray(np.broadcast_to(pts, (nv, *pts.shape[1:])))
    return prm, pts, n


def _references(
    trajectories: Sequence[Trajectory], t: np.ndarray, hold: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference position, velocity, acceleration (N, T, 3) at the ticks ``t`` (hold-averaged if ``hold``)."""
    nv = len(trajectories)
    pos = np.empty((nv, t.shape[0], 3))
    vel = np.empty_like(pos)
    acc = np.empty_like(pos)
    cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for v, traj in enumerate(trajectories):
        if id(traj) not in cache:
            p, d, a = traj.sample_many(t)
            if hold > 0.0 and traj.corner == "blend":
                _, d_next, _ = traj.sample_many(t + hold)
                a = (d_next - d) / hold  # as Trajectory.sample(t, hold)
            cache[id(traj)] = (p, d, a)
        pos[v], vel[v], acc[v] = cache[id(traj)]
    return pos, vel, acc


def simulate_batch(
    trajectories: Sequence[Trajectory],
    params: VehicleParams | Sequence[VehicleParams],
    *,
    t_end: float,
    controller_params: VehicleParams | Sequence[VehicleParams] | None = None,
    plant_variant: ModelVariant = "exact",
    controller_variant: ModelVariant = "exact",
    kp: float | Sequence[float] | np.ndarray = 3.0,
    kd: float | Sequence[float] | np.ndarray = 1.0,
    torque_limit: float | Sequence[float] | np.ndarray = math.inf,
    torque_distribution: Distribution = "paper",
    yaw_weight: float | Sequence[float] | np.ndarray = YAW_WEIGHT,
    hold_compensation: bool = False,
    control_rate: float = 200.0,
    physics_rate: float = 1000.0,
    x0: np.ndarray | None = None,
    log: bool = True,
) -> BatchRun:
    """Run N = ``len(trajectories)`` vehicles in closed loop, each along its own trajectory.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        One per vehicle (the same object may repeat; it is sampled once).
    params : VehicleParams or sequence
        The plants: one for all or one per vehicle (all with the same number of casters).
    t_end : float
        Duration [s]: ``round(t_end * control_rate) + 1`` ticks from t = 0, as ``reproduce.simulate``.
    controller_params : VehicleParams or sequence, optional
        The controllers' models (default: the plants', no mismatch).
    plant_variant, controller_variant : {"exact", "paper"}
        Model variants of the plants and of the controllers' models.
    kp, kd : float, (3,) or (N, 3)
        ``K_P`` [1/s^2] and ``K_D`` [1/s], per axis and per vehicle.
    torque_limit : float or (N,)
        Per-wheel limit [N m], ``math.inf`` for none (clipping, or the bound of ``"bounded"``).
    torque_distribution : {"paper", "min_norm", "bounded"}
        How the torques of eq. (32) are chosen.
    yaw_weight : float or (N,)
        ``"bounded"``: weight [m] of a yaw acceleration error when the demand is out of reach.
    hold_compensation : bool
        Evaluate the law at the mid-hold state, with the hold-averaged reference acceleration.
    control_rate, physics_rate : float
        [Hz]; their ratio must be a positive integer.
    x0 : (N, 6 + 3n), optional
        Initial states (default: each at its reference at t = 0, casters aligned, as ``reproduce.simulate``).
    log : bool
        Keep every tick's state and torque (N T (8n + 6) floats); off for large N.
    """
    nv = len(trajectories)
    if nv == 0:
        raise ClosedLoopError("no trajectories")
    if torque_distribution not in DISTRIBUTIONS:
        raise ClosedLoopError(f"torque_distribution must be one of {DISTRIBUTIONS}, got {torque_distribution!r}")
    sub = physics_rate / control_rate
    if abs(sub - round(sub)) > _INTEGER_TOL or sub < 1:
        raise ClosedLoopError(f"physics_rate / control_rate must be a positive integer, got {sub}")
    plants = [params] if isinstance(params, VehicleParams) else list(params)
    ctrls = plants if controller_params is None else (
        [controller_params] if isinstance(controller_params, VehicleParams) else list(controller_params)
    )
    plant_prm, plant_pts, n = _vehicle_arrays(plants, nv)
    ctrl_prm, ctrl_pts, n_ctrl = _vehicle_arrays(ctrls, nv)
    if n_ctrl != n:
        raise ClosedLoopError("the controllers' models must have the plants' number of casters")
    period = 1.0 / control_rate
    ticks = round(t_end * control_rate) + 1
    t = np.arange(ticks) / control_rate
    hold = period if hold_compensation else 0.0
    ref_pos, ref_vel, ref_acc = _references(trajectories, t, hold)
    nx = 6 + 3 * n
    if x0 is None:
        xs = np.zeros((nv, nx))
        starts: dict[tuple[int, int], np.ndarray] = {}  # by (trajectory, plant) object: fleets repeat them
        for v, traj in enumerate(trajectories):
            plant = plants[v if len(plants) > 1 else 0]
            key = (id(traj), id(plant))
            if key not in starts:
                ref0 = traj.sample(0.0)
                hint = traj.sample(min(traj.duration, 0.5)).velocity
                alpha = aligned_headings(AsocModel(plant, plant_variant), ref0.position, ref0.velocity, hint)
                starts[key] = np.concatenate((ref0.position, ref0.velocity, alpha))
            xs[v, 0 : 6 + n] = starts[key]
    else:
        xs = np.array(x0, dtype=float, order="C")
        if xs.shape != (nv, nx):
            raise ClosedLoopError(f"x0 must have shape ({nv}, {nx}), got {xs.shape}")
    limits = _per_vehicle("torque_limit", torque_limit, nv, 0)
    if not (limits > 0.0).all():
        raise ClosedLoopError("torque_limit [N m] must be > 0 (math.inf: none)")
    log_x = np.empty((nv, ticks if log else 0, nx))
    log_tau = np.empty((nv, ticks if log else 0, 2 * n))
    out = [np.zeros(nv, dtype=np.int64), np.zeros(nv), np.zeros(nv), np.zeros(nv)]
    _loop_kernels.closed_loop_batch(
        xs, plant_prm, plant_pts, plant_variant == "exact", ctrl_prm, ctrl_pts, controller_variant == "exact",
        _per_vehicle("kp", kp, nv, 3), _per_vehicle("kd", kd, nv, 3), limits,
        _per_vehicle("yaw_weight", yaw_weight, nv, 0), _CODES[torque_distribution], hold,
        ref_pos, ref_vel, ref_acc, 1.0 / physics_rate, round(sub), log_x, log_tau, *out,
    )
    return BatchRun(
        t=t, final_state=xs, saturation_count=out[0], sum_sq_position_error=out[1], max_position_error=out[2],
        peak_torque=out[3], state=log_x if log else None, tau=log_tau if log else None,
    )
