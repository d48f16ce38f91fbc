"""The Robotino model: parameters, kinematics (eqs. 1-4) and the motor relations."""

import dataclasses
import math

import numpy as np
import pytest

from swarmsearch_env.robotino import (
    ROBOTINO2,
    ROBOTINO3,
    DriveModel,
    DriveState,
    RobotinoParams,
    body_to_global,
    body_to_wheel_speeds,
    global_to_body,
    global_to_wheel_speeds,
    make_params,
    required_currents,
    rotation_inverse,
    wheel_forces_to_body_wrench,
    wheel_matrix,
    wheel_speeds_to_body,
)


def eq1_matrix(phi: float, p: RobotinoParams) -> np.ndarray:
    """S_g of eq. (1), written out row by row as in the paper."""
    alpha = np.radians(p.wheel_angles_deg)
    return np.array(
        [[-math.sin(phi + a), math.cos(phi + a), p.wheel_distance] for a in alpha]
    )


def test_wheel_matrix_is_the_papers_s_l() -> None:
    s3 = math.sqrt(3) / 2
    R = ROBOTINO2.wheel_distance
    expected = np.array([[0, 1, R], [-s3, -0.5, R], [s3, -0.5, R]])
    np.testing.assert_allclose(wheel_matrix(ROBOTINO2), expected, atol=1e-15)


@pytest.mark.parametrize("phi", [0.0, 0.3, -1.2, 2.5, math.pi, 5.9])
def test_eq4_equals_eq1_for_any_orientation(phi: float) -> None:
    p = ROBOTINO2
    s_g = wheel_matrix(p) @ rotation_inverse(np.array(phi))  # eq. (4) factorisation
    np.testing.assert_allclose(s_g, eq1_matrix(phi, p), atol=1e-14)
    u_dot = np.array([[0.3, -0.2, 0.7]])
    omega = global_to_wheel_speeds(u_dot, np.array([phi]), wheel_matrix(p), p.wheel_radius)
    np.testing.assert_allclose(omega[0], eq1_matrix(phi, p) @ u_dot[0] / p.wheel_radius)


def test_forward_of_inverse_is_identity_vectorised() -> None:
    rng = np.random.default_rng(0)
    params = [ROBOTINO2, ROBOTINO3, ROBOTINO2, make_params(overrides={"wheel_radius": 0.05})]
    s_l = np.stack([wheel_matrix(p) for p in params])
    radius = np.array([p.wheel_radius for p in params])
    v = rng.normal(size=(4, 3))
    omega = body_to_wheel_speeds(v, s_l, radius)
    np.testing.assert_allclose(wheel_speeds_to_body(omega, s_l, radius), v, atol=1e-12)
    phi = rng.uniform(-math.pi, math.pi, size=4)
    np.testing.assert_allclose(global_to_body(body_to_global(v, phi), phi), v, atol=1e-12)


def test_pure_rotation_gives_three_equal_wheel_speeds() -> None:
    omega = body_to_wheel_speeds(np.array([[0.0, 0.0, 1.5]]), wheel_matrix(ROBOTINO2), 0.04)
    np.testing.assert_allclose(omega[0], np.full(3, 1.5 * 0.125 / 0.04))


def test_wheel_forces_to_wrench_is_eq7() -> None:
    f = np.array([[1.0, 2.0, -0.5]])
    s3 = math.sqrt(3) / 2
    R = ROBOTINO2.wheel_distance
    s_i_t = np.array([[0, -s3, s3], [1, -0.5, -0.5], [R, R, R]])  # eq. (7)
    np.testing.assert_allclose(wheel_forces_to_body_wrench(f, wheel_matrix(ROBOTINO2))[0],
                               s_i_t @ f[0])


def test_s_l_transpose_s_l_is_isotropic_for_both_presets() -> None:
    # the drive model folds rotor inertia into the body mass; this is why that is exact
    for p in (ROBOTINO2, ROBOTINO3):
        s = wheel_matrix(p)
        np.testing.assert_allclose(s.T @ s, np.diag([1.5, 1.5, 3 * p.wheel_distance**2]),
                                   atol=1e-14)


def test_stall_current_matches_motor_data() -> None:
    model = DriveModel([ROBOTINO2])
    state = DriveState.zeros(1)
    # shaft held still: rolling wheels on a robot that cannot move
    model.step(state, np.full((1, 3), 24.0), np.zeros((1, 3)), 0.01)
    np.testing.assert_allclose(state.current[0], 24.0 / 5.95, rtol=0.01)
    assert abs(ROBOTINO2.stall_current - 24.0 / 5.95) < 1e-12


def test_full_electrical_current_rises_with_time_constant_l_over_r() -> None:
    model = DriveModel([ROBOTINO2], full_electrical=True)
    state = DriveState.zeros(1)
    tau = ROBOTINO2.inductance / ROBOTINO2.resistance
    model.step(state, np.full((1, 3), 24.0), np.zeros((1, 3)), tau)
    np.testing.assert_allclose(state.current[0], (24 / 5.95) * (1 - math.exp(-1)), rtol=1e-9)


def test_no_load_speed_from_motor_data() -> None:
    p = ROBOTINO2
    # about 467 rad/s at the motor without friction, a little less with it
    assert 400 < p.no_load_motor_speed < 24 / p.back_emf_constant
    assert 1.0 < p.no_load_rim_speed < 1.17


def test_required_currents_of_a_steady_motion_balance_friction_only() -> None:
    p = ROBOTINO2
    c = required_currents(p, 0.4, np.array([0.0, 0.0, 2.0]), np.zeros(3))
    omega_m = 2.0 * p.wheel_distance / p.wheel_radius * p.gear_ratio
    expected = (p.viscous_friction * omega_m + p.coulomb_friction) / p.torque_constant
    np.testing.assert_allclose(c, np.full(3, expected))


def test_required_currents_of_an_acceleration_follow_newton() -> None:
    p = ROBOTINO2
    accel = np.array([0.5, 0.0, 0.0])
    c = required_currents(p, 0.0, np.zeros(3), accel)
    f = p.torque_constant * p.gear_ratio * c / p.wheel_radius
    j_wheel = p.rotor_inertia * p.gear_ratio**2
    # wheel forces accelerate body and reflected rotor inertia
    wrench = wheel_forces_to_body_wrench(f[None], wheel_matrix(p))[0]
    m_eff = p.mass + 1.5 * j_wheel / p.wheel_radius**2
    np.testing.assert_allclose(wrench, [m_eff * 0.5, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize(
    "field, value",
    [("mass", -1.0), ("wheel_radius", 0.0), ("resistance", float("nan")),
     ("battery_voltage", float("inf")), ("traction_coefficient", -0.1),
     ("drive_delay", -0.01), ("drive_delay", 60.0)],
)
def test_invalid_parameters_fail_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        RobotinoParams(**{field: value})


def test_wheel_angles_must_be_120_degrees_apart() -> None:
    with pytest.raises(ValueError, match="wheel_angles_deg"):
        RobotinoParams(wheel_angles_deg=(0.0, 90.0, 240.0))


def test_make_params_overrides_and_rejects_unknown_names() -> None:
    p = make_params("robotino3", {"mass": 25.0})
    assert p.mass == 25.0 and p.gear_ratio == 32.0
    with pytest.raises(ValueError, match="masss"):
        make_params("robotino2", {"masss": 1.0})
    with pytest.raises(ValueError, match="robotino9"):
        make_params("robotino9")


def test_identified_preset_is_the_identified_loop_at_the_wheel() -> None:
    p = make_params("robotino2-identified")
    # PARAMETERS.md gives k_p, k_i at the motor shaft; the PI here acts on the wheel speed
    assert p.speed_kp == pytest.approx(1.67 * 16) and p.speed_ki == pytest.approx(0.00114 * 16)
    assert p.drive_delay == 0.15
    assert make_params("robotino2").drive_delay == 0.0  # today's drive stays the default
    assert dataclasses.replace(p, speed_kp=0.6, speed_ki=6.0, drive_delay=0.0) == ROBOTINO2


def test_delayed_setpoints_interpolate_between_substeps() -> None:
    model = DriveModel([make_params(overrides={"drive_delay": 0.025})])
    state = DriveState.zeros(1, model.history_length(0.01))
    out = [model.delayed_setpoints(state, np.full((1, 3), float(k + 1)), 0.01)[0, 0]
           for k in range(6)]
    # 2.5 substeps late: halfway between the set-points of 2 and 3 substeps ago (0 before)
    np.testing.assert_allclose(out, [0.0, 0.0, 0.5, 1.5, 2.5, 3.5])
