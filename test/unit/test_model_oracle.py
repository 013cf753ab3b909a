"""An independent oracle for the vehicle's dynamics: maximal coordinates and Lagrange multipliers.

Nothing here reuses the model's maths (no G, E, H_i, N, g_i): the vehicle is written
down from scratch as rigid bodies, with every coordinate kept and the no-slip
conditions imposed as constraints.

Coordinates (3 + 3n)::

    q = [X, Y, phi, alpha_1..alpha_n, theta_1r, theta_1l, ..., theta_nr, theta_nl]

Geometry (docs/model.md, "Symbols and geometry"): caster i swivels about ``C_i = (X, Y) + R(phi) p_i``; its
heading ``alpha_i`` is absolute, ``c1 = (cos a, sin a)``, ``c2 = (-sin a, cos a)``; the
axle centre is ``A_i = C_i - L_O c1``, the right wheel at ``A_i - (L_S/2) c2``, the left
at ``A_i + (L_S/2) c2``; the caster's c.o.m. (mass m, wheels included) is ``b`` ahead of
the axle: ``P_i = C_i - (L_O - b) c1``.

Kinetic energy, ``T = 1/2 qd^T M(q) qd``::

    T = 1/2 m_u (Xd^2 + Yd^2) + 1/2 J phid^2
        + sum_i [ 1/2 m |Pdot_i|^2 + 1/2 J_C alphad_i^2 + 1/2 j_W (thetad_ir^2 + thetad_il^2) ]

(the wheel's inertia about the vertical is part of J_C; its spin axis is horizontal and
principal, so spin and yaw do not couple in T).

Constraints, 3 per caster, linear in qd (``A(q) qd = 0``):

* the axle does not slide sideways: ``c2 . Adot_i = c2 . Cdot_i - L_O alphad_i = 0``
* each wheel rolls: ``c1 . (wheel centre velocity) = r thetad``, i.e.
  ``c1 . Cdot_i + (L_S/2) alphad_i - r thetad_ir = 0`` and
  ``c1 . Cdot_i - (L_S/2) alphad_i - r thetad_il = 0``.

Lagrange-d'Alembert with multipliers: ``M qdd + C(q, qd) = Q + A^T lambda`` and the
differentiated constraints ``A qdd + Adot qd = 0``, solved together as one linear
(KKT) system. ``Q`` holds the motor torques ``k tau`` on the wheel coordinates (the
reaction on the caster is about the horizontal axle and does no planar work).
``C = Mdot qd - 1/2 d(qd^T M qd)/dq`` is derived analytically below (each caster's
c.o.m. contributes ``m Jp^T (Jpdot qd)``) and checked against central finite
differences of ``M(q)`` in :func:`test_oracle_coriolis_matches_lagrangian_finite_differences`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from vehicles import random_params

from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import VehicleParams

# Agreement bound, oracle vs model. Both compute the same exact-arithmetic quantity in
# float64; they differ only by rounding, amplified by the condition of the systems they
# solve (the KKT matrix here, condition ~1e4-1e6 with masses of kg and j_W of 1e-3 kg m^2
# next to unit constraint rows; the 3x3 adjugate solve in the model). eps * cond is then
# 1e-12..1e-10; 1e-9 leaves margin for that without hiding a modelling error, which shows
# at the 1e-2..1e0 level (see the paper variant below).
REL_TOL = 1e-9


@dataclass(frozen=True)
class Vehicle:
    """The physical constants, read once from VehicleParams (plain floats, no model code)."""

    m_u: float
    J: float
    m: float
    J_C: float
    b: float
    L_S: float
    L_O: float
    r: float
    j_W: float  # noqa: N815 (the paper's name)
    k: float
    p: np.ndarray  # (n, 2) mounting points in the body frame

    @classmethod
    def of(cls, params: VehicleParams) -> Vehicle:
        radius = np.asarray(params.caster_mount_radius)
        angle = np.asarray(params.caster_mount_angle)
        return cls(
            m_u=params.chassis_mass,
            J=params.chassis_inertia,
            m=params.caster_mass,
            J_C=params.caster_inertia,
            b=params.caster_com_offset,
            L_S=params.wheel_split,
            L_O=params.caster_offset,
            r=params.wheel_radius,
            j_W=params.wheel_inertia,
            k=params.gear_ratio,
            p=np.column_stack((radius * np.cos(angle), radius * np.sin(angle))),
        )

    @property
    def n(self) -> int:
        return self.p.shape[0]

    @property
    def size(self) -> int:
        return 3 + 3 * self.n

    # indices into q
    def ia(self, i: int) -> int:
        return 3 + i

    def ir(self, i: int) -> int:
        return 3 + self.n + 2 * i

    def il(self, i: int) -> int:
        return 3 + self.n + 2 * i + 1


def rot(phi: float) -> np.ndarray:
    return np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])


def rot_d(phi: float) -> np.ndarray:
    """dR/dphi."""
    return np.array([[-np.sin(phi), -np.cos(phi)], [np.cos(phi), -np.sin(phi)]])


def c1c2(alpha: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([np.cos(alpha), np.sin(alpha)]), np.array([-np.sin(alpha), np.cos(alpha)])


def com_jacobian(v: Vehicle, q: np.ndarray, i: int) -> np.ndarray:
    """Jp (2, 3 + 3n): d P_i / d q for the caster's c.o.m. P_i = (X, Y) + R(phi) p_i - (L_O - b) c1."""
    jp = np.zeros((2, v.size))
    jp[:, 0] = (1.0, 0.0)
    jp[:, 1] = (0.0, 1.0)
    jp[:, 2] = rot_d(q[2]) @ v.p[i]
    _, c2 = c1c2(q[v.ia(i)])
    jp[:, v.ia(i)] = -(v.L_O - v.b) * c2  # d c1 / d alpha = c2
    return jp


def mass_matrix(v: Vehicle, q: np.ndarray) -> np.ndarray:
    """M(q), (3 + 3n) square: T = 1/2 qd^T M qd."""
    mm = np.zeros((v.size, v.size))
    mm[0, 0] = mm[1, 1] = v.m_u
    mm[2, 2] = v.J
    for i in range(v.n):
        jp = com_jacobian(v, q, i)
        mm += v.m * jp.T @ jp
        mm[v.ia(i), v.ia(i)] += v.J_C
        mm[v.ir(i), v.ir(i)] += v.j_W
        mm[v.il(i), v.il(i)] += v.j_W
    return mm


def coriolis(v: Vehicle, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, qd) = Mdot qd - 1/2 grad_q(qd^T M qd), analytically.

    Only the casters' c.o.m. terms depend on q. For a point mass at P(q),
    d/dt dT/dqd - dT/dq = m Jp^T Pddot, and Pddot = Jp qdd + Jpdot qd with
    Jpdot qd = d^2P/dt^2 at qdd = 0 = R''(phi) p phid^2 - (L_O - b) (d^2 c1/dt^2 at alphadd = 0)
             = -R(phi) p phid^2 + (L_O - b) alphad^2 c1.
    """
    out = np.zeros(v.size)
    phid = qd[2]
    for i in range(v.n):
        ad = qd[v.ia(i)]
        c1, _ = c1c2(q[v.ia(i)])
        jp = com_jacobian(v, q, i)
        jpdot_qd = -rot(q[2]) @ v.p[i] * phid**2 + (v.L_O - v.b) * ad**2 * c1
        out += v.m * jp.T @ jpdot_qd
    return out


def constraints(v: Vehicle, q: np.ndarray) -> np.ndarray:
    """A(q) (3n, 3 + 3n): the no-slip and rolling conditions A qd = 0."""
    a = np.zeros((3 * v.n, v.size))
    half = 0.5 * v.L_S
    for i in range(v.n):
        c1, c2 = c1c2(q[v.ia(i)])
        dc_dphi = rot_d(q[2]) @ v.p[i]  # Cdot_i = (Xd, Yd) + dc_dphi * phid
        lateral, right, left = 3 * i, 3 * i + 1, 3 * i + 2
        a[lateral, 0:2] = c2
        a[lateral, 2] = c2 @ dc_dphi
        a[lateral, v.ia(i)] = -v.L_O
        for row, sign, wheel in ((right, 1.0, v.ir(i)), (left, -1.0, v.il(i))):
            a[row, 0:2] = c1
            a[row, 2] = c1 @ dc_dphi
            a[row, v.ia(i)] = sign * half
            a[row, wheel] = -v.r
    return a


def constraints_dot_qd(v: Vehicle, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Adot qd, analytically: only c1, c2 (through alpha) and R'(phi) change.

    d/dt(c2 . Cdot) at qdd = 0 = -alphad c1 . Cdot + c2 . R'' p phid^2 = -alphad c1 . Cdot - phid^2 c2 . R p
    d/dt(c1 . Cdot) at qdd = 0 =  alphad c2 . Cdot - phid^2 c1 . R p
    """
    out = np.zeros(3 * v.n)
    phid = qd[2]
    for i in range(v.n):
        ad = qd[v.ia(i)]
        c1, c2 = c1c2(q[v.ia(i)])
        rp = rot(q[2]) @ v.p[i]
        cdot = qd[0:2] + rot_d(q[2]) @ v.p[i] * phid
        out[3 * i] = -ad * (c1 @ cdot) - phid**2 * (c2 @ rp)
        out[3 * i + 1] = out[3 * i + 2] = ad * (c2 @ cdot) - phid**2 * (c1 @ rp)
    return out


def generalized_forces(v: Vehicle, tau: np.ndarray) -> np.ndarray:
    out = np.zeros(v.size)
    for i in range(v.n):
        out[v.ir(i)] = v.k * tau[2 * i]
        out[v.il(i)] = v.k * tau[2 * i + 1]
    return out


def consistent_velocity(v: Vehicle, q: np.ndarray, body_velocity: np.ndarray) -> np.ndarray:
    """The qd with the given body velocity (Xd, Yd, phid) that satisfies A(q) qd = 0."""
    a = constraints(v, q)
    qd = np.zeros(v.size)
    qd[0:3] = body_velocity
    qd[3:] = np.linalg.solve(a[:, 3:], -a[:, 0:3] @ body_velocity)
    return qd


def oracle_accelerations(v: Vehicle, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, float]:
    """The accelerations qdd (3 + 3n,) from the KKT system, and the condition number of that system."""
    mm = mass_matrix(v, q)
    a = constraints(v, q)
    nc = a.shape[0]
    kkt = np.zeros((v.size + nc, v.size + nc))
    kkt[: v.size, : v.size] = mm
    kkt[: v.size, v.size :] = a.T
    kkt[v.size :, : v.size] = a
    rhs = np.concatenate((generalized_forces(v, tau) - coriolis(v, q, qd), -constraints_dot_qd(v, q, qd)))
    sol = np.linalg.solve(kkt, rhs)
    return sol[: v.size], float(np.linalg.cond(kkt))


# -- random vehicles and states ------------------------------------------------------------


def random_state(rng: np.random.Generator, v: Vehicle, speed: float, yaw_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd): random pose, caster headings and wheel angles; body speed ``speed`` [m/s]."""
    q = np.concatenate((rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi, 1 + v.n), rng.uniform(-9, 9, 2 * v.n)))
    heading = rng.uniform(-np.pi, np.pi)
    body_velocity = np.array([speed * np.cos(heading), speed * np.sin(heading), yaw_rate * rng.uniform(-1, 1)])
    return q, consistent_velocity(v, q, body_velocity)


def model_state(v: Vehicle, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """The model's state layout: X, Y, phi, Xd, Yd, phid, alpha_1..n, theta_1r, theta_1l, ..."""
    return np.concatenate((q[0:3], qd[0:3], q[3:]))


def scaled_error(v: Vehicle, got: np.ndarray, want: np.ndarray) -> float:
    """|got - want| / |want| with the yaw row in m/s^2 (times the mean mount radius)."""
    scale = np.array([1.0, 1.0, float(np.mean(np.hypot(v.p[:, 0], v.p[:, 1])))])
    return float(np.linalg.norm((got - want) * scale) / np.linalg.norm(want * scale))


# -- the oracle checks itself --------------------------------------------------------------


def test_oracle_coriolis_matches_lagrangian_finite_differences() -> None:
    # C = Mdot qd - 1/2 d(qd^T M qd)/dq with dM/dq_l by central differences (step h):
    # truncation ~ h^2 |M'''| / 6 ~ 1e-10 |M| and rounding ~ eps |M| / h ~ 1e-11 |M|, so
    # the analytic C must match to ~1e-8 of its size; a sign error in a term would not.
    rng = np.random.default_rng(7)
    h = 1e-5
    for n in (2, 3, 4, 6):
        v = Vehicle.of(random_params(rng, n))
        q, qd = random_state(rng, v, speed=3.0, yaw_rate=2.0)
        dm = np.empty((v.size, v.size, v.size))
        for ell in range(v.size):
            e = np.zeros(v.size)
            e[ell] = h
            dm[ell] = (mass_matrix(v, q + e) - mass_matrix(v, q - e)) / (2 * h)
        mdot = np.tensordot(qd, dm, axes=1)
        grad = np.array([qd @ dm[ell] @ qd for ell in range(v.size)])
        c_fd = mdot @ qd - 0.5 * grad
        c = coriolis(v, q, qd)
        assert np.linalg.norm(c - c_fd) <= 1e-8 * np.linalg.norm(c), (n, c, c_fd)
        # and Adot qd against the derivative of A along qd (unit step along qd/|qd|, so that
        # the step in alpha is h and not h * alpha_dot ~ 20 h)
        speed = float(np.linalg.norm(qd))
        u = qd / speed
        adot_fd = (constraints(v, q + h * u) - constraints(v, q - h * u)) / (2 * h) @ qd * speed
        adot = constraints_dot_qd(v, q, qd)
        assert np.linalg.norm(adot - adot_fd) <= 1e-8 * np.linalg.norm(adot), n


def test_oracle_velocity_and_acceleration_satisfy_the_constraints() -> None:
    # The KKT solution must keep A qd = 0 satisfied to second order: A qdd + Adot qd = 0,
    # and the solved wheel rates must reproduce the rolling relation for each wheel.
    rng = np.random.default_rng(11)
    v = Vehicle.of(random_params(rng, 3))
    q, qd = random_state(rng, v, speed=3.0, yaw_rate=2.0)
    qdd, _ = oracle_accelerations(v, q, qd, rng.normal(0, 2, 2 * v.n))
    a = constraints(v, q)
    assert np.abs(a @ qd).max() < 1e-12
    assert np.abs(a @ qdd + constraints_dot_qd(v, q, qd)).max() < 1e-9 * np.abs(qdd).max()


def test_oracle_pure_translation_closed_form() -> None:
    # Casters aligned with the motion, equal wheel torques tau, symmetric mounting
    # (sum p_i = 0): the vehicle translates. Power balance: all of m_u + n m moves at v
    # and 2n wheels spin at v / r, so d/dt[1/2 (m_u + n m + 2 n j_W / r^2) v^2] = 2 n k tau v / r
    # gives a = 2 n k tau / r / (m_u + n m + 2 n j_W / r^2); for Table II and tau = 1 N m
    # a = 8 / 0.08 / (1.98 + 30.24 + 8 * 0.0027 / 0.0064) = 100 / 35.595 = 2.8094 m/s^2.
    params = VehicleParams.table2()
    v = Vehicle.of(params)
    heading = 0.7
    q = np.concatenate(([0.3, -0.2, 0.4], np.full(v.n, heading), np.zeros(2 * v.n)))
    qd = consistent_velocity(v, q, np.array([2.0 * np.cos(heading), 2.0 * np.sin(heading), 0.0]))
    qdd, _ = oracle_accelerations(v, q, qd, np.ones(2 * v.n))
    n, r = v.n, v.r
    a = 2 * n * v.k * 1.0 / r / (v.m_u + n * v.m + 2 * n * v.j_W / r**2)
    assert a == pytest.approx(100.0 / 35.595, rel=1e-12)
    np.testing.assert_allclose(qdd[0:3], [a * np.cos(heading), a * np.sin(heading), 0.0], atol=1e-12)
    np.testing.assert_allclose(qdd[3 : 3 + n], 0.0, atol=1e-12)  # casters keep their heading


# -- the model against the oracle ----------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_exact_model_matches_oracle(n: int) -> None:
    rng = np.random.default_rng(100 + n)
    worst = 0.0
    for trial in range(12):
        params = VehicleParams.table2() if (n == 4 and trial == 0) else random_params(rng, n)
        v = Vehicle.of(params)
        model = AsocModel(params, variant="exact")
        for speed, yaw_rate in ((0.0, 0.0), (0.5, 0.5), (3.0, 3.0)):
            q, qd = random_state(rng, v, speed, yaw_rate)
            tau = rng.normal(0.0, 2.0, 2 * n)
            qdd, cond = oracle_accelerations(v, q, qd, tau)
            assert cond < 1e8  # the bound REL_TOL assumes a well-posed KKT system
            x = model_state(v, q, qd)
            err = scaled_error(v, model.forward_dynamics(x, tau), qdd[0:3])
            worst = max(worst, err)
            # the model's kinematics: alpha_dot (2)-(3) and wheel speeds (1), (5)
            alpha_dot, omega = model.caster_rates(x)
            np.testing.assert_allclose(alpha_dot, qd[3 : 3 + n], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(omega, qd[3 + n :], rtol=1e-12, atol=1e-12)
            # the model's energy is the rigid-body energy 1/2 qd^T M qd
            assert model.kinetic_energy(x) == pytest.approx(0.5 * qd @ mass_matrix(v, q) @ qd, rel=1e-12, abs=1e-12)
    assert worst < REL_TOL, worst


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_paper_model_matches_oracle_only_without_swivel_rates(n: int) -> None:
    # The paper's model drops the caster's rotating-frame terms g_i, which vanish when
    # every caster's swivel rate alpha_dot_i is zero: with each caster aligned with the
    # velocity of its swivel point, the paper's model is exact too.
    rng = np.random.default_rng(200 + n)
    params = random_params(rng, n)
    v = Vehicle.of(params)
    paper = AsocModel(params, variant="paper")
    q, _ = random_state(rng, v, 0.0, 0.0)
    body_velocity = np.array([2.5, -1.0, 1.5])
    for i in range(n):
        cdot = body_velocity[0:2] + rot_d(q[2]) @ v.p[i] * body_velocity[2]
        q[v.ia(i)] = np.arctan2(cdot[1], cdot[0])
    qd = consistent_velocity(v, q, body_velocity)
    np.testing.assert_allclose(qd[3 : 3 + n], 0.0, atol=1e-12)
    tau = rng.normal(0.0, 2.0, 2 * n)
    qdd, _ = oracle_accelerations(v, q, qd, tau)
    assert scaled_error(v, paper.forward_dynamics(model_state(v, q, qd), tau), qdd[0:3]) < REL_TOL


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_paper_model_departs_from_oracle_at_speed(n: int) -> None:
    # At 3 m/s with misaligned casters the swivel rates are of order v / L_O ~ 20 rad/s
    # and m b alpha_dot^2 ~ 7.56 * 0.051 * 400 ~ 150 N per caster: of the order of the
    # inertial forces themselves. The paper's Xddot must then be off by far more than
    # REL_TOL; docs/model.md ("Two variants") gives a median of ~44 % on the Table II vehicle.
    rng = np.random.default_rng(300 + n)
    errors = []
    for _trial in range(20):
        params = VehicleParams.table2() if n == 4 else random_params(rng, n)
        v = Vehicle.of(params)
        paper = AsocModel(params, variant="paper")
        exact = AsocModel(params, variant="exact")
        q, qd = random_state(rng, v, speed=3.0, yaw_rate=0.0)
        tau = rng.normal(0.0, 2.0, 2 * n)
        qdd, _ = oracle_accelerations(v, q, qd, tau)
        x = model_state(v, q, qd)
        assert scaled_error(v, exact.forward_dynamics(x, tau), qdd[0:3]) < REL_TOL
        errors.append(scaled_error(v, paper.forward_dynamics(x, tau), qdd[0:3]))
    errors = np.asarray(errors)
    assert errors.min() > 1e3 * REL_TOL, errors
    assert np.median(errors) > 0.1, np.median(errors)


def test_paper_model_error_on_table2_is_of_the_reported_size() -> None:
    # docs/model.md ("Two variants"): a median of ~44 % in Xddot at 3 m/s with misaligned
    # casters, ~6 % at 0.5 m/s. Measured here on Table II over 300 states per speed (uniform
    # random caster headings and wheel torques tau ~ N(0, 2 N m)): ~44 % at 3 m/s, ~6 % at
    # 0.5 m/s. The dropped g_i grow with v^2 while the torque part of Xddot does not, so
    # the ratio grows with speed. (At zero torque it does not: both models are then
    # homogeneous of degree 2 in the velocity, and the ratio is ~45 % at any speed.)
    params = VehicleParams.table2()
    v = Vehicle.of(params)
    paper = AsocModel(params, variant="paper")
    rng = np.random.default_rng(5)
    medians = {}
    for speed in (0.5, 3.0):
        errors = []
        for _ in range(300):
            q, qd = random_state(rng, v, speed=speed, yaw_rate=0.0)
            tau = rng.normal(0.0, 2.0, 2 * v.n)
            qdd, _ = oracle_accelerations(v, q, qd, tau)
            errors.append(scaled_error(v, paper.forward_dynamics(model_state(v, q, qd), tau), qdd[0:3]))
        medians[speed] = float(np.median(errors))
    assert 0.25 < medians[3.0] < 0.7, medians
    assert 0.02 < medians[0.5] < 0.15, medians
