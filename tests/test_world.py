"""The pymunk world driven by the Robotino drive model: physical sanity."""

import math
import sys

import numpy as np
import pytest
from reference import ReferenceWorld, count_contacts_numpy

from swarmsearch_env.robotino import make_params
from swarmsearch_env.scenario import Box, RobotSpec, Scenario, Timing
from swarmsearch_env.world import World


def make_world(poses, obstacles=(), substeps=5, params=None, compiled=True, **kw) -> World:
    """A world of robots at ``poses``; ``compiled=False``: the numpy reference World
    (tests/reference.py); ``kw`` go to World (full_electrical)."""
    robots = tuple(RobotSpec(name=f"robot_{i + 1}", pose=tuple(p)) for i, p in enumerate(poses))
    scenario = Scenario(name="test", robots=robots, obstacles=tuple(obstacles),
                        timing=Timing(substeps=substeps))
    return (World if compiled else ReferenceWorld)(scenario, params=params, **kw)


def run(world: World, command, steps: int) -> None:
    commands = np.tile(np.asarray(command, float), (world.n_robots, 1))
    for _ in range(steps):
        world.step(commands)


@pytest.mark.parametrize("phi", [0.0, 0.9, -2.2, math.pi])
@pytest.mark.parametrize("direction", [0.0, 0.5, 1.7, -2.6])
def test_commanded_speed_is_reached_in_any_direction_and_orientation(phi, direction) -> None:
    world = make_world([(0.0, 0.0, phi)])
    command = [0.3 * math.cos(direction), 0.3 * math.sin(direction), 0.0]
    run(world, command, 20)  # 2 s: the speed loop has settled
    v = world.body_velocities()[0]
    assert np.linalg.norm(v[:2]) == pytest.approx(0.3, rel=0.05)
    np.testing.assert_allclose(v[:2], command[:2], atol=0.015)
    assert abs(v[2]) < 0.02
    # heading unchanged: the robot translates without turning
    assert abs((world.poses[0, 2] - phi + math.pi) % (2 * math.pi) - math.pi) < 0.02


def test_pure_rotation_turns_all_wheels_equally() -> None:
    world = make_world([(0.0, 0.0, 0.0)])
    run(world, [0.0, 0.0, 1.0], 20)
    assert world.velocities[0, 2] == pytest.approx(1.0, rel=0.02)
    speeds = world.drive_state.wheel_speed[0]
    np.testing.assert_allclose(speeds, speeds[0], rtol=1e-6)
    assert speeds[0] == pytest.approx(1.0 * 0.125 / 0.04, rel=0.02)
    np.testing.assert_allclose(world.poses[0, :2], 0.0, atol=1e-6)


def test_rotation_commanded_far_past_the_limit_saturates_at_no_load_speed() -> None:
    world = make_world([(0.0, 0.0, 0.0)])
    p = world.params[0]
    run(world, [0.0, 0.0, 100.0], 30)
    rim = world.velocities[0, 2] * p.wheel_distance
    np.testing.assert_allclose(world.drive_state.voltage[0], 24.0)
    assert rim == pytest.approx(p.no_load_rim_speed, rel=0.01)
    assert rim <= 24.0 / p.back_emf_constant / p.gear_ratio * p.wheel_radius  # 1.17 m/s


def test_sideways_speed_commanded_far_past_the_limit_is_bounded_by_the_motors() -> None:
    # along body x wheel 1 stands still and wheels 2 and 3 run at +-sqrt(3)/2 of the speed
    world = make_world([(0.0, -1.0, 0.0)])
    p = world.params[0]
    run(world, [10.0, 0.0, 0.0], 12)
    v = world.body_velocities()[0]
    limit = p.no_load_rim_speed / (math.sqrt(3) / 2)
    assert v[0] == pytest.approx(limit, rel=0.03)
    assert v[0] <= limit * 1.001


def test_energy_positive_grows_with_speed_and_zero_at_rest() -> None:
    energies = []
    for speed in (0.0, 0.2, 0.4):
        world = make_world([(0.0, -1.0, 0.0)])
        run(world, [speed, 0.0, 0.0], 20)
        energies.append(world.drive_state.energy[0])
        if speed == 0.0:
            assert world.drive_state.power[0] == 0.0
    assert energies[0] == 0.0
    assert 0.0 < energies[1] < energies[2]


def test_robot_driven_into_a_wall_stops_there_and_its_wheels_slip() -> None:
    world = make_world([(1.0, 0.0, 0.0)])
    run(world, [0.5, 0.0, 0.0], 30)
    r = world.params[0].body_radius
    assert world.poses[0, 0] == pytest.approx(1.5 - r, abs=2e-3)  # touching, not through
    assert world.poses[0, 0] <= 1.5 - r + 1e-3
    assert abs(world.velocities[0, 0]) < 1e-3
    assert world.drive_state.slipping[0, 1:].all()  # wheels 2 and 3 drive along x
    rim = world.drive_state.wheel_speed[0] * world.params[0].wheel_radius
    assert np.all(np.abs(rim[1:]) > 0.1)  # spinning while the body stands
    assert world.bumper[0] and world.contacts.static_events[0] >= 1


def test_robot_slides_off_a_wall_when_command_reverses() -> None:
    world = make_world([(1.0, 0.0, 0.0)])
    run(world, [0.5, 0.0, 0.0], 20)
    run(world, [-0.3, 0.0, 0.0], 20)
    assert world.body_velocities()[0, 0] == pytest.approx(-0.3, rel=0.05)
    assert not world.drive_state.slipping.any()


def test_head_on_robots_do_not_interpenetrate() -> None:
    world = make_world([(-0.6, 0.0, 0.0), (0.6, 0.0, math.pi)])
    run(world, [0.6, 0.0, 0.0], 40)
    gap = np.linalg.norm(world.poses[0, :2] - world.poses[1, :2])
    assert gap >= 2 * 0.185 - 2e-3
    assert world.contacts.robot_events.min() >= 1


def test_robots_never_leave_the_arena_or_enter_obstacles() -> None:
    rng = np.random.default_rng(3)
    box = Box(center=(0.0, 0.0), size=(0.6, 0.6))
    poses = [(-1.0, -1.0, 0.0), (1.0, 1.0, 1.0), (-1.0, 1.0, 2.0), (1.0, -1.0, 3.0)]
    world = make_world(poses, obstacles=[box])
    # contacts are resolved after they are found, so a robot at 1 m/s may sink in by up to
    # one substep of travel (2 cm at 50 Hz) before it is pushed out: allow 1.2 cm
    tolerance = 0.012
    for _ in range(300):
        world.step(rng.uniform(-1.0, 1.0, size=(4, 3)) * [1.0, 1.0, 3.0])
        xy = world.poses[:, :2]
        assert np.all(np.abs(xy) <= 1.5 - 0.185 + tolerance)
        # distance from robot centre to the box is at least the body radius
        d = np.maximum(np.abs(xy) - 0.3, 0.0)
        assert np.all(np.linalg.norm(d, axis=1) >= 0.185 - tolerance)


def test_same_commands_give_bit_identical_trajectories_over_3000_steps() -> None:
    poses = [(-1.0, -1.0, 0.0), (1.0, 1.0, 1.0), (-1.0, 1.0, 2.0), (0.5, -1.0, 3.0)]
    box = Box(center=(0.0, 0.2), size=(0.5, 0.4), angle=0.3)
    trajectories = []
    for _ in range(2):
        world = make_world(poses, obstacles=[box])
        rng = np.random.default_rng(42)
        out = []
        for _ in range(3000):
            world.step(rng.uniform(-0.8, 0.8, size=(4, 3)))
            out.append(world.poses.copy())
        trajectories.append(np.array(out))
    assert np.array_equal(trajectories[0], trajectories[1])


def test_heterogeneous_masses_accelerate_differently() -> None:
    params = [make_params(overrides={"mass": 11.0}), make_params(overrides={"mass": 22.0})]
    world = make_world([(-1.2, -1.0, 0.0), (-1.2, -0.3, 0.0)], params=params)
    world.step(np.array([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    v = world.body_velocities()[:, 0]
    assert v[0] > v[1] > 0.0
    run(world, [0.5, 0.0, 0.0], 20)
    np.testing.assert_allclose(world.body_velocities()[:, 0], 0.5, rtol=0.05)


def test_voltage_mode_applies_the_voltages() -> None:
    world = make_world([(0.0, 0.0, 0.0)])
    commands = np.array([[6.0, 6.0, 6.0]])
    for _ in range(20):
        world.step(commands, voltages=True)
    np.testing.assert_allclose(world.drive_state.voltage[0], 6.0)
    assert world.velocities[0, 2] > 0.5  # equal voltages turn the robot
    np.testing.assert_allclose(world.poses[0, :2], 0.0, atol=1e-6)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_commands_raise_and_leave_the_state_intact(bad) -> None:
    world = make_world([(0.0, 0.0, 0.0), (0.8, 0.0, 0.0)])
    run(world, [0.2, 0.0, 0.0], 3)
    before = world.poses.copy()
    with pytest.raises(ValueError, match="robot_2"):
        world.step(np.array([[0.1, 0.0, 0.0], [bad, 0.0, 0.0]]))
    assert np.array_equal(world.poses, before)
    run(world, [0.2, 0.0, 0.0], 3)
    assert np.all(np.isfinite(world.poses))


def test_wrong_command_shape_raises() -> None:
    world = make_world([(0.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match="shape"):
        world.step(np.zeros((2, 3)))


def test_unpowered_robot_draws_nothing_and_stays_put() -> None:
    world = make_world([(-0.6, -1.0, 0.0), (0.0, 0.5, 0.0)])
    active = np.array([True, False])
    commands = np.array([[0.4, 0.0, 0.0], [0.4, 0.0, 0.0]])
    for _ in range(30):
        world.step(commands, active=active)
    assert world.drive_state.energy[1] == 0.0
    assert np.all(world.drive_state.current[1] == 0.0)
    np.testing.assert_array_equal(world.poses[1], [0.0, 0.5, 0.0])
    assert world.poses[0, 0] > 0.4


def test_external_robot_follows_the_set_pose_and_is_not_pushed() -> None:
    robots = (RobotSpec(name="robot_1", pose=(-0.6, 0.0, 0.0)),
              RobotSpec(name="robot_2", pose=(0.0, 0.0, 0.0), kind="real",
                        url="http://127.0.0.1:1"))
    world = World(Scenario(name="t", robots=robots))
    for _ in range(30):
        world.set_external_pose(1, (0.0, 0.0, 0.0))
        world.step(np.array([[0.4, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(world.poses[1], [0.0, 0.0, 0.0], atol=1e-9)
    assert world.poses[0, 0] < -0.37 + 2e-3
    world.set_external_pose(1, (0.1, 0.2, 0.5))
    world.step(np.zeros((2, 3)))
    np.testing.assert_allclose(world.poses[1], [0.1, 0.2, 0.5], atol=1e-9)


@pytest.mark.parametrize("voltages", [False, True])
@pytest.mark.parametrize("full_electrical", [False, True])
def test_compiled_kernel_matches_the_numpy_reference(voltages, full_electrical) -> None:
    # slips, walls, an obstacle, actuator faults, an unpowered robot, mixed masses
    poses = [(-1.0, -1.0, 0.0), (1.0, 1.0, 1.0), (-1.0, 1.0, 2.0), (0.5, -1.0, 3.0)]
    box = Box(center=(0.0, 0.2), size=(0.5, 0.4), angle=0.3)
    params = [make_params(overrides={"mass": 11.0 + 3 * i}) for i in range(4)]
    worlds = [make_world(poses, obstacles=[box], params=params, compiled=c,
                         full_electrical=full_electrical) for c in (True, False)]
    scale = np.array([[1, 1, 1], [0, 1, 1], [1, 0.5, 1], [1, 1, 1.0]])
    for w in worlds:
        w.drive.current_scale = scale
    rng = np.random.default_rng(1)
    slipped = 0
    for k in range(600):
        commands = rng.uniform(-1, 1, size=(4, 3)) * (24.0 if voltages else 1.0)
        for w in worlds:
            w.step(commands, voltages=voltages, active=np.array([True, True, True, k < 300]))
        slipped += worlds[0].drive_state.slipping.sum()
    assert slipped > 100  # the comparison covers slipping wheels
    np.testing.assert_allclose(worlds[0].poses, worlds[1].poses, atol=1e-8)
    np.testing.assert_allclose(worlds[0].drive_state.energy, worlds[1].drive_state.energy,
                               rtol=1e-8)
    np.testing.assert_allclose(worlds[0].drive_state.current, worlds[1].drive_state.current,
                               atol=1e-6)


def speed_trace(params, command, steps: int, **kw) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame speeds and poses (steps, 3) of one robot at 10 Hz holding ``command``."""
    world = make_world([(0.0, 0.0, 0.3)], params=[params], **kw)
    speeds, poses = [], []
    for _ in range(steps):
        world.step(np.array([command], float))
        speeds.append(world.body_velocities()[0].copy())
        poses.append(world.poses[0].copy())
    return np.array(speeds), np.array(poses)


def make_fast_world(params, compiled=True, **kw) -> World:
    """One robot, control period = one 20 ms substep (the default substep length)."""
    robots = (RobotSpec(name="robot_1", pose=(0.0, 0.0, 0.3)),)
    scenario = Scenario(name="t", robots=robots, timing=Timing(control_dt=0.02, substeps=1))
    return (World if compiled else ReferenceWorld)(scenario, params=[params], **kw)


def trace(world: World, command, steps: int) -> np.ndarray:
    out = []
    for _ in range(steps):
        world.step(np.array([command], float))
        out.append(world.body_velocities()[0].copy())
    return np.array(out)


@pytest.mark.parametrize("compiled", [True, False])
def test_drive_delay_shifts_the_response_by_the_delay(compiled) -> None:
    command = [0.25, -0.1, 0.8]
    base = trace(make_fast_world(make_params(), compiled=compiled), command, 40)
    late = trace(make_fast_world(make_params(overrides={"drive_delay": 0.06}),
                                 compiled=compiled), command, 40)
    # three substeps of nothing, then the undelayed response, step for step
    np.testing.assert_array_equal(late[:3], 0.0)
    np.testing.assert_allclose(late[3:], base[:-3], atol=1e-12)
    # a delay between two substeps gives a response between theirs (interpolated set-points)
    half = trace(make_fast_world(make_params(overrides={"drive_delay": 0.07}),
                                 compiled=compiled), command, 40)
    later = trace(make_fast_world(make_params(overrides={"drive_delay": 0.08}),
                                  compiled=compiled), command, 40)
    speed = [np.linalg.norm(t[:, :2], axis=1) for t in (late, half, later)]
    assert np.all(speed[0] >= speed[1] - 1e-12) and np.all(speed[1] >= speed[2] - 1e-12)
    assert speed[0][4] > speed[1][4] > speed[2][4]


def test_the_delay_holds_the_last_commands_after_a_stop_and_reset_forgets_them() -> None:
    world = make_fast_world(make_params(overrides={"drive_delay": 0.2}))
    trace(world, [0.3, 0.0, 0.0], 30)
    moving = trace(world, [0.0, 0.0, 0.0], 10)
    assert moving[8, 0] > 0.25  # 0.18 s after the stop the drive still runs the old command
    assert abs(trace(world, [0.0, 0.0, 0.0], 60)[-1, 0]) < 0.01
    trace(world, [0.3, 0.0, 0.0], 30)
    world.reset_arena(0)  # the commands in flight are gone with the episode
    np.testing.assert_allclose(trace(world, [0.0, 0.0, 0.0], 15), 0.0, atol=1e-12)


def test_identified_controller_is_stable_at_the_default_substep() -> None:
    identified = make_params("robotino2-identified")
    command = [0.3, 0.0, 0.0]
    coarse, coarse_pose = speed_trace(identified, command, 30)  # 5 substeps: 20 ms
    fine, fine_pose = speed_trace(identified, command, 30, substeps=50)  # 2 ms substeps
    assert make_world([(0.0, 0.0, 0.0)], params=[identified]).micro_steps[0] > 5
    # the delay, then a fast rise to a speed a few per cent short of the command (P droop)
    assert np.all(np.abs(coarse[:1, 0]) < 1e-9)
    assert 0.27 < coarse[-1, 0] < 0.295
    np.testing.assert_allclose(np.abs(np.diff(coarse[2:, 0])), 0.0, atol=1e-4)  # no ringing
    # as 2 ms substeps, once the set-point arrived (at 20 ms the 0.15 s delay falls between
    # two substeps: the step is spread over one, which keeps the distance travelled)
    np.testing.assert_allclose(coarse[2:], fine[2:], atol=1e-3)
    np.testing.assert_allclose(coarse_pose, fine_pose, atol=2e-3)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_robots_motion_does_not_depend_on_the_other_robots_drives(compiled) -> None:
    # each robot gets the drive updates its own loop needs, whatever the others need
    stiff = make_params("robotino2-identified", {"mass": 13.0})
    light = make_params("robotino2-identified", {"mass": 6.0})
    alone = make_world([(0.0, 0.0, 0.0)], params=[stiff], compiled=compiled)
    paired = make_world([(0.0, 0.0, 0.0), (0.9, 0.9, 0.0)], params=[stiff, light],
                        compiled=compiled)
    assert paired.micro_steps[1] > paired.micro_steps[0]
    for k in range(25):
        command = [0.0, 0.3 if k < 12 else -0.2, 0.8 if k % 5 else 0.0]
        alone.step(np.array([command]))
        paired.step(np.array([command, command]))
    np.testing.assert_array_equal(alone.poses[0], paired.poses[0])
    np.testing.assert_array_equal(alone.drive_state.wheel_speed[0],
                                  paired.drive_state.wheel_speed[0])


@pytest.mark.parametrize("full_electrical", [False, True])
def test_compiled_kernel_matches_the_numpy_reference_with_delays_and_micro_steps(
        full_electrical) -> None:
    poses = [(-1.0, -1.0, 0.0), (1.0, 1.0, 1.0), (-1.0, 1.0, 2.0), (0.5, -1.0, 3.0)]
    box = Box(center=(0.0, 0.2), size=(0.5, 0.4), angle=0.3)
    params = [make_params("robotino2-identified"),
              make_params(overrides={"drive_delay": 0.05, "mass": 8.0}),
              make_params(overrides={"drive_delay": 0.13}),
              make_params("robotino2-identified", {"drive_delay": 0.0, "mass": 15.0})]
    worlds = [make_world(poses, obstacles=[box], params=params, compiled=c,
                         full_electrical=full_electrical) for c in (True, False)]
    assert worlds[0].micro_steps.max() > 1 and worlds[0].micro_steps.min() == 1
    rng = np.random.default_rng(4)
    smooth = np.zeros((4, 3))
    slipped = np.zeros(4)
    for _ in range(300):
        # the stiff robots get slowly varying commands: a step makes their wheels slip at
        # once, and then a rounding difference of 1e-16 (sin(phi + alpha) is computed two
        # ways) can decide whether a wheel slips in this substep or the next
        smooth = np.clip(smooth + rng.normal(0.0, 0.003, size=(4, 3)), -0.3, 0.3)
        commands = rng.uniform(-1, 1, size=(4, 3))
        commands[[0, 3]] = smooth[[0, 3]]
        for w in worlds:
            w.step(commands)
        slipped += worlds[0].drive_state.slipping.any(axis=1)
    assert slipped[1] > 20 and slipped[2] > 20  # slipping wheels under micro-steps
    np.testing.assert_allclose(worlds[0].poses, worlds[1].poses, atol=1e-8)
    np.testing.assert_allclose(worlds[0].drive_state.energy, worlds[1].drive_state.energy,
                               rtol=1e-8)
    np.testing.assert_array_equal(worlds[0].drive_state.head, worlds[1].drive_state.head)
    np.testing.assert_allclose(worlds[0].drive_state.history, worlds[1].drive_state.history)


def test_bumper_releases_in_the_step_after_the_robot_leaves_the_wall() -> None:
    """pymunk keeps a pair's arbiter a few substeps after it separates: not a contact."""
    world = make_world([(1.0, 0.0, 0.0)])
    run(world, [0.5, 0.0, 0.0], 25)
    assert world.bumper[0] and world.contacts.touching[0] == 1
    for _ in range(20):
        run(world, [-0.3, 0.0, 0.0], 1)
        if 1.5 - world.params[0].body_radius - world.poses[0, 0] > 1e-4:
            break  # clear of the wall at the end of this step
    run(world, [-0.3, 0.0, 0.0], 1)  # a whole step away from it
    assert not world.bumper[0], "a contact that has ended still shows on the bumper"
    assert world.contacts.touching[0] == 0 and world.contacts.static_events[0] == 1


@pytest.mark.parametrize("compiled_counts", [True, False])
def test_contacts_of_real_robots_are_counted(compiled_counts, monkeypatch) -> None:
    """A real robot (kinematic) moved into a wall and into another real robot: both count."""
    import swarmsearch_env.world as world_module

    if not compiled_counts:
        monkeypatch.setattr(world_module, "count_contacts", count_contacts_numpy)
    robots = (RobotSpec(name="robot_1", pose=(1.0, 0.0, 0.0), kind="real", url="http://a"),
              RobotSpec(name="robot_2", pose=(0.0, 1.0, 0.0), kind="real", url="http://b"),
              RobotSpec(name="robot_3", pose=(0.0, -1.0, 0.0)))
    world = World(Scenario(name="t", robots=robots))
    for k in range(1, 12):  # robot_1 into the +x wall (x = 1.5) and past its surface
        world.set_external_pose(0, (1.0 + 0.04 * k, 0.0, 0.0))
        world.step(np.zeros((3, 3)))
    assert world.contacts.static_events[0] == 1 and world.bumper[0]
    for k in range(1, 12):  # robot_2 down onto robot_1's old place, now robot_1 is back
        world.set_external_pose(0, (0.6, 0.0, 0.0))
        world.set_external_pose(1, (0.6, 1.0 - 0.06 * k, 0.0))
        world.step(np.zeros((3, 3)))
    assert world.contacts.robot_events[:2].tolist() == [1, 1]
    assert world.contacts.robot_events[2] == 0 and not world.bumper[2]


@pytest.mark.parametrize("compiled_counts", [True, False])
def test_contact_counting_skips_arbiters_without_contact_points(compiled_counts) -> None:
    """A cached arbiter (count 0, kept after separation) is not a contact; a first one is."""
    import swarmsearch_env.world as world_module

    count = (world_module.count_contacts if compiled_counts
             else count_contacts_numpy)
    cols = world_module._ARBITER_COLUMNS
    ids = np.array([100, 200, 300], dtype=np.uintp)  # robots 0, 1, 2; 999 is the static body

    def row(a, b, first, n):
        r = np.zeros(4, np.uintp)
        r[cols] = [a, b, first, n]
        return r

    ints = np.concatenate([row(100, 999, 1, 1),   # robot 0 meets a wall
                           row(200, 300, 0, 0),   # robots 1 and 2 have just separated
                           row(300, 999, 0, 2)])  # robot 2 still on a wall (not new)
    static, robot = np.zeros(3, np.int64), np.zeros(3, np.int64)
    touching, touched = np.zeros(3, np.int64), np.zeros(3, bool)
    count(ints, cols, ids, np.arange(3, dtype=np.int64), static, robot, touching, touched)
    assert static.tolist() == [1, 0, 0] and robot.tolist() == [0, 0, 0]
    assert touching.tolist() == [1, 0, 1] and touched.tolist() == [True, False, True]


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_batch_buffers_free_their_memory() -> None:
    # pymunk's own batch Buffer never frees its C arrays (~1 kB per World, one World per
    # episode): 20000 buffers filled by a read would hold ~6 MB
    import ctypes
    import gc

    import pymunk
    import pymunk.batch as pmb

    from swarmsearch_env.world import Buffer

    space = pymunk.Space()
    for _ in range(9):
        body = pymunk.Body(1.0, 1.0)
        space.add(body, pymunk.Circle(body, 0.1))
    probe = Buffer()
    pmb.get_space_bodies(space, pmb.BodyFields.BODY_ID, probe)
    rows = len(np.frombuffer(probe.int_buf(), dtype=np.uintp))
    forces = np.arange(3.0 * rows)

    def churn(n: int) -> None:
        for _ in range(n):
            read = Buffer()
            pmb.get_space_bodies(space, pmb.BodyFields.POSITION | pmb.BodyFields.VELOCITY, read)
            written = Buffer()
            written.set_float_buf(forces)
            pmb.set_space_bodies(space, pmb.BodyFields.FORCE | pmb.BodyFields.TORQUE, written)
        gc.collect()
        ctypes.CDLL("libc.so.6").malloc_trim(0)

    churn(2000)  # warm up the allocator
    before = _rss_mb()
    churn(20000)
    assert _rss_mb() - before < 1.0
    assert forces.tolist() == list(range(3 * rows))  # the array set into one is not freed
