"""Torque distributions: the torque map of eq. (24), min-norm, bounded (against scipy on random problems)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog, lsq_linear, minimize

from asoc_ugv_control import _alloc_kernels
from asoc_ugv_control.controllers import ControllerError, InverseDynamicsController
from asoc_ugv_control.distribution import DISTRIBUTIONS, bounded_torques, distribute, min_norm_torques
from asoc_ugv_control.trajectory import Reference
from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import VehicleParams

PARAMS = VehicleParams.table2()


def _state(model: AsocModel, rng: np.random.Generator, speed: float = 1.0) -> np.ndarray:
    return model.initial_state(
        pose=(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)),
        velocity=speed * rng.normal(size=3),
        caster_headings=rng.uniform(-math.pi, math.pi, model.n),
    )


@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_torque_map_is_the_affine_forward_dynamics(variant: str) -> None:
    model = AsocModel(PARAMS, variant)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = _state(model, rng, speed=2.0)
        amat, c = model.torque_map(x)
        assert amat.shape == (3, 8)
        np.testing.assert_array_equal(c, model.forward_dynamics(x, np.zeros(8)))  # same operations, bit for bit
        for _ in range(3):
            tau = rng.normal(0.0, 2.0, 8)
            np.testing.assert_allclose(amat @ tau + c, model.forward_dynamics(x, tau), rtol=0, atol=1e-12)
        # columns against central finite differences of forward dynamics (exact: the map is affine)
        h = 1e-3
        for j in range(8):
            e = np.zeros(8)
            e[j] = h
            fd = (model.forward_dynamics(x, e) - model.forward_dynamics(x, -e)) / (2 * h)
            np.testing.assert_allclose(amat[:, j], fd, rtol=0, atol=1e-10)


def test_min_norm_equals_lstsq_and_pinv() -> None:
    model = AsocModel(PARAMS, "exact")
    rng = np.random.default_rng(2)
    for _ in range(50):
        x = _state(model, rng)
        amat, c = model.torque_map(x)
        rhs = rng.normal(0, 3, 3) - c
        tau = min_norm_torques(amat, rhs)
        np.testing.assert_allclose(tau, np.linalg.lstsq(amat, rhs, rcond=None)[0], rtol=0, atol=1e-11)
        np.testing.assert_allclose(tau, np.linalg.pinv(amat) @ rhs, rtol=0, atol=1e-11)


@pytest.mark.parametrize("variant", ["exact", "paper"])
def test_each_distribution_gives_the_commanded_acceleration(variant: str) -> None:
    model = AsocModel(PARAMS, variant)
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(40):
        x = _state(model, rng, speed=1.5)
        a = rng.normal(0, 2, 3)
        paper, _ = distribute(model, x, a, "paper")
        mn, _ = distribute(model, x, a, "min_norm")
        np.testing.assert_allclose(model.forward_dynamics(x, paper), a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(model.forward_dynamics(x, mn), a, rtol=0, atol=1e-9)
        assert np.linalg.norm(mn) <= np.linalg.norm(paper) * (1 + 1e-12)
        ratios.append(np.linalg.norm(paper) / np.linalg.norm(mn))
        # bounded with a limit that binds but leaves the demand reachable: still exact
        limit = 0.8 * np.abs(mn).max()
        feasible = linprog(np.zeros(8), A_eq=model.torque_map(x)[0], b_eq=a - model.torque_map(x)[1],
                           bounds=[(-limit, limit)] * 8, method="highs").status == 0
        bd, held = distribute(model, x, a, "bounded", limit=limit)
        assert np.abs(bd).max() <= limit
        if feasible:
            assert held > 0
            np.testing.assert_allclose(model.forward_dynamics(x, bd), a, rtol=0, atol=1e-9)
    assert np.median(ratios) > 1.05  # the paper's split is not the smallest


def test_bounded_equals_min_norm_when_the_limit_is_slack() -> None:
    model = AsocModel(PARAMS, "exact")
    rng = np.random.default_rng(4)
    for _ in range(30):
        x = _state(model, rng)
        a = rng.normal(0, 2, 3)
        mn, _ = distribute(model, x, a, "min_norm")
        bd, held = distribute(model, x, a, "bounded", limit=np.abs(mn).max() * 1.0001)
        np.testing.assert_array_equal(bd, mn)
        assert held == 0
        unbounded, _ = distribute(model, x, a, "bounded")
        np.testing.assert_array_equal(unbounded, mn)


def _qp_reference(amat: np.ndarray, rhs: np.ndarray, limit: float) -> np.ndarray:
    """The equality-constrained QP by scipy's SLSQP: min |tau|^2 / 2, A tau = rhs, box."""
    res = minimize(
        lambda t: 0.5 * t @ t, np.clip(np.linalg.pinv(amat) @ rhs, -limit, limit), jac=lambda t: t,
        constraints=[{"type": "eq", "fun": lambda t: amat @ t - rhs, "jac": lambda _t: amat}],
        bounds=[(-limit, limit)] * amat.shape[1], method="SLSQP", options={"ftol": 1e-15, "maxiter": 500},
    )
    return res.x


def _penalty_reference(amat: np.ndarray, rhs: np.ndarray, limit: float, yaw_weight: float) -> np.ndarray:
    """The documented degraded problem as a bounded least squares, by scipy's BVLS."""
    eps = _alloc_kernels.PENALTY * np.trace(amat @ amat.T) / 3.0
    w = np.diag([1.0, 1.0, yaw_weight])
    m = amat.shape[1]
    stacked = np.vstack([w @ amat / math.sqrt(eps), np.eye(m)])
    target = np.concatenate([w @ rhs / math.sqrt(eps), np.zeros(m)])
    return lsq_linear(stacked, target, bounds=(-limit, limit), method="bvls", tol=1e-15).x


def test_bounded_matches_scipy_on_random_problems() -> None:
    # feasible demands against the exact QP (SLSQP), unreachable ones against the degraded problem (BVLS)
    model = AsocModel(PARAMS, "exact")
    rng = np.random.default_rng(5)
    counts = {True: 0, False: 0}
    for _ in range(200):
        x = _state(model, rng)
        amat, c = model.torque_map(x)
        rhs = rng.normal(0, 3, 3) - c
        limit = rng.uniform(0.2, 3.0)
        yaw_weight = float(rng.choice([0.3, 1.0, 3.0]))
        tau, _ = bounded_torques(amat, rhs, limit, yaw_weight)
        assert np.abs(tau).max() <= limit
        feasible = linprog(np.zeros(8), A_eq=amat, b_eq=rhs, bounds=[(-limit, limit)] * 8, method="highs").status == 0
        counts[feasible] += 1
        ref = _qp_reference(amat, rhs, limit) if feasible else _penalty_reference(amat, rhs, limit, yaw_weight)
        np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-7)
    assert min(counts.values()) > 30  # both kinds were exercised


def test_unreachable_demand_follows_the_documented_priority() -> None:
    # A yaw acceleration that the limit allows alone, with a linear one far out of reach: a large
    # yaw_weight keeps the yaw acceleration; the achieved acceleration minimises |W (Xddot - a)|.
    model = AsocModel(PARAMS, "exact")
    x = model.initial_state(caster_headings=0.3)
    amat, c = model.torque_map(x)
    limit = 1.0
    a = np.array([20.0, -5.0, 1.5])
    achieved = {}
    for weight in (0.01, 1.0, 100.0):
        tau, held = bounded_torques(amat, a - c, limit, weight)
        assert held > 0
        assert np.abs(tau).max() <= limit
        achieved[weight] = amat @ tau + c
        w = np.array([1.0, 1.0, weight])
        # no box-feasible torque does better in the weighted residual (clipped alternatives, random ones)
        best = np.linalg.norm(w * (achieved[weight] - a))
        rng = np.random.default_rng(6)
        for cand in [np.clip(np.linalg.pinv(amat) @ (a - c), -limit, limit), *rng.uniform(-limit, limit, (500, 8))]:
            assert best <= np.linalg.norm(w * (amat @ cand + c - a)) + 1e-9
    assert abs(achieved[100.0][2] - a[2]) < 1e-3  # the heading first
    assert abs(achieved[0.01][2] - a[2]) > abs(achieved[100.0][2] - a[2])
    # the linear acceleration points the way demanded (within the reachable set)
    lin = achieved[100.0][:2]
    assert float(lin @ a[:2]) / (np.linalg.norm(lin) * np.linalg.norm(a[:2])) > 0.9


def test_controller_distribution_parameter() -> None:
    model = AsocModel(PARAMS, "exact")
    rng = np.random.default_rng(7)
    x = _state(model, rng)
    _, omega = model.caster_rates(x)
    ref = Reference(x[0:3] + 0.1, x[3:6] - 0.2, np.array([0.5, -0.3, 0.2]))
    taus = {}
    for dist in DISTRIBUTIONS:
        ctrl = InverseDynamicsController(model, torque_distribution=dist, torque_limit=0.5)
        taus[dist] = ctrl.compute(x[0:3], x[3:6], x[6:10], omega, ref)
        assert np.abs(taus[dist]).max() <= 0.5
    paper = InverseDynamicsController(model, torque_limit=0.5).compute(x[0:3], x[3:6], x[6:10], omega, ref)
    np.testing.assert_array_equal(taus["paper"], paper)  # the default is the paper's
    with pytest.raises(ControllerError, match="torque_distribution"):
        InverseDynamicsController(model, torque_distribution="fastest")  # type: ignore[arg-type]
    with pytest.raises(ControllerError, match="yaw_weight"):
        InverseDynamicsController(model, torque_distribution="bounded", yaw_weight=0.0)


def test_bounded_controller_counts_torques_at_the_limit() -> None:
    model = AsocModel(PARAMS, "exact")
    x = model.initial_state(caster_headings=0.0)
    _, omega = model.caster_rates(x)
    ctrl = InverseDynamicsController(model, torque_distribution="bounded", torque_limit=0.2)
    ref = Reference(np.array([-1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))  # 3 m/s^2 ahead: out of reach
    tau = ctrl.compute(x[0:3], x[3:6], x[6:10], omega, ref)
    np.testing.assert_allclose(np.abs(tau), 0.2)
    assert ctrl.saturation_count == 8
