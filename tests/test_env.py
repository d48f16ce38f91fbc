"""The ParallelEnv as a researcher uses it: PettingZoo's API tests and our own semantics."""

import pickle

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, render_test, seed_test

import swarmsearch_env
from swarmsearch_env import observation_layout, parallel_env
from swarmsearch_env.scenario import FaultSpec, list_scenarios


def random_actions(env, rng):
    return {a: rng.uniform(env.action_space(a).low, env.action_space(a).high)
            for a in env.agents}


def test_pettingzoo_parallel_api() -> None:
    parallel_api_test(parallel_env("paper-arena", max_time=20.0), num_cycles=200)


def test_pettingzoo_seed_test_through_aec() -> None:
    seed_test(lambda: swarmsearch_env.env("open-arena", n_robots=4, max_time=10.0,
                                          ir_noise_volts=0.02), num_cycles=50)


def test_pettingzoo_render_test() -> None:
    render_test(lambda render_mode=None: parallel_env(
        "paper-arena", render_mode=render_mode, max_time=5.0) and swarmsearch_env.env(
        "paper-arena", render_mode=render_mode, max_time=5.0))


def test_spaces_are_the_same_objects_every_call() -> None:
    env = parallel_env()
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)


def test_metadata_follows_pettingzoo() -> None:
    env = parallel_env()
    assert set(env.metadata) >= {"render_modes", "name", "render_fps", "is_parallelizable"}
    assert env.metadata["is_parallelizable"] is True


def test_observation_layout_names_every_slot_once() -> None:
    layout = observation_layout(4)
    covered = np.zeros(45, int)
    for s in layout.values():
        covered[s] += 1
    assert np.all(covered == 1)
    env = parallel_env()
    assert env.observation_space("robot_1").shape == (45,)


def test_observation_contents_are_what_the_layout_says() -> None:
    env = parallel_env("paper-arena")
    obs, infos = env.reset(seed=0)
    L = env.layout
    o = obs["robot_1"]
    pose = env.world.poses[0]
    np.testing.assert_allclose(o[L["position"]], pose[:2], atol=1e-6)
    np.testing.assert_allclose(o[L["heading"]], [np.cos(pose[2]), np.sin(pose[2])], atol=1e-6)
    target = infos["robot_1"]["target"]
    assert o[L["fitness"]][0] == pytest.approx(np.linalg.norm(pose[:2] - target), abs=1e-5)
    assert np.all((o[L["ir"]] >= 0.04) & (o[L["ir"]] <= 0.30))
    assert o[L["time_remaining"]][0] == pytest.approx(1.0)
    # the swarm best is the best first reading in the swarm (evaluation centre)
    best = min(ob[L["fitness"]][0] for ob in obs.values())
    assert o[L["swarm_best_value"]][0] == pytest.approx(best, abs=1e-6)


def test_target_is_never_in_the_observation_but_is_in_state_and_infos() -> None:
    env = parallel_env("paper-arena")
    obs, infos = env.reset(seed=1)
    target = np.array([-0.5, 0.45], dtype=np.float32)
    for o in obs.values():
        for k in range(len(o) - 1):
            assert not np.allclose(o[k:k + 2], target, atol=1e-4)
    np.testing.assert_allclose(infos["robot_3"]["target"], target)
    np.testing.assert_allclose(env.state()[-3:-1], target)
    assert env.state().shape == env.state_space.shape


def test_state_is_in_state_space() -> None:
    env = parallel_env("paper-arena")
    env.reset(seed=0)
    assert env.state_space.contains(env.state())


def test_3000_steps_same_seed_bit_identical_observations() -> None:
    from dataclasses import replace

    from swarmsearch_env.scenario import get_scenario

    # a target that random actions never hit, so that the episode runs its 3000 steps
    scenario = replace(get_scenario("paper-arena"), target_radius=1e-9)
    runs = []
    for _ in range(2):
        env = parallel_env(scenario, max_time=400.0, ir_noise_volts=0.02,
                           localisation_noise=0.005)
        obs, _ = env.reset(seed=123)
        rng = np.random.default_rng(7)
        out = []
        for _ in range(3000):
            if not env.agents:
                break
            obs, *_ = env.step(random_actions(env, rng))
            out.append(np.stack([obs[a] for a in sorted(obs)]))
        runs.append(out)
    assert len(runs[0]) == len(runs[1]) == 3000
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)


def test_pickle_round_trip_continues_identically_from_reset() -> None:
    env = parallel_env("paper-arena")
    env.reset(seed=5)
    clone = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(0)
    for _ in range(50):
        act = random_actions(env, rng)
        o1, r1, *_ = env.step(act)
        o2, r2, *_ = clone.step(act)
        for a in o1:
            assert np.array_equal(o1[a], o2[a])
            assert r1[a] == r2[a]


def test_pickle_mid_episode_continues_closely() -> None:
    # pymunk does not pickle its solver caches, so a mid-episode copy agrees to
    # rounding, not bit for bit (reset rebuilds the Space for exact replays)
    env = parallel_env("paper-arena")
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(20):
        env.step(random_actions(env, rng))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        act = random_actions(env, rng)
        o1, *_ = env.step(act)
        o2, *_ = clone.step(act)
        for a in o1:
            np.testing.assert_allclose(o1[a], o2[a], atol=1e-3)


@pytest.mark.parametrize("name", list_scenarios())
def test_every_named_scenario_builds_and_steps(name: str) -> None:
    env = parallel_env(name, max_time=3.0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps = 0
    while env.agents:
        env.step(random_actions(env, rng))
        steps += 1
    assert steps == 30


def test_random_layout_scenario_builds() -> None:
    env = parallel_env("random", n_robots=6, layout_seed=3, max_time=1.0)
    obs, _ = env.reset(seed=0)
    assert len(obs) == 6


def test_random_layouts_can_draw_their_field_too() -> None:
    from swarmsearch_env.core import SwarmCore
    from swarmsearch_env.fields import FIELDS
    from swarmsearch_env.scenario import random_layout
    from swarmsearch_env.vector import make_vec_env

    env = parallel_env("random", layout_seed=3, layout_field="mixed", max_time=1.0)
    assert env.scenario.field == random_layout(3, field="mixed").field
    env.reset(seed=0)
    assert type(env.field) is FIELDS[env.scenario.field.kind]
    every_reset = parallel_env("paper-arena", randomize_layout=True, max_time=1.0,
                               layout_field="occluded-light")
    every_reset.reset(seed=1)
    assert every_reset.scenario.name.startswith("random-")
    assert every_reset.scenario.field.kind == "occluded-light"
    batch = SwarmCore("paper-arena", every_reset.config, 2)
    batch.reset(seed=0)
    assert [type(f).__name__ for f in batch.fields] == ["OccludedLightField"] * 2
    venv = make_vec_env("random", 2, seed=0, randomize_layout=True, layout_pool=2,
                        layout_field="multi-source", max_time=1.0)
    assert {s.field.kind for s in venv.layout_pool.layouts} == {"multi-source"}
    with pytest.raises(ValueError, match="layout_field must be one of distance, noisy-distance"):
        parallel_env("random", layout_field="smell")
    with pytest.raises(ValueError, match="layout_field is the field of random layouts"):
        parallel_env("paper-arena", layout_field="mixed")


def test_truncation_at_max_time_with_metrics() -> None:
    env = parallel_env("open-arena", max_time=2.0)
    env.reset(seed=0)
    zero = {a: np.zeros(3) for a in env.agents}
    for _ in range(20):
        obs, rew, term, trunc, infos = env.step(zero)
    assert all(trunc.values()) and not any(term.values())
    assert env.agents == []
    m = infos["robot_1"]["episode"]
    assert m["success"] is False and m["search_time"] is None
    assert m["time"] == pytest.approx(2.0)
    assert m["energy_total"] == 0.0


def test_finding_the_target_terminates_everyone() -> None:
    env = parallel_env("open-arena", max_time=60.0)
    env.reset(seed=0)
    target = np.array([-0.5, 0.45])
    found = False
    for _ in range(600):
        actions = {}
        for a in env.agents:
            i = env.agent_index[a]
            x, y, phi = env.world.poses[i]
            d = target - [x, y]
            v = 0.4 * d / max(np.linalg.norm(d), 0.4)
            c, s = np.cos(phi), np.sin(phi)
            actions[a] = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], 0.0])
        obs, rew, term, trunc, infos = env.step(actions)
        if any(term.values()):
            found = True
            break
    assert found and all(term.values())
    m = infos["robot_1"]["episode"]
    assert m["success"] and 0 < m["search_time"] < 60
    assert m["finder"] in env.possible_agents
    assert max(rew.values()) >= env.reward_weights.found - 1.0


def test_out_of_range_actions_are_clipped() -> None:
    from swarmsearch_env.scenario import RobotSpec, Scenario

    env = parallel_env(Scenario(name="one", robots=(RobotSpec("robot_1", (-1.25, -1.2, 0.0)),)))
    env.reset(seed=0)
    big = {a: np.array([50.0, 0.0, 0.0]) for a in env.agents}
    for _ in range(18):
        env.step(big)
    v = env.world.body_velocities()[:, 0]
    np.testing.assert_allclose(v, env.robot_params["robot_1"].max_linear_speed, rtol=0.05)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_actions_raise_naming_the_agent_and_physics_stays_finite(bad) -> None:
    env = parallel_env("paper-arena")
    env.reset(seed=0)
    actions = {a: np.zeros(3) for a in env.agents}
    actions["robot_2"] = np.array([0.1, bad, 0.0])
    with pytest.raises(ValueError, match="robot_2"):
        env.step(actions)
    assert np.all(np.isfinite(env.world.poses))
    env.step({a: np.zeros(3) for a in env.agents})  # the env goes on
    obs, _ = env.reset(seed=1)  # and resets
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_wrong_keys_and_shapes_raise() -> None:
    env = parallel_env("paper-arena")
    env.reset(seed=0)
    actions = {a: np.zeros(3) for a in env.agents}
    with pytest.raises(ValueError, match="robot_99"):
        env.step({**actions, "robot_99": np.zeros(3)})
    with pytest.raises(ValueError, match="robot_1"):
        env.step({**actions, "robot_1": np.zeros(2)})
    missing = dict(actions)
    del missing["robot_4"]
    with pytest.raises(ValueError, match="robot_4"):
        env.step(missing)


def test_dropout_removes_the_agent_in_the_step_it_fails_and_never_revives() -> None:
    env = parallel_env("paper-interaction-4")
    env.reset(seed=0)
    assert any(f.kind == "dropout" and f.robot == "robot_4" for f in env.scenario.faults)
    zero = {a: np.zeros(3) for a in env.possible_agents}
    seen_terminal = None
    for _ in range(1, 1200):
        acts = {a: zero[a] for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        if "robot_4" in term and term["robot_4"]:
            seen_terminal = env.time
            assert any(e["kind"] == "dropout" for e in infos["robot_4"]["events"])
        if seen_terminal is not None:
            assert "robot_4" not in env.agents
        if seen_terminal is not None and env.time > seen_terminal + 5:
            break
    assert seen_terminal == pytest.approx(100.0)


def test_keep_mode_keeps_a_zero_slot_and_ignores_its_actions() -> None:
    env = parallel_env("paper-interaction-4", dead_agents="keep",
                       max_time=120.0)
    env.reset(seed=0)
    for _ in range(1001):
        obs, rew, term, trunc, infos = env.step({a: np.zeros(3) for a in env.agents})
    assert "robot_4" in env.agents
    assert np.all(obs["robot_4"] == 0)
    pose = env.world.poses[3].copy()
    acts = {a: np.zeros(3) for a in env.agents}
    acts["robot_4"] = np.array([0.5, 0.0, 0.0])
    for _ in range(10):
        env.step(acts)
    np.testing.assert_allclose(env.world.poses[3], pose, atol=1e-3)


def test_voltage_action_type() -> None:
    env = parallel_env("open-arena", action_type="voltage")
    env.reset(seed=0)
    assert env.action_space("robot_1").high[0] == pytest.approx(24.0)
    for _ in range(10):
        env.step({a: np.array([5.0, 5.0, 5.0]) for a in env.agents})
    assert np.all(env.world.velocities[:, 2] > 0.3)


def test_bad_options_raise() -> None:
    with pytest.raises(ValueError, match="action_type"):
        parallel_env(action_type="torque")
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="ascii")
    with pytest.raises(ValueError):
        parallel_env("paper-arena", n_robots=0)


def test_fault_naming_unknown_robot_raises() -> None:
    from dataclasses import replace

    from swarmsearch_env.scenario import get_scenario

    s = get_scenario("open-arena")
    s = replace(s, faults=(FaultSpec(kind="dropout", robot="robot_42", time=1.0),))
    with pytest.raises(ValueError, match="robot_42"):
        parallel_env(s).reset(seed=0)


def test_rgb_array_frame() -> None:
    env = parallel_env("paper-arena", render_mode="rgb_array", render_size=300)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (300, 300, 3) and frame.dtype == np.uint8
    assert (frame != frame[0, 0]).any()


@pytest.mark.parametrize("option, value", [
    ("max_time", 0), ("max_time", -5), ("max_time", float("nan")), ("max_time", float("inf")),
    ("max_time", 0.04), ("localisation_noise", float("inf")), ("localisation_noise", -0.1),
    ("ir_noise_volts", float("nan")), ("fitness_noise", -1), ("fitness_noise", "0.1"),
])
def test_bad_option_values_raise_at_construction_naming_the_option(option, value) -> None:
    with pytest.raises(ValueError, match=option):
        parallel_env("paper-arena", **{option: value})


def test_a_short_max_time_that_rounds_to_one_step_runs_one_step() -> None:
    env = parallel_env("paper-arena", max_time=0.06)
    env.reset(seed=0)
    *_, truncations, _ = env.step({a: np.zeros(3) for a in env.agents})
    assert all(truncations.values()) and not env.agents


@pytest.mark.parametrize("seed", [-1, 1.5, "abc", True])
def test_bad_seeds_raise_naming_the_seed(seed) -> None:
    env = parallel_env("paper-arena")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)


def test_numpy_integer_seeds_are_seeds() -> None:
    env = parallel_env("paper-arena", localisation_noise=0.01)
    a, _ = env.reset(seed=np.int64(3))
    b, _ = env.reset(seed=3)
    np.testing.assert_array_equal(a["robot_1"], b["robot_1"])


def test_reset_options_must_be_a_dict_and_unknown_keys_are_named() -> None:
    env = parallel_env("paper-arena")
    with pytest.raises(ValueError, match="dict"):
        env.reset(options=["max_time", 5])
    with pytest.warns(UserWarning, match="max_tme"):
        env.reset(options={"max_tme": 5})


@pytest.mark.parametrize("bad", [["1", "0", "0"], np.array(["0.1", "0", "0"]), [0.1j, 0, 0],
                                 np.array([0.1 + 0.5j, 0, 0]), [10**400, 0, 0]],
                         ids=["str", "numpy-str", "complex", "numpy-complex", "huge-int"])
def test_actions_that_are_not_real_numbers_raise_naming_the_agent(bad) -> None:
    env = parallel_env("paper-arena")
    env.reset(seed=0)
    poses = env.world.poses.copy()
    actions = {a: np.zeros(3) for a in env.agents}
    with pytest.raises(ValueError, match="robot_3"):
        env.step({**actions, "robot_3": bad})
    np.testing.assert_array_equal(env.world.poses, poses)


def test_keep_mode_ignores_any_action_of_a_dropped_robot() -> None:
    from dataclasses import replace

    from swarmsearch_env.scenario import get_scenario

    s = replace(get_scenario("open-arena"),
                faults=(FaultSpec(kind="dropout", robot="robot_2", time=0.1),))
    env = parallel_env(s, dead_agents="keep")
    env.reset(seed=0)
    env.step({a: np.zeros(3) for a in env.agents})
    assert "robot_2" in env.agents and not env.alive[1]
    actions = {a: np.zeros(3) for a in env.agents}
    for bad in (np.array([np.nan, 0, 0]), np.zeros(2), "go"):
        env.step({**actions, "robot_2": bad})  # not live: ignored, not validated
    env.step({a: actions[a] for a in env.agents if a != "robot_2"})  # nor needed
    with pytest.raises(ValueError, match="robot_1"):
        env.step({**actions, "robot_1": np.array([np.inf, 0, 0])})


def test_raw_env_is_the_aec_class_as_in_pettingzoo_modules() -> None:
    from pettingzoo import AECEnv
    from pettingzoo.test import api_test
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    from swarmsearch_env import swarmsearch_v0

    raw = swarmsearch_v0.raw_env("paper-arena", max_time=2.0)
    assert isinstance(raw, AECEnv)
    wrapped = swarmsearch_v0.env("paper-arena", max_time=2.0)
    assert isinstance(wrapped, OrderEnforcingWrapper)
    assert isinstance(wrapped.env, swarmsearch_v0.raw_env)
    assert isinstance(swarmsearch_v0.parallel_env(), swarmsearch_env.SwarmSearchEnv)
    api_test(wrapped, num_cycles=25)


def test_laser_option_appends_the_scan_the_layout_names() -> None:
    from swarmsearch_env.scenario import scenario_from_dict, scenario_to_dict
    from swarmsearch_env.sensors import LaserScanner, LaserSpec

    plain = parallel_env("paper-arena")
    assert "laser" not in plain.layout and plain.laser_spec is None
    data = scenario_to_dict(plain.scenario)
    data["laser"] = {"resolution": 0.1, "noise_std": 0.0, "max_range": 4.0}
    scenario = scenario_from_dict(data)
    env = parallel_env(scenario, laser=True)
    beams = scenario.laser.n_beams
    assert env.layout["laser"] == slice(45, 45 + beams)
    assert env.observation_space("robot_1").shape == (45 + beams,)
    obs, _ = env.reset(seed=3)
    obs_plain, _ = plain.reset(seed=3)
    o = obs["robot_1"]
    assert o.shape == (45 + beams,) and env.observation_space("robot_1").contains(o)
    np.testing.assert_array_equal(o[:45], obs_plain["robot_1"])  # the rest unchanged
    want = LaserScanner(scenario.laser, env.n_robots).scan(
        env.world.poses, env.geometry, env.world.body_radius)
    np.testing.assert_allclose(o[env.layout["laser"]], want[0], atol=1e-5)
    assert np.any(o[env.layout["laser"]] < 3.0)  # it sees the walls
    actions = {a: np.array([0.1, 0.0, 0.2]) for a in env.agents}
    obs, *_ = env.step(actions)
    assert obs["robot_1"][env.layout["time_remaining"]][0] < 1.0
    # a scenario without a laser section gets the default scanner
    assert parallel_env("paper-arena", laser=True).laser_spec == LaserSpec()
    with pytest.raises(ValueError, match="laser"):
        parallel_env("paper-arena", laser="yes")
    from swarmsearch_env.core import SwarmCore

    core = SwarmCore(scenario, env.config, 3)  # a laser in every arena of a core
    obs = core.reset(seed=0)
    assert obs.shape == (3, 8, env.obs_size)
    np.testing.assert_array_equal(obs[0], np.stack(list(env.reset(seed=0)[0].values())))
