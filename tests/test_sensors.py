"""Ray casting, Robotino IR sensors and bumper (swarmsearch_env.sensors)."""

from __future__ import annotations

import numpy as np
import pymunk
import pytest
from reference import read_arenas_numpy, scan_numpy

from swarmsearch_env import sensors
from swarmsearch_env.cells import BRUTE_FORCE_MAX
from swarmsearch_env.sensors import (
    ArenaGeometry,
    IRSensors,
    IRSpec,
    StaticGeometry,
    bumper_contact,
    cast_rays,
    distance_to_volts,
    volts_to_distance,
)

R_BODY = 0.185
NO_CIRCLES = (np.zeros((0, 2)), np.zeros(0))


def _geometry(*segments: tuple[tuple[float, float], tuple[float, float]]) -> StaticGeometry:
    a = np.array([s[0] for s in segments], dtype=float).reshape(-1, 2)
    b = np.array([s[1] for s in segments], dtype=float).reshape(-1, 2)
    return StaticGeometry(a, b)


def _ray(origin: tuple[float, float], angle: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([origin], dtype=float), np.array([[np.cos(angle), np.sin(angle)]])


# ----------------------------------------------------------------------------- geometry


def test_from_polygons_builds_walls_and_closed_edges() -> None:
    square = np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]])
    wall = np.array([[0.5, 0.5], [0.5, 2.5]])  # K = 2: one open segment
    g = StaticGeometry.from_polygons([square, wall], (0.0, 3.0, 0.0, 3.0))
    assert g.n_segments == 4 + 4 + 1
    # the square's closing edge (last vertex back to the first) is there
    assert any(np.allclose(a, [1.0, 2.0]) and np.allclose(b, [1.0, 1.0])
               for a, b in zip(g.seg_a, g.seg_b, strict=True))
    with pytest.raises(ValueError, match="polygon 0"):
        StaticGeometry.from_polygons([np.zeros((1, 2))], (0.0, 3.0, 0.0, 3.0))
    with pytest.raises(ValueError, match="arena_bounds"):
        StaticGeometry.from_polygons([], (3.0, 0.0, 0.0, 3.0))


# ----------------------------------------------------------------------------- cast_rays


def test_ray_hits_segment_at_known_distance() -> None:
    g = _geometry(((2.0, -1.0), (2.0, 1.0)))
    o, d = _ray((0.0, 0.0), 0.0)
    assert cast_rays(o, d, 10.0, g, *NO_CIRCLES)[0] == 2.0
    # oblique: 45 degrees to a wall 1 m away -> sqrt(2)
    o, d = _ray((1.0, 0.0), np.pi / 4)
    assert cast_rays(o, d, 10.0, g, *NO_CIRCLES)[0] == pytest.approx(np.sqrt(2.0), abs=1e-12)


def test_ray_misses_segment() -> None:
    g = _geometry(((2.0, 0.5), (2.0, 1.0)))
    o, d = _ray((0.0, 0.0), 0.0)
    assert cast_rays(o, d, 10.0, g, *NO_CIRCLES)[0] == 10.0
    # segment behind the origin
    g = _geometry(((-2.0, -1.0), (-2.0, 1.0)))
    assert cast_rays(o, d, 10.0, g, *NO_CIRCLES)[0] == 10.0
    # in line but farther than max_range
    g = _geometry(((2.0, -1.0), (2.0, 1.0)))
    assert cast_rays(o, d, 1.5, g, *NO_CIRCLES)[0] == 1.5


def test_parallel_ray_does_not_hit() -> None:
    g = _geometry(((0.0, 1.0), (5.0, 1.0)), ((0.0, -1.0), (5.0, -1.0)))
    o, d = _ray((0.0, 0.0), 0.0)
    assert cast_rays(o, d, 10.0, g, *NO_CIRCLES)[0] == 10.0


def test_ray_hits_circle_at_analytic_distance() -> None:
    o, d = _ray((0.0, 0.0), 0.0)
    centers, radii = np.array([[3.0, 0.5]]), np.array([1.0])
    got = cast_rays(o, d, 10.0, _geometry(), centers, radii)[0]
    assert got == pytest.approx(3.0 - np.sqrt(1.0 - 0.25), abs=1e-12)
    # a ray passing beside the circle, and one pointing away from it
    for angle in (np.pi / 2, np.pi):
        o, d = _ray((0.0, 0.0), angle)
        assert cast_rays(o, d, 10.0, _geometry(), centers, radii)[0] == 10.0


def test_circle_hits_random_analytic() -> None:
    rng = np.random.default_rng(3)
    n = 200
    centers = rng.uniform(-2, 2, (1, 2)).repeat(n, axis=0)
    radius = 0.4
    # aim at random points of the circle's chord plane: offset h from the centre line
    origins = centers + rng.uniform(1.0, 3.0, (n, 1)) * np.array([[-1.0, 0.0]])
    h = rng.uniform(-0.39, 0.39, n)
    d = np.column_stack([np.ones(n), np.zeros(n)])
    origins[:, 1] += h
    dist_centre = centers[:, 0] - origins[:, 0]
    expected = dist_centre - np.sqrt(radius**2 - h**2)
    got = cast_rays(origins, d, 10.0, _geometry(), centers[:1], np.array([radius]))
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_owner_circle_is_excluded_and_other_circles_inside_hit_at_zero() -> None:
    centers = np.array([[0.0, 0.0], [1.0, 0.0]])
    radii = np.array([0.2, 0.2])
    o, d = _ray((0.0, 0.0), 0.0)  # starts at the centre of circle 0
    assert cast_rays(o, d, 10.0, _geometry(), centers, radii, np.array([0]))[0] == (
        pytest.approx(0.8, abs=1e-12)
    )
    assert cast_rays(o, d, 10.0, _geometry(), centers, radii, np.array([-1]))[0] == 0.0
    assert cast_rays(o, d, 10.0, _geometry(), centers, radii)[0] == 0.0
    # owner 1, starting inside circle 0 -> 0; pointing away from everything -> max_range
    o, d = _ray((0.05, 0.0), np.pi)
    assert cast_rays(o, d, 10.0, _geometry(), centers, radii, np.array([1]))[0] == 0.0
    o, d = _ray((1.0, 0.0), 0.0)
    assert cast_rays(o, d, 10.0, _geometry(), centers, radii, np.array([1]))[0] == 10.0
    with pytest.raises(ValueError, match="ray_owner"):
        cast_rays(o, d, 10.0, _geometry(), centers, radii, np.array([2]))


def test_nearest_of_several_hits_wins() -> None:
    g = _geometry(((5.0, -1.0), (5.0, 1.0)), ((3.0, -1.0), (3.0, 1.0)), ((4.0, -1.0), (4.0, 1.0)))
    o, d = _ray((0.0, 0.0), 0.0)
    assert cast_rays(o, d, 10.0, g, *NO_CIRCLES)[0] == 3.0
    centers, radii = np.array([[2.5, 0.0], [1.5, 3.0]]), np.array([0.25, 0.25])
    assert cast_rays(o, d, 10.0, g, centers, radii)[0] == pytest.approx(2.25, abs=1e-12)
    centers = np.array([[3.6, 0.0]])
    assert cast_rays(o, d, 10.0, g, centers, radii[:1])[0] == 3.0


def test_per_ray_max_range() -> None:
    g = _geometry(((2.0, -10.0), (2.0, 10.0)))
    o = np.zeros((3, 2))
    d = np.tile([1.0, 0.0], (3, 1))
    got = cast_rays(o, d, np.array([1.0, 2.5, 5.0]), g, *NO_CIRCLES)
    np.testing.assert_array_equal(got, [1.0, 2.0, 2.0])


def test_no_shapes_gives_max_range() -> None:
    o, d = _ray((0.0, 0.0), 0.3)
    assert cast_rays(o, d, 0.3, _geometry(), *NO_CIRCLES)[0] == 0.3


def _random_scene(
    rng: np.random.Generator, n_circles: int = 12
) -> tuple[StaticGeometry, np.ndarray, np.ndarray]:
    polys = []
    for _ in range(5):
        c = rng.uniform(0.4, 2.6, 2)
        k = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        polys.append(c + rng.uniform(0.1, 0.35, (k, 1)) * np.column_stack([np.cos(ang),
                                                                          np.sin(ang)]))
    geometry = StaticGeometry.from_polygons(polys, (0.0, 3.0, 0.0, 3.0))
    centers = rng.uniform(0.2, 2.8, (n_circles, 2))
    radii = rng.uniform(0.05, 0.25, n_circles)
    return geometry, centers, radii


def test_cross_check_against_pymunk() -> None:
    rng = np.random.default_rng(11)
    geometry, centers, radii = _random_scene(rng)
    space = pymunk.Space()
    shapes: list[pymunk.Shape] = [
        pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0)  # radius 0: a thin line
        for a, b in zip(geometry.seg_a, geometry.seg_b, strict=True)
    ]
    shapes += [pymunk.Circle(space.static_body, float(r), tuple(c))
               for c, r in zip(centers, radii, strict=True)]
    space.add(*shapes)

    # origins outside every circle (pymunk reports no hit from inside a circle)
    origins = rng.uniform(0.01, 2.99, (3000, 2))
    gap = np.linalg.norm(origins[:, None] - centers[None], axis=2) - radii
    origins = origins[np.all(gap > 1e-3, axis=1)][:1000]
    angle = rng.uniform(-np.pi, np.pi, origins.shape[0])
    dirs = np.column_stack([np.cos(angle), np.sin(angle)])
    max_range = 1.5
    got = cast_rays(origins, dirs, max_range, geometry, centers, radii)

    expected = np.empty(origins.shape[0])
    for i, (o, d) in enumerate(zip(origins, dirs, strict=True)):
        end = o + max_range * d
        hit = space.segment_query_first(tuple(o), tuple(end), 0.0, pymunk.ShapeFilter())
        expected[i] = max_range if hit is None else hit.alpha * max_range
    assert np.mean(got < max_range) > 0.5  # the scene is busy enough to test something
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_batch_equals_chunks_and_internal_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(5)
    geometry, centers, radii = _random_scene(rng, n_circles=128)
    n = 1152
    origins = rng.uniform(0.0, 3.0, (n, 2))
    angle = rng.uniform(-np.pi, np.pi, n)
    dirs = np.column_stack([np.cos(angle), np.sin(angle)])
    owner = rng.integers(-1, 128, n)
    full = cast_rays(origins, dirs, 0.3, geometry, centers, radii, owner)
    parts = [cast_rays(origins[i : i + 100], dirs[i : i + 100], 0.3, geometry, centers, radii,
                       owner[i : i + 100]) for i in range(0, n, 100)]
    np.testing.assert_array_equal(full, np.concatenate(parts))
    assert np.all(np.signbit(full) == 0)  # no -0.0
    # a single ray goes through BLAS's matrix-vector path: equal to rounding only
    singles = [cast_rays(origins[i : i + 1], dirs[i : i + 1], 0.3, geometry, centers, radii,
                         owner[i : i + 1])[0] for i in range(0, n, 97)]
    np.testing.assert_allclose(full[::97], singles, rtol=0, atol=1e-12)
    # the memory-bounding block loop inside cast_rays gives the same answer
    monkeypatch.setattr(sensors, "_MAX_BLOCK_ELEMENTS", 5_000)
    blocked = cast_rays(origins, dirs, 0.3, StaticGeometry(geometry.seg_a, geometry.seg_b),
                        centers, radii, owner)
    np.testing.assert_array_equal(full, blocked)


# ----------------------------------------------------------------------------- IR sensors


def _read(pose_list: np.ndarray | list[list[float]], geometry: StaticGeometry,
          rng: np.random.Generator | None = None, spec: IRSpec | None = None) -> np.ndarray:
    poses = np.asarray(pose_list, dtype=float)
    ir = IRSensors(spec or IRSpec(), poses.shape[0])
    return ir.read(poses, geometry, poses[:, :2], np.full(poses.shape[0], R_BODY), rng)


WALL_X = R_BODY + 0.15  # a wall 0.15 m in front of the body surface of a robot at the origin
WALL = _geometry(((WALL_X, -5.0), (WALL_X, 5.0)))


def test_wall_in_front_reads_its_surface_distance() -> None:
    r = _read([[0.0, 0.0, 0.0]], WALL)[0]
    assert r[0] == pytest.approx(0.15, abs=0.01)
    assert r[0] == pytest.approx(0.15, abs=1e-12)
    # sensors 2 and 9 (+-40 degrees) see the wall obliquely
    oblique = (WALL_X - R_BODY * np.cos(np.radians(40))) / np.cos(np.radians(40))
    np.testing.assert_allclose(r[[1, 8]], oblique, atol=1e-12)
    # sensors 3 to 8 face away: nothing in range
    np.testing.assert_array_equal(r[2:8], 0.30)


def test_nothing_in_range_reads_exactly_max_range() -> None:
    g = StaticGeometry.from_polygons([], (0.0, 3.0, 0.0, 3.0))
    r = _read([[1.5, 1.5, 0.3], [0.6, 0.6, -2.0]], g)
    assert r.shape == (2, 9)
    assert np.all(r == 0.30)


def test_rotation_moves_reading_to_next_sensor_counter_clockwise() -> None:
    base = _read([[0.0, 0.0, 0.0]], WALL)[0]
    turned_cw = _read([[0.0, 0.0, -np.radians(40)]], WALL)[0]
    turned_ccw = _read([[0.0, 0.0, np.radians(40)]], WALL)[0]
    # robot turned clockwise by 40 deg: sensor 2 now faces the wall
    assert turned_cw[1] == pytest.approx(0.15, abs=1e-12)
    np.testing.assert_allclose(turned_cw, np.roll(base, 1), atol=1e-12)
    np.testing.assert_allclose(turned_ccw, np.roll(base, -1), atol=1e-12)


def test_two_robots_facing_each_other_read_surface_distance() -> None:
    g = StaticGeometry.from_polygons([], (-5.0, 5.0, -5.0, 5.0))
    gap = 0.23
    x = 2 * R_BODY + gap
    r = _read([[0.0, 0.0, 0.0], [x, 0.0, np.pi]], g)
    np.testing.assert_allclose(r[:, 0], gap, atol=1e-12)
    np.testing.assert_array_equal(r[:, 2:8], 0.30)


def test_close_obstacle_clips_to_min_range_and_mount_radius_array() -> None:
    g = _geometry(((R_BODY + 0.01, -1.0), (R_BODY + 0.01, 1.0)))
    assert _read([[0.0, 0.0, 0.0]], g)[0, 0] == 0.04
    # a per-robot mount radius (a bigger robot) moves the ray start outwards
    ir = IRSensors(IRSpec(), 2, mount_radius=np.array([0.10, 0.15]))
    far = _geometry(((0.35, -1.0), (0.35, 1.0)))
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    # robots far apart as circles so that they do not see each other
    centers = np.array([[0.0, 0.0], [100.0, 100.0]])
    r = ir.read(poses, far, centers, np.array([0.10, 0.15]))
    np.testing.assert_allclose(r[:, 0], [0.25, 0.20], atol=1e-12)


def test_characteristic_round_trip_on_table_points() -> None:
    spec = IRSpec()
    volts = np.array(spec.volts_table)
    metres = np.array(spec.metres_table)
    in_range = metres <= spec.max_range
    np.testing.assert_allclose(volts_to_distance(volts[in_range], spec), metres[in_range],
                               atol=1e-12)
    np.testing.assert_allclose(distance_to_volts(volts_to_distance(volts[in_range], spec), spec),
                               volts[in_range], atol=1e-12)
    # beyond the range the characteristic is clipped
    np.testing.assert_array_equal(volts_to_distance(volts[~in_range], spec), spec.max_range)
    assert volts_to_distance(np.array([5.0]), spec)[0] == spec.min_range
    # between points it is linear: half way between 0.50 V (0.25 m) and 0.75 V (0.18 m)
    assert volts_to_distance(np.array([0.625]), spec)[0] == pytest.approx(0.215, abs=1e-12)
    d = np.linspace(0.04, 0.30, 50)
    assert np.all(np.diff(distance_to_volts(d, spec)) < 0)


def test_noise_changes_readings_within_range_and_is_reproducible() -> None:
    g = StaticGeometry.from_polygons([], (0.0, 3.0, 0.0, 3.0))
    spec = IRSpec(noise_std_volts=0.1)
    poses = np.array([[0.3, 0.3, 0.2], [2.8, 1.5, 1.0], [1.5, 1.5, 0.0], [1.5, 2.75, 2.0]])
    clean = _read(poses, g, spec=IRSpec())
    a = _read(poses, g, np.random.default_rng(42), spec)
    b = _read(poses, g, np.random.default_rng(42), spec)
    c = _read(poses, g, np.random.default_rng(43), spec)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, clean)
    assert np.all((a >= 0.04) & (a <= 0.30))
    # without an rng the noisy spec reads clean
    np.testing.assert_array_equal(_read(poses, g, None, spec), clean)


def test_read_rejects_bad_pose_shape() -> None:
    ir = IRSensors(IRSpec(), 2)
    with pytest.raises(ValueError, match="poses"):
        ir.read(np.zeros((3, 3)), WALL, np.zeros((3, 2)), np.full(3, R_BODY))


def test_irsensors_rebuilds_buffers_for_new_geometry() -> None:
    ir = IRSensors(IRSpec(), 1)
    pose = np.array([[0.0, 0.0, 0.0]])
    c, r = pose[:, :2], np.array([R_BODY])
    assert ir.read(pose, WALL, c, r)[0, 0] == pytest.approx(0.15)
    empty = StaticGeometry.from_polygons([], (-5.0, 5.0, -5.0, 5.0))
    assert ir.read(pose, empty, c, r)[0, 0] == 0.30
    # an extra (non-robot) circle in front
    c2, r2 = np.array([[0.0, 0.0], [0.5, 0.0]]), np.array([R_BODY, 0.1])
    assert ir.read(pose, empty, c2, r2)[0, 0] == pytest.approx(0.5 - 0.1 - R_BODY, abs=1e-12)


# ----------------------------------------------------------------------------- many arenas

ARENA_BOUNDS = (0.0, 3.0, 0.0, 3.0)


def _random_boxes(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """n rotated boxes inside the 3 m x 3 m arena."""
    boxes = []
    for _ in range(n):
        c = rng.uniform(0.5, 2.5, 2)
        hx, hy = rng.uniform(0.08, 0.35, 2)
        a = rng.uniform(0.0, np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        boxes.append(c + corners @ rot.T)
    return boxes


def _arena_scene(
    rng: np.random.Generator, sizes: list[int]
) -> tuple[list[StaticGeometry], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A different layout per arena; robots (local frame) crowded together and near the walls."""
    geoms = [StaticGeometry.from_polygons(_random_boxes(rng, int(rng.integers(0, 5))),
                                          ARENA_BOUNDS) for _ in sizes]
    first = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    m = int(first[-1])
    # half of the robots in a 1.2 m square (close to each other), half along the walls
    xy = rng.uniform(0.9, 2.1, (m, 2))
    near_wall = rng.random(m) < 0.5
    xy[near_wall] = rng.uniform(0.15, 0.45, (int(near_wall.sum()), 2))
    flip = rng.random((m, 2)) < 0.5
    xy[near_wall & flip[:, 0], 0] = 3.0 - xy[near_wall & flip[:, 0], 0]
    xy[near_wall & flip[:, 1], 1] = 3.0 - xy[near_wall & flip[:, 1], 1]
    poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, m)])
    radii = rng.uniform(0.12, 0.2, m)
    mount = radii * rng.uniform(0.9, 1.0, m)
    return geoms, first, poses, radii, mount


def _per_arena_reference(geoms: list[StaticGeometry], first: np.ndarray, poses: np.ndarray,
                         radii: np.ndarray, mount: np.ndarray, spec: IRSpec | None = None,
                         rng: np.random.Generator | None = None) -> np.ndarray:
    """One IRSensors.read per arena, that arena's robots as the circles."""
    out = []
    for a, g in enumerate(geoms):
        lo, hi = first[a], first[a + 1]
        if hi > lo:
            ir = IRSensors(spec or IRSpec(), hi - lo, mount_radius=mount[lo:hi])
            out.append(ir.read(poses[lo:hi], g, poses[lo:hi, :2], radii[lo:hi], rng))
    return np.concatenate(out)


def test_read_arenas_equals_per_arena_read() -> None:
    rng = np.random.default_rng(21)
    sizes = [8, 8, 1, 0, 12, 5, 8]  # unequal, one robot alone, one empty arena
    geoms, first, poses, radii, mount = _arena_scene(rng, sizes)
    assert len({g.n_segments for g in geoms}) > 1  # the layouts differ
    spec = IRSpec()
    ir = IRSensors(spec, poses.shape[0], mount_radius=mount)
    got = ir.read_arenas(poses, first, ArenaGeometry.from_geometries(geoms), radii)
    expected = _per_arena_reference(geoms, first, poses, radii, mount)
    assert got.shape == (poses.shape[0], spec.n_sensors)
    # busy enough to test something: many hits, some at min_range, some in between
    assert np.mean(got < spec.max_range) > 0.3
    assert np.any(got == spec.min_range)
    assert np.mean((got > spec.min_range) & (got < spec.max_range)) > 0.15
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    # unclipped (min_range 0): hits at 0 from starts inside another robot, and near-zero hits
    spec0 = IRSpec(min_range=0.0)
    ir0 = IRSensors(spec0, poses.shape[0], mount_radius=mount)
    got0 = ir0.read_arenas(poses, first, ArenaGeometry.from_geometries(geoms), radii)
    assert np.any(got0 == 0.0) and np.any((got0 > 0.0) & (got0 < 0.04))
    np.testing.assert_allclose(
        got0, _per_arena_reference(geoms, first, poses, radii, mount, spec0), rtol=0, atol=1e-9)
    # several seeds and layouts
    for seed in range(5):
        geoms, first, poses, radii, mount = _arena_scene(np.random.default_rng(seed), [8] * 4)
        ir = IRSensors(spec, poses.shape[0], mount_radius=mount)
        got = ir.read_arenas(poses, first, ArenaGeometry.from_geometries(geoms), radii)
        expected = _per_arena_reference(geoms, first, poses, radii, mount)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_read_arenas_ignores_robots_of_other_arenas() -> None:
    g = StaticGeometry.from_polygons([], ARENA_BOUNDS)
    poses0 = np.array([[1.0, 1.5, 0.0], [2.2, 2.2, 1.0]])
    gap = 0.1
    intruder = [1.0 + 2 * R_BODY + gap, 1.5, np.pi]  # right in front of robot 0's sensor 1
    poses = np.vstack([poses0, poses0, [intruder]])
    first = np.array([0, 2, 5])
    geometry = ArenaGeometry.from_geometries([g, g])
    ir = IRSensors(IRSpec(), 5)
    got = ir.read_arenas(poses, first, geometry, np.full(5, R_BODY))
    alone = _read(poses0, g)
    # arena 0 does not see arena 1's extra robot at the same local coordinates
    np.testing.assert_array_equal(got[:2], alone)
    assert got[0, 0] == 0.30
    # arena 1 does: robot 0 sees it at the gap, and it sees robot 0
    assert got[2, 0] == pytest.approx(gap, abs=1e-12)
    assert got[4, 0] == pytest.approx(gap, abs=1e-12)
    np.testing.assert_array_equal(got[2, 1:], alone[0, 1:])
    np.testing.assert_array_equal(got[:2], read_arenas_numpy(ir, poses, first, geometry,
                                                                 np.full(5, R_BODY))[:2])


def test_arena_geometry_from_geometries_pads_and_checks() -> None:
    walls = StaticGeometry.from_polygons([], ARENA_BOUNDS)
    box = StaticGeometry.from_polygons(_random_boxes(np.random.default_rng(0), 2), ARENA_BOUNDS)
    geometry = ArenaGeometry.from_geometries([walls, box])
    assert geometry.segments.shape == (2, 12, 4)
    assert geometry.segments.dtype == np.float64 and geometry.segments.flags.c_contiguous
    np.testing.assert_array_equal(geometry.count, [4, 12])
    assert geometry.count.dtype == np.int64
    np.testing.assert_array_equal(geometry.segments[1, :, :2], box.seg_a)
    np.testing.assert_array_equal(geometry.segments[1, :, 2:], box.seg_b)
    np.testing.assert_array_equal(geometry.segments[0, 4:], 0.0)
    assert geometry.geometries == [walls, box]
    # built from arrays alone, the per-arena geometries are derived
    again = ArenaGeometry(geometry.segments, geometry.count)
    np.testing.assert_array_equal(again.geometries[1].seg_b, box.seg_b)
    assert again.geometries[0].n_segments == 4
    with pytest.raises(ValueError, match="count"):
        ArenaGeometry(geometry.segments, np.array([4, 13]))
    with pytest.raises(ValueError, match="segments"):
        ArenaGeometry(np.zeros((2, 3)), np.array([0, 0]))


def test_set_arena_replaces_layout_and_grows() -> None:
    walls = StaticGeometry.from_polygons([], ARENA_BOUNDS)
    geometry = ArenaGeometry.from_geometries([walls, walls])
    poses = np.array([[1.0, 1.5, 0.0], [1.0, 1.5, 0.0]])  # one robot per arena, same pose
    first = np.array([0, 1, 2])
    radii = np.full(2, R_BODY)
    ir = IRSensors(IRSpec(), 2)
    assert np.all(ir.read_arenas(poses, first, geometry, radii) == 0.30)
    # a 40-gon (40 segments, more than S_max = 4) 0.12 m in front of arena 1's robot
    ang = np.linspace(0.0, 2 * np.pi, 40, endpoint=False)
    centre, r_poly = np.array([1.0 + R_BODY + 0.12 + 0.3, 1.5]), 0.3
    poly = centre + r_poly * np.column_stack([np.cos(ang), np.sin(ang)])  # vertex at angle pi
    new = StaticGeometry.from_polygons([poly], ARENA_BOUNDS)
    geometry.set_arena(1, new)
    assert geometry.max_segments == 44 and geometry.segments.shape == (2, 44, 4)
    np.testing.assert_array_equal(geometry.count, [4, 44])
    assert geometry.geometries[1] is new
    got = ir.read_arenas(poses, first, geometry, radii)
    assert np.all(got[0] == 0.30)  # arena 0 unchanged
    assert got[1, 0] == pytest.approx(0.12, abs=1e-12)
    assert np.sum(got[1] < 0.30) >= 1
    np.testing.assert_allclose(got[1:], _read(poses[1:], new), rtol=0, atol=1e-12)
    np.testing.assert_allclose(got, read_arenas_numpy(ir, poses, first, geometry, radii),
                               rtol=0, atol=1e-12)
    # back to the walls: the 40 extra rows are no longer seen
    geometry.set_arena(1, walls)
    np.testing.assert_array_equal(geometry.count, [4, 4])
    np.testing.assert_array_equal(geometry.segments[1, 4:], 0.0)
    assert np.all(ir.read_arenas(poses, first, geometry, radii) == 0.30)
    # a layout into arena 0, fitting in S_max: no reallocation
    seg = geometry.segments
    geometry.set_arena(0, new)
    assert geometry.segments is seg
    assert ir.read_arenas(poses, first, geometry, radii)[0, 0] == pytest.approx(0.12, abs=1e-12)
    with pytest.raises(IndexError):
        geometry.set_arena(2, walls)


def test_read_arenas_noise_reproducible_and_within_range() -> None:
    geoms, first, poses, radii, mount = _arena_scene(np.random.default_rng(8), [8, 8, 8])
    geometry = ArenaGeometry.from_geometries(geoms)
    noisy = IRSensors(IRSpec(noise_std_volts=0.1), poses.shape[0], mount_radius=mount)
    clean_ir = IRSensors(IRSpec(), poses.shape[0], mount_radius=mount)
    clean = clean_ir.read_arenas(poses, first, geometry, radii)
    a = noisy.read_arenas(poses, first, geometry, radii, np.random.default_rng(42))
    b = noisy.read_arenas(poses, first, geometry, radii, np.random.default_rng(42))
    c = noisy.read_arenas(poses, first, geometry, radii, np.random.default_rng(43))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.mean(a != clean) > 0.5
    for r in (a, c):
        assert np.all((r >= 0.04) & (r <= 0.30))
    # the noise is that of one read per arena in arena order with the same rng
    ref = _per_arena_reference(geoms, first, poses, radii, mount, IRSpec(noise_std_volts=0.1),
                               np.random.default_rng(42))
    np.testing.assert_allclose(a, ref, rtol=0, atol=1e-9)
    # noise_std 0 with an rng, or noise without an rng: the clean reading, rng untouched
    g = np.random.default_rng(1)
    np.testing.assert_array_equal(clean_ir.read_arenas(poses, first, geometry, radii, g), clean)
    np.testing.assert_array_equal(noisy.read_arenas(poses, first, geometry, radii), clean)
    assert g.random() == np.random.default_rng(1).random()


def test_the_numpy_reference_equals_the_compiled_cast() -> None:
    geoms, first, poses, radii, mount = _arena_scene(np.random.default_rng(4), [8, 3, 8, 6])
    geometry = ArenaGeometry.from_geometries(geoms)
    spec = IRSpec(noise_std_volts=0.05)
    ir = IRSensors(spec, poses.shape[0], mount_radius=mount)
    compiled = ir.read_arenas(poses, first, geometry, radii)
    compiled_noisy = ir.read_arenas(poses, first, geometry, radii, np.random.default_rng(3))
    reference = read_arenas_numpy(ir, poses, first, geometry, radii)
    assert np.mean(compiled < 0.30) > 0.3
    np.testing.assert_allclose(reference, compiled, rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        read_arenas_numpy(ir, poses, first, geometry, radii, np.random.default_rng(3)),
        compiled_noisy, rtol=0, atol=1e-9)


def test_read_arenas_rejects_bad_arguments() -> None:
    g = StaticGeometry.from_polygons([], ARENA_BOUNDS)
    geometry = ArenaGeometry.from_geometries([g, g])
    ir = IRSensors(IRSpec(), 4)
    poses = np.array([[0.5, 0.5, 0.0], [1.5, 1.5, 0.0], [0.5, 0.5, 0.0], [2.5, 2.5, 0.0]])
    radii = np.full(4, R_BODY)
    with pytest.raises(ValueError, match="poses"):
        ir.read_arenas(poses[:3], np.array([0, 2, 3]), geometry, radii)
    with pytest.raises(ValueError, match="arena_first must have shape"):
        ir.read_arenas(poses, np.array([0, 4]), geometry, radii)
    for bad in ([0, 2, 3], [1, 2, 4], [0, 3, 2]):
        with pytest.raises(ValueError, match="ascend"):
            ir.read_arenas(poses, np.array(bad), geometry, radii)
    # int32 offsets, a float list of poses and a scalar radius are accepted
    got = ir.read_arenas(poses.tolist(), np.array([0, 2, 4], dtype=np.int32), geometry, R_BODY)
    np.testing.assert_array_equal(got, ir.read_arenas(poses, np.array([0, 2, 4]), geometry,
                                                      radii))


# ----------------------------------------------------------------------------- grid culling


ALL_PAIRS = np.iinfo(np.int64).max  # grid_min of the ray kernel that never uses the grid


def _grid_scene(rng: np.random.Generator, sizes: list[int], width: float) -> tuple[
    np.ndarray, np.ndarray, np.ndarray
]:
    """Arenas of the given sizes in a width x width square: clusters, a lattice, spread robots."""
    first = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    poses = []
    for a, n in enumerate(sizes):
        kind = a % 3
        if kind == 0:  # clusters of overlapping robots
            centres = rng.uniform(0.0, width, (4, 2))
            xy = centres[rng.integers(0, 4, n)] + rng.normal(0.0, 0.25, (n, 2))
        elif kind == 1:  # a lattice at the reach (equal distances, cell boundaries)
            side = int(np.ceil(np.sqrt(n)))
            k = np.arange(n)
            xy = np.column_stack([k % side, k // side]) * 0.25
        else:
            xy = rng.uniform(0.0, width, (n, 2))
        poses.append(np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)]))
    return first, np.concatenate(poses), rng.uniform(0.12, 0.2, first[-1])


def test_grid_culling_equals_all_pairs_kernel() -> None:
    """The grid-culled ray kernel reads bit for bit what it reads testing all pairs."""
    rng = np.random.default_rng(5)
    for trial in range(6):
        sizes = [0, 5, 33, 40, 300, 600][trial % 2:] if trial < 4 else [600, 1, 350]
        first, poses, radii = _grid_scene(rng, sizes, float(rng.choice([3.0, 8.0, 30.0])))
        m = poses.shape[0]
        if trial == 5:  # non-finite poses: they see and are seen by nothing
            poses[rng.integers(0, m, 6), rng.integers(0, 3, 6)] = [np.nan, np.inf, -np.inf] * 2
        bounds = (-2.0, 32.0, -2.0, 32.0)
        geometry = ArenaGeometry.from_geometries(
            [StaticGeometry.from_polygons(_random_boxes(rng, 3), bounds) for _ in sizes])
        ir = IRSpec()
        laser = sensors.LaserSpec()
        cases = [  # (forward, mount, offsets, max_range): the IR sensors and the laser
            (np.zeros(m), radii * rng.uniform(0.9, 1.0, m), IRSensors(ir, 1).offsets,
             ir.max_range),
            (np.full(m, laser.mount_x), np.zeros(m), laser.angles, laser.max_range),
            (np.zeros(m), radii, IRSensors(ir, 1).offsets, np.inf),  # no grid: all pairs
        ]
        for forward, mount, offsets, max_range in cases:
            args = (poses, first, geometry.segments, geometry.count, radii, forward, mount,
                    offsets, float(max_range), 0.0)
            expected = np.empty((m, offsets.size))
            got = np.empty((m, offsets.size))
            sensors._arenas_kernel(*args, ALL_PAIRS, expected)  # no grid: all pairs
            sensors._arenas_kernel(*args, BRUTE_FORCE_MAX, got)
            np.testing.assert_array_equal(got, expected)
            if max_range == ir.max_range:  # busy enough to test something
                assert np.mean(expected < max_range) > 0.1


# ----------------------------------------------------------------------------- bumper


def test_bumper_wall_contact() -> None:
    g = StaticGeometry.from_polygons([], (0.0, 3.0, 0.0, 3.0))
    xy = np.array([[R_BODY, 0.5], [R_BODY + 0.01, 2.0], [1.5, 3.0 - R_BODY], [1.5, 1.5]])
    radii = np.full(4, R_BODY)
    # robots are far apart as circles here, only walls matter
    touch = bumper_contact(xy, radii, g, xy, radii)
    np.testing.assert_array_equal(touch, [True, False, True, False])


def test_bumper_robot_contact_and_own_disc_excluded() -> None:
    g = StaticGeometry.from_polygons([], (-5.0, 5.0, -5.0, 5.0))
    xy = np.array([[0.0, 0.0], [2 * R_BODY, 0.0], [2.0, 0.0], [2.0 + 2 * R_BODY + 0.01, 0.0]])
    radii = np.full(4, R_BODY)
    touch = bumper_contact(xy, radii, g, xy, radii)
    np.testing.assert_array_equal(touch, [True, True, False, False])
    # a single robot alone: its own disc does not count
    assert not bumper_contact(xy[:1], radii[:1], g, xy[:1], radii[:1])[0]


def test_bumper_obstacle_corner() -> None:
    box = np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]])
    g = StaticGeometry.from_polygons([box], (0.0, 3.0, 0.0, 3.0))
    diag = np.array([-1.0, -1.0]) / np.sqrt(2)
    xy = np.array([[1.0, 1.0] + diag * R_BODY, [1.0, 1.0] + diag * (R_BODY + 0.01)])
    radii = np.full(2, R_BODY)
    far = np.array([[10.0, 10.0], [20.0, 20.0]])
    np.testing.assert_array_equal(bumper_contact(xy, radii, g, far, radii), [True, False])


# ----------------------------------------------------------------------------- laser scanner


def _pymunk_scan(world, spec: sensors.LaserSpec) -> np.ndarray:
    """The scans of every robot of a one-arena World by pymunk's own segment queries (in the
    shared Space, where the arena sits at its offset)."""
    ranges = np.empty((world.n_robots, spec.n_beams))
    for i, (x, y, phi) in enumerate(world.poses):  # the reference: one query per beam
        own = set(world.bodies[i].shapes)
        x, y = x + world.offsets[i, 0], y + world.offsets[i, 1]
        origin = (x + spec.mount_x * np.cos(phi), y + spec.mount_x * np.sin(phi))
        for k, angle in enumerate(phi + spec.angles):
            end = (origin[0] + spec.max_range * np.cos(angle),
                   origin[1] + spec.max_range * np.sin(angle))
            hits = [h.alpha for h in world.space.segment_query(origin, end, 0.0,
                                                               pymunk.ShapeFilter())
                    if h.shape not in own]
            ranges[i, k] = spec.max_range * min(hits, default=1.0)
    return np.clip(ranges, spec.min_range, spec.max_range)


def test_laser_scan_equals_pymunk_segment_queries_within_1_cm() -> None:
    from swarmsearch_env.scenario import get_scenario
    from swarmsearch_env.world import World

    world = World(get_scenario("paper-mixed-8"))
    world.step(np.tile([0.3, 0.0, 0.8], (world.n_robots, 1)))  # turned a little, off the grid
    spec = sensors.LaserSpec(resolution=0.02, noise_std=0.0)
    scanner = sensors.LaserScanner(spec, world.n_robots)
    polygons = [o.vertices() for o in world.scenario.obstacles]
    geometry = StaticGeometry.from_polygons(polygons, world.scenario.arena.bounds())
    got = scanner.scan(world.poses, geometry, world.body_radius)
    want = _pymunk_scan(world, spec)
    assert got.shape == (8, spec.n_beams)
    assert np.any(got < 1.0) and np.any(got > 2.0)  # walls near and far, robots in between
    np.testing.assert_allclose(got, want, atol=0.01)


def test_laser_default_is_the_urg_04lx_and_sees_a_wall_ahead() -> None:
    spec = sensors.LaserSpec()
    assert spec.n_beams == 682 and spec.angles[0] == pytest.approx(np.radians(-119.53), abs=1e-3)
    assert spec.angles[-1] == pytest.approx(np.radians(119.88), abs=1e-3)
    quiet = sensors.LaserSpec(angle_min=-0.5, angle_max=0.5, resolution=0.5, noise_std=0.0,
                              max_range=4.0)
    wall = _geometry(((2.0, -10.0), (2.0, 10.0)))
    scan = sensors.LaserScanner(quiet, 1).scan(np.array([[0.0, 0.0, 0.0]]), wall, R_BODY)
    d = 2.0 - quiet.mount_x
    np.testing.assert_allclose(scan[0], [d / np.cos(0.5), d, d / np.cos(0.5)], atol=1e-12)
    # nothing within range: max_range; facing away from the wall: nothing
    away = sensors.LaserScanner(quiet, 1).scan(np.array([[0.0, 0.0, np.pi]]), wall, R_BODY)
    assert np.all(away == 4.0)


def test_laser_noise_is_seeded_and_stays_in_range() -> None:
    spec = sensors.LaserSpec(noise_std=0.05, max_range=1.0)
    wall = _geometry(((0.5, -10.0), (0.5, 10.0)))
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    scanner = sensors.LaserScanner(spec, 2)
    a = scanner.scan(poses, wall, R_BODY, np.random.default_rng(1))
    b = scanner.scan(poses, wall, R_BODY, np.random.default_rng(1))
    clean = scanner.scan(poses, wall, R_BODY)
    np.testing.assert_array_equal(a, b)
    assert np.all((a >= spec.min_range) & (a <= spec.max_range))
    assert 0.02 < np.std(a - clean) < 0.08


def test_laser_kernel_equals_the_numpy_reference_across_arenas() -> None:
    rng = np.random.default_rng(5)
    geoms = [StaticGeometry.from_polygons(_random_boxes(rng, 4), ARENA_BOUNDS) for _ in range(3)]
    geometry = ArenaGeometry.from_geometries(geoms)
    first = np.array([0, 3, 3, 7])
    poses = np.column_stack([rng.uniform(0.3, 2.7, (7, 2)), rng.uniform(-np.pi, np.pi, 7)])
    scanner = sensors.LaserScanner(sensors.LaserSpec(resolution=0.05), 7)
    compiled = scanner.scan_arenas(poses, first, geometry, R_BODY)
    radii = np.full(7, R_BODY)
    reference = np.clip(scan_numpy(scanner, poses, first, geometry, radii),
                        scanner.spec.min_range, scanner.spec.max_range)
    np.testing.assert_allclose(reference, compiled, atol=1e-9)
