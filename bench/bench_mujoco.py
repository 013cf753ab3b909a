"""Our model against MuJoCo on the 4-caster Table II vehicle: speed and accuracy, side by side.

Run: ``.venv/bin/python bench/bench_mujoco.py [--xml PATH]`` (about 30 s; ``--quick`` for less).

The MuJoCo model is the anchor ``asoc_vehicle.xml`` (default
``/work/shared/anchors/mujoco/asoc_vehicle.xml``; see the README beside it): the
same vehicle with soft wheel-ground contacts instead of rolling constraints.
It is read from its path, not copied.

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
2 dt, as the anchor has at 1e-3 s), and MuJoCo's sideways wheel creep.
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
from _common import print_header, time_call

from asoc_ugv_sim import AsocModel, VehicleParams

try:
    import mujoco
    from mujoco import rollout
except ImportError as exc:  # the benchmark is about MuJoCo: without it there is nothing to measure
    sys.exit(f"bench_mujoco: cannot import mujoco ({exc}); it is pinned in requirements.txt")

DEFAULT_XML = Path("/work/shared/anchors/mujoco/asoc_vehicle.xml")
N_CASTERS = 4
DT = 1e-3  # [s], physics step of both engines
CONTROL_DT = 5e-3  # [s], the torque profile is held for 5 ms (200 Hz control)
DURATION = 2.0  # [s]
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


class AnchorError(RuntimeError):
    """The MuJoCo model is missing or is not the 4-caster vehicle this benchmark expects."""


# -- the open-loop torque profile ----------------------------------------------------------------

_YAW_SIGN = (0.0, -1.0, 0.0, 1.0)  # forward force on casters 1 (+y) and 3 (-y) turns the body


@dataclass(frozen=True)
class Profile:
    """Open-loop torques per caster i at time t [s], amplitudes [N m]::

        drive_i = drive sin(pi t / 2) + yaw s_i sin(pi t)          (s = 0, -1, 0, +1)
        diff_i  = steer sin(2 pi steer_hz t) + fight (-1)^i sin(2 pi t)
        tau_ir  = drive_i + diff_i,   tau_il = drive_i - diff_i

    ``drive`` pushes forward, ``yaw`` turns the body (forward force on casters 1
    and 3), ``steer`` swivels all casters together, and ``fight`` swivels
    neighbouring casters against each other through the chassis: it loads the
    contacts without moving the vehicle much.
    """

    name: str
    drive: float
    yaw: float
    steer: float
    steer_hz: float
    fight: float

    def torques(self, duration: float = DURATION, control_dt: float = CONTROL_DT) -> np.ndarray:
        """Torques (K, 8) [N m], one row per tick (zero-order hold), our joint order (r, l of caster 0, 1, ...)."""
        ticks = round(duration / control_dt)
        tau = np.empty((ticks, 2 * N_CASTERS))
        for k in range(ticks):
            t = k * control_dt
            for i in range(N_CASTERS):
                drive = self.drive * math.sin(math.pi * t / 2.0) + self.yaw * _YAW_SIGN[i] * math.sin(math.pi * t)
                diff = self.steer * math.sin(2.0 * math.pi * self.steer_hz * t) + self.fight * (-1.0) ** i * math.sin(
                    2.0 * math.pi * t
                )
                tau[k, 2 * i] = drive + diff  # right wheel
                tau[k, 2 * i + 1] = drive - diff  # left wheel
        return tau


#: gentle: about 1.6 m, swivel rates below 2 rad/s; swivelling: about 3.7 m, swivel rates near 9 rad/s.
PROFILES = (
    Profile("gentle", drive=0.45, yaw=0.2, steer=0.1, steer_hz=0.5, fight=3.2),
    Profile("swivelling", drive=0.3, yaw=0.2, steer=2.0, steer_hz=1.0, fight=1.3),
)


# -- the MuJoCo side -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Anchor:
    """Index maps between the MuJoCo model and our state and torque layout."""

    model: mujoco.MjModel
    q_xyphi: tuple[int, int, int]  # qpos addresses of x, y, phi
    v_xyphi: tuple[int, int, int]  # qvel addresses of x, y, phi
    q_swivel: np.ndarray  # (n,) qpos addresses of the swivel hinges
    swivel_sign: np.ndarray  # (n,) +1 if the hinge axis is +z
    q_wheel: np.ndarray  # (2n,) qpos addresses of the wheel hinges, our order
    wheel_sign: np.ndarray  # (2n,) +1 if a positive hinge angle rolls the caster forward
    actuator: np.ndarray  # (2n,) actuator index driving each of our wheels
    ctrl_scale: np.ndarray  # (2n,) ctrl = ctrl_scale * tau
    wheel_body: np.ndarray  # (2n,) body ids of the wheels
    caster_body: np.ndarray  # (n,) body ids of the casters

    def to_ours(self, data: mujoco.MjData) -> np.ndarray:
        """Our state vector (6 + 3n,) from a MuJoCo state."""
        q, v = data.qpos, data.qvel
        x = np.empty(6 + 3 * N_CASTERS)
        x[0:3] = q[list(self.q_xyphi)]
        x[3:6] = v[list(self.v_xyphi)]
        x[6 : 6 + N_CASTERS] = x[2] + self.swivel_sign * q[self.q_swivel]
        x[6 + N_CASTERS :] = self.wheel_sign * q[self.q_wheel]
        return x

    def set_ctrl(self, data: mujoco.MjData, tau: np.ndarray) -> None:
        data.ctrl[self.actuator] = self.ctrl_scale * tau

    def ctrl_of(self, tau: np.ndarray) -> np.ndarray:
        """MuJoCo control vectors (..., nu) from our torques (..., 2n)."""
        out = np.zeros((*tau.shape[:-1], self.model.nu))
        out[..., self.actuator] = self.ctrl_scale * tau
        return out


def load_anchor(path: Path) -> Anchor:
    """Load the anchor and map its joints and actuators to our layout, checking every assumption."""
    if not path.is_file():
        msg = f"MuJoCo model not found: {path} (pass --xml PATH to the anchor asoc_vehicle.xml)"
        raise AnchorError(msg)
    model = mujoco.MjModel.from_xml_path(str(path))

    def joint(name: str) -> int:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            msg = f"{path}: no joint named {name!r} (expected the 4-caster anchor)"
            raise AnchorError(msg)
        return jid

    def body(name: str) -> int:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            msg = f"{path}: no body named {name!r}"
            raise AnchorError(msg)
        return bid

    jx, jy, jphi = joint("x"), joint("y"), joint("phi")
    q_swivel, swivel_sign, q_wheel, wheel_sign, actuator, scale, wheel_body, caster_body = ([] for _ in range(8))
    for i in range(N_CASTERS):
        js = joint(f"swivel{i}")
        q_swivel.append(model.jnt_qposadr[js])
        swivel_sign.append(math.copysign(1.0, model.jnt_axis[js][2]))
        caster_body.append(body(f"caster{i}"))
        for side in ("r", "l"):
            jw = joint(f"th{i}{side}")
            bw = body(f"w{i}{side}")
            # The caster heading c1 points from the wheel axle to the swivel axis (caster frame):
            # a wheel rolls forward along c1 when it spins about z x c1.
            pos = model.body_pos[bw]
            c1 = np.array([-pos[0], 0.0, 0.0]) / abs(pos[0])
            forward_spin = np.cross([0.0, 0.0, 1.0], c1)
            sign = math.copysign(1.0, float(model.jnt_axis[jw] @ forward_spin))
            # right wheel on -c2, left on +c2 (MODEL_NOTES)
            lateral = pos[1] * math.copysign(1.0, c1[0])
            if (side == "r") != (lateral < 0.0):
                msg = f"{path}: wheel w{i}{side} is not on the {'right' if side == 'r' else 'left'} of caster {i}"
                raise AnchorError(msg)
            acts = [a for a in range(model.nu) if model.actuator_trnid[a][0] == jw
                    and model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT]
            if len(acts) != 1:
                msg = f"{path}: expected one motor on joint th{i}{side}, found {len(acts)}"
                raise AnchorError(msg)
            gear = model.actuator_gear[acts[0]][0]
            q_wheel.append(model.jnt_qposadr[jw])
            wheel_sign.append(sign)
            actuator.append(acts[0])
            scale.append(sign / gear)
            wheel_body.append(bw)
    return Anchor(
        model=model,
        q_xyphi=(model.jnt_qposadr[jx], model.jnt_qposadr[jy], model.jnt_qposadr[jphi]),
        v_xyphi=(model.jnt_dofadr[jx], model.jnt_dofadr[jy], model.jnt_dofadr[jphi]),
        q_swivel=np.array(q_swivel),
        swivel_sign=np.array(swivel_sign),
        q_wheel=np.array(q_wheel),
        wheel_sign=np.array(wheel_sign),
        actuator=np.array(actuator),
        ctrl_scale=np.array(scale),
        wheel_body=np.array(wheel_body),
        caster_body=np.array(caster_body),
    )


def anchor_with_dt(path: Path, dt: float, scale_solref: bool) -> mujoco.MjModel:
    """The anchor at time step ``dt`` [s]; contact solref time constant 2 dt if ``scale_solref``."""
    model = mujoco.MjModel.from_xml_path(str(path))
    model.opt.timestep = dt
    if scale_solref:
        contact = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        model.geom_solref[contact, 0] = 2.0 * dt
    return model


def settled(model: mujoco.MjModel, seconds: float = 0.1) -> mujoco.MjData:
    """MuJoCo data at rest on its wheels (zero torque for ``seconds``), clock reset to 0."""
    data = mujoco.MjData(model)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    data.qvel[:] = 0.0
    data.time = 0.0
    mujoco.mj_forward(model, data)
    return data


def run_mujoco(anchor: Anchor, model: mujoco.MjModel, tau: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Drive the anchor with the profile: (our states at each tick (K + 1, nx), max sideways and
    longitudinal wheel slip [m/s])."""
    data = settled(model)
    substeps = round(CONTROL_DT / model.opt.timestep)
    out = [anchor.to_ours(data)]
    vel6 = np.empty(6)
    side_slip = 0.0
    roll_slip = 0.0
    r = 0.08
    for k in range(tau.shape[0]):
        anchor.set_ctrl(data, tau[k])
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        for j, bw in enumerate(anchor.wheel_body):
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, bw, vel6, 0)
            frame = data.xmat[anchor.caster_body[j // 2]].reshape(3, 3)
            c1, c2 = frame[:, 0], frame[:, 1]
            side_slip = max(side_slip, abs(float(vel6[3:] @ c2)))
            spin = anchor.wheel_sign[j] * data.qvel[model.jnt_dofadr[model.body_jntadr[bw]]]
            roll_slip = max(roll_slip, abs(float(vel6[3:] @ c1) - r * spin))
        out.append(anchor.to_ours(data))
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


def sign_check(anchor: Anchor, ours: AsocModel) -> list[str]:
    """Short runs (0.3 s) with simple torques on both engines: they must move the same way."""
    lines = []
    cases = {
        "all wheels +0.5 N m (drive forward)": np.full(2 * N_CASTERS, 0.5),
        "right +0.3, left -0.3 on every caster (swivel)": np.tile([0.3, -0.3], N_CASTERS),
        "casters 1, 3 forward/back +-0.5 N m (yaw)": np.array([0, 0, -0.5, -0.5, 0, 0, 0.5, 0.5], dtype=float),
    }
    for name, tau in cases.items():
        profile = np.tile(tau, (60, 1))
        mj = run_mujoco(anchor, anchor.model, profile)[0]
        us = run_ours(ours, mj[0], profile, DT)
        # displacement of X, Y, phi, alpha_1..4, all wheel angles
        d_mj = mj[-1] - mj[0]
        d_us = us[-1] - us[0]
        cos = float(d_mj @ d_us / (np.linalg.norm(d_mj) * np.linalg.norm(d_us)))
        big = np.abs(d_us) > 0.1 * np.abs(d_us).max()
        agree = bool(np.all(np.sign(d_mj[big]) == np.sign(d_us[big])))
        lines.append(f"  {name:48s} cos(displacements) = {cos:+.4f}, signs of large components agree: {agree}")
        if cos < 0.95 or not agree:
            msg = f"sign conventions disagree between MuJoCo and our model in case {name!r}: cos = {cos:.3f}"
            raise AnchorError(msg)
    return lines


# -- speed ---------------------------------------------------------------------------------------


def bench_speed(anchor: Anchor, ours: AsocModel, tau: np.ndarray, repeat: int, batch_steps: int) -> None:
    model = anchor.model
    per_step = np.repeat(tau, round(CONTROL_DT / DT), axis=0)  # (steps, 8): one torque row per 1 ms step
    ctrl_seq = anchor.ctrl_of(per_step)  # (steps, nu)
    n_steps = per_step.shape[0]

    # Starting states in motion (halfway through the profile): a vehicle at rest is cheaper for MuJoCo.
    data_mid = settled(model)
    for k in range(n_steps // 2):
        data_mid.ctrl[:] = ctrl_seq[k]
        mujoco.mj_step(model, data_mid)
    state_mid = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, data_mid, state_mid, FULL)
    x_mid = anchor.to_ours(data_mid)
    ctrl_half = ctrl_seq[n_steps // 2 :]
    tau_half = per_step[n_steps // 2 :]
    loop_n = ctrl_half.shape[0]

    data = mujoco.MjData(model)

    def mj_loop() -> None:
        mujoco.mj_setState(model, data, state_mid, FULL)
        for k in range(loop_n):
            data.ctrl[:] = ctrl_half[k]
            mujoco.mj_step(model, data)

    x = x_mid.copy()

    def our_loop() -> None:
        x[:] = x_mid
        for k in range(loop_n):
            ours.step(x, tau_half[k], DT)

    def our_compiled() -> None:
        x[:] = x_mid
        for k in range(loop_n // 5):
            ours.step(x, tau_half[5 * k], DT, 5)

    def our_compiled_long() -> None:
        x[:] = x_mid
        ours.step(x, tau_half[0], DT, loop_n)

    t_mj = time_call(mj_loop, repeat=repeat, number=1)
    t_us = time_call(our_loop, repeat=repeat, number=1)
    t_us5 = time_call(our_compiled, repeat=repeat, number=1)
    t_usl = time_call(our_compiled_long, repeat=repeat, number=1)
    mj_rate = loop_n / t_mj.best
    us_rate = loop_n / t_us.best
    print(f"## speed, single vehicle, dt = {DT:g} s, {loop_n} steps in motion per repeat [steps/s: best (median of {repeat})]")
    print(f"MuJoCo mj_step, Python loop (ctrl set every step)        {mj_rate:12,.0f} ({loop_n / t_mj.median:,.0f})")
    print(f"ours AsocModel.step(steps=1), Python loop (tau every step) {us_rate:10,.0f} ({loop_n / t_us.median:,.0f})")
    print(f"ours AsocModel.step(steps=5), one call per 200 Hz tick    {loop_n / t_us5.best:11,.0f} ({loop_n / t_us5.median:,.0f})")
    print(f"ours AsocModel.step(steps={loop_n}), one call             {loop_n / t_usl.best:11,.0f} ({loop_n / t_usl.median:,.0f})")
    print(f"ratio ours/MuJoCo, one Python call per step: {us_rate / mj_rate:6.1f} x   (target >= 1)")
    print(f"ratio ours/MuJoCo, ours compiled (steps=5):  {loop_n / t_us5.best / mj_rate:6.1f} x")
    print()

    # Batches: MuJoCo rollout over copies in motion; our step_batch over the same number of vehicles.
    print(f"## speed, many vehicles [vehicle-steps/s: best (median of {repeat})], {batch_steps} steps per call")
    best_mj = {}
    for nbatch in (64, 1000):
        init = np.tile(state_mid, (nbatch, 1))
        ctrl = np.ascontiguousarray(np.tile(ctrl_half[None, :batch_steps], (nbatch, 1, 1)))
        state_out = np.empty((nbatch, batch_steps, state_mid.size))
        for nthread, label in ((0, "calling thread"), (1, "pool of 1 thread"), (2, "pool of 2 threads")):
            with rollout.Rollout(nthread=nthread) as pool:
                datas = [mujoco.MjData(model) for _ in range(max(1, nthread))]
                t = time_call(lambda: pool.rollout(model, datas, init, ctrl, state=state_out),  # noqa: B023
                              repeat=repeat, number=1)
            rate = nbatch * batch_steps / t.best
            best_mj[nbatch] = max(best_mj.get(nbatch, 0.0), rate)
            print(f"MuJoCo rollout, {nbatch:4d} copies, {label:18s} {rate:12,.0f} ({nbatch * batch_steps / t.median:,.0f})")
    nv = 1000
    xs = np.tile(x_mid, (nv, 1))
    taus_seq = np.ascontiguousarray(np.tile(tau_half[:batch_steps, None, :], (1, nv, 1)))  # (steps, N, 8)

    def our_batch_1() -> None:
        xs[:] = x_mid
        for k in range(batch_steps):
            ours.step_batch(xs, taus_seq[k], DT, 1)

    def our_batch_5() -> None:
        xs[:] = x_mid
        for k in range(batch_steps // 5):
            ours.step_batch(xs, taus_seq[5 * k], DT, 5)

    t_b1 = time_call(our_batch_1, repeat=repeat, number=1)
    t_b5 = time_call(our_batch_5, repeat=repeat, number=1)
    rate_b1 = nv * batch_steps / t_b1.best
    rate_b5 = nv * (batch_steps // 5 * 5) / t_b5.best
    print(f"ours step_batch, {nv} vehicles, steps=1 (new tau every step) {rate_b1:10,.0f} ({nv * batch_steps / t_b1.median:,.0f})"
          f"  [numba {numba.get_num_threads()} threads]")
    print(f"ours step_batch, {nv} vehicles, steps=5 (200 Hz ticks)       {rate_b5:10,.0f} ({nv * (batch_steps // 5 * 5) / t_b5.median:,.0f})")
    print(f"ratio ours (steps=1) / best MuJoCo rollout, 1000 vehicles: {rate_b1 / best_mj[1000]:6.1f} x   (target >= 10)")
    print(f"ratio ours (steps=1) / best MuJoCo rollout, 64 copies:     {rate_b1 / best_mj[64]:6.1f} x")
    print()


# -- accuracy ------------------------------------------------------------------------------------


def bench_accuracy(path: Path, anchor: Anchor, profile: Profile, dts: tuple[float, ...]) -> None:
    tau = profile.torques()
    exact = AsocModel(VehicleParams.table2(), "exact")
    paper = AsocModel(VehicleParams.table2(), "paper")
    mj_ref_run, side_slip, roll_slip = run_mujoco(anchor, anchor.model, tau)
    x0 = mj_ref_run[0]  # MuJoCo at rest on its wheels, mapped to our state: alpha = 0
    ref = run_ours(exact, x0, tau, 1e-4)
    path_len = float(np.sum(np.hypot(*np.diff(ref[:, 0:2], axis=0).T)))
    n = N_CASTERS

    def errors(run: np.ndarray) -> str:
        pos = np.hypot(run[:, 0] - ref[:, 0], run[:, 1] - ref[:, 1])
        head = np.abs(run[:, 2] - ref[:, 2])
        swivel = np.abs((run[:, 6 : 6 + n] - run[:, 2:3]) - (ref[:, 6 : 6 + n] - ref[:, 2:3]))
        return (f"{pos[-1] * 1e3:12.3e} {pos.max() * 1e3:12.3e} {head[-1] * 1e3:11.3e} "
                f"{swivel[-1].max() * 1e3:12.3e}")

    rates = np.abs(np.diff(ref[:, 6 : 6 + n], axis=0)).max() / CONTROL_DT
    print(f"## accuracy, profile '{profile.name}': open-loop torques, {DURATION:g} s, |tau| <= {np.abs(tau).max():.2f} N m, "
          f"from rest with casters along +x; {profile}")
    print(f"reference: ours, exact model, RK4 dt = 1e-4 s: travels {path_len:.3f} m, ends at X {ref[-1, 0]:+.4f} m, "
          f"Y {ref[-1, 1]:+.4f} m, phi {ref[-1, 2]:+.4f} rad, swivels "
          + " ".join(f"{a:+.3f}" for a in ref[-1, 6 : 6 + n] - ref[-1, 2])
          + f" rad; top speed {np.hypot(ref[:, 3], ref[:, 4]).max():.2f} m/s, |alpha_dot| up to {rates:.1f} rad/s")
    print(f"{'run':52s} {'pos @2s [mm]':>12s} {'max pos [mm]':>12s} {'phi @2s [mrad]':>11s} {'swivel @2s [mrad]':>12s}")
    print(f"{'ours, exact, RK4 dt = 1e-3 s':52s} {errors(run_ours(exact, x0, tau, 1e-3))}")
    print(f"{'ours, paper model (no g_i), RK4 dt = 1e-3 s':52s} {errors(run_ours(paper, x0, tau, 1e-3))}")
    print(f"{'MuJoCo anchor as is, dt = 1e-3 s (solref 0.002)':52s} {errors(mj_ref_run)}")
    slips = [(DT, side_slip, roll_slip)]
    for dt in dts:
        model = anchor_with_dt(path, dt, scale_solref=True)
        run, s_slip, r_slip = run_mujoco(anchor, model, tau)
        slips.append((dt, s_slip, r_slip))
        print(f"{f'MuJoCo, dt = {dt:g} s (solref {2 * dt:g} = 2 dt)':52s} {errors(run)}")
    if dts:
        dt = min(dts)
        run, _, _ = run_mujoco(anchor, anchor_with_dt(path, dt, scale_solref=False), tau)
        print(f"{f'MuJoCo, dt = {dt:g} s, solref 0.002 as in the XML':52s} {errors(run)}")
    print("MuJoCo wheel slip (max over the run, at the wheel centres): "
          + "; ".join(f"dt {dt:g}: sideways {s:.4f} m/s, rolling {r:.4f} m/s" for dt, s, r in slips))
    print()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--xml", type=Path, default=DEFAULT_XML, help=f"the MuJoCo anchor (default {DEFAULT_XML})")
    p.add_argument("--quick", action="store_true", help="fewer repeats, fewer MuJoCo time steps")
    p.add_argument("--repeat", type=int, default=None, help="repeats per speed figure (default 5, quick 2)")
    args = p.parse_args(argv)
    repeat = args.repeat or (2 if args.quick else 5)
    try:
        anchor = load_anchor(args.xml)
    except (AnchorError, ValueError) as exc:
        print(f"bench_mujoco: {exc}", file=sys.stderr)
        return 2
    print_header("bench_mujoco: our ASOC model against MuJoCo", extra=[f"anchor  : {args.xml}"])
    t0 = time.perf_counter()
    ours = AsocModel(VehicleParams.table2(), "exact")
    tau = PROFILES[0].torques()
    print("## sign conventions (0.3 s runs from rest, MuJoCo against ours)")
    try:
        for line in sign_check(anchor, ours):
            print(line)
    except AnchorError as exc:
        print(f"bench_mujoco: {exc}", file=sys.stderr)
        return 1
    print()
    bench_speed(anchor, ours, tau, repeat, batch_steps=20 if args.quick else 50)
    for profile in PROFILES:
        bench_accuracy(args.xml, anchor, profile, (5e-4, 2e-4) if args.quick else (5e-4, 2e-4, 1e-4))
    print(f"(wall time of this run: {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
