"""The compiled obstacle-point stage (``policies/avoidance_points.py``) from random states.

The episodes of ``test_avoidance_compiled.py`` reach the IR memory, the points inferred
between the rays, their refutation and the noise estimate as the scenarios happen to; here
random memories and noise filters, and readings cast in an arena with a box (at the sensor's
range limits, on the arena walls, beside neighbours), drive consecutive calls of
``_constraints`` and ``noise_estimate`` on the compiled layer and on the numpy reference,
which must agree bit for bit; points placed at the refutation and flat-surface thresholds
check the strict comparisons.
"""

from __future__ import annotations

import copy
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import reference_avoidance
from reference_avoidance import ReferenceAvoidance

from swarmsearch_env.policies.avoidance import AvoidanceConfig, ObstacleAvoidance

RADIUS = 0.185
ARENA = (0.0, 2.0, 0.0, 2.0)
BOX = (0.8, 1.2, 0.8, 1.3)
FIXED = AvoidanceConfig(ir_noise_volts=0.02)
CONSTRAINTS = ("directions", "gaps", "inferred", "neighbour", "hard")


def twin(layer: ObstacleAvoidance) -> ReferenceAvoidance:
    """A deep copy of ``layer`` that runs the numpy reference (as ``Twin`` does)."""
    reference = copy.deepcopy(layer)
    reference.__class__ = ReferenceAvoidance
    return reference  # type: ignore[return-value]


def assert_same_state(compiled: ObstacleAvoidance, reference: ObstacleAvoidance,
                      where: str) -> None:
    """Every state array of the two layers is equal, bit for bit (dtype and shape too)."""
    for name, value in vars(reference).items():
        if isinstance(value, np.ndarray):
            mine = getattr(compiled, name)
            assert mine.shape == value.shape and mine.dtype == value.dtype, name
            np.testing.assert_array_equal(mine, value, err_msg=f"{name}, {where}")


def both_constraints(compiled: ObstacleAvoidance, reference: ObstacleAvoidance,
                     *args: np.ndarray, where: str = "") -> Any:
    """``_constraints`` of both layers on copies of the same inputs, compared; the compiled's."""
    want = reference._constraints(*copy.deepcopy(args))
    got = compiled._constraints(*args)
    for name in CONSTRAINTS:
        mine, theirs = getattr(got, name), getattr(want, name)
        assert mine.dtype == theirs.dtype and mine.shape == theirs.shape, name
        np.testing.assert_array_equal(mine, theirs, err_msg=f"{name}, {where}")
    assert_same_state(compiled, reference, where)
    return got


def cast(origin: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(..., 9) IR readings, m: from the body surface to the arena walls or the box, clipped."""
    c, s = np.cos(angles), np.sin(angles)
    ox = origin[..., 0, None] + RADIUS * c
    oy = origin[..., 1, None] + RADIUS * s
    with np.errstate(divide="ignore", invalid="ignore"):
        exits = []
        for o, d, lo, hi in ((ox, c, ARENA[0], ARENA[1]), (oy, s, ARENA[2], ARENA[3])):
            exits.append(np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf)))
        near, far = [], []
        for o, d, lo, hi in ((ox, c, BOX[0], BOX[1]), (oy, s, BOX[2], BOX[3])):
            t1, t2 = (lo - o) / d, (hi - o) / d
            near.append(np.nan_to_num(np.minimum(t1, t2), nan=-np.inf))
            far.append(np.nan_to_num(np.maximum(t1, t2), nan=np.inf))
    enter, leave = np.maximum(*near), np.minimum(*far)
    box = np.where(leave >= np.maximum(enter, 0.0), np.maximum(enter, 0.0), np.inf)
    return np.clip(np.minimum(np.minimum(*exits), box), 0.04, 0.30)


def scramble(layer: ObstacleAvoidance, rng: np.random.Generator, position: np.ndarray,
             heading: np.ndarray) -> None:
    """A random state: IR memory round each robot (cast, or anywhere), noise filters, runs."""
    n, t, k = layer.n, layer.memory_steps, layer.config.n_sensors
    origin = position[:, None] + rng.normal(0.0, 0.03, (n, t, 2))
    angle = (heading[:, None, None] + rng.normal(0.0, 0.1, (n, t, 1))
             + layer.offsets[None, None, :])
    ir = cast(origin, angle)
    ir[rng.random(ir.shape) < 0.1] = 0.04
    reach = RADIUS + ir
    hits = origin[..., None, :] + reach[..., None] * np.stack([np.cos(angle), np.sin(angle)],
                                                              axis=-1)
    hits[rng.random((n, t, k)) < 0.1] += rng.normal(0.0, 0.05, 2)
    # inferred points: between two hits, pulled toward the robot, or on a remembered ray
    middle = 0.5 * (hits + np.roll(hits, -1, axis=2))
    pull = rng.uniform(0.0, 1.0, (n, t, k, 1))
    inferred = origin[..., None, :] + pull * (middle - origin[..., None, :])
    on_ray = rng.random((n, t, k)) < 0.3
    inferred[on_ray] = (origin[..., None, :] + (RADIUS + rng.uniform(0.0, 0.35, (n, t, k, 1)))
                        * np.stack([np.cos(angle), np.sin(angle)], axis=-1))[on_ray]
    layer.points[:] = np.concatenate([hits, inferred], axis=2)
    layer.seen[:] = np.concatenate([(ir < 0.3) & (rng.random(ir.shape) < 0.9),
                                    rng.random(ir.shape) < 0.5], axis=2)
    layer.floor_hit[:] = ir <= 0.04
    layer.ray_origin[:] = origin
    layer.ray_angle[:] = angle
    layer.ray_reach[:] = np.where(rng.random((n, t, 1)) < 0.1, 0.0, reach)  # 0: no scan yet
    layer.calls[:] = rng.choice([0, 1, 2, 3, 9, 10, 11, 19, 20, 37], n)
    v0 = layer.free_volts
    volts = v0 + rng.choice([0.0, 0.0, 0.01, 0.05, 0.2, 0.5, np.nan], (2, n, k))
    layer.last_volts[:], layer.previous_volts[:] = volts
    sigma = rng.choice([0.0, 0.01, 0.03], (n, 1, 1)) * np.where(
        np.arange(k) == 0, rng.choice([1.0, 5.0], (n, 1, 1)), 1.0)  # sensor 0 noisier, some
    flicker = np.maximum(rng.normal(0.0, 1.0, layer.flicker.shape) * sigma, 0.0)
    flicker[rng.random(flicker.shape) < 0.005] = 0.15  # a glimpse of an obstacle
    flicker[rng.random(flicker.shape) < rng.choice([1.0, 0.99, 0.95, 0.5, 0.3], (n, 1, 1))] = (
        np.nan)
    layer.flicker[:] = flicker
    layer.noise[:] = np.where(rng.random((n, 1)) < 0.5, np.nan, rng.choice([0.0, 0.01], (n, 1)))
    layer.start_noise[:] = rng.choice([np.nan, 0.0, 0.004, 0.02], n)
    layer.noisy[:] = rng.random(n) < 0.5
    layer.run[:] = rng.integers(0, 4, (n, k))


def counting(method: Callable[..., Any], counts: Counter, name: str,
             tally: Callable[[Any], int]) -> Callable[..., Any]:
    """``method``, adding ``tally`` of each result to ``counts[name]``."""
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        out = method(*args, **kwargs)
        counts[name] += int(tally(out))
        return out
    return wrapped


@pytest.mark.parametrize(("config", "bounds"), [(AvoidanceConfig(), False),
                                                (AvoidanceConfig(), True), (FIXED, True)],
                         ids=["estimated noise", "estimated noise, walls", "fixed noise, walls"])
def test_the_compiled_points_are_the_numpy_points_from_random_states(
        monkeypatch: pytest.MonkeyPatch, config: AvoidanceConfig, bounds: bool) -> None:
    rng = np.random.default_rng(7 + bounds + 2 * (config.ir_noise_volts is not None))
    counts: Counter = Counter()
    monkeypatch.setattr(reference_avoidance, "flat_reference", counting(
        reference_avoidance.flat_reference, counts, "flat", np.sum))
    n_all, k, b = 12, config.n_sensors, 4
    for trial in range(12):
        compiled = ObstacleAvoidance(config, n_all, np.full(n_all, RADIUS))
        if bounds:
            compiled.set_bounds(rng.choice(n_all, 8, replace=False), ARENA)
        position = rng.uniform(0.2, 1.8, (n_all, 2))
        heading = rng.uniform(-np.pi, np.pi, n_all)
        velocity = rng.normal(0.0, 0.15, (n_all, 2))
        turn = rng.normal(0.0, 0.3, n_all) * (rng.random(n_all) < 0.5)
        scramble(compiled, rng, position, heading)
        reference = twin(compiled)
        reference._refuted = counting(reference._refuted, counts, "refuted", np.sum)
        reference._face_ends = counting(reference._face_ends, counts, "face ends",
                                        lambda out: out[1].sum())
        reference._between_rays = counting(reference._between_rays, counts, "inferred",
                                           lambda out: out[1].sum())
        for call in range(8):
            where = f"trial {trial}, call {call}"
            idx = np.sort(rng.choice(n_all, int(rng.integers(1, n_all + 1)), replace=False))
            n = idx.size
            ir = cast(position[idx], heading[idx, None] + compiled.offsets)
            ir += rng.normal(0.0, 0.005, ir.shape) * (rng.random(ir.shape) < 0.2)
            edge = rng.random(ir.shape) < 0.1
            ir[edge] = rng.choice([0.04, 0.04 + 1e-6, 0.30, 0.30 - 1e-6, 0.29, 0.27, 0.1],
                                  edge.sum())
            ir = np.clip(ir, 0.04, 0.30)
            # neighbours: other robots, and some on remembered hits (those are stale then)
            neighbours = np.zeros((n, b, 5))
            other = rng.integers(0, n_all, (n, b))
            neighbours[..., :2] = position[other] - position[idx, None]
            stale = rng.random((n, b)) < 0.5
            slot, entry = rng.integers(0, compiled.memory_steps, (n, b)), rng.integers(0, k, (n, b))
            on_hit = compiled.points[idx[:, None], slot, entry] - position[idx, None]
            on_hit += rng.normal(0.0, 0.1, on_hit.shape)
            neighbours[..., :2] = np.where(stale[..., None], on_hit, neighbours[..., :2])
            neighbours[..., 2:4] = rng.normal(0.0, 0.1, (n, b, 2))
            neighbours[..., 4] = rng.choice([0.0, 0.5, 1.0, 1.0, 1.0], (n, b))
            before = compiled.seen[idx].reshape(n, -1).copy()
            got = both_constraints(compiled, reference, idx, position[idx].copy(),
                                   heading[idx].copy(), ir, neighbours, where=where)
            m = compiled.points.shape[1] * compiled.points.shape[2]
            # remembered points that stay seen but give no constraint: beside a neighbour
            current = compiled.point_slot == ((compiled.calls[idx] - 1) % compiled.memory_steps
                                              )[:, None]
            counts["stale"] += int((before & ~current & compiled.seen[idx].reshape(n, -1)
                                    & ~np.isfinite(got.gaps[:, :m])).sum())
            counts["hard"] += int(got.hard.sum())
            counts["confirmed"] += int((compiled.run[idx] == config.confirm_steps).sum())
            position[idx] += 0.1 * velocity[idx]
            heading[idx] += 0.1 * turn[idx]
    for name in ("flat", "refuted", "face ends", "inferred", "stale", "hard", "confirmed"):
        assert counts[name] > 0, counts  # the branch was reached


def test_an_inferred_point_is_refuted_only_strictly_inside_a_free_ray() -> None:
    """Remembered corners on the free ray 0 (along +x from the origin) at its thresholds."""
    cfg = AvoidanceConfig()
    layer = ObstacleAvoidance(cfg, 1, np.full(1, RADIUS))
    k, t = cfg.n_sensors, layer.memory_steps
    ir = np.full((1, k), 0.30)
    ir[0, 0] = 0.2
    end = (RADIUS + ir[0, 0]) - cfg.refute_margin  # the ray is free up to here from the origin
    width, x = cfg.refute_width, 0.3
    cases = [((end, 0.0), False), ((np.nextafter(end, 0.0), 0.0), True),
             ((x, width), False), ((x, np.nextafter(width, 0.0)), True),
             ((x, -width), False), ((x, -np.nextafter(width, 0.0)), True),
             ((RADIUS, 0.0), False), ((np.nextafter(RADIUS, 1.0), 0.0), True)]
    layer.calls[:] = t  # writes slot 0; the cases are in slots 1...
    for c, (point, _) in enumerate(cases):
        layer.points[0, 1 + c // k, k + c % k] = point
        layer.seen[0, 1 + c // k, k + c % k] = True
    reference = twin(layer)
    nobody = np.zeros((1, 1, 5))
    both_constraints(layer, reference, np.array([0]), np.zeros((1, 2)), np.zeros(1), ir,
                     nobody)
    for c, (point, refuted) in enumerate(cases):
        assert layer.seen[0, 1 + c // k, k + c % k] != refuted, point


def boundary(f: Callable[[float], float], x: float, target: float) -> tuple[float, float]:
    """The largest float near ``x`` with ``f <= target`` and the next one (``f > target``)."""
    while f(x) > target:
        x = np.nextafter(x, -np.inf)
    while f(np.nextafter(x, np.inf)) <= target:
        x = np.nextafter(x, np.inf)
    return x, np.nextafter(x, np.inf)


def below(f: Callable[[float], float], x: float, target: float) -> tuple[float, float]:
    """The largest float near ``x`` with ``f < target`` and the next one (``f >= target``)."""
    low, high = boundary(f, x, target)
    return (np.nextafter(low, -np.inf), low) if f(low) == target else (low, high)


def test_two_hits_are_flat_only_strictly_within_the_tolerances() -> None:
    """Rays 0 and 1 at -20 and +20 degrees hit the line x = 0 (their segment runs along +y);
    a remembered hit, or a wall, at the thresholds of ``flat_tolerance``/``flat_extension``
    (exactly at them, and the float next to them)."""
    cfg = AvoidanceConfig()
    tol, ext = cfg.flat_tolerance, cfg.flat_extension
    half = 0.5 * cfg.sensor_spacing
    assert -half + cfg.sensor_spacing == half and np.sin(-half) == -np.sin(half)
    reach = RADIUS + 0.2
    px = -(reach * np.cos(half))  # the robot at (px, 0): the hits at x = 0 exactly
    ax, ay = px + reach * np.cos(half), reach * np.sin(-half)
    assert ax == 0.0
    length = reach * np.sin(half) - ay
    off_in, off_out = below(lambda q: q - ax, ax + tol, tol)  # flat: |off| < tol
    far_short, far_beyond = boundary(lambda q: q - ay, ay + length + ext, length + ext)
    back_beyond, back_short = below(lambda q: q - ay, ay - ext, -ext)
    wall_in, wall_out = below(lambda w: w - ax, ax + tol, tol)
    assert off_out == wall_out == tol and far_short - ay == length + ext
    assert back_short - ay == -ext
    beyond = ay + length + ext + 0.01
    # (remembered hit, wall x or None, flat)
    cases = [((off_in, beyond), None, True), ((off_out, beyond), None, False),
             ((ax, far_beyond), None, True), ((ax, far_short), None, False),
             ((ax, back_beyond), None, True), ((ax, back_short), None, False),
             (None, wall_in, True), (None, wall_out, False), (None, None, False)]
    n, k = len(cases), cfg.n_sensors
    layer = ObstacleAvoidance(cfg, n, np.full(n, RADIUS))
    layer.set_bounds(np.arange(n), (-5.0, 5.0, -5.0, 5.0))
    for r, (point, wall, _) in enumerate(cases):
        if point is not None:
            layer.points[r, 3, 2] = point
            layer.seen[r, 3, 2] = True
        if wall is not None:
            layer.bounds[r, 1] = wall
    ir = np.full((n, k), 0.30)
    ir[:, :2] = 0.2
    reference = twin(layer)
    position = np.column_stack([np.full(n, px), np.zeros(n)])
    both_constraints(layer, reference, np.arange(n), position, np.full(n, -half), ir,
                     np.zeros((n, 1, 5)))
    assert np.all(layer.seen[:, 0, k]) and np.all(layer.points[:, 0, k, 1] == 0.0)
    for r, (point, wall, flat) in enumerate(cases):
        # flat: the nearest point of the segment; else the Thales corner, half a chord nearer
        assert (layer.points[r, 0, k, 0] == ax) == flat, (point, wall)


@pytest.mark.parametrize("config", [AvoidanceConfig(), FIXED], ids=["estimated", "fixed"])
def test_the_compiled_noise_estimate_is_the_numpy_one_from_random_histories(
        config: AvoidanceConfig) -> None:
    rng = np.random.default_rng(11)
    n_all, k = 10, config.n_sensors
    uneven = 0
    for trial in range(30):
        compiled = ObstacleAvoidance(config, n_all, np.full(n_all, RADIUS))
        scramble(compiled, rng, rng.uniform(0.2, 1.8, (n_all, 2)),
                 rng.uniform(-np.pi, np.pi, n_all))
        reference = twin(compiled)
        for call in range(12):
            where = f"trial {trial}, call {call}"
            idx = np.sort(rng.choice(n_all, int(rng.integers(1, n_all + 1)), replace=False))
            noise = np.abs(rng.normal(0.0, 1.0, (idx.size, k))) * rng.choice(
                [0.0, 0.01, 0.03], (idx.size, 1))
            volts = compiled.free_volts + np.where(
                rng.random((idx.size, k)) < 0.5, 0.0, noise)
            edge = rng.random(volts.shape) < 0.1
            volts[edge] = compiled.free_volts + rng.choice(
                [1e-9, 2e-9, config.noise_band, config.noise_band + 1e-9, 1.0, -0.01],
                edge.sum())
            want = reference.noise_estimate(idx, volts.copy())
            got = compiled.noise_estimate(idx, volts)
            assert got.dtype == want.dtype and got.shape == want.shape
            np.testing.assert_array_equal(got, want, err_msg=where)
            assert_same_state(compiled, reference, where)
            uneven += int((got.max(axis=1) > got.min(axis=1)).sum())
    # a sensor noisier than the others has its own estimate
    assert uneven > 0 or config.ir_noise_volts is not None
