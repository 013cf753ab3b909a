"""The wheel motors' torque-speed envelope (asoc_ugv_sim.actuators) and its use by the command gate.

Closed forms of the assumed DC gearmotor (docs/model.md, "Actuators"): driving torque
``tau_s (1 - |w| / w0)``, none beyond ``w0``; braking (torque against the motion) and any
torque at rest up to ``tau_s``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from asoc_ugv_sim.actuators import MotorLimits, available_torque
from asoc_ugv_sim.command_gate import CommandGate

TAU_S = 10.0  # [N m]
W0 = 75.0  # [rad/s]


def test_available_torque_closed_forms_at_rest_half_and_no_load_speed() -> None:
    w = np.array([0.0, W0 / 2, -W0 / 2, W0, 2 * W0, -W0])
    np.testing.assert_allclose(available_torque(w, TAU_S, W0), [TAU_S, TAU_S / 2, TAU_S / 2, 0.0, 0.0, 0.0])
    assert available_torque(np.array([0.3 * W0]), TAU_S, W0)[0] == pytest.approx(0.7 * TAU_S)


def test_driving_is_limited_by_speed_braking_up_to_the_stall_torque() -> None:
    m = MotorLimits(TAU_S, W0)
    tau = np.array([1e12, -1e12, 1e12, -1e12, 1e12, -1e12, 3.0, -3.0])
    w = np.array([0.0, 0.0, W0 / 2, -W0 / 2, W0, 2 * W0, W0 / 2, 0.9 * W0])
    # at rest: tau_s either way; driving at w0/2: tau_s/2; driving at w0: 0; braking beyond w0:
    # tau_s; 3 N m driving at w0/2 is within tau_s/2 = 5; -3 N m against +0.9 w0 is braking
    np.testing.assert_allclose(m.clamp(tau, w), [TAU_S, -TAU_S, TAU_S / 2, -TAU_S / 2, 0.0, -TAU_S, 3.0, -3.0])


def test_small_torques_inside_the_envelope_pass_unchanged() -> None:
    m = MotorLimits(TAU_S, W0)
    tau = np.array([1.6, -1.6, 0.0, 2.0])
    w = np.array([37.5, -37.5, 80.0, -10.0])  # 3 m/s at r = 0.08 m is 37.5 rad/s: tau_s/2 = 5 > 1.6
    assert np.array_equal(m.clamp(tau, w), tau)


def test_infinite_limits_mean_none() -> None:
    w = np.array([0.0, W0, 1e6])
    assert np.all(MotorLimits(math.inf, math.inf).clamp(np.array([1e300, -1e300, 1e300]), w) == [1e300, -1e300, 1e300])
    assert np.array_equal(MotorLimits(TAU_S, math.inf).clamp(np.array([50.0, 50.0, -50.0]), w), [TAU_S, TAU_S, -TAU_S])
    # no torque limit, but no drive beyond the no-load speed (inf * 0 must not give nan)
    np.testing.assert_array_equal(MotorLimits(math.inf, W0).clamp(np.array([5e3, 5e3, 5e3]), w), [5e3, 0.0, 0.0])
    assert not MotorLimits(TAU_S, math.inf).speed_dependent


def test_gate_counts_values_beyond_the_envelope_at_arrival_and_limits_every_step() -> None:
    gate = CommandGate(4, limit=TAU_S, no_load_speed=W0)
    w = np.array([0.0, W0 / 2, W0 / 2, -W0])
    assert gate.check([8.0, 8.0, -8.0, 1e12], w) is None
    # 8 N m driving at w0/2 (limit 5) is beyond; -8 against +w0/2 is braking (limit 10); 1e12 is beyond
    assert (gate.clamped_values, gate.last_clamped) == (2, True)
    assert np.array_equal(gate.tau, [8.0, 8.0, -8.0, TAU_S])  # held clamped to the stall torque only
    np.testing.assert_allclose(gate.limit_step(gate.tau, w), [8.0, 5.0, -8.0, TAU_S])
    np.testing.assert_allclose(gate.limit_step(gate.tau, lambda: np.zeros(4)), [8.0, 8.0, -8.0, TAU_S])
    flat = CommandGate(4, limit=TAU_S)  # no speed dependence: the command itself, no speeds read
    assert flat.limit_step(flat.tau, lambda: pytest.fail("speeds read")) is flat.tau
