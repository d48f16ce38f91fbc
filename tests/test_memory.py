"""The observation's memory fields (EnvConfig(memory=True)): what each one reads, and when."""

import numpy as np
import pytest

from swarmsearch_env import parallel_env
from swarmsearch_env.core import batched_env
from swarmsearch_env.memory import DISPLACEMENT_LAG, SINCE_SCALE, VISIT_CELL, VISIT_SCALE
from swarmsearch_env.observation import MEMORY_FIELDS, observation_layout, observation_size


def still(env):
    return {a: np.zeros(3, np.float32) for a in env.agents}


def test_memory_fields_are_appended_only_when_asked() -> None:
    assert observation_size(4) == 45
    assert observation_size(4, memory=True) == 45 + 17
    plain = observation_layout(4)
    with_memory = observation_layout(4, memory=True)
    assert all(with_memory[name] == where for name, where in plain.items())
    assert tuple(n for n in with_memory if n not in plain) == MEMORY_FIELDS
    env = parallel_env("open-arena", memory=True)
    assert env.observation_space("robot_1").shape == (62,)
    env.reset(seed=0)
    assert env.state() is not None


def test_a_robot_standing_still_counts_the_time_since_its_bests_improved() -> None:
    env = parallel_env("open-arena", memory=True, max_time=60.0)
    obs, _ = env.reset(seed=0)
    L = env.layout
    assert obs["robot_1"][L["since_swarm_best"]][0] == 0.0
    for _ in range(100):  # 10 s: nobody moves, no best improves (exact distance field)
        obs, *_ = env.step(still(env))
    for agent in env.agents:
        assert obs[agent][L["since_swarm_best"]][0] == pytest.approx(10.0 / SINCE_SCALE)
        assert obs[agent][L["since_self_best"]][0] == pytest.approx(10.0 / SINCE_SCALE)
        np.testing.assert_allclose(obs[agent][L["fitness_history"]], 0.0, atol=1e-6)
        np.testing.assert_allclose(obs[agent][L["displacement"]], 0.0, atol=1e-6)
    for _ in range(250):  # past 30 s the clock reads 1
        obs, *_ = env.step(still(env))
    assert obs["robot_1"][L["since_swarm_best"]][0] == 1.0


def test_driving_to_the_target_improves_the_bests_and_shows_in_the_history() -> None:
    env = parallel_env("open-arena", memory=True, max_time=60.0)
    obs, infos = env.reset(seed=0)
    L = env.layout
    target = np.asarray(infos["robot_1"]["target"])
    agent = max(env.agents, key=lambda a: np.linalg.norm(obs[a][L["position"]] - target))
    # 6 s at 0.25 m/s ends short of the target (the others stand still): the episode goes on
    assert np.linalg.norm(obs[agent][L["position"]] - target) > 1.5 + 0.2
    for _ in range(60):
        o = obs[agent]
        c, s = o[L["heading"]]
        to = target - o[L["position"]]
        v = 0.25 * to / max(np.linalg.norm(to), 1e-9)
        act = still(env)
        act[agent] = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], 0.0], np.float32)
        obs, *_ = env.step(act)
        assert env.agents, "the target was found: the test drives too far"
    o = obs[agent]
    assert o[L["since_self_best"]][0] < 0.05  # improving all the time
    history = o[L["fitness_history"]]
    assert np.all(history > 0.0)  # it was farther 1, 2 and 4 s ago (the distance field)
    assert history[0] < history[1] < history[2]
    moved = np.linalg.norm(o[L["displacement"]])
    assert moved == pytest.approx(0.25 * DISPLACEMENT_LAG * 0.1, rel=0.25)  # 5 s at ~0.25 m/s


def test_visits_count_the_time_in_the_cells_round_the_robot() -> None:
    env = parallel_env("open-arena", memory=True, max_time=60.0)
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        obs, *_ = env.step(still(env))
    L = env.layout
    for agent in env.agents:
        visits = obs[agent][L["visits"]]
        assert visits[4] == pytest.approx(10.0 / VISIT_SCALE)  # its own cell, 10 s
        x, y = obs[agent][L["position"]]
        xmin, xmax, ymin, ymax = env.scenario.arena.bounds()
        ix, iy = int((x - xmin) // VISIT_CELL), int((y - ymin) // VISIT_CELL)
        nx = int(round((xmax - xmin) / VISIT_CELL))
        for k, (dy, dx) in enumerate((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)):
            outside = not (0 <= ix + dx < nx and 0 <= iy + dy < nx)
            if outside:
                assert visits[k] == 1.0
            elif k != 4:
                assert visits[k] == 0.0


def test_restarting_one_arena_forgets_its_memory_only() -> None:
    core = batched_env("open-arena", 2, memory=True, max_time=60.0)
    core.reset(seed=0)
    zero = np.zeros((2, core.n_robots, 3))
    for _ in range(50):
        obs, *_ = core.step(zero)
    since = core.layout["since_swarm_best"]
    assert np.all(obs[:, :, since] > 0.1)
    obs = core.reset_arenas([0])
    assert np.all(obs[0, :, since] == 0.0)
    assert np.all(obs[1, :, since] == pytest.approx(5.0 / SINCE_SCALE))
    np.testing.assert_allclose(obs[0, :, core.layout["visits"]][:, 4], 0.0)


def test_memory_observations_are_the_same_for_the_same_seed() -> None:
    def run():
        env = parallel_env("paper-arena", memory=True, max_time=20.0)
        from swarmsearch_env.policies import make_policy

        policy = make_policy("mechanical-pso", env)
        obs, _ = env.reset(seed=3)
        policy.reset(3)
        out = []
        while env.agents:
            obs, *_ = env.step(policy.act(obs))
            out.append(np.stack([obs[a] for a in sorted(obs)]) if obs else None)
        return out

    first, second = run(), run()
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        if a is not None:
            np.testing.assert_array_equal(a, b)
