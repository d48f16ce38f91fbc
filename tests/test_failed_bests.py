"""The evaluation centre and a robot that stops reporting: keep, forget or drop its bests."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmsearch_env.comms import Comms
from swarmsearch_env.core import batched_env
from swarmsearch_env.env import parallel_env
from swarmsearch_env.experiments import run_batched_episodes, run_episode
from swarmsearch_env.policies import make_policy
from swarmsearch_env.scenario import (
    CommsSpec,
    ScenarioError,
    get_scenario,
    scenario_from_dict,
    scenario_to_dict,
)


def told(mode: str, forget_after: float = 1.0, steps: int = 15) -> list[float]:
    """What robot 1 is told of the swarm best, step by step, when robot 0 (which holds the
    best, 1.0) stops reporting after the reset; robot 1's own best is 5.0."""
    comms = Comms(CommsSpec(failed_bests=mode, forget_after=forget_after), 2, control_dt=0.1)
    rng = np.random.default_rng(0)
    positions = np.array([[0.0, 0.0], [1.0, 0.0]])
    fitness = np.array([1.0, 5.0])
    comms.reset(positions, fitness, np.ones(2, bool), rng)
    heard = [float(comms.known_best_value[1])]
    for _ in range(steps):
        comms.update(positions, np.array([9.0, 9.0]), np.array([False, True]), rng)
        heard.append(float(comms.known_best_value[1]))
    return heard


def test_keep_holds_a_silent_robots_best_for_good() -> None:
    assert told("keep") == [1.0] * 16


def test_drop_forgets_a_silent_robot_in_the_next_step() -> None:
    assert told("drop") == [1.0] + [5.0] * 15


def test_forget_holds_it_for_forget_after_seconds() -> None:
    # heard at the reset; 1.0 s = 10 steps of 0.1 s later it still counts, then not
    assert told("forget", forget_after=1.0) == [1.0] * 11 + [5.0] * 5


def test_a_robot_that_reports_again_is_heard_again() -> None:
    comms = Comms(CommsSpec(failed_bests="drop"), 2)
    rng = np.random.default_rng(0)
    xy = np.array([[0.0, 0.0], [1.0, 0.0]])
    comms.reset(xy, np.array([1.0, 5.0]), np.ones(2, bool), rng)
    comms.update(xy, np.array([9.0, 9.0]), np.array([False, True]), rng)
    assert comms.known_best_value[1] == 5.0
    comms.update(xy, np.array([9.0, 9.0]), np.ones(2, bool), rng)  # its radio is back
    assert comms.known_best_value[1] == 1.0
    np.testing.assert_array_equal(comms.known_best_position[1], [0.0, 0.0])


def with_mode(mode: str) -> object:
    s = get_scenario("paper-interaction-4")
    return dataclasses.replace(s, comms=dataclasses.replace(s.comms, failed_bests=mode))


def test_after_robot_4_drops_the_swarm_best_is_the_three_robots_under_drop() -> None:
    """Sec. 4.2: once robot 4 stops (t = 100 s), under "drop" the others are told the best of
    the three that remain; under "keep" robot 4's best can stay the swarm best."""
    for mode in ("keep", "drop"):
        env = parallel_env(with_mode(mode), max_time=140.0)
        policy = make_policy("mechanical-pso", env, preset="paper")
        obs, _ = env.reset(seed=3)
        policy.reset(seed=3)
        core = env.unwrapped.core
        while env.agents:
            obs, *_ = env.step(policy.act({a: obs[a] for a in env.agents}))
        comms = core.comms
        remaining = comms.self_best_value[0, :3].min()
        assert core.dropped[0, 3]
        if mode == "drop":
            assert comms.centre_best_value[0] == remaining
        else:  # in this run the failed robot 4 holds the best, 0.36 m from the target
            assert comms.self_best_value[0, 3] < remaining
            assert comms.centre_best_value[0] == comms.self_best_value[0, 3]


def test_batched_episodes_are_the_single_envs_under_forget() -> None:
    """Arenas restarting one by one keep the others' report clocks (the batched run is the
    single env's, episode by episode)."""
    s = dataclasses.replace(with_mode("forget"),
                            comms=CommsSpec(failed_bests="forget", forget_after=2.0))
    s = dataclasses.replace(s, faults=(dataclasses.replace(s.faults[0], time=3.0),))
    seeds = [0, 1, 2]
    batched = run_batched_episodes("mechanical-pso", seeds, s, n_arenas=2, max_time=20.0)
    for seed, row in zip(seeds, batched, strict=True):
        env = parallel_env(s, max_time=20.0)
        alone = run_episode(env, make_policy("mechanical-pso", env), seed).metrics
        assert (row["success"], row["search_time"]) == (alone["success"], alone["search_time"])
        assert row["path_length"] == alone["path_length"]


def test_scenario_files_take_the_option_and_name_bad_values() -> None:
    data = scenario_to_dict(get_scenario("paper-arena"))
    data["comms"] = {"failed_bests": "drop"}
    assert scenario_from_dict(data, "x.yaml").comms.failed_bests == "drop"
    data["comms"] = {"failed_bests": "ignore"}
    with pytest.raises(ScenarioError, match=r"comms\.failed_bests.*keep.*forget.*drop"):
        scenario_from_dict(data, "x.yaml")
    data["comms"] = {"failed_bests": "forget", "forget_after": -1.0}
    with pytest.raises(ScenarioError, match=r"comms\.forget_after"):
        scenario_from_dict(data, "x.yaml")
    data["comms"] = {"mode": "neighbourhood", "comm_range": 1.0, "failed_bests": "drop"}
    with pytest.raises(ScenarioError, match=r"comms\.failed_bests.*swarm"):
        scenario_from_dict(data, "x.yaml")
    batch = batched_env(with_mode("drop"), 2)
    batch.reset(seed=0)
    assert batch.comms.spec.failed_bests == "drop"
