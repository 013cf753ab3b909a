"""Compiled closed loop for N vehicles against ``reproduce.simulate`` (the Python loop), and its arguments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asoc_ugv_control.closed_loop import ClosedLoopError, simulate_batch
from asoc_ugv_control.controllers import InverseDynamicsController
from asoc_ugv_control.reproduce import scenarios, simulate
from asoc_ugv_control.trajectory import Trajectory
from asoc_ugv_sim.model import AsocModel
from asoc_ugv_sim.params import VehicleParams

PARAMS = VehicleParams.table2()
CASES = [  # (distribution, torque limit [N m], hold compensation, controller model)
    ("paper", math.inf, False, "paper"),
    ("paper", 1.0, True, "exact"),
    ("min_norm", 1.0, False, "exact"),
    ("bounded", 1.0, False, "exact"),
]


def _trajectory(name: str, corner: str) -> Trajectory:
    sc = next(s for s in scenarios(quick=True) if s.name == name)
    return Trajectory.from_poses(sc.poses, nominal_speed=sc.speed, corner=corner, max_accel=sc.max_accel)


@pytest.mark.parametrize("name", ["step", "trajectory1"])
@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}-{'zoh' if c[2] else 'plain'}" for c in CASES])
def test_one_vehicle_equals_the_reproduce_loop(name: str, case: tuple) -> None:
    dist, limit, hold, variant = case
    traj = _trajectory(name, "blend")
    ctrl = InverseDynamicsController(
        AsocModel(PARAMS, variant), torque_limit=limit, hold_period=0.005 if hold else None, torque_distribution=dist
    )
    ref = simulate(AsocModel(PARAMS, "exact"), ctrl, traj, t_end=traj.duration, hold=hold)
    run = simulate_batch(
        [traj], PARAMS, t_end=traj.duration, controller_variant=variant, torque_limit=limit,
        torque_distribution=dist, hold_compensation=hold,
    )
    np.testing.assert_allclose(run.state[0, :, 0:3], ref.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.state[0, :, 3:6], ref.velocity, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.tau[0], ref.tau, rtol=0, atol=1e-12)
    assert run.saturation_count[0] == ref.saturation_count
    err = np.hypot(*(ref.pose[:, 0:2] - ref.pose_d[:, 0:2]).T)
    assert run.max_position_error[0] == pytest.approx(err.max(), abs=1e-12)
    assert run.rms_position_error()[0] == pytest.approx(math.sqrt(np.mean(err**2)), abs=1e-12)
    assert run.peak_torque[0] == pytest.approx(np.abs(ref.tau).max(), abs=1e-12)


def test_vehicles_are_independent_with_their_own_parameters_gains_and_references() -> None:
    trajs = [_trajectory("trajectory1", "blend"), _trajectory("step", "impulse")]
    heavy = VehicleParams.from_mapping({**PARAMS.to_mapping(), "chassis_mass": 5.0})
    kp = np.array([[3.0, 3.0, 3.0], [5.0, 4.0, 6.0]])
    t_end = 2.0
    both = simulate_batch(trajs, [PARAMS, heavy], t_end=t_end, kp=kp, kd=(1.0, 2.0, 1.5), torque_limit=[math.inf, 2.0])
    for v in range(2):
        one = simulate_batch(
            [trajs[v]], [PARAMS, heavy][v], t_end=t_end, kp=kp[v], kd=(1.0, 2.0, 1.5), torque_limit=[math.inf, 2.0][v]
        )
        np.testing.assert_array_equal(both.state[v], one.state[0])
        np.testing.assert_array_equal(both.final_state[v], one.final_state[0])
    assert not np.array_equal(both.state[0], both.state[1])


def test_no_log_gives_the_same_metrics() -> None:
    traj = _trajectory("step", "blend")
    a = simulate_batch([traj] * 3, PARAMS, t_end=1.0)
    b = simulate_batch([traj] * 3, PARAMS, t_end=1.0, log=False)
    assert b.state is None
    assert b.tau is None
    np.testing.assert_array_equal(a.final_state, b.final_state)
    np.testing.assert_array_equal(a.sum_sq_position_error, b.sum_sq_position_error)


def test_invalid_arguments() -> None:
    traj = _trajectory("step", "blend")
    with pytest.raises(ClosedLoopError, match="distribution"):
        simulate_batch([traj], PARAMS, t_end=1.0, torque_distribution="fast")  # type: ignore[arg-type]
    with pytest.raises(ClosedLoopError, match="integer"):
        simulate_batch([traj], PARAMS, t_end=1.0, physics_rate=1500.0, control_rate=1000.0)
    with pytest.raises(ClosedLoopError, match="VehicleParams"):
        simulate_batch([traj] * 3, [PARAMS, PARAMS], t_end=1.0)
    with pytest.raises(ClosedLoopError, match="kp"):
        simulate_batch([traj] * 2, PARAMS, t_end=1.0, kp=np.ones((3, 3)))
    with pytest.raises(ClosedLoopError, match="x0"):
        simulate_batch([traj], PARAMS, t_end=1.0, x0=np.zeros((1, 3)))
    with pytest.raises(ClosedLoopError, match="no trajectories"):
        simulate_batch([], PARAMS, t_end=1.0)
