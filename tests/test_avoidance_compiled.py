"""The compiled avoidance layer against its numpy original, bit for bit, over whole episodes.

Hand-written policies run on the batched core with their avoidance layer replaced by a
:class:`Twin`: every call goes to the compiled layer and to
:class:`~reference_avoidance.ReferenceAvoidance` (the numpy layer it was compiled from,
changed with it since), each with its own state, on the same inputs. The safe velocities
must be equal, and so must every state array (IR memory, noise filters, following and
yielding state, the gaps the search layer reads), at every step, in scenarios that
exercise the noise estimate, the tight level, boundary following, dead ends, yielding
and dropped-out robots.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np
import pytest
from reference_avoidance import ReferenceAvoidance

import swarmsearch_env.policies as policies
from swarmsearch_env.experiments import run_batched_episodes
from swarmsearch_env.policies.avoidance import ObstacleAvoidance
from swarmsearch_env.scenario import FaultSpec, get_scenario


class Twin:
    """The compiled layer, with the numpy reference run beside it and compared each call."""

    def __init__(self, compiled: ObstacleAvoidance) -> None:
        self.compiled = compiled
        self.reference = copy.deepcopy(compiled)
        self.reference.__class__ = ReferenceAvoidance
        self.calls = 0
        self.robot_calls = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.compiled, name)

    def reset(self, rows: np.ndarray | None = None) -> None:
        self.compiled.reset(rows)
        self.reference.reset(rows)

    def set_bounds(self, rows: np.ndarray, bounds: Any) -> None:
        self.compiled.set_bounds(rows, bounds)
        self.reference.set_bounds(rows, bounds)

    def safe_velocity(self, idx: np.ndarray, *args: Any) -> np.ndarray:
        want = self.reference.safe_velocity(idx, *copy.deepcopy(args))
        got = self.compiled.safe_velocity(idx, *args)
        where = f"call {self.calls}"
        assert got.dtype == want.dtype and got.shape == want.shape, where
        np.testing.assert_array_equal(got, want, err_msg=f"safe velocity, {where}")
        for name, value in vars(self.reference).items():
            if isinstance(value, np.ndarray):
                mine = getattr(self.compiled, name)
                assert mine.shape == value.shape and mine.dtype == value.dtype, name
                np.testing.assert_array_equal(mine, value, err_msg=f"{name}, {where}")
        self.calls += 1
        self.robot_calls += len(idx)
        return got


CASES = [
    # the fault sweep's episodes: half the swarm drops out in the first 5 s
    ("mechanical-pso", None, "paper-arena", {"faults": "dropout"}),
    ("mechanical-pso", "paper", "paper-mixed-8", {}),
    ("mechanical-pso", None, "hard-noisy", {}),  # IR noise: the online estimate, confirmation
    ("mechanical-pso", None, "hard-corridor", {}),  # the tight level, yielding
    ("mechanical-pso", None, "hard-staggered", {}),
    ("mechanical-pso", None, "hard-u-trap", {}),  # boundary following, dead ends
    ("mechanical-pso", None, "hard-room", {}),
    ("mechanical-pso", None, "hard-clutter", {}),
    ("random-walk", None, "hard-pocket", {}),
    ("classic-pso", None, "hard-shadow", {}),
    # 16 robots at a crowded random start: slots, neighbours beside boxes, cornered yields
    ("mechanical-pso", None, "paper-arena", {"crowd": 3}),
]


@pytest.mark.parametrize(("policy", "preset", "scenario", "extra"), CASES,
                         ids=[f"{c[0]}-{c[2]}" for c in CASES])
def test_the_compiled_layer_is_the_numpy_layer(monkeypatch: pytest.MonkeyPatch, policy: str,
                                               preset: str | None, scenario: str,
                                               extra: dict[str, Any]) -> None:
    twins: list[Twin] = []
    make = policies.make_array_policy

    def make_twinned(*args: Any, **kwargs: Any) -> Any:
        driver = make(*args, **kwargs)
        driver.avoidance = Twin(driver.avoidance)
        twins.append(driver.avoidance)
        return driver

    monkeypatch.setattr(policies, "make_array_policy", make_twinned)
    options: dict[str, Any] = {"max_time": 25.0}
    if "crowd" in extra:
        scenario = get_scenario(scenario).with_robots(16, extra["crowd"])
    if extra.get("faults") == "dropout":
        base = get_scenario(scenario)
        scenario = dataclasses.replace(base, faults=tuple(
            FaultSpec(kind="dropout", time=1.0 + r) for r in range(len(base.robots) // 2)))
    rows = run_batched_episodes(policy, [3, 4, 5], scenario, n_arenas=2, preset=preset,
                                **options)
    assert len(rows) == 3
    (twin,) = twins
    assert twin.robot_calls > 1000  # the comparison ran
