"""Trap layouts (swarmsearch_env.traps): seeded, valid, reachable, novel, and two families whose
parameter ranges do not overlap."""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
import yaml

from swarmsearch_env.scenario import (
    LAYOUT_FIELDS,
    Arena,
    Box,
    Obstacle,
    Polygon,
    Scenario,
    ScenarioError,
    _points_polygon_distance,
    _polygon_gap,
    get_scenario,
    get_suite,
    list_scenarios,
    reachable_robots,
    scenario_from_dict,
    scenario_to_dict,
    validate,
)
from swarmsearch_env.traps import (
    _RANGES,
    HELDOUT_COMBOS,
    SHARED_PARAMS,
    TRAP_FAMILIES,
    TRAP_KINDS,
    TrapInfo,
    trap_layout,
    trap_layout_info,
)

N_CHECKED = 40  # seeds per family checked in full
N_NOVEL = 100  # seeds per family compared with the hard suite
TOLERANCE = 0.05  # m (+ rad): obstacles this close count as the same obstacle


@functools.cache
def layout(family: str, seed: int) -> tuple[Scenario, TrapInfo]:
    """Each layout is built once for the whole file."""
    return trap_layout_info(seed, family=family)


def layouts(family: str, n: int) -> list[tuple[Scenario, TrapInfo]]:
    return [layout(family, seed) for seed in range(n)]


# ---------------------------------------------------------------------------------------------
# Seeding


@pytest.mark.parametrize("family", TRAP_FAMILIES)
def test_same_seed_same_scenario(family: str) -> None:
    a, b = trap_layout(7, family=family), trap_layout(7, family=family)
    assert a == b
    assert a.name == f"{family}-7"
    c = trap_layout(8, family=family)
    assert c.obstacles != a.obstacles and c.robots != a.robots


def test_families_differ_for_a_seed() -> None:
    assert trap_layout(3).obstacles != trap_layout(3, family="traps-heldout").obstacles


def test_forced_kind_is_named() -> None:
    s, info = trap_layout_info(4, kind="corridor", family="traps-heldout")
    assert s.name == "traps-heldout-corridor-4" and info.kind == "corridor"
    assert s == trap_layout(4, kind="corridor", family="traps-heldout")
    assert "trap layout: corridor (rotated " in s.description


# ---------------------------------------------------------------------------------------------
# Validity


def _inside_arena(s: Scenario) -> bool:
    xmin, xmax, ymin, ymax = s.arena.bounds()
    for ob in s.obstacles:
        v = ob.vertices()
        if v[:, 0].min() < xmin or v[:, 0].max() > xmax or v[:, 1].min() < ymin \
                or v[:, 1].max() > ymax:
            return False
    return True


def _sight_blocked(s: Scenario, p: tuple[float, float]) -> bool:
    """Does some obstacle cut the straight line from p to the target (sampled every 5 mm)?"""
    a, b = np.asarray(p[:2]), np.asarray(s.field.target)
    n = max(2, int(np.linalg.norm(b - a) / 0.005))
    points = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    return any((_points_polygon_distance(points, ob.vertices()) == 0.0).any()
               for ob in s.obstacles)


@pytest.mark.parametrize("family", TRAP_FAMILIES)
def test_layouts_are_valid_and_reachable(family: str) -> None:
    kinds = set()
    for seed, (s, info) in enumerate(layouts(family, N_CHECKED)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no robot that cannot reach, none at the target
            validate(s)
        assert reachable_robots(s).all(), s.name
        assert s.name == f"{family}-{seed}"
        assert s.description.startswith(f"trap layout: {info.kind} (rotated "), s.description
        assert f"field {s.field.kind}" in s.description
        xy = np.array([r.pose[:2] for r in s.robots])
        assert len(xy) == 8
        assert np.hypot(*(xy - np.asarray(s.field.target)).T).min() >= 1.0 - 1e-9, s.name
        assert _inside_arena(s), s.name
        assert all(isinstance(ob, Box) for ob in s.obstacles)
        assert all(type(x) is float for ob in s.obstacles for x in (*ob.center, *ob.size))
        kinds.add(info.kind)
        walls = [ob for ob in s.obstacles[: len(s.obstacles) - info.extra_boxes]
                 if min(ob.size) < 0.101 and max(ob.size) > 0.3]
        if info.kind != "clutter":  # built of thin walls, 0.06-0.10 m
            assert walls, s.name
        # the target is behind the structure: every straight approach is blocked
        if info.kind in ("pocket", "room", "corridor", "staggered", "room+wall",
                         "corridor+clutter"):
            assert all(_sight_blocked(s, r.pose) for r in s.robots), s.name
    if family == "traps":
        assert kinds == set(TRAP_KINDS)
    else:
        assert kinds & set(TRAP_KINDS) and kinds & set(HELDOUT_COMBOS)


def test_u_traps_block_most_approaches() -> None:
    """A U-trap's robots may see past an arm, but most of them face its closed end."""
    blocked = total = 0
    for seed in range(6):
        s = trap_layout(seed, kind="u-trap")
        blocked += sum(_sight_blocked(s, r.pose) for r in s.robots)
        total += len(s.robots)
    assert blocked >= 0.6 * total


@pytest.mark.parametrize("n_robots", [1, 4, 12])
def test_robot_counts(n_robots: int) -> None:
    for family in TRAP_FAMILIES:
        s = trap_layout(0, n_robots=n_robots, family=family)
        assert len(s.robots) == n_robots and reachable_robots(s).all()


# ---------------------------------------------------------------------------------------------
# Errors


def test_unknown_family_kind_and_field_list_the_valid_ones() -> None:
    with pytest.raises(ScenarioError, match=r"family: 'trap'.*expected one of traps, "
                                            r"traps-heldout"):
        trap_layout(0, family="trap")
    with pytest.raises(ScenarioError, match="kind: 'maze': .*expected one of pocket, u-trap, "
                                            "room, corridor, staggered, clutter$"):
        trap_layout(0, kind="maze")
    with pytest.raises(ScenarioError, match=r"kind: 'room\+wall': .*expected one of pocket"):
        trap_layout(0, kind="room+wall")  # a combination: heldout only
    with pytest.raises(ScenarioError, match="field: 'light'.*expected one of distance"):
        trap_layout(0, field="light")


@pytest.mark.parametrize("n_robots", [0, -1, 2.5, True])
def test_bad_n_robots(n_robots: object) -> None:
    with pytest.raises(ScenarioError, match="n_robots: .*expected a positive integer"):
        trap_layout(0, n_robots=n_robots)  # type: ignore[arg-type]


def test_bad_seed_and_impossible_layout() -> None:
    with pytest.raises(ScenarioError, match="seed: -1: expected an integer >= 0"):
        trap_layout(-1)
    with pytest.raises(ScenarioError, match="n_robots: 40: too many robots"):
        trap_layout(0, n_robots=40)
    with pytest.raises(ScenarioError, match="could not fit a u-trap trap and 8 robots"):
        trap_layout(0, kind="u-trap", arena=Arena(2.0, 2.0))


# ---------------------------------------------------------------------------------------------
# Novelty: no layout repeats a hand-made hard-suite scenario


def _normal_box(ob: Obstacle) -> tuple[float, float, float, float, float, float] | None:
    """(cx, cy, long side, short side, angle, angle period) of a box, None for a polygon."""
    if not isinstance(ob, Box):
        return None
    w, h = ob.size
    a = ob.angle
    if w < h:
        w, h, a = h, w, a + math.pi / 2
    period = math.pi / 2 if abs(w - h) < 1e-9 else math.pi
    return (ob.center[0], ob.center[1], w, h, a % period, period)


def _obstacle_distance(p: Obstacle, q: Obstacle) -> float:
    """Centre distance + size differences (m) + angle difference (rad); inf for unlike
    obstacles; polygons: the largest vertex distance (same vertex count, same order)."""
    a, b = _normal_box(p), _normal_box(q)
    if a is not None and b is not None:
        da = abs(a[4] - b[4]) % a[5]
        angle = min(da, a[5] - da) if a[5] == b[5] else math.inf
        return math.hypot(a[0] - b[0], a[1] - b[1]) + abs(a[2] - b[2]) + abs(a[3] - b[3]) + angle
    if isinstance(p, Polygon) and isinstance(q, Polygon) and \
            len(p.vertices_xy) == len(q.vertices_xy):
        return float(np.hypot(*(p.vertices() - q.vertices()).T).max())
    return math.inf


def geometry_distance(suite: Scenario, s: Scenario) -> float:
    """How far s's obstacles are from reproducing the suite scenario's: inf for another
    obstacle count, else the largest, over the suite's obstacles, distance to the nearest
    obstacle of s."""
    if len(suite.obstacles) != len(s.obstacles):
        return math.inf
    return max((min(_obstacle_distance(p, q) for q in s.obstacles) for p in suite.obstacles),
               default=0.0)


def hard_suite() -> list[Scenario]:
    """The "hard" suite and every other shipped hard-* scenario."""
    names = set(get_suite("hard")) | {n for n in list_scenarios() if n.startswith("hard-")}
    return [get_scenario(name) for name in sorted(names)]


def test_geometry_distance_can_fail() -> None:
    """The check below would catch a copy: ~0 for a suite scenario against itself, below the
    tolerance for one moved by 1 cm or with its boxes turned half a turn."""
    for suite in hard_suite():
        assert geometry_distance(suite, suite) == pytest.approx(0.0, abs=1e-12), suite.name
        moved = replace(suite, obstacles=tuple(
            replace(ob, center=(ob.center[0] + 0.01, ob.center[1])) if isinstance(ob, Box)
            else ob for ob in suite.obstacles[::-1]))
        assert geometry_distance(suite, moved) < TOLERANCE, suite.name
        turned = replace(suite, obstacles=tuple(
            replace(ob, angle=ob.angle + math.pi) if isinstance(ob, Box) else ob
            for ob in suite.obstacles))
        assert geometry_distance(suite, turned) < 1e-9, suite.name
    u = get_scenario("hard-u-trap")
    assert geometry_distance(u, get_scenario("hard-pocket")) > TOLERANCE  # similar, not equal


@pytest.mark.parametrize("family", TRAP_FAMILIES)
def test_no_layout_reproduces_the_hard_suite(family: str) -> None:
    suite = hard_suite()
    assert len(suite) >= 10
    for s, _ in layouts(family, N_NOVEL):
        for h in suite:
            assert geometry_distance(h, s) > TOLERANCE, (s.name, h.name)


# ---------------------------------------------------------------------------------------------
# Training and held-out ranges


def _in_bands(x: float, bands: tuple[tuple[float, float], ...]) -> bool:
    return any(lo <= x < hi for lo, hi in bands)


def test_range_tables_are_disjoint() -> None:
    train, heldout = _RANGES["traps"], _RANGES["traps-heldout"]
    for key, bands in train.items():
        assert key in heldout
        if key in SHARED_PARAMS:
            assert heldout[key] == bands
            continue
        for lo, hi in heldout[key]:
            for a, b in bands:
                assert hi <= a or lo >= b, key  # half-open bands that do not overlap


def test_heldout_draws_lie_outside_the_training_ranges() -> None:
    train, heldout = _RANGES["traps"], _RANGES["traps-heldout"]
    seen: set[str] = set()
    for family, own in (("traps", train), ("traps-heldout", heldout)):
        for s, info in layouts(family, N_NOVEL):
            for key, values in info.params.items():
                for x in values:
                    assert _in_bands(x, own[key]), (s.name, key, x)
                    if family == "traps-heldout" and key in train and key not in SHARED_PARAMS:
                        assert not _in_bands(x, train[key]), (s.name, key, x)
                        seen.add(key)
    assert {"corridor.width", "u-trap.width", "room.width", "staggered.gap",
            "clutter.gap"} <= seen


@pytest.mark.parametrize("family", TRAP_FAMILIES)
def test_corridor_widths_measured_on_the_walls(family: str) -> None:
    """The corridor's clear width, measured between its walls, is the width drawn: inside
    0.45-0.8 m for "traps", outside it for "traps-heldout"."""
    widths = []
    for seed in range(8):
        s, info = trap_layout_info(seed, family=family, kind="corridor")
        i, j = info.corridor
        gap = _polygon_gap(s.obstacles[i].vertices(), s.obstacles[j].vertices())
        assert gap == pytest.approx(info.params["corridor.width"][0], abs=1e-3)
        widths.append(gap)
    inside = [0.45 - 1e-3 <= w <= 0.8 + 1e-3 for w in widths]
    assert all(inside) if family == "traps" else not any(inside)
    if family == "traps-heldout":  # both bands
        assert min(widths) < 0.45 and max(widths) > 0.8


@pytest.mark.parametrize("family", TRAP_FAMILIES)
def test_clutter_gaps_measured_on_the_posts(family: str) -> None:
    for seed in range(4):
        s, info = trap_layout_info(seed, family=family, kind="clutter")
        posts = [ob.vertices() for ob in s.obstacles[: info.posts]]
        assert info.posts >= 5 and len(s.obstacles) == info.posts + info.extra_boxes
        gaps = [_polygon_gap(a, b) for k, a in enumerate(posts) for b in posts[k + 1:]]
        assert min(gaps) >= info.params["clutter.gap"][0] - 1e-3


def test_structure_counts() -> None:
    assert {info.structures for _, info in layouts("traps", N_NOVEL)} == {1}
    heldout = [info for _, info in layouts("traps-heldout", N_NOVEL)]
    assert {info.structures for info in heldout} == {1, 2}
    assert all((info.structures == 2) == (info.kind in HELDOUT_COMBOS) for info in heldout)
    assert {info.kind for info in heldout} == set(TRAP_KINDS + HELDOUT_COMBOS)


# ---------------------------------------------------------------------------------------------
# Fields


def test_mixed_draws_several_fields() -> None:
    kinds = set()
    for seed in range(12):
        s = trap_layout(seed, field="mixed")
        noisy = s.field.kind == "distance" and "noise_std" in s.field.params
        kinds.add("noisy-distance" if noisy else s.field.kind)
    assert len(kinds) >= 3, kinds


@pytest.mark.parametrize("family", TRAP_FAMILIES)
def test_field_does_not_change_the_layout(family: str) -> None:
    for seed in range(2):
        base = layout(family, seed)[0]
        for field in LAYOUT_FIELDS:
            s = trap_layout(seed, field=field, family=family)
            assert s.obstacles == base.obstacles and s.robots == base.robots, (seed, field)
            assert s.field.target == base.field.target and s.name == base.name
            assert replace(s, field=base.field, description=base.description) == base
            if field in ("occluded-light", "multi-source"):
                assert s.field.kind == field


@pytest.mark.parametrize("family", TRAP_FAMILIES)
def test_yaml_round_trip(family: str) -> None:
    for seed in range(2):
        s = trap_layout(seed, field="mixed", family=family)
        text = yaml.safe_dump(scenario_to_dict(s))
        assert scenario_from_dict(yaml.safe_load(text)) == s


# --------------------------------------------------------------- the families in the env
def test_the_env_plays_a_trap_family_by_name_and_by_option() -> None:
    from swarmsearch_env import parallel_env
    from swarmsearch_env.core import batched_env

    env = parallel_env("traps", layout_seed=3)
    assert env.scenario.obstacles == trap_layout(3).obstacles
    held = parallel_env("traps-heldout", layout_seed=3, layout_field="mixed")
    assert held.scenario.name == "traps-heldout-3"
    core = batched_env("random", 2, randomize_layout=True, layout_family="traps")
    core.reset(seed=0)
    assert all(s.name.startswith("traps-") for s in core.scenarios)
    with pytest.raises(ValueError, match="contradicts"):
        parallel_env("traps", layout_family="traps-heldout")
    with pytest.raises(ValueError, match="layout_family must be one of boxes, traps, "
                                         "traps-heldout"):
        parallel_env("random", layout_family="maze")
    with pytest.raises(ValueError, match="layout_family is the generator of random layouts"):
        parallel_env("paper-arena", layout_family="traps")


def test_a_layout_pool_serves_the_family() -> None:
    from swarmsearch_env.vector import make_vec_env

    venv = make_vec_env("traps", 2, seed=0, layout_pool=4, randomize_layout=True)
    assert all(s.name.startswith("traps-") for s in venv.layout_pool.layouts)
