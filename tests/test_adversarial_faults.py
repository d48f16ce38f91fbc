"""Faults that pick their robot or their moment from the search: adversarial dropouts,
triggers, and what never happened (unfired, pending) counted apart from what did."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmsearch_env.core import batched_env
from swarmsearch_env.env import parallel_env
from swarmsearch_env.experiments import run_batched_episodes, run_episode
from swarmsearch_env.faults import FaultContext, FaultInjector
from swarmsearch_env.policies import make_policy
from swarmsearch_env.scenario import FaultSpec, ScenarioError, get_scenario, validate

NAMES = ("a", "b", "c", "d")


def context(**changes: object) -> FaultContext:
    base = {"positions": np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]),
            "target": np.array([3.5, 0.0]), "self_best_value": np.array([0.5, 0.1, 0.9, 0.3]),
            "centre_best": np.array([1.0, 0.0]),
            "passage_width": lambda width: np.array([False, False, True, False])}
    return FaultContext(**{**base, **changes})


def injector(**params: object) -> FaultInjector:
    f = FaultInjector((FaultSpec("dropout", time=1.0, params={"count": 1, **params}),),
                      NAMES, 60.0, 0.1)
    f.reset(np.random.default_rng(0))
    return f


@pytest.mark.parametrize(("select", "robot"), [("swarm_best", "b"), ("nearest_target", "d"),
                                               ("passage", "c")])
def test_an_adversarial_dropout_takes_the_robot_it_names(select: str, robot: str) -> None:
    f = injector(select=select)
    assert f.step(0.5, context=context()) == []  # not due yet
    (event,) = f.step(1.0, context=context())
    assert event.robot == robot and event.kind == "dropout"
    assert f.outcome() == {"planned": 1, "started": 1, "unfired": 0, "pending": 0}


def test_a_passage_dropout_waits_for_a_robot_in_a_passage() -> None:
    f = injector(select="passage")
    nobody = context(passage_width=lambda width: np.zeros(4, bool))
    assert f.step(1.0, context=nobody) == [] and f.step(5.0, context=nobody) == []
    assert f.outcome() == {"planned": 1, "started": 0, "unfired": 1, "pending": 0}
    (event,) = f.step(5.1, context=context())
    assert event.robot == "c" and event.time == 5.1


def test_a_trigger_fires_when_the_swarm_best_nears_the_target() -> None:
    f = injector(trigger="swarm_best_near", trigger_distance=0.6)
    assert f.step(2.0, context=context()) == []  # the centre's best is 2.5 m from the target
    (event,) = f.step(2.1, context=context(centre_best=np.array([3.0, 0.1])))
    assert event.time == 2.1


def test_a_spec_hits_each_robot_once_and_never_a_dropped_one() -> None:
    f = FaultInjector((FaultSpec("dropout", params={"count": 3, "select": "swarm_best",
                                                    "window": [1.0, 1.0]}),), NAMES, 60.0, 0.1)
    f.reset(np.random.default_rng(0))
    events = f.step(1.0, context=context())
    # by own best: b (0.1), d (0.3), a (0.5)
    assert [e.robot for e in events] == ["b", "d", "a"]


def test_a_fault_due_after_the_search_is_pending_not_a_failure() -> None:
    s = dataclasses.replace(get_scenario("paper-arena"), faults=(
        FaultSpec("dropout", time=100.0, params={"count": 2}),))
    env = parallel_env(s, max_time=120.0)
    m = run_episode(env, make_policy("mechanical-pso", env), 0).metrics
    assert m["success"] and m["search_time"] < 100.0
    assert m["failed"] == [] and m["fault_plan"] == {"planned": 2, "started": 0, "unfired": 0,
                                                     "pending": 2}


def test_in_passage_reads_the_corridor_and_not_the_open_floor() -> None:
    core = batched_env("hard-corridor", 1)
    core.reset(seed=0)
    core.world.poses[0, :2] = [0.0, 0.0]  # inside the 0.5 m corridor
    core.world.poses[1, :2] = [-1.0, -1.2]  # below the cross wall, 0.86 m above the bottom one
    core.world.poses[2, :2] = [-1.31, -1.31]  # pressed into the arena's corner: no passage
    inside = core._fault_context(0).passage_width(0.6)
    assert inside[0] and not inside[1:].any()
    assert core._fault_context(0).passage_width(0.9)[1]  # the 0.86 m gap is one at 0.9 m


def test_a_passage_dropout_in_the_corridor_blocks_it() -> None:
    """The robot that stops in the corridor stays there: the run that threads it in a
    fault-free episode is cut off."""
    s = get_scenario("hard-corridor")
    faulted = dataclasses.replace(s, faults=(FaultSpec("dropout", params={
        "count": 1, "select": "passage", "window": [0.0, 0.0]}),))
    free, hit = (run_batched_episodes("mechanical-pso", [0], x, n_arenas=1, max_time=120.0)[0]
                 for x in (s, faulted))
    assert free["success"]
    assert hit["fault_plan"]["started"] == 1 and not hit["success"]
    (event,) = [e for e in hit["faults"] if e["kind"] == "dropout"]
    assert event["select"] == "passage"


def test_bad_select_and_trigger_name_the_choices() -> None:
    s = get_scenario("paper-arena")
    for params, match in (({"count": 1, "select": "fastest"}, "select.*swarm_best"),
                          ({"count": 1, "trigger": "soon"}, "trigger.*swarm_best_near"),
                          ({"count": 1, "trigger_distance": -1.0}, "trigger_distance")):
        bad = dataclasses.replace(s, faults=(FaultSpec("dropout", params=params),))
        with pytest.raises(ScenarioError, match=match):
            validate(bad)
    both = dataclasses.replace(s, faults=(FaultSpec("dropout", robot="robot_1",
                                                    params={"select": "swarm_best"}),))
    with pytest.raises(ScenarioError, match="give one"):
        validate(both)


def test_a_fault_that_starts_late_lasts_its_duration() -> None:
    f = FaultInjector((FaultSpec("comm_loss", time=1.0, duration=5.0, params={
        "count": 1, "trigger": "swarm_best_near", "trigger_distance": 0.6}),), NAMES, 60.0, 0.1)
    f.reset(np.random.default_rng(0))
    near = context(centre_best=np.array([3.0, 0.1]))
    assert f.step(10.0, context=context()) == []
    (start,) = f.step(20.0, context=near)
    assert start.phase == "start" and f.step(24.9, context=near) == []
    (end,) = f.step(25.0, context=near)
    assert end.phase == "end"


def test_a_fault_of_a_robot_already_out_is_neither_unfired_nor_pending() -> None:
    f = FaultInjector((FaultSpec("dropout", robot="a", time=2.0),
                       FaultSpec("comm_loss", robot="a", time=3.0),
                       FaultSpec("comm_loss", robot="a", time=50.0)), NAMES, 60.0, 0.1)
    f.reset(np.random.default_rng(0))
    for t in (2.0, 3.0, 10.0):
        f.step(t)
    assert f.outcome() == {"planned": 3, "started": 1, "unfired": 0, "pending": 0}
