"""Hand-written policies on arrays: A arenas of N robots driven at once, each arena on its own."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmsearch_env import SwarmSearchEnv
from swarmsearch_env.config import EnvConfig
from swarmsearch_env.core import SwarmCore
from swarmsearch_env.experiments import run_batched_episodes, run_episode
from swarmsearch_env.policies import POLICIES, make_array_policy, make_policy
from swarmsearch_env.scenario import FaultSpec, get_scenario

# a robot drops out at 4 s (fixed, so that the single env and the batch plan it alike)
DROPOUT = dataclasses.replace(get_scenario("paper-arena"), faults=(
    FaultSpec(kind="dropout", robot="robot_3", time=4.0),))
# half the swarm drops out at random times: plans drawn from each arena's own stream
RANDOM_DROPOUT = dataclasses.replace(get_scenario("paper-arena"), faults=(
    FaultSpec(kind="dropout", params={"fraction": 0.5, "window": (2.0, 20.0)}),))

CASES = [("mechanical-pso", None), ("mechanical-pso", "paper"), ("classic-pso", None),
         ("random-walk", None), ("levy-walk", None)]
assert {name for name, _ in CASES} == set(POLICIES)
PARAMS = {"paper": {"max_speed": 0.3}}  # the paper's 0.04 m/s would hardly move in 30 s


def stacked(obs: dict, names: list[str], size: int) -> np.ndarray:
    zero = np.zeros(size, np.float32)
    return np.stack([obs.get(a, zero) for a in names])


@pytest.mark.parametrize(("name", "preset"), CASES)
def test_one_arena_acts_as_the_dict_policy_on_the_single_env(name: str, preset: str | None
                                                             ) -> None:
    """A = 1: the same commands and observations bit for bit, a dropped robot included (it
    vanishes from the single env's dict, its row is zero in the batch)."""
    params = PARAMS.get(preset or "", {})
    env = SwarmSearchEnv(DROPOUT, max_time=30.0)
    single = make_policy(name, env, preset, **params)
    batch = SwarmCore(DROPOUT, EnvConfig(max_time=30.0, dead_agents="keep"), 1)
    policy = make_array_policy(name, batch, preset, **params)
    obs, _ = env.reset(seed=7)
    single.reset(7)
    obs_b = batch.reset(seed=7)
    policy.reset(7)
    names = env.possible_agents
    steps = 0
    while env.agents:
        actions = single.act({a: obs[a] for a in env.agents})
        commands = policy.act_array(obs_b)  # default: rows that are not all zero act
        np.testing.assert_array_equal(commands[0], stacked(actions, names, 3), err_msg=str(steps))
        obs, *_ = env.step(actions)
        obs_b, _, done, _ = batch.step(commands)
        np.testing.assert_array_equal(obs_b[0], stacked(obs, names, env.obs_size))
        steps += 1
    assert done[0] and steps > 40, steps
    assert batch.episode_metrics(0)["failed"] == ["robot_3"]
    assert not np.any(commands[0, 2])  # the dropped robot is sent nothing


def test_an_arena_acts_alike_whatever_runs_beside_it_and_restarts_on_its_own() -> None:
    """Arena 0 of 4 is arena 0 of 1 bit for bit (policy seeded s + a, faults from per-arena
    streams); restarted mid-run (off the others' iteration phase), it is a fresh run."""
    def batch_of(arenas: int) -> SwarmCore:
        return SwarmCore(RANDOM_DROPOUT, EnvConfig(max_time=30.0,
                                                 dead_agents="keep"), arenas)

    runs = {}
    for arenas in (1, 4):
        batch = batch_of(arenas)
        policy = make_array_policy("mechanical-pso", batch)
        obs = batch.reset(seed=3)
        policy.reset(3)
        record = []
        for step in range(250):
            if step == 93:  # arena 0 restarts with a seed of its own
                fresh = batch.reset_arenas([0], seeds=[11])
                obs[0] = fresh[0]
                policy.reset([11], arenas=[0])
            commands = policy.act_array(obs, batch.live)
            record.append((commands[0].copy(), obs[0].copy()))
            obs, *_ = batch.step(commands)
        runs[arenas] = record
        if arenas == 4:
            assert len({batch.episode_metrics(a)["energy_total"] for a in range(4)}) == 4
            assert policy.arena_steps.tolist() == [157, 250, 250, 250]
    for (c1, o1), (c4, o4) in zip(runs[1], runs[4], strict=True):
        np.testing.assert_array_equal(c1, c4)
        np.testing.assert_array_equal(o1, o4)
    # the restart is a fresh episode of seed 11: as a one-arena batch reset with it
    batch = batch_of(1)
    policy = make_array_policy("mechanical-pso", batch)
    batch.reset(seed=3)
    obs = batch.reset_arenas([0], seeds=[11])
    policy.reset([11])
    for commands_then, obs_then in runs[4][93:]:
        np.testing.assert_array_equal(obs[0], obs_then)
        commands = policy.act_array(obs, batch.live)
        np.testing.assert_array_equal(commands[0], commands_then)
        obs, *_ = batch.step(commands)


def test_each_arena_draws_from_its_own_generator() -> None:
    batch = SwarmCore("paper-arena", EnvConfig(dead_agents="keep"), 3)
    policy = make_array_policy("random-walk", batch)
    policy.reset(5)
    rows = np.array([1, 8, 9, 20])  # arena 0 robot 1; arena 1 robots 0, 1; arena 2 robot 4
    draws = policy.draw(rows, lambda g, n: g.random((2, n)), axis=1)
    for a, seed in enumerate((5, 6, 7)):
        own = np.random.default_rng(seed).random((2, 8))
        mine = policy.arena_of[rows] == a
        np.testing.assert_array_equal(draws[:, mine], own[:, rows[mine] - 8 * a])
    policy.reset([1, 2], arenas=[0, 2])
    assert policy.draw(np.array([0]), lambda g, n: g.random(n))[0] == (
        np.random.default_rng(1).random(8)[0])
    policy.reset(0, arenas=[1], bounds=(-1.0, 1.0, -2.0, 2.0))  # a new layout's walls
    np.testing.assert_array_equal(policy.avoidance.bounds[8:16], [[-1.0, 1.0, -2.0, 2.0]] * 8)
    np.testing.assert_array_equal(policy.bounds[:8], [[-1.5, 1.5, -1.5, 1.5]] * 8)
    with pytest.raises(ValueError, match="seeds for"):
        policy.reset([1], arenas=[0, 2])
    with pytest.raises(ValueError, match="act_array"):
        policy.act({})
    with pytest.raises(ValueError, match="shape"):
        policy.act_array(np.zeros((2, 8, batch.obs_size)))


def test_batched_episodes_are_the_single_env_episodes_of_their_seeds() -> None:
    """Every episode, in whichever arena it ran, is the single env's of its seed bit for bit
    (the arenas sit in one binade of the shared Space: moving one is exact)."""
    seeds = [4, 9, 2, 13, 21]
    rows = run_batched_episodes("mechanical-pso", seeds, n_arenas=3, max_time=15.0)
    env = SwarmSearchEnv("paper-arena", max_time=15.0)
    policy = make_policy("mechanical-pso", env)
    assert [r["seed"] for r in rows] == seeds
    for row, seed in zip(rows, seeds, strict=True):
        single = run_episode(env, policy, seed).metrics
        assert set(row) == set(single)
        assert row["policy"] == single["policy"] == "mechanical-pso"
        for key, value in single.items():
            if key != "wall_time":
                assert row[key] == value, (seed, key)
