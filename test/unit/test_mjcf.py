"""The generated MuJoCo vehicle: it compiles, has the parameters' masses and names, and moves like our model.

``mujoco`` is a test and benchmark dependency (requirements.txt): it is imported at the
top so that these tests fail, and are not skipped, where it is missing.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from asoc_ugv_sim import interface
from asoc_ugv_sim.mjcf import BODY_JOINTS, MjcfError, actuator_names, vehicle_mjcf
from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import VehicleParams

DT = 1e-3  # [s]


def three_casters() -> VehicleParams:
    """Table II casters on three unequal mounts: equal forward torques also turn the body."""
    return dataclasses.replace(
        VehicleParams.table2(), caster_mount_radius=(0.30, 0.42, 0.36), caster_mount_angle=(0.2, 2.3, 4.0)
    )


def six_casters() -> VehicleParams:
    """Another vehicle altogether: six unequal mounts, L_S / (2 L_O) != 1, k != 1."""
    return VehicleParams(
        chassis_mass=12.0,
        chassis_inertia=0.9,
        caster_mass=3.0,
        caster_inertia=0.05,
        caster_com_offset=0.02,
        wheel_split=0.2,
        caster_offset=0.07,
        wheel_radius=0.06,
        wheel_inertia=0.0008,
        gear_ratio=4.0,
        caster_mount_radius=(0.5, 0.45, 0.55, 0.5, 0.4, 0.6),
        caster_mount_angle=(0.0, 0.9, 2.1, 3.0, 4.2, 5.3),
    )


VEHICLES = {"table2": VehicleParams.table2, "three": three_casters, "six": six_casters}


@pytest.fixture(params=sorted(VEHICLES))
def params(request: pytest.FixtureRequest) -> VehicleParams:
    return VEHICLES[request.param]()


def compile_model(params: VehicleParams, **options: float | None) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(vehicle_mjcf(params, **options))


def dof(model: mujoco.MjModel, joint: str) -> int:
    return int(model.jnt_dofadr[model.joint(joint).id])


def our_state(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> np.ndarray:
    """Our state (6 + 3n,) from MuJoCo's: alpha_i = phi + swivel_i (both hinges about +z)."""

    def q(joint: str) -> float:
        return float(data.qpos[model.jnt_qposadr[model.joint(joint).id]])

    x, y, _, phi = (q(j) for j in BODY_JOINTS)
    velocity = [float(data.qvel[dof(model, j)]) for j in (BODY_JOINTS[0], BODY_JOINTS[1], BODY_JOINTS[3])]
    alpha = [phi + q(j) for j in interface.swivel_joint_names(n)]
    wheels = [q(j) for j in interface.wheel_joint_names(n)]
    return np.array([x, y, phi, *velocity, *alpha, *wheels])


def test_compiles_with_the_parameters_masses_and_inertias(params: VehicleParams) -> None:
    model = compile_model(params)
    n = params.n_casters
    assert model.nq == model.nv == 4 + 3 * n
    assert math.isclose(float(model.body_mass.sum()), params.total_mass, rel_tol=1e-12)
    chassis = model.body(interface.BASE_FRAME).id
    assert model.body_mass[chassis] == pytest.approx(params.chassis_mass, rel=1e-12)
    assert model.body_inertia[chassis][2] == pytest.approx(params.chassis_inertia, rel=1e-9)
    # Joint-space mass matrix at rest, casters along the body's x axis: the caster assembly about its
    # swivel axis is J_C + m (L_O - b)^2 (its c.o.m. is L_O - b behind it), a wheel about its axle j_W,
    # and a slide carries the whole vehicle.
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    assert mass[dof(model, "x"), dof(model, "x")] == pytest.approx(params.total_mass, rel=1e-12)
    swivel = params.caster_inertia + params.caster_mass * (params.caster_offset - params.caster_com_offset) ** 2
    for joint in interface.swivel_joint_names(n):
        assert mass[dof(model, joint), dof(model, joint)] == pytest.approx(swivel, rel=1e-9)
    for joint in interface.wheel_joint_names(n):
        assert mass[dof(model, joint), dof(model, joint)] == pytest.approx(params.wheel_inertia, rel=1e-9)


def test_joint_and_actuator_names_and_order(params: VehicleParams) -> None:
    model = compile_model(params)
    n = params.n_casters
    joints = [model.joint(j).name for j in range(model.njnt)]
    per_caster = [
        [interface.swivel_joint_names(n)[i], *interface.wheel_joint_names(n)[2 * i : 2 * i + 2]] for i in range(n)
    ]
    assert joints == [*BODY_JOINTS, *(name for names in per_caster for name in names)]
    assert model.nu == 2 * n
    assert [model.actuator(a).name for a in range(model.nu)] == actuator_names(n)
    driven = [model.joint(model.actuator_trnid[a][0]).name for a in range(model.nu)]
    assert driven == interface.wheel_joint_names(n)  # the torque order: right, left of caster 0, then 1, ...
    np.testing.assert_array_equal(model.actuator_gear[:, 0], params.gear_ratio)


def test_contact_settings() -> None:
    model = compile_model(VehicleParams.table2())
    assert model.opt.timestep == DT
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert (model.opt.impratio, model.opt.noslip_iterations) == (10.0, 10)
    spheres = model.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE
    assert spheres.sum() == 8
    contact = spheres | (model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
    np.testing.assert_array_equal(model.geom_friction[contact, 0], 5.0)
    np.testing.assert_array_equal(model.geom_solref[contact], [[0.002, 1.0]] * int(contact.sum()))
    np.testing.assert_allclose(model.geom_solimp[contact, :3], [[0.95, 0.99, 0.001]] * int(contact.sum()))
    np.testing.assert_array_equal(model.geom_size[spheres, 0], 0.08)
    # The other geoms are drawings only.
    assert not (model.geom_contype[~contact] | model.geom_conaffinity[~contact]).any()
    # timeconst=None: solref's time constant follows dt (2 dt).
    scaled = compile_model(VehicleParams.table2(), dt=2e-4, timeconst=None)
    assert scaled.opt.timestep == 2e-4
    np.testing.assert_allclose(scaled.geom_solref[contact, 0], 4e-4)


#: Wheel torques [N m] per caster (right, left): equal ones drive forward; unequal ones also swivel.
TORQUES = {"forward": (0.5, 0.5), "steer": (0.6, 0.4)}


@pytest.mark.parametrize("torques", sorted(TORQUES))
def test_open_loop_run_agrees_with_our_model(params: VehicleParams, torques: str) -> None:
    """0.5 s of constant forward torques from rest, casters along +x, on both engines.

    The bound is MuJoCo's soft-contact creep, not our error (RK4 at 1 ms is exact to ~1e-10 mm
    here): a soft contact transmits the traction force only while the wheel slips a little
    against the floor, about 1 mm/s at these loads, so MuJoCo falls behind by a fraction of a
    millimetre in 0.5 s (measured 0.35 mm on Table II and the three-caster vehicle, 0.8 mm on
    the six-caster one, which travels twice as far; swivel angles within 1.1 mrad). The creep
    scales with dt and solref's time constant (docs/benchmarks.md); 3 mm leaves room for other
    MuJoCo versions without letting a wrong mass, lever arm, wheel side or sign pass (each of
    those changes the 0.17-0.38 m travel or the 0.2-0.45 rad swivel by far more).
    """
    model = compile_model(params)
    n = params.n_casters
    data = mujoco.MjData(model)
    for _ in range(100):  # settle on the wheels (the contacts take up the weight), then start from rest
        mujoco.mj_step(model, data)
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    x = our_state(model, data, n)
    np.testing.assert_allclose(x[2:], 0.0, atol=1e-9)  # casters still along +x, no wheel turned
    tau = np.tile(TORQUES[torques], n) / params.gear_ratio  # motor torques: k tau at the wheels
    data.ctrl[:] = tau
    steps = 500
    for _ in range(steps):
        mujoco.mj_step(model, data)
    ours = AsocModel(params, "exact")
    ours.step(x, tau, DT, steps)
    theirs = our_state(model, data, n)
    pose, velocity, alpha, wheels = ours.split(x)
    pose_mj, velocity_mj, alpha_mj, wheels_mj = ours.split(theirs)
    assert pose[0] > 0.15  # it did drive: 0.17 m to 0.38 m
    assert math.hypot(*(pose_mj[:2] - pose[:2])) < 3e-3  # [m]
    assert abs(pose_mj[2] - pose[2]) < 1e-3  # [rad]
    np.testing.assert_allclose(alpha_mj, alpha, atol=3e-3)  # [rad]
    np.testing.assert_allclose(velocity_mj, velocity, atol=2e-3)  # [m/s, m/s, rad/s]
    np.testing.assert_allclose(wheels_mj, wheels, atol=3e-3 / params.wheel_radius)  # [rad], the same creep


def test_bad_options_and_parameters_are_named_errors() -> None:
    table2 = VehicleParams.table2()
    with pytest.raises(MjcfError, match="dt"):
        vehicle_mjcf(table2, dt=0.0)
    with pytest.raises(MjcfError, match="wheel_mass"):
        vehicle_mjcf(table2, wheel_mass=4.0)  # two wheels heavier than the caster
    with pytest.raises(MjcfError, match="wheel_inertia"):
        vehicle_mjcf(dataclasses.replace(table2, wheel_inertia=0.0))
    with pytest.raises(MjcfError, match="caster_inertia"):
        vehicle_mjcf(dataclasses.replace(table2, caster_inertia=1e-4))


def test_writing_the_model_does_not_import_mujoco() -> None:
    code = (
        "import sys\n"
        "from asoc_ugv_sim import VehicleParams\n"
        "from asoc_ugv_sim.mjcf import vehicle_mjcf\n"
        "vehicle_mjcf(VehicleParams.table2())\n"
        "print('mujoco' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "False"
