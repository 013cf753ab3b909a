"""Cost of the vehicle model: forward and inverse dynamics, RK4 steps, n casters, batches.

Run: ``.venv/bin/python bench/bench_model.py`` (about a minute; ``--quick`` for a few seconds).

Prints, for the 4-caster Table II vehicle (exact model):

* microseconds per forward-dynamics evaluation and per inverse-dynamics call
  through the Python API (``AsocModel.forward_dynamics``, ``inverse_dynamics``);
* microseconds per RK4 step through the Python API (``AsocModel.step``,
  ``steps=1``: one call per step, as a simulator loop driven from Python) and
  inside the compiled loop (``steps=10000``, per step);
* the same for the dense numpy transcription of the paper
  (``asoc_ugv_sim.reference``), the "plain numpy" baseline, with the ratio;
* cost against the number of casters n = 2, 4, 8, 16 (evenly spaced at
  radius 0.415 m) with a fitted line, to show it is linear in n;
* vehicle-steps per second of ``step_batch`` over N = 1000 vehicles.

Figures are ``best / median`` of several repeats (the machine is shared).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numba
import numpy as np
from _common import fit_line, print_header, time_call

from asoc_ugv_sim import AsocModel, VehicleParams
from asoc_ugv_sim.reference import reference_derivative, reference_forward

DT = 1e-3  # [s], the simulator's physics step


def moving_state(model: AsocModel, rng: np.random.Generator) -> np.ndarray:
    """A generic state: moving and turning, casters misaligned."""
    x = model.initial_state(pose=(0.3, -0.2, 0.4), velocity=(0.8, -0.3, 0.5))
    x[6 : 6 + model.n] = rng.uniform(-math.pi, math.pi, model.n)
    return x


def evenly_spaced(n: int, radius: float = 0.415) -> VehicleParams:
    """Table II casters, ``n`` of them evenly spaced on a circle of ``radius`` [m]."""
    base = VehicleParams.table2().to_mapping()
    base["caster_mount_radius"] = [radius] * n
    base["caster_mount_angle"] = [2.0 * math.pi * i / n for i in range(n)]
    return VehicleParams.from_mapping(base)


def dense_derivative(params: VehicleParams, x: np.ndarray, tau: np.ndarray, exact: bool) -> np.ndarray:
    """dx/dt from one build of the paper's dense matrices: eqs. (24)-(26) and (1)-(5)."""
    return reference_derivative(params, x, tau, exact=exact)


def dense_rk4_step(params: VehicleParams, x: np.ndarray, tau: np.ndarray, dt: float, exact: bool) -> np.ndarray:
    """One classical RK4 step on the dense numpy transcription (returns a new state)."""
    k1 = dense_derivative(params, x, tau, exact)
    k2 = dense_derivative(params, x + 0.5 * dt * k1, tau, exact)
    k3 = dense_derivative(params, x + 0.5 * dt * k2, tau, exact)
    k4 = dense_derivative(params, x + dt * k3, tau, exact)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def bench_four_casters(repeat: int, min_time: float, loop_steps: int) -> None:
    """Time the model of the 4-caster Table II vehicle and check it against the reference."""
    rng = np.random.default_rng(1)
    params = VehicleParams.table2()
    model = AsocModel(params, "exact")
    x0 = moving_state(model, rng)
    tau = rng.uniform(-3.0, 3.0, 2 * model.n)
    accel = np.array([0.5, -0.2, 0.3])

    # Correctness first: the kernels and the dense transcription agree, and the bench's
    # dense derivative is the reference's.
    acc_kernel = model.forward_dynamics(x0, tau)
    acc_ref = reference_forward(params, x0, tau, exact=True)
    d_dense = dense_derivative(params, x0, tau, True)
    x_kernel = model.step(x0.copy(), tau, DT)
    x_dense = dense_rk4_step(params, x0, tau, DT, True)
    print(
        "check: |forward kernel - reference| = "
        f"{np.max(np.abs(acc_kernel - acc_ref)):.1e}, |dense derivative acc - reference| = "
        f"{np.max(np.abs(d_dense[3:6] - acc_ref)):.1e}, "
        f"|RK4 step kernel - dense| = {np.max(np.abs(x_kernel - x_dense)):.1e}"
    )
    print()

    # Long loops coast (zero torque): energy is conserved, the state stays bounded, and the
    # cost of an evaluation does not depend on the values.
    zero = np.zeros(2 * model.n)
    xs = x0.copy()
    t_fd = time_call(lambda: model.forward_dynamics(x0, tau), repeat=repeat, min_time=min_time)
    t_id = time_call(lambda: model.inverse_dynamics(x0, accel), repeat=repeat, min_time=min_time)
    t_ke = time_call(lambda: model.kinetic_energy(x0), repeat=repeat, min_time=min_time)
    t_step1 = time_call(lambda: model.step(xs, zero, DT), repeat=repeat, min_time=min_time)
    t_loop = time_call(lambda: model.step(xs, zero, DT, loop_steps), repeat=repeat, number=1)
    t_ref_fd = time_call(lambda: reference_forward(params, x0, tau, exact=True), repeat=repeat, min_time=min_time)
    t_ref_rk4 = time_call(lambda: dense_rk4_step(params, x0, tau, DT, True), repeat=repeat, min_time=min_time)

    print(f"## 4-caster Table II vehicle, exact model, dt = {DT:g} s  [us per call: best / median of {repeat}]")
    print(f"{'what':58s} {'best':>9s}   {'median':>9s}")
    print(f"{'forward dynamics, Python API (forward_dynamics)':58s} {t_fd.us()}")
    print(f"{'inverse dynamics, Python API (inverse_dynamics)':58s} {t_id.us()}")
    print(f"{'kinetic energy, Python API (kinetic_energy)':58s} {t_ke.us()}")
    print(f"{'RK4 step, Python API (step, steps=1)':58s} {t_step1.us()}")
    print(f"{f'RK4 step, compiled loop (step, steps={loop_steps}), per step':58s} {t_loop.us(loop_steps)}")
    print(f"{'forward dynamics in the loop (RK4 step / 4)':58s} {t_loop.us(4 * loop_steps)}")
    print(f"{'dense numpy transcription: reference_forward':58s} {t_ref_fd.us()}")
    print(f"{'dense numpy transcription: RK4 step (4 evaluations)':58s} {t_ref_rk4.us()}")
    print()
    print("ratios (best / best, same run):")
    print(f"  forward dynamics: dense numpy / Python API        {t_ref_fd.best / t_fd.best:8.0f} x")
    print(
        f"  forward dynamics: dense numpy / compiled loop     {t_ref_fd.best / (t_loop.best / loop_steps / 4):8.0f} x"
    )
    print(f"  RK4 step:         dense numpy / Python API step   {t_ref_rk4.best / t_step1.best:8.0f} x")
    print(f"  RK4 step:         dense numpy / compiled loop     {t_ref_rk4.best / (t_loop.best / loop_steps):8.0f} x")
    print(
        f"  Python API call overhead on one RK4 step          {(t_step1.best - t_loop.best / loop_steps) * 1e6:8.2f} us"
    )
    print(f"  single vehicle, compiled loop: {1.0 / (t_loop.best / loop_steps):,.0f} steps/s = "
          f"{1.0 / (t_loop.best / loop_steps) * DT:,.0f} x real time at dt = {DT:g} s")
    print()


def bench_casters(repeat: int, loop_steps: int, ns: tuple[int, ...]) -> None:
    """Time the model over numbers of casters ``ns``."""
    rng = np.random.default_rng(2)
    rows = []
    for n in ns:
        params = evenly_spaced(n)
        model = AsocModel(params, "exact")
        x0 = moving_state(model, rng)
        tau = rng.uniform(-3.0, 3.0, 2 * n)
        zero = np.zeros(2 * n)
        xs = x0.copy()
        t_loop = time_call(lambda: model.step(xs, zero, DT, loop_steps), repeat=repeat, number=1)  # noqa: B023 (timed at once, inside the iteration)
        t_api = time_call(lambda: model.forward_dynamics(x0, tau), repeat=repeat, min_time=0.05)  # noqa: B023 (timed at once, inside the iteration)
        t_ref = time_call(lambda: reference_forward(params, x0, tau, exact=True), repeat=repeat, min_time=0.05)  # noqa: B023 (timed at once, inside the iteration)
        rows.append((n, t_loop.best / loop_steps, t_loop.median / loop_steps, t_api.best, t_ref.best))
    print(
        f"## cost against the number of casters n (evenly spaced, radius 0.415 m; best of {repeat}, median in brackets)"
    )
    a, b, worst = fit_line([float(r[0]) for r in rows], [r[1] for r in rows])
    print(f"{'n':>3s} {'RK4 step, compiled loop [us]':>30s} {'t/n [us]':>9s} {'(t - t0)/n [us]':>16s} "
          f"{'forward_dynamics API [us]':>26s} {'dense reference_forward [us]':>29s}")
    for n, best, med, api, ref in rows:
        print(f"{n:3d} {best * 1e6:18.3f} ({med * 1e6:7.3f}) {best * 1e6 / n:9.3f} {(best - a) * 1e6 / n:16.3f} "
              f"{api * 1e6:26.3f} {ref * 1e6:29.1f}")
    print(f"fit, compiled RK4 step: t(n) = t0 + slope * n = {a * 1e6:.3f} us + {b * 1e6:.3f} us * n; "
          f"largest residual {worst * 100:.1f} % of t(n)")
    n_lo, n_hi = rows[0], rows[-1]
    print(
        f"growth from n = {n_lo[0]} to {n_hi[0]} ({n_hi[0] / n_lo[0]:.0f}x casters): compiled RK4 step "
        f"{n_hi[1] / n_lo[1]:.2f}x, Python API forward {n_hi[3] / n_lo[3]:.2f}x, "
        f"dense reference {n_hi[4] / n_lo[4]:.2f}x"
    )
    print()


def bench_batch(repeat: int, n_vehicles: int, steps: int) -> None:
    """Time ``step_batch`` over ``n_vehicles`` vehicles."""
    rng = np.random.default_rng(3)
    model = AsocModel(VehicleParams.table2(), "exact")
    xs = np.stack([moving_state(model, rng) for _ in range(n_vehicles)])
    taus = np.zeros((n_vehicles, 2 * model.n))
    t_batch = time_call(lambda: model.step_batch(xs, taus, DT, steps), repeat=repeat, number=1)
    t_tick = time_call(lambda: model.step_batch(xs, taus, DT, 1), repeat=repeat, min_time=0.1)

    # The same work on one thread: one compiled loop per vehicle.
    def serial() -> None:
        for v in range(n_vehicles):
            model.step(xs[v], taus[v], DT, steps)

    t_serial = time_call(serial, repeat=max(3, repeat // 2), number=1)
    vs = n_vehicles * steps
    print(f"## batch: N = {n_vehicles} vehicles (4 casters, exact), {steps} steps per call "
          f"[numba {numba.get_num_threads()} threads, layer {numba.threading_layer()}]")
    print(f"step_batch(steps={steps}):    {vs / t_batch.best:14,.0f} vehicle-steps/s "
          f"(median {vs / t_batch.median:,.0f}); {t_batch.best * 1e6 / vs:.3f} us per vehicle-step")
    print(f"step_batch(steps=1):       {n_vehicles / t_tick.best:14,.0f} vehicle-steps/s "
          f"(median {n_vehicles / t_tick.median:,.0f}); one call per physics step")
    print(f"serial step() per vehicle: {vs / t_serial.best:14,.0f} vehicle-steps/s (one thread)")
    print(f"parallel speed-up of step_batch over serial: {t_serial.best / t_batch.best:.2f}x on "
          f"{numba.get_num_threads()} threads")
    print()


def main(argv: list[str] | None = None) -> int:
    """Run the model benchmarks; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats and shorter loops (a few seconds)")
    p.add_argument("--repeat", type=int, default=None, help="repeats per figure (default 7, quick 3)")
    args = p.parse_args(argv)
    repeat = args.repeat or (3 if args.quick else 7)
    min_time = 0.03 if args.quick else 0.15
    loop_steps = 2000 if args.quick else 20000
    print_header("bench_model: cost of the ASOC vehicle model",
                 extra=[f"numba   : {numba.get_num_threads()} threads (NUMBA_NUM_THREADS)"])
    t0 = time.perf_counter()
    bench_four_casters(repeat, min_time, loop_steps)
    bench_casters(repeat, loop_steps, (2, 4, 8, 16))
    bench_batch(max(3, repeat // 2 + 1), 1000, 100 if args.quick else 1000)
    print(f"(wall time of this run: {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
