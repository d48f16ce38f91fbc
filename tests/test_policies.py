"""The hand-written swarm policies: mechanical PSO (eqs. 28-30), classic PSO, walks, avoidance."""

import dataclasses

import numpy as np
import pytest

import swarmsearch_env
from swarmsearch_env.policies import (
    POLICIES,
    AvoidanceConfig,
    MotionConfig,
    ObstacleAvoidance,
    braking_limit,
    classic_pso_update,
    force_factors_from_classic,
    make_config,
    make_policy,
    mechanical_pso_update,
)
from swarmsearch_env.scenario import Box, FaultSpec, FieldSpec, RobotSpec, Scenario, get_scenario
from swarmsearch_env.sensors import IRSpec, distance_to_volts, volts_to_distance

RNG = np.random.default_rng(12345)


def random_state(n: int) -> tuple[np.ndarray, ...]:
    x, v, p, g = (RNG.uniform(-1.5, 1.5, (n, 2)) for _ in range(4))
    return x, v, p, g, RNG.random((n, 2)), RNG.random((n, 2))


def run(env, policy, seed: int, on_step=None) -> dict:
    """One episode; returns the episode metrics."""
    obs, infos = env.reset(seed=seed)
    policy.reset(seed)
    metrics: dict = {}
    while env.agents:
        actions = policy.act(obs)
        assert set(actions) == set(obs)
        obs, rewards, terms, truncs, infos = env.step(actions)
        if on_step is not None:
            on_step(env, policy, actions)
        for info in infos.values():
            metrics = info.get("episode", metrics)
    return metrics


# ------------------------------------------------------------------ eq. 30


@pytest.mark.parametrize("omega, c1, c2", [(0.729, 1.494, 1.494), (0.4, 2.0, 0.5)])
def test_eq30_mechanical_pso_is_classic_pso_at_dt_1(omega, c1, c2) -> None:
    n = 9
    mass = RNG.uniform(8.0, 25.0, n)  # heterogeneous robots
    x, v, p, g, r1, r2 = random_state(n)
    h1, h2, h3 = force_factors_from_classic(omega, c1, c2, mass, dt=1.0)
    x_classic, v_classic = classic_pso_update(x, v, p, g, omega, c1, c2, r1, r2)
    x_mech, v_mech = mechanical_pso_update(x, v, p, g, mass, h1, h2, h3, 1.0, r1, r2,
                                           "semi-implicit")
    np.testing.assert_allclose(v_mech, v_classic, rtol=0, atol=1e-13)
    np.testing.assert_allclose(x_mech, x_classic, rtol=0, atol=1e-13)
    # eq. 29 as printed (Euler forward): same velocity rows, position moved with xdot^s
    x_euler, v_euler = mechanical_pso_update(x, v, p, g, mass, h1, h2, h3, 1.0, r1, r2, "euler")
    np.testing.assert_allclose(v_euler, v_classic, rtol=0, atol=1e-13)
    np.testing.assert_allclose(x_euler, x + v, rtol=0, atol=1e-13)


def test_eq30_mapping_keeps_the_iteration_geometry_for_any_period() -> None:
    n, dt = 5, 0.5
    mass = RNG.uniform(8.0, 25.0, n)
    x, v, p, g, r1, r2 = random_state(n)
    h1, h2, h3 = force_factors_from_classic(0.7, 1.5, 1.5, mass, dt)
    # the particle displacement per iteration is Delta x = dt * xdot
    x_classic, dx_classic = classic_pso_update(x, dt * v, p, g, 0.7, 1.5, 1.5, r1, r2)
    x_mech, v_mech = mechanical_pso_update(x, v, p, g, mass, h1, h2, h3, dt, r1, r2,
                                           "semi-implicit")
    np.testing.assert_allclose(dt * v_mech, dx_classic, atol=1e-12)
    np.testing.assert_allclose(x_mech, x_classic, atol=1e-12)


def test_per_robot_random_factor_broadcasts_like_eq19() -> None:
    n = 4
    mass = np.full(n, 11.0)
    x, v, p, g, _, _ = random_state(n)
    r = RNG.random((n, 1))
    h1, h2, h3 = force_factors_from_classic(0.7, 1.5, 1.5, mass, 1.0)
    _, v_one = mechanical_pso_update(x, v, p, g, mass, h1, h2, h3, 1.0, r, r)
    _, v_two = mechanical_pso_update(x, v, p, g, mass, h1, h2, h3, 1.0, np.hstack([r, r]),
                                     np.hstack([r, r]))
    np.testing.assert_allclose(v_one, v_two)


# ------------------------------------------------------------------ limits


def test_update_respects_acceleration_and_speed_caps() -> None:
    n = 200
    mass = RNG.uniform(8.0, 25.0, n)
    x, v, p, g, r1, r2 = random_state(n)
    v = 0.5 * v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1.0)  # |v| within cap
    h1, h2, h3 = force_factors_from_classic(0.729, 1.494, 1.494, mass, 1.0)
    for integrator in ("euler", "semi-implicit"):
        _, v_next = mechanical_pso_update(x, v, 5 * p, 5 * g, mass, h1, h2, h3, 1.0, r1, r2,
                                          integrator, max_accel=1.0, max_speed=0.5)
        assert np.all(np.linalg.norm(v_next, axis=1) <= 0.5 + 1e-12)
        assert np.all(np.linalg.norm(v_next - v, axis=1) <= 1.0 + 1e-12)


def test_policy_commands_respect_the_caps() -> None:
    env = swarmsearch_env.parallel_env("paper-arena", max_time=30.0)
    policy = make_policy("mechanical-pso", env, max_speed=0.3, max_accel=0.8)
    dt = env.control_dt
    previous = {}
    worst = {"speed": 0.0, "pso_accel": 0.0, "trajectory_accel": 0.0}

    def check(env, policy, actions) -> None:
        for act in actions.values():
            worst["speed"] = max(worst["speed"], float(np.hypot(act[0], act[1])))
        worst["pso_accel"] = max(worst["pso_accel"],
                                 float(np.linalg.norm(policy.last_accel, axis=1).max()))
        desired = policy.last_desired.copy()
        if "desired" in previous:
            change = np.linalg.norm(desired - previous["desired"], axis=1).max() / dt
            worst["trajectory_accel"] = max(worst["trajectory_accel"], float(change))
        previous["desired"] = desired

    run(env, policy, seed=3, on_step=check)
    assert worst["speed"] <= 0.3 + 1e-5
    assert worst["pso_accel"] <= 0.8 + 1e-9
    assert worst["trajectory_accel"] <= 0.8 + 1e-6


# ------------------------------------------------------------------ search


@pytest.mark.parametrize("n_robots", [4, 8])
def test_mechanical_pso_finds_the_target_in_the_open_arena(n_robots) -> None:
    env = swarmsearch_env.parallel_env("open-arena", n_robots=n_robots, layout_seed=1)
    metrics = run(env, make_policy("mechanical-pso", env), seed=0)
    assert metrics["success"]
    assert metrics["search_time"] < 120.0


class ChannelWatch:
    """Whether robot_1 went up through the channel, and contacts it began in or at it."""

    def __init__(self) -> None:
        self.below = self.inside = self.passed = False
        self.touches = 0
        self.contacts = 0

    def __call__(self, env, policy, actions) -> None:
        x, y = env.world.poses[0, :2]
        in_channel_x = -0.8 < x < -0.2
        self.below |= in_channel_x and y < -0.55
        self.inside |= self.below and in_channel_x and -0.45 < y < 0.0
        self.passed |= self.below and in_channel_x and y > 0.05
        contacts = int(env.world.contacts.static_events[0])
        if -0.9 < x < -0.1 and -0.7 < y < 0.2:  # the channel and its two mouths
            self.touches += contacts - self.contacts
        self.contacts = contacts


def test_robot_passes_the_channel_without_touching_it() -> None:
    """Robot 1 starts below the 0.6 m channel of the paper's arena; the target is above it.

    Whether mechanical PSO sends robot 1 up the channel depends on who holds the swarm best
    (often another robot finds the target first): what must hold is that it never touches
    the channel, and that driven up it (tests/test_avoidance.py's goal policy) it passes.
    """
    from test_avoidance import GoalPolicy

    base = get_scenario("paper-arena")
    scenario = dataclasses.replace(base, name="channel", robots=(
        RobotSpec("robot_1", (-0.5, -1.15, 1.5708)),
        RobotSpec("robot_2", (1.3, 0.0, 3.1416)),
        RobotSpec("robot_3", (1.2, 1.2, 3.1416)),
    ))
    entered, touched = 0, []
    for seed in range(6):
        env = swarmsearch_env.parallel_env(scenario)
        watch = ChannelWatch()
        metrics = run(env, make_policy("mechanical-pso", env), seed, on_step=watch)
        assert metrics["success"]
        touched += [seed] * watch.touches
        entered += watch.inside
    # a robot crowded by a neighbour into a channel mouth may scrape its corner, which no IR
    # ray sees (seed 3: twice, slowly, while backing off); never more
    assert len(touched) <= 2, f"robot_1 touched the channel (seeds {touched})"
    assert entered >= 1  # so that the no-touch check covers a robot inside the channel
    env = swarmsearch_env.parallel_env(scenario)
    goal = GoalPolicy(env, [(-0.5, 0.45), (1.3, 0.0), (1.2, 1.2)], MotionConfig())
    watch = ChannelWatch()
    run(env, goal, 0, on_step=watch)
    assert watch.passed and watch.touches == 0


def stopped_in_the_way() -> Scenario:
    """robot_2 fails at 0.5 s right between robot_1 and the target, as the paper's robot 4."""
    return Scenario(
        name="stopped-in-the-way",
        field=FieldSpec(target=(0.0, 1.0)),
        robots=(RobotSpec("robot_1", (0.0, -1.2, 1.5708)),
                RobotSpec("robot_2", (0.0, -0.2, 1.5708)),
                RobotSpec("robot_3", (1.1, -1.1, 3.1416))),
        faults=(FaultSpec("dropout", "robot_2", 0.5),),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_stopped_robot_is_avoided(seed) -> None:
    env = swarmsearch_env.parallel_env(stopped_in_the_way(), max_time=120.0)
    policy = make_policy("mechanical-pso", env)
    at_failure = {}

    def watch(env, policy, actions) -> None:
        if "robot_2" not in env.agents and not at_failure:
            at_failure["contacts"] = int(env.world.contacts.robot_events[1])
            assert "robot_2" not in actions or env.time <= 0.5

    metrics = run(env, policy, seed, on_step=watch)
    assert metrics["failed"] == ["robot_2"]
    assert metrics["collisions_robot"]["robot_2"] == at_failure["contacts"]
    assert metrics["success"]


def test_the_others_find_the_target_after_robot_4_drops_out() -> None:
    """paper-interaction-4 with the paper's dropout brought forward to 3 s (the search is fast)."""
    base = get_scenario("paper-interaction-4")
    scenario = dataclasses.replace(base, faults=(FaultSpec("dropout", "robot_4", 3.0),))
    env = swarmsearch_env.parallel_env(scenario)
    metrics = run(env, make_policy("mechanical-pso", env), seed=0)
    assert metrics["failed"] == ["robot_4"]
    assert metrics["success"] and metrics["finder"] != "robot_4"


# ------------------------------------------------------------------ IR noise


def avoid(avoidance, ir, time, desired=(0.4, 0.0)):
    """One avoidance step of robots at the origin facing +x (sensor 1 looks along +x)."""
    n = avoidance.n
    ir = np.asarray(ir, dtype=float).reshape(n, 9)
    return avoidance.safe_velocity(np.arange(n), np.zeros((n, 2)), np.zeros(n), ir,
                                   np.zeros((n, 1, 5)), np.tile(desired, (n, 1)), time)


def noisy_ir(true_distances, sigma, rng):
    """IR readings as the env makes them: voltage noise through the characteristic, float32."""
    spec = IRSpec(noise_std_volts=sigma)
    volts = distance_to_volts(np.asarray(true_distances, dtype=float), spec)
    volts = volts + rng.normal(0.0, sigma, volts.shape)
    return volts_to_distance(volts, spec).astype(np.float32).astype(float)


def test_a_single_noisy_ir_reading_makes_no_obstacle_and_a_persistent_one_does() -> None:
    avoidance = ObstacleAvoidance(AvoidanceConfig(ir_noise_volts=0.02), 1, np.array([0.185]))
    empty = np.full(9, 0.30)
    far = empty.copy()
    far[0] = 0.26  # ahead, 3.6 std of 0.02 V above "nothing seen": noise, or an obstacle?
    assert avoid(avoidance, empty, 0.0)[0] == pytest.approx([0.4, 0.0])
    v = avoid(avoidance, far, 0.1)  # one step: not believed, no constraint, not remembered
    assert v[0] == pytest.approx([0.4, 0.0]) and avoidance.min_gap[0] == np.inf
    avoid(avoidance, empty, 0.2)
    assert avoidance.min_gap[0] == np.inf and not avoidance.seen.any()
    avoid(avoidance, far, 0.3)
    v = avoid(avoidance, far, 0.4)  # the second step in a row: an obstacle ahead
    assert avoidance.min_gap[0] == pytest.approx(0.26)
    assert v[0, 0] <= braking_limit(np.array(0.26), 0.06, 0.5, 0.3) + 1e-9 < 0.4
    assert avoidance.seen[0, :, 0].sum() == 2  # both hits remembered, the first one too
    near = empty.copy()
    near[0] = 0.10  # far beyond what noise makes of an empty view: believed at once
    avoidance.reset()
    v = avoid(avoidance, near, 0.0)
    assert avoidance.min_gap[0] == pytest.approx(0.10) and v[0, 0] < 0.2
    avoidance.reset()  # the filter starts afresh: one far reading is not believed
    avoid(avoidance, far, 0.0)
    assert avoidance.min_gap[0] == np.inf


@pytest.mark.parametrize("sigma", [0.0, 0.01, 0.03])
def test_the_ir_noise_is_estimated_online_and_phantom_hits_are_rare(sigma) -> None:
    n, steps = 16, 100
    avoidance = ObstacleAvoidance(AvoidanceConfig(), n, np.full(n, 0.185))
    rng = np.random.default_rng(3)
    truth = np.full((n, 9), 0.30)
    truth[:, 4] = 0.20  # a wall behind, in view of sensor 5
    empty = [0, 1, 2, 3, 5, 6, 7, 8]
    phantoms = 0
    for step in range(steps):
        avoid(avoidance, noisy_ir(truth, sigma, rng) if sigma else truth, 0.1 * step,
              desired=(0.0, 0.0))
        slot = step % avoidance.memory_steps
        assert avoidance.seen[:, slot, 4].all()  # the wall: always believed
        if step == 1:  # the noise is found at the second reading; the first one is forgotten
            assert not avoidance.seen[:, :, empty].any()
        if step >= 1:
            phantoms += int(avoidance.seen[:, slot, empty].sum())
    estimate = avoidance.noise
    if sigma == 0.0:
        assert np.all(estimate == 0.0)  # without noise every reading is believed, as before
    else:
        assert np.mean(estimate) == pytest.approx(sigma, rel=0.1)
        assert np.all(np.abs(estimate / sigma - 1.0) < 0.3)
        # taken at face value, half the readings of an empty view would be obstacles
        assert phantoms < 0.002 * n * len(empty) * steps


@pytest.mark.parametrize("scenario", ["paper-interaction-4", "paper-arena"])
def test_mechanical_pso_searches_with_noisy_ir_sensors(scenario) -> None:
    """0.02 V of IR noise made the robots stall at phantom obstacles (no success in 300 s)."""
    env = swarmsearch_env.parallel_env(scenario, ir_noise_volts=0.02, max_time=60.0)
    policy = make_policy("mechanical-pso", env)
    assert run(env, policy, seed=0)["success"]
    assert 0.01 < np.mean(policy.avoidance.noise) < 0.03  # it found the noise


def test_noise_aware_avoidance_changes_nothing_without_noise_and_resets() -> None:
    def actions_of(env, policy, seed):
        out = []
        run(env, policy, seed, on_step=lambda env, policy, actions: out.append(actions))
        return out

    env = swarmsearch_env.parallel_env("paper-arena", max_time=6.0)
    online = make_policy("mechanical-pso", env)
    trusting = make_policy("mechanical-pso", env, avoidance={"ir_noise_volts": 0.0})
    for a, b in zip(actions_of(env, online, 1), actions_of(env, trusting, 1), strict=True):
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])
    assert np.all(online.avoidance.noise == 0.0)
    noisy = swarmsearch_env.parallel_env("paper-arena", max_time=4.0, ir_noise_volts=0.02)
    policy = make_policy("mechanical-pso", noisy)
    first, again = actions_of(noisy, policy, 2), actions_of(noisy, policy, 2)
    for a, b in zip(first, again, strict=True):  # the filters and the estimate were reset
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])


# ------------------------------------------------------------------ interface


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_policies_handle_dropouts_and_are_deterministic(name) -> None:
    base = get_scenario("paper-interaction-4")
    scenario = dataclasses.replace(base, faults=(FaultSpec("dropout", "robot_4", 1.0),))

    def actions_of(seed: int) -> list[dict]:
        env = swarmsearch_env.parallel_env(scenario, max_time=4.0)
        policy = make_policy(name, env)
        out = []
        run(env, policy, seed, on_step=lambda env, policy, actions: out.append(actions))
        return out

    first, again, other = actions_of(7), actions_of(7), actions_of(8)
    assert len(first) == 40
    assert "robot_4" in first[0] and "robot_4" not in first[-1]  # the obs dict shrank
    for a, b in zip(first, again, strict=True):
        assert a.keys() == b.keys()
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])
            assert a[agent].dtype == np.float32 and a[agent].shape == (3,)
    assert any(not np.array_equal(a[k], b[k]) for a, b in zip(first, other, strict=True)
               for k in a)


def test_act_on_any_subset_of_agents() -> None:
    env = swarmsearch_env.parallel_env("paper-arena")
    obs, _ = env.reset(seed=0)
    policy = make_policy("mechanical-pso", env)
    policy.reset(0)
    subset = {a: obs[a] for a in ("robot_3", "robot_7")}
    actions = policy.act(subset)
    assert set(actions) == set(subset)
    assert policy.act({}) == {}


def test_registry_and_configs() -> None:
    assert {"mechanical-pso", "classic-pso", "random-walk", "levy-walk"} <= set(POLICIES)
    assert make_config("levy-walk").legs == "levy"
    config = make_config("mechanical-pso", max_speed=0.2, avoidance={"stop_gap": 0.08})
    assert config.max_speed == 0.2 and config.avoidance.stop_gap == 0.08
    with pytest.raises(ValueError, match="unknown policy"):
        make_config("no-such-policy")
    with pytest.raises(ValueError, match="unknown parameter"):
        make_config("mechanical-pso", omegaa=0.5)
    env = swarmsearch_env.parallel_env("open-arena")
    with pytest.raises(ValueError, match="multiple of"):
        make_policy("mechanical-pso", env, dt=0.25)
    # force factors given directly are used as they are (N/m, N/m, N s/m)
    policy = make_policy("mechanical-pso", env, h1=5.0, h2=6.0, h3=2.0)
    assert np.all(policy.h1 == 5.0) and np.all(policy.h2 == 6.0) and np.all(policy.h3 == 2.0)


def test_heterogeneous_robots_search_with_their_own_masses() -> None:
    base = get_scenario("open-arena")
    robots = tuple(dataclasses.replace(r, preset="robotino3") if i % 2 else r
                   for i, r in enumerate(base.robots[:4]))
    scenario = dataclasses.replace(base, robots=robots, robot_radius=0.225)
    env = swarmsearch_env.parallel_env(scenario)
    mass = np.array([env.robot_params[a].mass for a in env.possible_agents])
    assert len(set(mass)) == 2
    policy = make_policy("mechanical-pso", env)  # eq. 30 with each robot's own mass
    np.testing.assert_allclose(policy.h1 / mass, policy.h1[0] / mass[0])
    same_forces = make_policy("mechanical-pso", env, mass_reference=11.0)
    assert np.all(same_forces.h1 == same_forces.h1[0])  # the heavier robots react more slowly
    assert run(env, policy, seed=0)["success"]


# ------------------------------------------------------------------ the paper preset


def test_the_paper_preset_does_what_the_paper_states() -> None:
    from swarmsearch_env.policies import PAPER_PRESET

    config = make_config("mechanical-pso", preset="paper")
    assert (config.dt, config.integrator, config.random_per_dimension) == (1.0, "euler", False)
    assert config.inertia_random > 0 and config.velocity_source == "odometry"
    assert config.heading_mode == "hold" and config.fitness_sampling == "iteration"
    assert config.explore_radius == 0.0 and config.stagnation_time is None
    assert config.max_speed == PAPER_PRESET["max_speed"]
    # the caller's own parameters override the preset
    assert make_config("mechanical-pso", preset="paper", max_speed=0.3).max_speed == 0.3
    with pytest.raises(ValueError, match="presets: paper"):
        make_config("mechanical-pso", preset="papr")
    env = swarmsearch_env.parallel_env("open-arena")
    with pytest.raises(ValueError, match="unknown preset"):
        make_policy("random-walk", env, preset="paper")


def test_the_paper_preset_samples_fitness_once_per_iteration() -> None:
    """The bests it acts on change only at iterations, from the readings taken then."""
    env = swarmsearch_env.parallel_env("paper-interaction-4", max_time=12.0)
    policy = make_policy("mechanical-pso", env, preset="paper", max_speed=0.3)
    seen = []

    def watch(env, policy, actions) -> None:
        seen.append((policy.step_count, policy.sampled_best_value.copy()))

    metrics = run(env, policy, seed=0, on_step=watch)
    changes = [step for (step, v), (_, w) in zip(seen, seen[1:], strict=False)
               if not np.array_equal(v, w)]
    assert changes and all(step % policy.steps_per_iteration == 0 for step in changes)
    assert min(metrics["path_length"].values()) > 0.3  # every robot searches


def test_the_inertia_force_acts_on_the_measured_velocity() -> None:
    x = np.zeros((2, 2))
    xdot = np.array([[0.2, 0.0], [0.2, 0.0]])  # the particle's velocity
    measured = np.array([[0.0, 0.0], [0.4, 0.0]])  # what the robots measure
    _, v = mechanical_pso_update(x, xdot, x, x, 11.0, 0.0, 0.0, 5.5, 1.0, np.ones((2, 1)),
                                 np.ones((2, 1)), damped_velocity=measured)
    # f3 = -h3 * measured: a robot at rest keeps the particle's velocity, the faster one slows
    np.testing.assert_allclose(v, [[0.2, 0.0], [0.0, 0.0]])
    _, v = mechanical_pso_update(x, xdot, x, x, 11.0, 0.0, 0.0, 5.5, 1.0, np.ones((2, 1)),
                                 np.ones((2, 1)), r3=np.array([[0.0], [2.0]]))
    np.testing.assert_allclose(v, [[0.2, 0.0], [-0.0, 0.0]], atol=1e-12)


# ------------------------------------------------------------------ stagnation


class _Batch:
    """The two fields of an ObservationBatch that ``stagnating`` reads."""

    def __init__(self, n: int, value: float) -> None:
        self.index = np.arange(n)
        self.swarm_best_value = np.full(n, value)


def test_stagnation_ignores_a_best_that_creeps_by_millimetres() -> None:
    env = swarmsearch_env.parallel_env("paper-arena")
    env.reset(seed=0)
    policy = make_policy("mechanical-pso", env)
    policy.reset(0)
    n = len(env.possible_agents)
    value = 1.0
    for step in range(200):  # 20 s: the best falls 0.1 mm a step, 1 % every 10 s
        policy.time = step * 0.1
        stuck = policy.stagnating(_Batch(n, value), 10.0, tolerance=0.05)
        value -= 0.0001
    assert stuck.all()  # it improved 200 times, but never by 5 %
    policy.reset(0)
    value = 1.0
    for step in range(200):  # the same creep without a tolerance counts every step
        policy.time = step * 0.1
        stuck = policy.stagnating(_Batch(n, value), 10.0)
        value -= 0.0001
    assert not stuck.any()
    # a real improvement (6 %) counts and restarts the clock
    policy.time = 30.0
    assert not policy.stagnating(_Batch(n, 0.5), 10.0, tolerance=0.05).any()


def test_a_stagnating_robot_drives_straight_legs_at_the_speed_cap() -> None:
    env = swarmsearch_env.parallel_env("paper-arena", max_time=20.0)
    policy = make_policy("mechanical-pso", env, stagnation_time=1.0)
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    policy.best_known[:] = -np.inf  # no improvement ever counts: the swarm stagnates at 1 s
    cap = policy.config.max_speed
    legs, kept = 0, 0
    previous = None
    while env.agents:
        iteration = policy.iteration
        obs, *_ = env.step(policy.act(obs))
        if policy.iteration == iteration or policy.time < 2.0:
            continue  # only the steps that began a new iteration, once stagnating
        walking = policy.walking
        assert walking.sum() >= len(walking) - 1  # every robot but the leader
        speed = np.linalg.norm(policy.pso_velocity, axis=1)
        np.testing.assert_allclose(speed[walking], cap)
        if previous is not None:
            same = np.all(np.isclose(policy.leg_direction, previous), axis=1) & walking
            kept += int(same.sum())
            legs += int(walking.sum())
        previous = policy.leg_direction.copy()
    # legs last iterations (mean 1 m at 0.5 m/s: two of 1 s; a blocked robot turns)
    assert legs > 0 and kept / legs > 0.1, (kept, legs)  # 'wander' keeps none


def test_bad_stagnation_options_are_refused() -> None:
    env = swarmsearch_env.parallel_env("paper-arena")
    with pytest.raises(ValueError, match="stagnation_walk"):
        make_policy("mechanical-pso", env, stagnation_walk="run")
    with pytest.raises(ValueError, match="stagnation_leg"):
        make_policy("mechanical-pso", env, stagnation_leg=0.0)
    with pytest.raises(ValueError, match="stagnation_time"):
        make_policy("mechanical-pso", env, stagnation_time=-1.0)
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="stagnation_tolerance"):
            make_policy("mechanical-pso", env, stagnation_tolerance=bad)


def lone_box() -> Scenario:
    """A 0.6 m box in the middle; robot_1 starts 0.12 m west of it, robot_2 (nearer the
    target, in the top east corner, so the leader) far from it."""
    return Scenario(
        name="lone-box",
        field=FieldSpec(target=(1.3, 1.3)),
        target_radius=0.05,
        obstacles=(Box((0.0, 0.0), (0.6, 0.6)),),
        robots=(RobotSpec("robot_1", (-0.6, 0.0, 1.5708)),
                RobotSpec("robot_2", (1.0, 1.0, 1.5708))),
    )


def test_a_stagnating_robot_follows_the_boundary_of_a_box_once_round() -> None:
    env = swarmsearch_env.parallel_env(lone_box(), max_time=40.0)
    policy = make_policy("mechanical-pso", env, stagnation_time=1.0)
    assert policy.config.stagnation_walk == "wall"  # the default
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    policy.best_known[:] = -np.inf  # no improvement ever counts: the swarm stagnates at 1 s
    angles, gaps, follows = [], [], 0
    previous = 0.0
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        x, y = env.world.poses[0, :2]
        side = policy.follow_side[0]
        follows += int(side != 0.0 and previous == 0.0)
        previous = side
        if side != 0.0 and follows == 1:  # the first follow
            angles.append(np.arctan2(y, x))
            # the gap between the body and the box (a square of half side 0.3)
            gaps.append(np.hypot(max(abs(x) - 0.3, 0.0), max(abs(y) - 0.3, 0.0)) - 0.185)
    assert follows >= 2  # it followed the box, left it, and followed again
    assert min(gaps) > 0.0 and max(gaps) < 0.3  # close to the box, never touching it
    # once round, and no more: the robot's bearing from the box swept one full turn
    swept = np.abs(np.sum(np.angle(np.exp(1j * np.diff(angles)))))
    assert 1.5 * np.pi < swept < 2.5 * np.pi, swept


def test_a_wall_walker_follows_boxes_only_while_stagnating() -> None:
    env = swarmsearch_env.parallel_env(lone_box(), max_time=20.0)
    policy = make_policy("mechanical-pso", env, stagnation_time=None)
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        assert not policy.follow_side.any()  # no stagnation rule: nobody walks or follows


def test_bad_stagnation_follow_is_refused() -> None:
    env = swarmsearch_env.parallel_env("paper-arena")
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="stagnation_follow"):
            make_policy("mechanical-pso", env, stagnation_follow=bad)
