"""Our model against MuJoCo on the same vehicle: speed and accuracy, side by side.

Run: ``.venv/bin/python bench/bench_mujoco.py [--params FILE] [--xml PATH]`` (about 30 s;
``--quick`` for less).

The MuJoCo model is generated from the vehicle parameters by
``asoc_ugv_sim.mjcf.vehicle_mjcf`` (default: the Table II vehicle; ``--params FILE``
takes the ``vehicle`` block of a params YAML): the same vehicle with soft
wheel-ground contacts instead of rolling constraints (docs/model.md, "The MuJoCo
vehicle"). ``--xml PATH`` loads your own MJCF file instead; it must name its joints
as the generated one does (``x``, ``y``, ``phi``, ``caster{i}_swivel_joint``,
``caster{i}_{right,left}_wheel_joint``, one motor on each wheel joint) and model the
vehicle of ``--params``.

Speed (same run, same machine, so the ratios hold even when the machine is busy):

* single vehicle, one call per physics step from a Python loop: ``mj_step``
  against ``AsocModel.step(steps=1)`` (dt = 1e-3 s, the exact model, RK4);
* our compiled loop (``AsocModel.step`` with many steps per call);
* many vehicles: ``mujoco.rollout`` over 64 and 1000 copies (calling thread,
  and a pool of 1 and 2 threads) against ``AsocModel.step_batch`` over 1000.

Accuracy: the same open-loop torques (2 s, 200 Hz zero-order hold, up to about
3.8 N m, from rest with every caster along +x) on both. The reference is our
exact model with RK4 at dt = 1e-4 s; we report the error of our RK4 at
dt = 1e-3 s and of MuJoCo at dt = 1e-3 s down to 1e-4 s (solref time constant
2 dt, as the default 0.002 s is at 1e-3 s), and MuJoCo's sideways wheel creep.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from _common import Timing, print_header, time_call

from asoc_ugv_sim import AsocModel, ParameterError, VehicleParams, interface, load_vehicle_params
from asoc_ugv_sim.mjcf import BODY_JOINTS, MjcfError, vehicle_mjcf

try:
    import mujoco
    from mujoco import rollout
except ImportError as exc:  # the benchmark is about MuJoCo: without it there is nothing to measure
    sys.exit(f"bench_mujoco: cannot import mujoco ({exc}); it is pinned in requirements.txt")

DT = 1e-3  # [s], physics step of both engines
CONTROL_DT = 5e-3  # [s], the torque profile is held for 5 ms (200 Hz control)
DURATION = 2.0  # [s]
DEFAULT_TIMECONST = 0.002  # [s], contact solref time constant of the model at DT (= 2 DT)
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


class MjModelError(RuntimeError):
    """The MuJoCo model cannot be loaded or does not match the vehicle and our conventions."""


# -- the open-loop torque profile ----------------------------------------------------------------


def yaw_signs(params: VehicleParams) -> np.ndarray:
    """s_i (n,): the yaw moment of a forward (+x) force on caster i, scaled to at most 1 in size.

    A force along +x at p_i turns the body by ``-p_iy``; on Table II s = (0, -1, 0, +1).
    """
    p_y = params.mount_points[:, 1]
    return -p_y / np.abs(params.mount_points).max()


@dataclass(frozen=True)
class Profile:
    """Open-loop torques per caster i at time t [s], amplitudes [N m].

    ::

        drive_i = drive sin(pi t / 2) + yaw s_i sin(pi t)          (s_i from yaw_signs)
        diff_i  = steer sin(2 pi steer_hz t) + fight (-1)^i sin(2 pi t)
        tau_ir  = drive_i + diff_i,   tau_il = drive_i - diff_i

    ``drive`` pushes forward, ``yaw`` turns the body (forward force on the casters
    off the x axis), ``steer`` swivels all casters together, and ``fight`` swivels
    neighbouring casters against each other through the chassis: it loads the
    contacts without moving the vehicle much.
    """

    name: str
    drive: float
    yaw: float
    steer: float
    steer_hz: float
    fight: float

    def torques(self, params: VehicleParams, duration: float = DURATION, control_dt: float = CONTROL_DT) -> np.ndarray:
        """Torques (K, 2n) [N m], one row per tick (zero-order hold), our joint order (r, l of caster 0, 1, ...)."""
        n = params.n_casters
        yaw_sign = yaw_signs(params)
        ticks = round(duration / control_dt)
        tau = np.empty((ticks, 2 * n))
        for k in range(ticks):
            t = k * control_dt
            for i in range(n):
                drive = self.drive * math.sin(math.pi * t / 2.0) + self.yaw * yaw_sign[i] * math.sin(math.pi * t)
                diff = self.steer * math.sin(2.0 * math.pi * self.steer_hz * t) + self.fight * (-1.0) ** i * math.sin(
                    2.0 * math.pi * t
                )
                tau[k, 2 * i] = drive + diff  # right wheel
                tau[k, 2 * i + 1] = drive - diff  # left wheel
        return tau


#: On Table II: gentle, about 1.6 m, swivel rates below 2 rad/s; swivelling, about 3.7 m, swivel rates near 9 rad/s.
PROFILES = (
    Profile("gentle", drive=0.45, yaw=0.2, steer=0.1, steer_hz=0.5, fight=3.2),
    Profile("swivelling", drive=0.3, yaw=0.2, steer=2.0, steer_hz=1.0, fight=1.3),
)


# -- the MuJoCo side -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Source:
    """Where the MuJoCo model comes from: generated from ``params``, or the user's ``xml`` file."""

    params: VehicleParams
    xml: Path | None = None

    def __str__(self) -> str:
        if self.xml is not None:
            return f"{self.xml} (your MJCF file)"
        return f"generated by asoc_ugv_sim.mjcf.vehicle_mjcf, {self.params.n_casters} casters"

    def model(self, dt: float = DT, scale_solref: bool = True) -> mujoco.MjModel:
        """Compile the model at time step ``dt`` [s], contact solref time constant 2 dt if ``scale_solref``.

        Otherwise the time constant stays 0.002 s (the generated model) or as in the XML (your file).
        """
        if self.xml is None:
            xml = vehicle_mjcf(self.params, dt=dt, timeconst=None if scale_solref else DEFAULT_TIMECONST)
            return mujoco.MjModel.from_xml_string(xml)
        if not self.xml.is_file():
            msg = f"MuJoCo model not found: {self.xml}"
            raise MjModelError(msg)
        model = mujoco.MjModel.from_xml_path(str(self.xml))
        if dt != DT:
            model.opt.timestep = dt
            if scale_solref:
                contact = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
                model.geom_solref[contact, 0] = 2.0 * dt
        return model


@dataclass(frozen=True)
class MjVehicle:
    """A MuJoCo model of the vehicle and the index maps between it and our state and torque layout."""

    model: mujoco.MjModel
    n: int
    q_xyphi: tuple[int, int, int]  # qpos addresses of x, y, phi
    v_xyphi: tuple[int, int, int]  # qvel addresses of x, y, phi
    q_swivel: np.ndarray  # (n,) qpos addresses of the swivel hinges
    swivel_sign: np.ndarray  # (n,) +1 if the hinge axis is +z
    q_wheel: np.ndarray  # (2n,) qpos addresses of the wheel hinges, our order
    v_wheel: np.ndarray  # (2n,) qvel addresses of the wheel hinges, our order
    wheel_sign: np.ndarray  # (2n,) +1 if a positive hinge angle rolls the caster forward
    actuator: np.ndarray  # (2n,) actuator index driving each of our wheels
    ctrl_scale: np.ndarray  # (2n,) ctrl = ctrl_scale * tau
    wheel_body: np.ndarray  # (2n,) body ids of the wheels
    caster_body: np.ndarray  # (n,) body ids of the casters

    def to_ours(self, data: mujoco.MjData) -> np.ndarray:
        """Our state vector (6 + 3n,) from a MuJoCo state."""
        q, v = data.qpos, data.qvel
        pose = q[list(self.q_xyphi)]
        alpha = pose[2] + self.swivel_sign * q[self.q_swivel]
        return np.concatenate((pose, v[list(self.v_xyphi)], alpha, self.wheel_sign * q[self.q_wheel]))

    def set_ctrl(self, data: mujoco.MjData, tau: np.ndarray) -> None:
        """Apply our torques ``tau`` (2n,) [N m] as MuJoCo controls."""
        data.ctrl[self.actuator] = self.ctrl_scale * tau

    def ctrl_of(self, tau: np.ndarray) -> np.ndarray:
        """MuJoCo control vectors (..., nu) from our torques (..., 2n)."""
        out = np.zeros((*tau.shape[:-1], self.model.nu))
        out[..., self.actuator] = self.ctrl_scale * tau
        return out


def map_vehicle(model: mujoco.MjModel, params: VehicleParams, where: str) -> MjVehicle:
    """Map the model's joints and actuators to our layout, checking every assumption."""
    n = params.n_casters

    def joint(name: str) -> int:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            msg = f"{where}: no joint named {name!r} (expected the {n}-caster vehicle of the parameters)"
            raise MjModelError(msg)
        return jid

    jx, jy, jphi = joint(BODY_JOINTS[0]), joint(BODY_JOINTS[1]), joint(BODY_JOINTS[3])
    wheel_joints = interface.wheel_joint_names(n)
    q_swivel, swivel_sign, caster_body = [], [], []
    q_wheel, v_wheel, wheel_sign, actuator, scale, wheel_body = ([] for _ in range(6))
    for i, swivel in enumerate(interface.swivel_joint_names(n)):
        js = joint(swivel)
        q_swivel.append(model.jnt_qposadr[js])
        swivel_sign.append(math.copysign(1.0, model.jnt_axis[js][2]))
        caster_body.append(model.jnt_bodyid[js])
        for k, side in enumerate(interface.WHEEL_SIDES):
            name = wheel_joints[2 * i + k]
            jw = joint(name)
            bw = model.jnt_bodyid[jw]
            # The caster heading c1 points from the wheel axle to the swivel axis (caster frame):
            # a wheel rolls forward along c1 when it spins about z x c1.
            pos = model.body_pos[bw]
            c1 = np.array([-pos[0], 0.0, 0.0]) / abs(pos[0])
            forward_spin = np.cross([0.0, 0.0, 1.0], c1)
            sign = math.copysign(1.0, float(model.jnt_axis[jw] @ forward_spin))
            # right wheel on -c2, left on +c2 (docs/model.md, "Symbols and geometry")
            lateral = pos[1] * math.copysign(1.0, c1[0])
            if (side == "right") != (lateral < 0.0):
                msg = f"{where}: the wheel of joint {name} is not on the {side} of caster {i}"
                raise MjModelError(msg)
            acts = [a for a in range(model.nu) if model.actuator_trnid[a][0] == jw
                    and model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT]
            if len(acts) != 1:
                msg = f"{where}: expected one motor on joint {name}, found {len(acts)}"
                raise MjModelError(msg)
            gear = model.actuator_gear[acts[0]][0]
            q_wheel.append(model.jnt_qposadr[jw])
            v_wheel.append(model.jnt_dofadr[jw])
            wheel_sign.append(sign)
            actuator.append(acts[0])
            scale.append(sign * params.gear_ratio / gear)  # joint torque k tau, as our model applies
            wheel_body.append(bw)
    return MjVehicle(
        model=model,
        n=n,
        q_xyphi=(model.jnt_qposadr[jx], model.jnt_qposadr[jy], model.jnt_qposadr[jphi]),
        v_xyphi=(model.jnt_dofadr[jx], model.jnt_dofadr[jy], model.jnt_dofadr[jphi]),
        q_swivel=np.array(q_swivel),
        swivel_sign=np.array(swivel_sign),
        q_wheel=np.array(q_wheel),
        v_wheel=np.array(v_wheel),
        wheel_sign=np.array(wheel_sign),
        actuator=np.array(actuator),
        ctrl_scale=np.array(scale),
        wheel_body=np.array(wheel_body),
        caster_body=np.array(caster_body),
    )


def settled(model: mujoco.MjModel, seconds: float = 0.1) -> mujoco.MjData:
    """MuJoCo data at rest on its wheels (zero torque for ``seconds``), clock reset to 0."""
    data = mujoco.MjData(model)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    data.qvel[:] = 0.0
    data.time = 0.0
    mujoco.mj_forward(model, data)
    return data


def run_mujoco(
    vehicle: MjVehicle, model: mujoco.MjModel, tau: np.ndarray, wheel_radius: float
) -> tuple[np.ndarray, float, float]:
    """Drive the MuJoCo vehicle with the profile ``tau`` (K, 2n) [N m].

    Returns our states at each tick (K + 1, nx) and the largest sideways and longitudinal wheel slip [m/s].
    """
    data = settled(model)
    substeps = round(CONTROL_DT / model.opt.timestep)
    out = [vehicle.to_ours(data)]
    vel6 = np.empty(6)
    side_slip = 0.0
    roll_slip = 0.0
    for k in range(tau.shape[0]):
        vehicle.set_ctrl(data, tau[k])
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        for j, bw in enumerate(vehicle.wheel_body):
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, bw, vel6, 0)
            frame = data.xmat[vehicle.caster_body[j // 2]].reshape(3, 3)
            c1, c2 = frame[:, 0], frame[:, 1]
            side_slip = max(side_slip, abs(float(vel6[3:] @ c2)))
            spin = vehicle.wheel_sign[j] * data.qvel[vehicle.v_wheel[j]]
            roll_slip = max(roll_slip, abs(float(vel6[3:] @ c1) - wheel_radius * spin))
        out.append(vehicle.to_ours(data))
    return np.array(out), side_slip, roll_slip


def run_ours(model: AsocModel, x0: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """Our RK4 under the profile: states at each tick (K + 1, nx)."""
    x = x0.copy()
    substeps = round(CONTROL_DT / dt)
    out = [x.copy()]
    for k in range(tau.shape[0]):
        model.step(x, tau[k], dt, substeps)
        out.append(x.copy())
    return np.array(out)


def sign_check(vehicle: MjVehicle, ours: AsocModel) -> list[str]:
    """Short runs (0.3 s) with simple torques on both engines: they must move the same way."""
    lines = []
    n = vehicle.n
    yaw = np.repeat(0.5 * np.round(yaw_signs(ours.params), 12), 2)
    cases = {
        "all wheels +0.5 N m (drive forward)": np.full(2 * n, 0.5),
        "right +0.3, left -0.3 on every caster (swivel)": np.tile([0.3, -0.3], n),
        "casters off the x axis forward/back 0.5 s_i N m (yaw)": yaw,
    }
    for name, tau in cases.items():
        if not tau.any():  # no caster off the x axis: nothing turns the body
            continue
        profile = np.tile(tau, (60, 1))
        mj = run_mujoco(vehicle, vehicle.model, profile, ours.params.wheel_radius)[0]
        us = run_ours(ours, mj[0], profile, DT)
        # displacement of X, Y, phi, alpha_1..n, all wheel angles
        d_mj = mj[-1] - mj[0]
        d_us = us[-1] - us[0]
        cos = float(d_mj @ d_us / (np.linalg.norm(d_mj) * np.linalg.norm(d_us)))
        big = np.abs(d_us) > 0.1 * np.abs(d_us).max()
        agree = bool(np.all(np.sign(d_mj[big]) == np.sign(d_us[big])))
        lines.append(f"  {name:54s} cos(displacements) = {cos:+.4f}, signs of large components agree: {agree}")
        if cos < 0.95 or not agree:
            msg = f"sign conventions disagree between MuJoCo and our model in case {name!r}: cos = {cos:.3f}"
            raise MjModelError(msg)
    return lines


# -- speed ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InMotion:
    """Both engines halfway through the torque profile (a vehicle at rest is cheaper for MuJoCo)."""

    state: np.ndarray  # MuJoCo's full physics state
    x: np.ndarray  # the same as our state (6 + 3n,)
    ctrl: np.ndarray  # (steps, nu) MuJoCo controls of the second half, one row per 1 ms step
    tau: np.ndarray  # (steps, 2n) [N m] our torques of the second half


def in_motion(vehicle: MjVehicle, tau: np.ndarray) -> InMotion:
    """Run MuJoCo through the first half of the profile ``tau`` (K, 2n) and return the starting point."""
    model = vehicle.model
    per_step = np.repeat(tau, round(CONTROL_DT / DT), axis=0)  # (steps, 2n): one torque row per 1 ms step
    ctrl_seq = vehicle.ctrl_of(per_step)  # (steps, nu)
    half = per_step.shape[0] // 2
    data = settled(model)
    for k in range(half):
        data.ctrl[:] = ctrl_seq[k]
        mujoco.mj_step(model, data)
    state = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, data, state, FULL)
    return InMotion(state=state, x=vehicle.to_ours(data), ctrl=ctrl_seq[half:], tau=per_step[half:])


def _rate(label: str, steps: int, timing: Timing, width: int = 62) -> str:
    """``label  best (median)`` in steps per second."""
    return f"{label:{width}s} {steps / timing.best:12,.0f} ({steps / timing.median:,.0f})"


def bench_single(vehicle: MjVehicle, ours: AsocModel, start: InMotion, repeat: int) -> None:
    """Print steps/s of one vehicle: MuJoCo's mj_step against our step, one Python call per step and compiled."""
    model = vehicle.model
    data = mujoco.MjData(model)
    loop_n = start.ctrl.shape[0]
    x = start.x.copy()

    def mj_loop() -> None:
        mujoco.mj_setState(model, data, start.state, FULL)
        for k in range(loop_n):
            data.ctrl[:] = start.ctrl[k]
            mujoco.mj_step(model, data)

    def our_loop() -> None:
        x[:] = start.x
        for k in range(loop_n):
            ours.step(x, start.tau[k], DT)

    def our_compiled() -> None:
        x[:] = start.x
        for k in range(loop_n // 5):
            ours.step(x, start.tau[5 * k], DT, 5)

    def our_compiled_long() -> None:
        x[:] = start.x
        ours.step(x, start.tau[0], DT, loop_n)

    t_mj = time_call(mj_loop, repeat=repeat, number=1)
    t_us = time_call(our_loop, repeat=repeat, number=1)
    t_us5 = time_call(our_compiled, repeat=repeat, number=1)
    t_usl = time_call(our_compiled_long, repeat=repeat, number=1)
    mj_rate = loop_n / t_mj.best
    print(f"## speed, single vehicle, dt = {DT:g} s, {loop_n} steps in motion per repeat "
          f"[steps/s: best (median of {repeat})]")
    print(_rate("MuJoCo mj_step, Python loop (ctrl set every step)", loop_n, t_mj))
    print(_rate("ours AsocModel.step(steps=1), Python loop (tau every step)", loop_n, t_us))
    print(_rate("ours AsocModel.step(steps=5), one call per 200 Hz tick", loop_n, t_us5))
    print(_rate(f"ours AsocModel.step(steps={loop_n}), one call", loop_n, t_usl))
    print(f"ratio ours/MuJoCo, one Python call per step: {loop_n / t_us.best / mj_rate:6.1f} x   (target >= 1)")
    print(f"ratio ours/MuJoCo, ours compiled (steps=5):  {loop_n / t_us5.best / mj_rate:6.1f} x")
    print()


def bench_batch(vehicle: MjVehicle, ours: AsocModel, start: InMotion, repeat: int, batch_steps: int) -> None:
    """Print vehicle-steps/s of many vehicles: MuJoCo's rollout over copies in motion against our step_batch."""
    model = vehicle.model
    print(f"## speed, many vehicles [vehicle-steps/s: best (median of {repeat})], {batch_steps} steps per call")
    best_mj = {}
    for nbatch in (64, 1000):
        init = np.tile(start.state, (nbatch, 1))
        ctrl = np.ascontiguousarray(np.tile(start.ctrl[None, :batch_steps], (nbatch, 1, 1)))
        state_out = np.empty((nbatch, batch_steps, start.state.size))
        for nthread, label in ((0, "calling thread"), (1, "pool of 1 thread"), (2, "pool of 2 threads")):
            with rollout.Rollout(nthread=nthread) as pool:
                datas = [mujoco.MjData(model) for _ in range(max(1, nthread))]
                t = time_call(lambda: pool.rollout(model, datas, init, ctrl, state=state_out),  # noqa: B023 (timed at once, inside the iteration)
                              repeat=repeat, number=1)
            best_mj[nbatch] = max(best_mj.get(nbatch, 0.0), nbatch * batch_steps / t.best)
            print(_rate(f"MuJoCo rollout, {nbatch:4d} copies, {label}", nbatch * batch_steps, t))
    nv = 1000
    xs = np.tile(start.x, (nv, 1))
    taus_seq = np.ascontiguousarray(np.tile(start.tau[:batch_steps, None, :], (1, nv, 1)))  # (steps, N, 2n)

    def our_batch_1() -> None:
        xs[:] = start.x
        for k in range(batch_steps):
            ours.step_batch(xs, taus_seq[k], DT, 1)

    def our_batch_5() -> None:
        xs[:] = start.x
        for k in range(batch_steps // 5):
            ours.step_batch(xs, taus_seq[5 * k], DT, 5)

    t_b1 = time_call(our_batch_1, repeat=repeat, number=1)
    t_b5 = time_call(our_batch_5, repeat=repeat, number=1)
    rate_b1 = nv * batch_steps / t_b1.best
    print(_rate(f"ours step_batch, {nv} vehicles, steps=1 (new tau every step)", nv * batch_steps, t_b1)
          + f"  [numba {numba.get_num_threads()} threads]")
    print(_rate(f"ours step_batch, {nv} vehicles, steps=5 (200 Hz ticks)", nv * (batch_steps // 5 * 5), t_b5))
    print(f"ratio ours (steps=1) / best MuJoCo rollout, 1000 vehicles: {rate_b1 / best_mj[1000]:6.1f} x"
          "   (target >= 10)")
    print(f"ratio ours (steps=1) / best MuJoCo rollout, 64 copies:     {rate_b1 / best_mj[64]:6.1f} x")
    print()


# -- accuracy ------------------------------------------------------------------------------------


def bench_accuracy(source: Source, vehicle: MjVehicle, profile: Profile, dts: tuple[float, ...]) -> None:
    """Print the errors of both engines under ``profile`` against our exact model at dt = 1e-4 s."""
    params = source.params
    tau = profile.torques(params)
    exact = AsocModel(params, "exact")
    paper = AsocModel(params, "paper")
    mj_ref_run, side_slip, roll_slip = run_mujoco(vehicle, vehicle.model, tau, params.wheel_radius)
    x0 = mj_ref_run[0]  # MuJoCo at rest on its wheels, mapped to our state: alpha = 0
    ref = run_ours(exact, x0, tau, 1e-4)
    ref_pose, ref_vel, ref_alpha, _ = exact.split(ref.T)  # (3, K + 1), (3, K + 1), (n, K + 1), ...
    path_len = float(np.sum(np.hypot(*np.diff(ref_pose[0:2], axis=1))))

    def errors(run: np.ndarray) -> str:
        pose, _, alpha, _ = exact.split(run.T)
        pos = np.hypot(pose[0] - ref_pose[0], pose[1] - ref_pose[1])
        head = np.abs(pose[2] - ref_pose[2])
        swivel = np.abs((alpha - pose[2]) - (ref_alpha - ref_pose[2]))
        return (f"{pos[-1] * 1e3:12.3e} {pos.max() * 1e3:12.3e} {head[-1] * 1e3:11.3e} "
                f"{swivel[:, -1].max() * 1e3:12.3e}")

    rates = np.abs(np.diff(ref_alpha, axis=1)).max() / CONTROL_DT
    print(f"## accuracy, profile '{profile.name}': open-loop torques, {DURATION:g} s, "
          f"|tau| <= {np.abs(tau).max():.2f} N m, from rest with casters along +x; {profile}")
    print(f"reference: ours, exact model, RK4 dt = 1e-4 s: travels {path_len:.3f} m, "
          f"ends at X {ref_pose[0, -1]:+.4f} m, Y {ref_pose[1, -1]:+.4f} m, phi {ref_pose[2, -1]:+.4f} rad, swivels "
          + " ".join(f"{a:+.3f}" for a in ref_alpha[:, -1] - ref_pose[2, -1])
          + f" rad; top speed {np.hypot(ref_vel[0], ref_vel[1]).max():.2f} m/s, |alpha_dot| up to {rates:.1f} rad/s")
    print(f"{'run':52s} {'pos @2s [mm]':>12s} {'max pos [mm]':>12s} {'phi @2s [mrad]':>11s} {'swivel @2s [mrad]':>12s}")
    print(f"{'ours, exact, RK4 dt = 1e-3 s':52s} {errors(run_ours(exact, x0, tau, 1e-3))}")
    print(f"{'ours, paper model (no g_i), RK4 dt = 1e-3 s':52s} {errors(run_ours(paper, x0, tau, 1e-3))}")
    print(f"{f'MuJoCo, dt = {DT:g} s (solref {DEFAULT_TIMECONST:g})':52s} {errors(mj_ref_run)}")
    slips = [(DT, side_slip, roll_slip)]
    for dt in dts:
        run, s_slip, r_slip = run_mujoco(vehicle, source.model(dt, scale_solref=True), tau, params.wheel_radius)
        slips.append((dt, s_slip, r_slip))
        print(f"{f'MuJoCo, dt = {dt:g} s (solref {2 * dt:g} = 2 dt)':52s} {errors(run)}")
    if dts:
        dt = min(dts)
        run, _, _ = run_mujoco(vehicle, source.model(dt, scale_solref=False), tau, params.wheel_radius)
        fixed = "as in the XML" if source.xml is not None else f"{DEFAULT_TIMECONST:g} kept"
        print(f"{f'MuJoCo, dt = {dt:g} s, solref {fixed}':52s} {errors(run)}")
    print("MuJoCo wheel slip (max over the run, at the wheel centres): "
          + "; ".join(f"dt {dt:g}: sideways {s:.4f} m/s, rolling {r:.4f} m/s" for dt, s, r in slips))
    print()


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; exit code 2 for a bad model or parameters, 1 if the sign conventions disagree."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--params", type=Path, default=None,
                   help="params YAML whose 'vehicle' block is the vehicle (default: Table II, VehicleParams.table2())")
    p.add_argument("--xml", type=Path, default=None,
                   help="your own MJCF file of that vehicle instead of the generated one (same joint names)")
    p.add_argument("--quick", action="store_true", help="fewer repeats, fewer MuJoCo time steps")
    p.add_argument("--repeat", type=int, default=None, help="repeats per speed figure (default 5, quick 2)")
    args = p.parse_args(argv)
    repeat = args.repeat or (2 if args.quick else 5)
    try:
        params = VehicleParams.table2() if args.params is None else load_vehicle_params(args.params)
        source = Source(params, args.xml)
        vehicle = map_vehicle(source.model(), params, str(args.xml or "generated model"))
    except (MjModelError, MjcfError, ParameterError, ValueError) as exc:  # ValueError: MuJoCo's XML errors
        print(f"bench_mujoco: {exc}", file=sys.stderr)
        return 2
    vehicle_name = "Table II" if args.params is None else str(args.params)
    print_header("bench_mujoco: our ASOC model against MuJoCo",
                 extra=[f"vehicle : {vehicle_name}, {params.n_casters} casters", f"MuJoCo  : {source}"])
    t0 = time.perf_counter()
    ours = AsocModel(params, "exact")
    tau = PROFILES[0].torques(params)
    print("## sign conventions (0.3 s runs from rest, MuJoCo against ours)")
    try:
        for line in sign_check(vehicle, ours):
            print(line)
    except MjModelError as exc:
        print(f"bench_mujoco: {exc}", file=sys.stderr)
        return 1
    print()
    start = in_motion(vehicle, tau)
    bench_single(vehicle, ours, start, repeat)
    bench_batch(vehicle, ours, start, repeat, batch_steps=20 if args.quick else 50)
    for profile in PROFILES:
        bench_accuracy(source, vehicle, profile, (5e-4, 2e-4) if args.quick else (5e-4, 2e-4, 1e-4))
    print(f"(wall time of this run: {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
