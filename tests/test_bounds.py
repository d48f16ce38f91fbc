"""Bounded scenarios and options: what would hang or exhaust memory fails at once, naming
the field (issue 24, items 4-8)."""

from __future__ import annotations

import time
from typing import Any

import pytest

import swarmsearch_env
from swarmsearch_env.scenario import (
    ScenarioError,
    get_scenario,
    load_yaml,
    scenario_from_dict,
    scenario_to_dict,
)


def paper(**changes: Any) -> dict[str, Any]:
    data = scenario_to_dict(get_scenario("paper-arena"))
    for path, value in changes.items():
        where = data
        keys = path.split(".")
        for key in keys[:-1]:
            where = where[int(key)] if isinstance(where, list) else where[key]
        where[keys[-1]] = value
    return data


@pytest.mark.parametrize(("path", "value", "match"), [
    ("timing.substeps", 1_000_000_000, r"timing\.substeps.*at most 100"),
    ("timing.control_dt", 1e-12, r"timing\.control_dt.*0\.001-1 s"),
    ("timing.max_time", 1e9, r"timing\.max_time.*control steps"),
    ("arena.height", 1e6, r"arena\.height.*at most 50 m"),
    ("arena.width", 1e300, r"arena\.width.*at most 50 m"),
    ("robots.0.name", "robot\n1", r"robots\[0\]\.name"),
    ("robots.0.name", "a/b", r"robots\[0\]\.name"),
    ("robots.0.name", "r" * 100_000, r"robots\[0\]\.name.*up to 64"),
])
def test_an_unbounded_value_names_its_field(path: str, value: Any, match: str) -> None:
    started = time.monotonic()
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(paper(**{path: value}), "x.yaml")
    assert time.monotonic() - started < 2.0


def test_huge_polygons_and_obstacle_counts_are_refused_at_once() -> None:
    ring = [[0.1 * (i % 2), 0.001 * i] for i in range(10_000)]
    data = paper(obstacles=[{"polygon": ring}])
    started = time.monotonic()
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.vertices_xy.*at most 64") as err:
        scenario_from_dict(data, "x.yaml")
    assert len(str(err.value)) < 400  # the value's start, not all 10,000 points
    many = paper(obstacles=[{"box": {"center": [0.0, 0.0], "size": [0.01, 0.01]}}] * 100_000)
    with pytest.raises(ScenarioError, match=r"obstacles.*at most 2000"):
        scenario_from_dict(many, "x.yaml")
    assert time.monotonic() - started < 10.0


@pytest.mark.parametrize(("params", "match"), [
    ({"count": 1000}, "more robots than the swarm has"),
    ({"rate": 1e300}, r"rate.*at most 10"),
])
def test_fault_params_beyond_the_swarm_are_refused(params: dict, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(paper(faults=[{"kind": "dropout", "params": params}]), "x.yaml")
    drift = paper(faults=[{"kind": "localisation", "params": {"count": 1, "drift": 1e300}}])
    with pytest.raises(ScenarioError, match=r"drift.*at most 1 m/s"):
        scenario_from_dict(drift, "x.yaml")


def test_a_5000_digit_integer_is_a_scenario_error() -> None:
    with pytest.raises(ScenarioError, match=r"x\.yaml: invalid YAML.*digits"):
        load_yaml("timing: {substeps: " + "9" * 5000 + "}", "x.yaml", ScenarioError)


def test_env_options_out_of_bounds_name_the_option() -> None:
    with pytest.raises(ValueError, match="k_neighbours must be at most 64"):
        swarmsearch_env.parallel_env("paper-arena", k_neighbours=10**6)
    with pytest.raises(ValueError, match="n_arenas must be at most 65536"):
        swarmsearch_env.batched_env("paper-arena", 10**9)
    for size in (-5, (640, 480)):
        with pytest.raises(ValueError, match="render_size must be"):
            swarmsearch_env.parallel_env("paper-arena", render_size=size)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before state\(\)"):
        swarmsearch_env.parallel_env("paper-arena").state()
    with pytest.raises(TypeError, match="scenario must be a scenario name"):
        swarmsearch_env.parallel_env(None)
