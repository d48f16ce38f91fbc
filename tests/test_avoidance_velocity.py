"""The compiled safe-velocity stage (``policies/avoidance_velocity.py``) on random constraints.

The episodes of ``test_avoidance_compiled.py`` reach the stage's branches as the scenarios
happen to; here random points (hard, inferred, neighbours, unused slots, NaN gaps, zero
directions) and random following and yielding state reach all of them, against the numpy
reference, bit for bit.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from reference_avoidance import Constraints as ReferenceConstraints
from reference_avoidance import ReferenceAvoidance

from swarmsearch_env.policies.avoidance import AvoidanceConfig, Constraints, ObstacleAvoidance
from swarmsearch_env.policies.avoidance_velocity import _pairwise_sum

STATE = ("side", "follow_until", "yield_until", "turned_back", "follow_tangent", "dead_end",
         "dead_ends", "stuck", "blocked", "squeezing", "min_gap")


def test_the_pairwise_sum_is_numpys() -> None:
    rng = np.random.default_rng(3)
    for n in [*range(300), 513, 1024, 2049]:
        x = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, size=n)
        assert _pairwise_sum(x) == x.reshape(1, -1).sum(axis=1)[0]


@pytest.mark.parametrize(("points", "unused"), [((1, 60), 0.3), ((120, 300), 0.9)])
def test_the_safe_stage_is_the_numpy_layer_on_random_constraints(points: tuple[int, int],
                                                                  unused: float) -> None:
    rng = np.random.default_rng(points[0])
    n_all = 12
    counts = dict.fromkeys(("squeezing", "dead_end", "stuck", "blocked", "way kept",
                            "yield given up"), 0)
    for trial in range(150):
        compiled = ObstacleAvoidance(AvoidanceConfig(), n_all, np.full(n_all, 0.185))
        n = int(rng.integers(1, n_all + 1))
        idx = np.sort(rng.choice(n_all, n, replace=False))
        m = int(rng.integers(*points))
        angle = rng.uniform(0.0, 2.0 * np.pi, (n, m))
        directions = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        directions[rng.random((n, m)) < 0.03] = 0.0
        gaps = rng.choice([0.0, 0.005, 0.02, 0.05, 0.06, 0.08, 0.1, 0.2, 0.3], (n, m))
        gaps += rng.normal(0.0, 0.01, (n, m)) * (rng.random((n, m)) < 0.5)
        gaps[rng.random((n, m)) < unused] = np.inf
        if trial % 7 == 0:
            gaps[rng.random((n, m)) < 0.05] = np.nan
        inferred = rng.random((n, m)) < 0.3
        neighbour = (rng.random((n, m)) < 0.2) & ~inferred
        hard = (rng.random((n, m)) < 0.1) & ~inferred & ~neighbour
        desired = rng.normal(0.0, 0.2, (n, 2)) * (rng.random((n, 1)) < 0.9)
        time = rng.uniform(0.0, 10.0, n) if trial % 2 else float(rng.uniform(0.0, 10.0))
        clock = np.broadcast_to(time, (n,))
        compiled.side[idx] = rng.choice([-1.0, 1.0], n)
        compiled.follow_until[idx] = clock + rng.choice([-np.inf, -0.5, 0.0, 0.5], n)
        compiled.yield_until[idx] = clock + rng.choice([-np.inf, -0.5, 0.0, 0.5], n)
        compiled.turned_back[idx] = clock + rng.choice([-np.inf, -4.0, -2.0], n)
        compiled.dead_end[idx] = rng.random(n) < 0.3
        compiled.dead_ends[idx] = rng.integers(0, 3, n)
        # the way followed so far: none, a unit vector, or one of the robots' directions
        way = rng.uniform(0.0, 2.0 * np.pi, n)
        compiled.follow_tangent[idx] = np.stack([np.cos(way), np.sin(way)], axis=-1) * (
            rng.random((n, 1)) < 0.7)
        before_side = compiled.side[idx].copy()
        before_yield = compiled.yield_until[idx].copy()
        before_follow = compiled.follow_until[idx].copy()
        reference = copy.deepcopy(compiled)
        reference.__class__ = ReferenceAvoidance
        c = (directions, gaps, inferred, neighbour, hard)
        compiled._constraints = lambda *_, c=c: Constraints(*c)  # type: ignore[method-assign]
        reference._constraints = (  # type: ignore[method-assign]
            lambda *_, c=c: ReferenceConstraints(*c))
        with np.errstate(all="ignore"):
            want = reference.safe_velocity(idx, None, None, None, None, desired.copy(), time)
            got = compiled.safe_velocity(idx, None, None, None, None, desired.copy(), time)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")
        for name in STATE:
            mine, theirs = getattr(compiled, name), getattr(reference, name)
            assert mine.dtype == theirs.dtype, name
            np.testing.assert_array_equal(mine, theirs, err_msg=f"{name}, trial {trial}")
        for name in ("squeezing", "dead_end", "stuck", "blocked"):
            counts[name] += int(getattr(compiled, name)[idx].sum())
        # the way kept (the side changed though not at a new episode or a turn back) and a
        # yield given up (cornered)
        kept = ((compiled.side[idx] != before_side) & (before_follow >= clock)
                & (compiled.turned_back[idx] != clock))
        counts["way kept"] += int(kept.sum())
        counts["yield given up"] += int(
            (np.isneginf(compiled.yield_until[idx]) & ~np.isneginf(before_yield)).sum())
    assert min(counts.values()) > 0, counts  # every branch was reached
