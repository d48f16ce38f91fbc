"""The simulation core: many arenas in one pymunk Space, stepped as one; the PettingZoo env
is its one-arena view, and an arena's run does not depend on the arenas beside it."""

import dataclasses

import numpy as np
import pytest

from swarmsearch_env import SwarmSearchEnv
from swarmsearch_env.config import EnvConfig
from swarmsearch_env.core import SwarmCore
from swarmsearch_env.scenario import CommsSpec, FaultSpec, get_scenario
from swarmsearch_env.vector import make_vec_env
from swarmsearch_env.world import World


def core_of(scenario: object, n_arenas: int, **options: object) -> SwarmCore:
    return SwarmCore(scenario, EnvConfig(**options), n_arenas)


def single_step(env: SwarmSearchEnv, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs, rew, *_ = env.step({a: commands[i] for i, a in enumerate(env.possible_agents)})
    zero = np.zeros(env.obs_size, np.float32)
    return (np.stack([obs.get(a, zero) for a in env.possible_agents]),
            np.array([rew.get(a, 0.0) for a in env.possible_agents]))


def neighbour_free(env: SwarmSearchEnv) -> np.ndarray:
    """Observation columns other than the neighbour block (whose order may tie-break apart)."""
    keep = np.ones(env.obs_size, bool)
    keep[env.layout["neighbours"]] = False
    return keep


SCENARIOS = {
    "paper-arena": get_scenario("paper-arena"),
    "neighbourhood-comms": dataclasses.replace(
        get_scenario("paper-arena"), comms=CommsSpec(mode="neighbourhood", comm_range=1.0)),
    "delayed-lossy-comms": dataclasses.replace(
        get_scenario("paper-arena"), comms=CommsSpec(mode="swarm", delay_steps=2)),
    "dropout-and-actuator": dataclasses.replace(get_scenario("paper-interaction-4"), faults=(
        FaultSpec(kind="dropout", robot="robot_2", time=3.0),
        FaultSpec(kind="actuator", robot="robot_1", time=1.0, params={"wheel": 2, "factor": 0.0}),
    )),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_each_arena_is_the_single_env(name: str) -> None:
    """Arena 0 is bit for bit the single env of the same seed; arena 2 (offset in the Space),
    restarted with episode seed 7, agrees to 1e-6 with the single env reset with seed 7.

    Each arena gets its own random commands, so the arenas also show they do not interact;
    random commands at full speed drive the robots into walls, boxes and each other.
    """
    scenario = SCENARIOS[name]
    options = dict(dead_agents="keep", max_time=15.0)
    singles = [SwarmSearchEnv(scenario, **options) for _ in range(2)]
    batch = core_of(scenario, 3, **options)
    obs_b = batch.reset(seed=0)
    obs_b[2] = batch.reset_arenas([2], seeds=[7])[2]
    keep = neighbour_free(singles[0])
    for seed, arena, env in zip((0, 7), (0, 2), singles, strict=True):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs_b[arena][:, keep],
                                      np.stack([obs[a] for a in env.possible_agents])[:, keep])
    rng = np.random.default_rng(1)
    high = singles[0].core.high
    contacts = 0
    for _ in range(100):
        commands = rng.uniform(-1.0, 1.0, (3, batch.n_robots, 3)) * high
        obs_b, rew_b, done, _ = batch.step(commands)
        obs0, rew0 = single_step(singles[0], commands[0])
        obs2, rew2 = single_step(singles[1], commands[2])
        np.testing.assert_array_equal(obs_b[0], obs0)
        np.testing.assert_array_equal(rew_b[0], rew0)
        np.testing.assert_allclose(obs_b[2][:, keep], obs2[:, keep], atol=1e-6)
        np.testing.assert_allclose(rew_b[2], rew2, atol=1e-6)
        contacts = singles[0].world.contacts.static_events.sum()
        assert not done.any()
    assert contacts > 5, "the run should have hit something"
    assert batch.episode_metrics(0)["collisions_total"] == singles[0].episode_metrics()[
        "collisions_total"]
    if name == "dropout-and-actuator":
        assert batch.episode_metrics(0)["failed"] == ["robot_2"]
        assert not batch.alive[:, 1].any() and np.all(obs_b[:, 1] == 0.0)


def test_a_restarted_arena_starts_like_a_fresh_env_and_leaves_the_others() -> None:
    env = SwarmSearchEnv("paper-arena", dead_agents="keep")
    batch = core_of("paper-arena", 2)
    first = batch.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        batch.step(rng.uniform(-1, 1, (2, 8, 3)) * env.core.high)
    poses_arena0 = batch.world.poses[:8].copy()
    energy_arena0 = batch.world.drive_state.energy[:8].copy()
    fresh = batch.reset_arenas(np.array([False, True]))
    np.testing.assert_array_equal(fresh[1], first[1])
    np.testing.assert_array_equal(batch.world.poses[:8], poses_arena0)
    np.testing.assert_array_equal(batch.world.drive_state.energy[:8], energy_arena0)
    assert np.all(batch.world.drive_state.energy[8:] == 0.0)
    assert batch.steps.tolist() == [30, 0]
    assert batch.world.contacts.static_events[8:].sum() == 0


def test_same_seed_same_run_through_auto_resets() -> None:
    def run(seed: int) -> np.ndarray:
        venv = make_vec_env("paper-interaction-4", 3, seed=seed, max_time=2.0, ir_noise_volts=0.02,
                            localisation_noise=0.01)
        rng = np.random.default_rng(5)
        frames = [venv.reset()]
        for _ in range(45):  # two auto-resets of every arena
            frames.append(venv.step(rng.uniform(-1, 1, (venv.num_envs, 3)).astype(np.float32))[0])
        return np.stack(frames)

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_bad_commands_raise_and_leave_the_physics_alone() -> None:
    batch = core_of("paper-arena", 2)
    batch.reset(seed=0)
    poses = batch.world.poses.copy()
    commands = np.zeros((2, 8, 3))
    commands[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"\(1, 'robot_4'\)"):
        batch.step(commands)
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.zeros((8, 3)))
    np.testing.assert_array_equal(batch.world.poses, poses)
    obs, *_ = batch.step(np.full((2, 8, 3), 5.0))  # clipped to the action space, not an error
    assert np.all(np.isfinite(obs))
    assert np.abs(batch.world.velocities[:, :2]).max() <= 1.0 + 1e-6


def test_real_robots_drive_one_arena() -> None:
    real = {"robot_1": "http://127.0.0.1:9"}  # never contacted: nothing is reset
    core = SwarmCore("paper-arena", EnvConfig(), 1, real_robots=real)
    assert core.real_indices == [0] and core.real is not None
    with pytest.raises(ValueError, match="real robots drive one arena"):
        SwarmCore("paper-arena", EnvConfig(), 2, real_robots=real)
    with pytest.raises(ValueError, match="real robots drive one arena"):
        make_vec_env("paper-arena", 2, real_robots=real)
    assert make_vec_env("paper-arena", 1, real_robots=real).core.real_indices == [0]


def test_layouts_change_per_arena_and_the_sensors_see_the_new_boxes() -> None:
    venv = make_vec_env("random", 3, seed=0, n_robots=3, max_time=0.3, randomize_layout=True,
                        layout_pool=4)
    batch = venv.core
    venv.reset()
    venv.layout_pool.refresh = 1.0  # every draw builds a new layout
    names = [s.name for s in batch.scenarios]
    for _ in range(3):  # auto-reset at 0.3 s
        venv.step(np.zeros((9, 3), np.float32))
    assert all(new != old for new, old in zip((s.name for s in batch.scenarios), names,
                                              strict=True))
    for a, scenario in enumerate(batch.scenarios):
        env = SwarmSearchEnv(scenario, dead_agents="keep")
        obs, _ = env.reset(seed=0)
        ir = env.layout["ir"]  # the reading at the restart, on the arena's new layout
        np.testing.assert_allclose(batch.last_ir[a],
                                   np.stack([obs[x] for x in env.possible_agents])[:, ir],
                                   atol=1e-6)


def test_world_arenas_do_not_touch_and_reset_in_place() -> None:
    s = get_scenario("paper-arena")
    world = World([s, s])
    x0 = world.poses.copy()
    commands = np.zeros((16, 3))
    commands[:8, 0] = 1.0  # arena 0 drives into its +x wall
    for _ in range(60):
        world.step(commands)
    assert np.all(world.poses[:8, 0] <= s.arena.bounds()[1])
    np.testing.assert_allclose(world.poses[8:], x0[8:], atol=1e-9)  # arena 1 untouched
    assert world.contacts.static_events[:8].sum() > 0
    assert world.contacts.static_events[8:].sum() == 0
    world.reset_arena(0)
    np.testing.assert_array_equal(world.poses, x0)
    assert world.contacts.static_events.sum() == 0 and not world.bumper.any()
    assert np.all(world.drive_state.wheel_speed == 0.0)


def test_compiled_neighbours_equal_the_numpy_reference() -> None:
    from reference import nearest_neighbours_numpy

    from swarmsearch_env.comms import nearest_neighbours

    rng = np.random.default_rng(0)
    for trial in range(60):
        arenas, n, k = rng.integers(1, 4), rng.integers(1, 9), rng.integers(0, 5)
        if trial % 2:  # a lattice: many equal distances, where the order must tie-break alike
            positions = rng.integers(0, 4, (arenas, n, 2)) * 0.5
        else:
            positions = rng.uniform(0, 3, (arenas, n, 2))
        velocities = rng.normal(size=(arenas, n, 2))
        present = rng.random((arenas, n)) > 0.3
        comm_range = float(rng.choice([0.6, 1.2, np.inf]))
        expected = nearest_neighbours_numpy(positions, velocities, present, k, comm_range)
        np.testing.assert_array_equal(
            nearest_neighbours(positions, velocities, present, k, comm_range), expected)
        np.testing.assert_array_equal(
            nearest_neighbours(positions[0], velocities[0], present[0], k, comm_range),
            expected[0])
    far = nearest_neighbours(np.array([[0.0, 0.0], [5.0, 0.0]]), np.zeros((2, 2)),
                             np.ones(2, bool), 1, 1.0)
    assert not far[..., 4].any(), "out of range is not a neighbour"


def _nearest_all_pairs_kernel(positions, velocities, present, comm_range, out) -> None:
    """Every arena searched pair by pair (``comms._nearest_all_pairs``, the kernel the grid
    search falls back to in small arenas), for the grid's answers to be compared with."""
    from swarmsearch_env import comms

    distance = np.empty(positions.shape[1])
    for a in range(positions.shape[0]):
        comms._nearest_all_pairs(positions, velocities, present, comm_range, out, a, distance)


def _crowd(rng: np.random.Generator, n: int, kind: int) -> np.ndarray:
    """(n, 2) positions: spread, clusters, a lattice (many ties), or a lattice with outliers."""
    if kind == 0:
        return rng.uniform(0.0, float(rng.choice([3.0, 20.0])), (n, 2))
    if kind == 1:  # tight clusters, some robots on top of each other
        centres = rng.uniform(0.0, 30.0, (5, 2))
        xy = centres[rng.integers(0, 5, n)] + rng.normal(0.0, 0.2, (n, 2))
        xy[rng.integers(0, n, n // 10)] = centres[0]
        return xy
    side = int(np.ceil(np.sqrt(n)))
    k = np.arange(n)
    xy = np.column_stack([k % side, k // side]) * 0.5
    if kind == 3:  # a few far away, and a line
        xy[: n // 20] = rng.uniform(-200.0, 200.0, (n // 20, 2))
        xy[n // 20: n // 5, 1] = 7.0
    return xy


def test_grid_neighbours_equal_the_all_pairs_kernel() -> None:
    """Many robots: the grid search finds the all-pairs kernel's neighbours bit for bit."""
    from swarmsearch_env.comms import nearest_neighbours

    rng = np.random.default_rng(3)
    filled = []
    for trial in range(24):
        n = int(rng.choice([33, 64, 300, 600]))
        arenas, k = int(rng.integers(1, 4)), int(rng.choice([1, 4, 8, 40]))
        positions = np.stack([_crowd(rng, n, (trial + a) % 4) for a in range(arenas)])
        if trial % 6 == 5:  # non-finite positions: neither neighbours nor with any
            positions[0, rng.integers(0, n, 5)] = [[np.nan, 0.0], [np.inf, 1.0], [0.0, -np.inf],
                                                   [np.nan, np.nan], [1e300, 0.0]]
        velocities = rng.normal(size=(arenas, n, 2))
        present = rng.random((arenas, n)) > float(rng.choice([0.0, 0.3, 0.97]))
        comm_range = float(rng.choice([0.0, 0.5, 0.6, 2.0, 1e9, np.inf]))
        expected = np.zeros((arenas, n, k, 5))
        _nearest_all_pairs_kernel(positions, velocities, present, comm_range, expected)
        got = nearest_neighbours(positions, velocities, present, k, comm_range)
        np.testing.assert_array_equal(got, expected)
        filled.append(got[..., 4].mean())
    assert np.median(filled) > 0.5  # mostly full neighbourhoods: something was tested


def test_grid_neighbours_in_a_small_swarm_are_the_all_pairs_ones() -> None:
    """Up to BRUTE_FORCE_MAX robots an arena is searched pair by pair, as before."""
    from swarmsearch_env.cells import BRUTE_FORCE_MAX
    from swarmsearch_env.comms import nearest_neighbours

    rng = np.random.default_rng(4)
    for n in (2, 8, BRUTE_FORCE_MAX, BRUTE_FORCE_MAX + 1):
        positions = rng.integers(0, 3, (2, n, 2)) * 0.5
        velocities = rng.normal(size=(2, n, 2))
        present = rng.random((2, n)) > 0.2
        for comm_range in (0.5, np.inf):
            expected = np.zeros((2, n, 4, 5))
            _nearest_all_pairs_kernel(positions, velocities, present, comm_range, expected)
            np.testing.assert_array_equal(
                nearest_neighbours(positions, velocities, present, 4, comm_range), expected)


def test_batched_env_entry_point_runs_a_user_loop() -> None:
    import swarmsearch_env

    batch = swarmsearch_env.batched_env("paper-arena", n_arenas=4, max_time=1.0)
    obs = batch.reset(seed=0)
    assert obs.shape == (4, 8, 45) and obs.dtype == np.float32
    ends = 0
    for _ in range(25):
        obs, rewards, done, time_limit = batch.step(np.zeros((4, 8, 3)))
        assert rewards.shape == (4, 8) and done.shape == time_limit.shape == (4,)
        if done.any():
            ends += int(done.sum())
            assert time_limit[done].all()
            obs[done] = batch.reset_arenas(done)[done]
            assert np.all(obs[done][..., -1] == 1.0)  # fresh episodes: all the time left
    assert ends == 8
    with pytest.raises(ValueError, match="dead_agents"):
        swarmsearch_env.batched_env("paper-arena", 2, dead_agents="remove")


def delayed(delay: int) -> object:
    return dataclasses.replace(get_scenario("paper-arena"),
                               comms=CommsSpec(mode="swarm", delay_steps=delay))


def test_comms_delay_holds_reports_for_delay_steps() -> None:
    """A report reaches the others exactly delay_steps control steps after it is made."""
    from swarmsearch_env.comms import Comms

    spec = CommsSpec(mode="swarm", delay_steps=3)
    comms = Comms(spec, 2)
    rng = np.random.default_rng(0)
    positions = np.array([[0.0, 0.0], [1.0, 0.0]])
    linked = np.ones(2, bool)
    comms.reset(positions, np.array([5.0, 6.0]), linked, rng)
    heard = []
    for step in range(6):
        fitness = np.array([1.0, 6.0]) if step == 0 else np.array([9.0, 9.0])
        comms.update(positions, fitness, linked, rng)
        heard.append(comms.known_best_value[1])
    # robot 1's own best is 6; the 5 reported at the reset (t = 0) is heard at t = 3,
    # the 1 reported at t = 1 at t = 4
    assert heard == [6.0, 6.0, 5.0, 1.0, 1.0, 1.0]
    assert comms.known_best_value[0] == 1.0  # its own best needs no radio


def test_restarting_one_arena_leaves_the_others_messages_in_flight() -> None:
    runs = []
    for restart in (False, True):
        batch = core_of(delayed(3), 2)
        batch.reset(seed=0)
        commands = np.tile([0.3, 0.1, 0.0], (2, 8, 1))
        values = []
        for step in range(10):
            obs, *_ = batch.step(commands)
            values.append(obs[0, :, 23].copy())  # arena 0's swarm best, as told
            if restart and step == 4:
                batch.reset_arenas(np.array([False, True]))
        runs.append(np.stack(values))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_a_restarted_arena_with_delayed_comms_is_the_single_env() -> None:
    env = SwarmSearchEnv(delayed(2), dead_agents="keep")
    batch = core_of(delayed(2), 2)
    batch.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(7):
        batch.step(rng.uniform(-1, 1, (2, 8, 3)) * env.core.high)
    first = batch.reset_arenas(np.array([True, False]))
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(first[0], np.stack([obs[a] for a in env.possible_agents]))
    for _ in range(20):
        commands = rng.uniform(-1, 1, (2, 8, 3)) * env.core.high
        obs_b, rew_b, _, _ = batch.step(commands)
        obs0, rew0 = single_step(env, commands[0])
        np.testing.assert_array_equal(obs_b[0], obs0)


def test_an_ended_arena_is_held_until_it_is_restarted() -> None:
    batch = core_of("paper-arena", 2, max_time=0.5)
    batch.reset(seed=0)
    commands = np.tile([0.5, 0.0, 0.0], (2, 8, 1))
    for _ in range(5):
        obs, rewards, done, time_limit = batch.step(commands)
    assert done.all() and time_limit.all()
    metrics = batch.episode_metrics(0)
    for _ in range(3):
        held, rewards, done, time_limit = batch.step(commands)
        np.testing.assert_array_equal(held, obs)
        assert np.all(rewards == 0.0) and done.all() and time_limit.all()
    assert batch.episode_metrics(0) == metrics and metrics["time"] == pytest.approx(0.5)
    batch.reset_arenas(np.array([True, False]))
    _, _, done, _ = batch.step(commands)
    assert done.tolist() == [False, True]


def test_reset_arenas_takes_indices_or_a_mask() -> None:
    batch = core_of("paper-arena", 4)
    batch.reset(seed=0)

    def run(steps: int) -> None:
        for _ in range(steps):
            batch.step(np.zeros((4, 8, 3)))

    run(3)
    batch.reset_arenas(np.array([0, 1, 2, 3]))  # indices, arena 0 included
    assert batch.steps.tolist() == [0, 0, 0, 0]
    run(2)
    batch.reset_arenas([2])
    assert batch.steps.tolist() == [2, 2, 0, 2]
    batch.reset_arenas(np.array([True, False, False, False]))
    assert batch.steps.tolist() == [0, 2, 0, 2]
    batch.reset_arenas([])
    assert batch.steps.tolist() == [0, 2, 0, 2]
    for bad in (np.array([True, False]), [4], [-1], [0.0, 1.0], [[0, 1]], "all"):
        with pytest.raises(ValueError, match="boolean mask of shape"):
            batch.reset_arenas(bad)


def test_commands_of_robots_that_are_not_live_are_ignored_not_validated() -> None:
    scenario = dataclasses.replace(get_scenario("open-arena"), faults=(
        FaultSpec(kind="dropout", robot="robot_2", time=0.1),))
    env = SwarmSearchEnv(scenario, dead_agents="keep", max_time=0.3)
    batch = SwarmCore(env.scenario, env.config, 2)
    batch.reset(seed=0)
    batch.step(np.zeros((2, 8, 3)))
    assert not batch.alive[:, 1].any()
    commands = np.zeros((2, 8, 3))
    commands[:, 1] = np.nan  # dropped robots: ignored, as in the single env
    batch.step(commands)
    _, _, done, _ = batch.step(commands)
    assert done.all()
    batch.step(np.full((2, 8, 3), np.inf))  # ended arenas: every command ignored
    batch.reset_arenas([0])
    with pytest.raises(ValueError, match=r"\(0, 'robot_1'\)"):
        batch.step(np.full((2, 8, 3), np.inf))
    with pytest.raises(ValueError, match="real numbers"):
        batch.step(np.full((2, 8, 3), "0.1"))


@pytest.mark.parametrize("scenario", ["paper-interaction-4", "delayed-lossy"])
def test_an_arena_runs_the_same_whatever_runs_beside_it(scenario: str) -> None:
    """Arena 2's run, with every kind of step noise and packet loss, is bit for bit the same
    in a core of 3, 6 or 20 arenas, whatever the other arenas do and whenever they restart."""
    base = get_scenario("paper-interaction-4")
    if scenario == "delayed-lossy":
        base = dataclasses.replace(base, comms=CommsSpec(mode="swarm", delay_steps=2,
                                                         packet_loss=0.3))
    options = dict(max_time=15.0, localisation_noise=0.01, ir_noise_volts=0.02,
                   fitness_noise=0.01)

    def run(n_arenas: int) -> np.ndarray:
        core = core_of(base, n_arenas, **options)
        frames = [core.reset(seed=3)[2]]
        mine = np.random.default_rng(1)
        others = np.random.default_rng(n_arenas)
        for step in range(120):
            commands = others.uniform(-1, 1, (n_arenas, core.n_robots, 3)) * core.high
            commands[2] = mine.uniform(-1, 1, (core.n_robots, 3)) * core.high
            obs, *_ = core.step(commands)
            frames.append(obs[2])
            if step % 25 == 10:  # the others restart now and then
                core.reset_arenas([a for a in range(n_arenas) if a != 2])
        assert core.world.contacts.static_events.sum() > 0
        return np.stack(frames)

    first = run(3)
    np.testing.assert_array_equal(first, run(6))
    np.testing.assert_array_equal(first, run(20))


def test_several_scenarios_one_per_arena() -> None:
    core = SwarmCore(["paper-arena", "open-arena"], EnvConfig(n_robots=8), 3)
    core.reset(seed=0)
    assert [s.name for s in core.scenarios] == ["paper-arena", "open-arena", "paper-arena"]
    with pytest.raises(ValueError, match="same robots, timing and comms"):
        SwarmCore(["paper-arena", delayed(3)], EnvConfig(), 2)
