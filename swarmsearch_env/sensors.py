"""Vectorised sensing: ray casting against segments and circles, Robotino IR sensors, laser
scanner, bumper.

Everything is batched numpy over all rays of all robots at once (no per-robot or per-ray
Python loops), because the sensors are read every env step for every robot.

Conventions: SI units (m, rad, V); a pose is ``(x, y, phi)`` with ``phi`` the heading of the
body +x axis in the world frame; robot ``i`` is circle ``i`` of the circle arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np
from numba import njit

from .cells import BRUTE_FORCE_MAX, bin_points, box_pad, cell_of

# Rays are cast in blocks so that the (shapes x rays) work matrix stays below this many elements
# (256 KB of float64): memory stays bounded and cache-sized, and the matrix product stays below
# OpenBLAS's threading threshold (threaded, it was 5x slower on a busy 2-core machine).  Up to
# about 16 robots are one block; 128 robots x 9 rays (24 segments, 128 circles) are 12 blocks,
# as fast as one big block on a quiet machine.
_MAX_BLOCK_ELEMENTS = 1 << 15

# Rows of the per-ray feature matrix (F, R).  Every quantity the ray tests need is bilinear in the
# ray origin o and direction d, hence linear in these features: one matrix product with a
# per-shape coefficient matrix (W, F) yields them all (one BLAS call instead of many small ops).
_OX, _OY, _ONE, _DX, _DY, _OXDX, _OXDY, _OYDX, _OYDY, _OX2, _OY2 = range(11)
_N_FEATURES = 11

# A miss is pushed out of the minimum as max(t, -margin * _BIG) with a negative margin (or made
# NaN, which np.fmin ignores); a hit has margin >= 0 and keeps its distance t unchanged.
_BIG = 1e300


@dataclass(eq=False)
class StaticGeometry:
    """The static segments of a world (arena walls, obstacle edges), with cached derived arrays.

    Built once per world; ``cast_rays``, ``IRSensors`` and ``bumper_contact`` use the
    precomputed arrays.
    """

    seg_a: np.ndarray  # (S, 2) segment start points, m
    seg_b: np.ndarray  # (S, 2) segment end points, m
    # Derived, precomputed in __post_init__:
    edge: np.ndarray = field(init=False, repr=False)  # (S, 2) b - a
    inv_len2: np.ndarray = field(init=False, repr=False)  # (S,) 1 / |e|^2 (0 for a point)
    seg_coeffs: np.ndarray = field(init=False, repr=False)  # (3S, F), see __post_init__
    # Work buffers of cast_rays, by (rays, circles); a few shapes recur every step.
    _batches: dict[tuple[int, int], _RayBatch] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.seg_a = np.ascontiguousarray(self.seg_a, dtype=np.float64).reshape(-1, 2)
        self.seg_b = np.ascontiguousarray(self.seg_b, dtype=np.float64).reshape(-1, 2)
        if self.seg_a.shape != self.seg_b.shape:
            raise ValueError(
                f"seg_a and seg_b must have the same shape, got {self.seg_a.shape} "
                f"and {self.seg_b.shape}"
            )
        a = self.seg_a
        e = self.seg_b - a
        n = a.shape[0]
        self.edge = e
        len2 = np.einsum("ij,ij->i", e, e)
        self.inv_len2 = np.divide(1.0, len2, out=np.zeros_like(len2), where=len2 > 0.0)
        # Ray o + t d meets segment a + s e at t = (a-o) x e / (d x e), s = (a-o) x d / (d x e).
        # Coefficient rows, in blocks of S: [d x e | (a-o) x d | (a-o) x e].
        g = np.zeros((3 * n, _N_FEATURES))
        g[:n, _DX] = e[:, 1]  # d x e = dx ey - dy ex
        g[:n, _DY] = -e[:, 0]
        g[n : 2 * n, _DX] = -a[:, 1]  # (a-o) x d = ax dy - ay dx - ox dy + oy dx
        g[n : 2 * n, _DY] = a[:, 0]
        g[n : 2 * n, _OXDY] = -1.0
        g[n : 2 * n, _OYDX] = 1.0
        g[2 * n :, _OX] = -e[:, 1]  # (a-o) x e = a x e - ox ey + oy ex
        g[2 * n :, _OY] = e[:, 0]
        g[2 * n :, _ONE] = a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0]
        self.seg_coeffs = g
        self._batches = {}

    @property
    def n_segments(self) -> int:
        """Number of segments S."""
        return int(self.seg_a.shape[0])

    def __getstate__(self) -> dict[str, object]:
        """Pickle without the work buffers (their views would not survive a copy)."""
        state = self.__dict__.copy()
        state["_batches"] = {}
        return state

    def _ray_batch(self, n_rays: int, n_circles: int) -> _RayBatch:
        """Cached work buffers for cast_rays (so one geometry must not cast in two threads)."""
        key = (n_rays, n_circles)
        batch = self._batches.get(key)
        if batch is None:
            if len(self._batches) >= 8:
                self._batches.clear()
            batch = self._batches[key] = _RayBatch(self, n_rays, n_circles)
        return batch

    @classmethod
    def from_polygons(
        cls,
        polygons: Sequence[np.ndarray],
        arena_bounds: tuple[float, float, float, float] | None = None,
    ) -> StaticGeometry:
        """Segments of closed polygons (each a (K, 2) vertex array) plus the 4 arena walls.

        ``arena_bounds`` is ``(xmin, xmax, ymin, ymax)`` in m (``None``: no walls).  A polygon
        with K = 2 vertices is a single open segment (a thin wall).
        """
        starts: list[np.ndarray] = []
        ends: list[np.ndarray] = []
        if arena_bounds is not None:
            xmin, xmax, ymin, ymax = (float(v) for v in arena_bounds)
            if not (xmin < xmax and ymin < ymax):
                raise ValueError(f"arena_bounds must be (xmin, xmax, ymin, ymax): {arena_bounds}")
            corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
            starts.append(corners)
            ends.append(np.roll(corners, -1, axis=0))
        for k, poly in enumerate(polygons):
            v = np.asarray(poly, dtype=np.float64)
            if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
                raise ValueError(f"polygon {k} must be a (K >= 2, 2) vertex array, got {v.shape}")
            if v.shape[0] == 2:
                starts.append(v[:1])
                ends.append(v[1:])
            else:
                starts.append(v)
                ends.append(np.roll(v, -1, axis=0))
        if not starts:
            return cls(np.zeros((0, 2)), np.zeros((0, 2)))
        return cls(np.concatenate(starts), np.concatenate(ends))


@dataclass(eq=False)
class ArenaGeometry:
    """The static segments of A arenas (each in its own local frame), padded to one array.

    ``segments[a, :count[a]]`` are arena a's segments as rows ``[ax, ay, bx, by]`` (m); rows past
    ``count[a]`` are padding (zeros) and never read.  ``geometries[a]`` is the same layout as a
    :class:`StaticGeometry` (used by the numpy fallback of :meth:`IRSensors.read_arenas`).
    Build with :meth:`from_geometries`; replace one arena's layout with :meth:`set_arena`.
    """

    segments: np.ndarray  # (A, S_max, 4) float64, C-contiguous
    count: np.ndarray  # (A,) int64
    geometries: list[StaticGeometry] = field(default_factory=list)

    def __post_init__(self) -> None:
        seg = np.ascontiguousarray(self.segments, dtype=np.float64)
        if seg.ndim != 3 or seg.shape[2] != 4:
            raise ValueError(f"segments must have shape (A, S_max, 4), got {seg.shape}")
        count = np.ascontiguousarray(self.count, dtype=np.int64).reshape(-1)
        if count.shape != (seg.shape[0],):
            raise ValueError(f"count must have shape ({seg.shape[0]},), got {count.shape}")
        if np.any(count < 0) or np.any(count > seg.shape[1]):
            raise ValueError(f"count must lie in [0, {seg.shape[1]}]: {count}")
        self.segments = seg
        self.count = count
        if not self.geometries:
            self.geometries = [
                StaticGeometry(seg[a, : count[a], :2], seg[a, : count[a], 2:])
                for a in range(seg.shape[0])  # per arena, at build time
            ]
        elif len(self.geometries) != seg.shape[0]:
            raise ValueError(f"need {seg.shape[0]} geometries, got {len(self.geometries)}")

    @classmethod
    def from_geometries(cls, geoms: Sequence[StaticGeometry]) -> ArenaGeometry:
        """Stack the segments of one StaticGeometry per arena (arena a is ``geoms[a]``)."""
        geoms = list(geoms)
        count = np.array([g.n_segments for g in geoms], dtype=np.int64)
        s_max = int(count.max()) if count.size else 0
        segments = np.zeros((len(geoms), s_max, 4))
        for a, g in enumerate(geoms):  # per arena, at build time
            segments[a, : g.n_segments, :2] = g.seg_a
            segments[a, : g.n_segments, 2:] = g.seg_b
        return cls(segments, count, geoms)

    @property
    def n_arenas(self) -> int:
        """Number of arenas A."""
        return int(self.segments.shape[0])

    @property
    def max_segments(self) -> int:
        """S_max, the padded number of segments per arena."""
        return int(self.segments.shape[1])

    def set_arena(self, a: int, geometry: StaticGeometry) -> None:
        """Replace arena a's segments (e.g. a reset on a new obstacle layout); grows S_max.

        Growing replaces ``segments`` by a new, bigger array (do not hold on to the old one).
        """
        a = int(a)
        if not 0 <= a < self.n_arenas:
            raise IndexError(f"arena {a} out of range [0, {self.n_arenas})")
        n = geometry.n_segments
        if n > self.max_segments:
            grown = np.zeros((self.n_arenas, n, 4))
            grown[:, : self.max_segments] = self.segments
            self.segments = grown
        self.segments[a, :n, :2] = geometry.seg_a
        self.segments[a, :n, 2:] = geometry.seg_b
        self.segments[a, n:] = 0.0
        self.count[a] = n
        self.geometries[a] = geometry


class _Block(NamedTuple):
    """Views into the work buffers for one block of rays [lo, lo + n)."""

    lo: int
    n: int
    feats: np.ndarray  # (F, n)
    prod: np.ndarray  # (W, n) all products
    den: np.ndarray  # (S, n) d x e, then scratch
    num_s: np.ndarray  # (S, n) (a-o) x d, then the hit margin
    t: np.ndarray  # (S, n) (a-o) x e, then the hit distance
    nb: np.ndarray  # (C, n) -b, then the hit distance
    nq: np.ndarray  # (C, n) -q
    disc: np.ndarray  # (C, n) scratch
    hits: np.ndarray  # (S + C, n) the hit distances (rows of t then nb)
    out: slice  # where the block's result goes


class _RayBatch:
    """Work buffers to cast R rays against one geometry and C circles, reusable across calls.

    Layout: features (F, R); coefficients (W, F) with W = 3S + 2C; products (W, block) with rows
    [d x e | (a-o) x d | (a-o) x e | -b | -q] (circle terms: b = (o-c).d, q = |o-c|^2 - r^2).
    """

    def __init__(self, geometry: StaticGeometry, n_rays: int, n_circles: int) -> None:
        s, c = geometry.n_segments, n_circles
        w = 3 * s + 2 * c
        self.geometry = geometry
        self.n_rays = n_rays
        self.n_circles = c
        self.feats = np.empty((_N_FEATURES, n_rays))
        self.feats[_ONE] = 1.0
        self.coeffs = np.zeros((w, _N_FEATURES))
        self.coeffs[: 3 * s] = geometry.seg_coeffs
        self.coeffs[3 * s : 3 * s + c, [_OXDX, _OYDY]] = -1.0  # -b = -o.d + c.d
        self.coeffs[3 * s + c :, [_OX2, _OY2]] = -1.0  # -q = -o.o + 2 o.c - c.c + r^2
        self.block = max(1, min(n_rays, _MAX_BLOCK_ELEMENTS // max(w, 1)))
        self.prod = np.empty((w, self.block))
        self.scratch = np.empty((c, self.block))
        self.blocks: list[_Block] = []
        for lo in range(0, n_rays, self.block):  # ray blocks (one up to ~16 robots), at build time
            n = min(self.block, n_rays - lo)
            p = self.prod[:, :n]
            self.blocks.append(
                _Block(
                    lo=lo,
                    n=n,
                    feats=self.feats[:, lo : lo + n],
                    prod=p,
                    den=p[:s],
                    num_s=p[s : 2 * s],
                    t=p[2 * s : 3 * s],
                    nb=p[3 * s : 3 * s + c],
                    nq=p[3 * s + c :],
                    disc=self.scratch[:, :n],
                    hits=p[2 * s : 3 * s + c],
                    out=slice(lo, lo + n),
                )
            )
        self.set_owner(None)

    def __reduce__(self) -> str | tuple[object, ...]:
        raise TypeError("_RayBatch holds views into its own buffers and cannot be copied")

    def set_rays(self, origins: np.ndarray, directions: np.ndarray) -> None:
        """Fill the origin and direction rows from (R, 2) arrays."""
        self.feats[_OX : _OY + 1] = origins.T
        self.feats[_DX : _DY + 1] = directions.T
        self.fill_products()

    def fill_products(self) -> None:
        """Fill the product rows from the origin and direction rows."""
        f = self.feats
        np.multiply(f[_OX], f[_DX : _DY + 1], out=f[_OXDX : _OXDY + 1])
        np.multiply(f[_OY], f[_DX : _DY + 1], out=f[_OYDX : _OYDY + 1])
        np.multiply(f[_OX : _OY + 1], f[_OX : _OY + 1], out=f[_OX2 : _OY2 + 1])

    def set_owner(self, ray_owner: np.ndarray | None) -> None:
        """Precompute, per block, the flat indices of each ray's own circle in ``prod``."""
        self.owner_idx: list[np.ndarray | None] = []
        s = self.geometry.n_segments
        if ray_owner is not None:
            if ray_owner.shape != (self.n_rays,):
                raise ValueError(f"ray_owner must have shape ({self.n_rays},): {ray_owner.shape}")
            if self.n_rays and ray_owner.max() >= self.n_circles:
                raise ValueError(f"ray_owner indexes circle {ray_owner.max()} of {self.n_circles}")
        for blk in self.blocks:  # ray blocks (one up to ~16 robots), at build time
            if ray_owner is None:
                self.owner_idx.append(None)
                continue
            own = ray_owner[blk.lo : blk.lo + blk.n]
            cols = np.flatnonzero(own >= 0)
            self.owner_idx.append((3 * s + own[cols]) * self.block + cols)

    def set_circles(self, centers: np.ndarray, radii: np.ndarray) -> None:
        """Fill the circle coefficient rows."""
        s, c = self.geometry.n_segments, self.n_circles
        self.coeffs[3 * s : 3 * s + c, _DX : _DY + 1] = centers
        np.multiply(centers, 2.0, out=self.coeffs[3 * s + c :, _OX : _OY + 1])
        cc = np.einsum("ij,ij->i", centers, centers)
        np.subtract(radii * radii, cc, out=self.coeffs[3 * s + c :, _ONE])

    def cast(self, max_range: float | np.ndarray) -> np.ndarray:
        """(R,) distance to the first hit, max_range where nothing is hit."""
        scalar_range = np.ndim(max_range) == 0
        initial = float(max_range) if scalar_range else np.inf
        result = np.empty(self.n_rays)
        flat = self.prod.reshape(-1)
        with np.errstate(all="ignore"):  # the inf and NaN below are intended
            for k, blk in enumerate(self.blocks):  # bounded ray blocks, not robots or rays
                np.matmul(self.coeffs, blk.feats, out=blk.prod)
                # Segments: s = num_s / den, t = num_t / den (parallel: inf or NaN, a miss).
                den, num_s, t = blk.den, blk.num_s, blk.t
                np.divide(1.0, den, out=den)
                np.multiply(t, den, out=t)
                np.multiply(num_s, den, out=num_s)
                np.subtract(1.0, num_s, out=den)
                np.minimum(num_s, den, out=num_s)  # >= 0 iff 0 <= s <= 1
                np.minimum(num_s, t, out=num_s)  # >= 0 iff a hit ahead on the segment
                np.multiply(num_s, -_BIG, out=num_s)  # <= 0 for a hit, else huge
                np.maximum(t, num_s, out=t)
                # Circles: t^2 - 2 (-b) t - (-q) = 0, near root t = -b - sqrt(b^2 - q).
                nb, nq, disc = blk.nb, blk.nq, blk.disc
                np.multiply(nb, nb, out=disc)
                np.add(disc, nq, out=disc)
                np.sqrt(disc, out=disc)  # NaN where the ray's line misses the circle
                np.subtract(nb, disc, out=nb)
                np.minimum(nq, 0.0, out=nq)  # 0 when the origin is inside (q <= 0)
                np.maximum(nb, nq, out=nb)  # inside: a hit at 0; outside: the near root
                np.multiply(nb, -_BIG, out=disc)  # huge when the circle is behind
                np.maximum(nb, disc, out=nb)
                owner = self.owner_idx[k]
                if owner is not None:
                    flat[owner] = np.nan  # NaN is ignored by fmin
                np.fmin.reduce(blk.hits, axis=0, initial=initial, out=result[blk.out])
        if not scalar_range:
            np.fmin(result, max_range, out=result)
        return np.add(result, 0.0, out=result)  # -0.0 (a hit at the origin) -> 0.0


def cast_rays(
    origins: np.ndarray,
    directions: np.ndarray,
    max_range: float | np.ndarray,
    geometry: StaticGeometry,
    circle_centers: np.ndarray,
    circle_radii: np.ndarray,
    ray_owner: np.ndarray | None = None,
) -> np.ndarray:
    """Distance along each ray to the first hit (segments or circles); max_range if none is hit.

    origins, directions: (R, 2), directions unit length; circle_centers (C, 2), circle_radii (C,);
    max_range: scalar or (R,), m.  ray_owner: (R,) index of the circle each ray belongs to (its own
    robot body), excluded from that ray's hits; -1 = none.  Hits behind the origin are ignored;
    a ray starting inside a (non-owner) circle hits at 0; rays parallel to a segment do not hit it
    (a ray running exactly along a segment's line is undefined).  Returns (R,) float64.

    Accuracy: about 1e-13 m for coordinates of a few metres (circle terms are expanded about the
    world origin), except for rays grazing a circle.  Work buffers are cached on ``geometry``,
    so one geometry must not be cast from two threads at once.
    """
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 2)
    centers = np.asarray(circle_centers, dtype=np.float64).reshape(-1, 2)
    radii = np.asarray(circle_radii, dtype=np.float64).reshape(-1)
    batch = geometry._ray_batch(o.shape[0], centers.shape[0])
    batch.set_rays(o, d)
    batch.set_owner(None if ray_owner is None else np.asarray(ray_owner, np.intp).reshape(-1))
    batch.set_circles(centers, radii)
    return batch.cast(max_range)


# Culling slack (m): a segment or circle farther than mount radius + max_range (+ this) from a
# robot's centre cannot be hit by its rays; the slack only keeps the test conservative.
_CULL_SLACK = 1e-6


def _cast_arenas(poses, arena_first, segments, seg_count, radii, forward, mount, offsets,
                 max_range, min_range, grid_min, out):  # pragma: no cover - compiled
    """Ray distances of every robot of every arena into ``out`` (M, K): the one ray kernel of
    the IR sensors (``IRSensors.read_arenas``) and the laser scanner (``LaserScanner``).

    Robot i of arena a (``arena_first[a] <= i < arena_first[a + 1]``) casts K rays, ray k along
    its heading + ``offsets[k]``, from ``forward[i]`` m ahead of its centre (along the heading)
    plus ``mount[i]`` m along the ray, against ``segments[a, :seg_count[a]]`` and the circles
    (``poses[j, :2]``, ``radii[j]``) of the other robots j of arena a; the same semantics as
    ``cast_rays`` in ``IRSensors.read``.  Writes max(min(hit, max_range), min_range).  Segments
    and circles out of reach of a robot are culled once per robot, before its K rays (in arenas of
    more than ``grid_min`` robots, ``cells.BRUTE_FORCE_MAX`` in the package, only the robots
    binned near it are tested, so the cost grows with N rather than N^2; the same circles in
    the same order as all pairs, which a huge ``grid_min`` gives); the
    per-ray tests are written without branches (selects), which made the kernel 2.5x faster
    than with early-outs (random branches mispredict).
    """
    n_arenas = seg_count.shape[0]
    n_sensors = offsets.shape[0]
    cos_off = np.empty(n_sensors)
    sin_off = np.empty(n_sensors)
    for k in range(n_sensors):
        cos_off[k] = math.cos(offsets[k])
        sin_off[k] = math.sin(offsets[k])
    n_max = 0
    for a in range(n_arenas):
        n_max = max(n_max, arena_first[a + 1] - arena_first[a])
    near_seg = np.empty((max(segments.shape[1], 1), 4))  # rows [ax, ay, ex, ey] within reach
    near_circle = np.empty((max(n_max, 1), 3))  # rows [cx, cy, r] within reach
    use = np.empty(max(n_max, 1), np.bool_)
    items = np.empty(max(n_max, 1), np.int64)
    candidates = np.empty(max(n_max, 1), np.int64)
    start = np.empty(4 * n_max + 2, np.int64)  # room for 4 n_max + 1 cells
    for a in range(n_arenas):
        lo = arena_first[a]
        hi = arena_first[a + 1]
        # a grid of cells of side the largest reach + radius (for large arenas whose reaches
        # and radii are finite, >= 0, the overflow-free case): the robots within reach of a
        # robot are in the cells around its own (per_m cells a metre); nx = 0: no grid, all
        # the robots are tested
        x0 = y0 = per_m = r_max = 0.0
        nx = ny = 0
        if hi - lo > grid_min:
            reach_min = math.inf
            reach_max = -math.inf
            r_min = math.inf
            r_max = -math.inf
            for i in range(lo, hi):
                reach = mount[i] + max_range + _CULL_SLACK
                reach_min = min(reach_min, reach)
                reach_max = max(reach_max, reach)
                r_min = min(r_min, radii[i])
                r_max = max(r_max, radii[i])
                use[i - lo] = math.isfinite(poses[i, 0]) and math.isfinite(poses[i, 1])
            side = reach_max + r_max
            if (reach_min >= 0.0 and r_min >= 0.0 and side <= 1e150
                    and use[:hi - lo].any()):
                x0, y0, per_m, nx, ny = bin_points(poses[lo:hi], use, side, 4 * (hi - lo) + 1,
                                                 items, start)
        for i in range(lo, hi):
            c_phi = math.cos(poses[i, 2])
            s_phi = math.sin(poses[i, 2])
            px = poses[i, 0] + forward[i] * c_phi  # where the rays start from (before mount)
            py = poses[i, 1] + forward[i] * s_phi
            reach = mount[i] + max_range + _CULL_SLACK
            # the segments within reach (distance from the centre to the closest point); every
            # segment is written, the count only advances past those within reach
            n_seg = 0
            for s in range(seg_count[a]):
                ax = segments[a, s, 0]
                ay = segments[a, s, 1]
                ex = segments[a, s, 2] - ax
                ey = segments[a, s, 3] - ay
                rx = px - ax
                ry = py - ay
                len2 = ex * ex + ey * ey
                u = (rx * ex + ry * ey) / len2 if len2 > 0.0 else 0.0
                u = min(max(u, 0.0), 1.0)
                gx = rx - u * ex
                gy = ry - u * ey
                near_seg[n_seg, 0] = ax
                near_seg[n_seg, 1] = ay
                near_seg[n_seg, 2] = ex
                near_seg[n_seg, 3] = ey
                n_seg += gx * gx + gy * gy <= reach * reach
            # the other robots of this arena within reach, in index order: all of them, or
            # those of the cells that the box of side 2 (reach + the largest radius) spans
            # (a superset of those within reach, see ``cells``), sorted
            n_cand = 0
            if nx == 0:
                for j in range(lo, hi):
                    candidates[n_cand] = j
                    n_cand += 1
            elif math.isfinite(px) and math.isfinite(py):  # else none within reach
                half = box_pad(px, py, reach + r_max)
                cx0 = cell_of(px - half, x0, per_m, nx)
                cx1 = cell_of(px + half, x0, per_m, nx)
                for cy in range(cell_of(py - half, y0, per_m, ny),
                                cell_of(py + half, y0, per_m, ny) + 1):
                    for s in range(start[cy * nx + cx0], start[cy * nx + cx1 + 1]):
                        j = lo + items[s]
                        p = n_cand  # insertion sort: few candidates, nearly in order
                        while p > 0 and candidates[p - 1] > j:
                            candidates[p] = candidates[p - 1]
                            p -= 1
                        candidates[p] = j
                        n_cand += 1
            n_circle = 0
            for c in range(n_cand):
                j = candidates[c]
                lim = reach + radii[j]
                gx = poses[j, 0] - px
                gy = poses[j, 1] - py
                near_circle[n_circle, 0] = poses[j, 0]
                near_circle[n_circle, 1] = poses[j, 1]
                near_circle[n_circle, 2] = radii[j]
                n_circle += (gx * gx + gy * gy <= lim * lim) and j != i
            for k in range(n_sensors):
                dx = c_phi * cos_off[k] - s_phi * sin_off[k]  # heading phi + offsets[k]
                dy = s_phi * cos_off[k] + c_phi * sin_off[k]
                ox = dx * mount[i] + px
                oy = dy * mount[i] + py
                best = max_range
                # circles, b = (o-c).d, q = |o-c|^2 - r^2: a start inside (q <= 0) hits at 0;
                # else the near root -b - sqrt(b^2 - q) if the line meets the circle ahead
                for c in range(n_circle):
                    gx = ox - near_circle[c, 0]
                    gy = oy - near_circle[c, 1]
                    r = near_circle[c, 2]
                    q = gx * gx + gy * gy - r * r
                    b = gx * dx + gy * dy
                    h = b * b - q
                    t = -b - math.sqrt(max(h, 0.0))
                    inside = q <= 0.0
                    t = 0.0 if inside else t
                    hit = inside | ((h >= 0.0) & (t >= 0.0))  # t >= 0 needs b < 0
                    best = t if (hit & (t < best)) else best
                # segments: o + t d = a + s e at t = (a-o) x e / (d x e), s = (a-o) x d / (d x e);
                # parallel (d x e = 0): t and s are inf or NaN, which fail the tests (a miss)
                for c in range(n_seg):
                    ex = near_seg[c, 2]
                    ey = near_seg[c, 3]
                    inv = 1.0 / (dx * ey - dy * ex)
                    wx = near_seg[c, 0] - ox
                    wy = near_seg[c, 1] - oy
                    t = (wx * ey - wy * ex) * inv
                    u = (wx * dy - wy * dx) * inv
                    hit = (t >= 0.0) & (t < best) & (u >= 0.0) & (u <= 1.0)
                    best = t if hit else best
                out[i, k] = max(best + 0.0, min_range)  # + 0.0: no -0.0


def _check_arena_args(
    n: int, poses: np.ndarray, arena_first: np.ndarray, geometry: ArenaGeometry,
    radii: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arguments of a cast over arenas (n robots) as contiguous float64 / int64 arrays,
    checked."""
    poses = np.ascontiguousarray(poses, dtype=np.float64)
    if poses.shape != (n, 3):
        raise ValueError(f"poses must have shape ({n}, 3), got {poses.shape}")
    first = np.ascontiguousarray(arena_first, dtype=np.int64).reshape(-1)
    if first.shape != (geometry.n_arenas + 1,):
        raise ValueError(
            f"arena_first must have shape ({geometry.n_arenas + 1},) for "
            f"{geometry.n_arenas} arenas, got {first.shape}"
        )
    if first[0] != 0 or first[-1] != n or np.any(first[1:] < first[:-1]):
        raise ValueError(f"arena_first must ascend from 0 to {n}: {first}")
    radii = np.ascontiguousarray(np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,)))
    return poses, first, radii


_arenas_kernel = njit(cache=True, nogil=True, error_model="numpy")(_cast_arenas)


@dataclass(frozen=True)
class IRSpec:
    """The Robotino infrared distance sensors (PARAMETERS.md, Sensors)."""

    n_sensors: int = 9
    spacing: float = 2.0 * np.pi / 9.0  # rad, 40 deg; sensor 1 faces body +x, the rest CCW
    min_range: float = 0.04  # m
    max_range: float = 0.30  # m
    # m; the sensors sit on the body edge, so rays start at the body surface.  Body radius 0.185 m
    # is the commonly cited Robotino 2 figure, unconfirmed (PARAMETERS.md).
    mount_radius: float = 0.185
    noise_std_volts: float = 0.0  # V, Gaussian noise in the voltage domain (the sensor is analog)
    # The characteristic, volts -> metres, linear between points (PARAMETERS.md), volts ascending.
    volts_table: tuple[float, ...] = (
        0.30, 0.39, 0.41, 0.50, 0.75, 0.80, 0.95, 1.05, 1.30, 1.40, 1.55, 1.80, 2.35, 2.55,
    )  # fmt: skip
    metres_table: tuple[float, ...] = (
        0.41, 0.35, 0.30, 0.25, 0.18, 0.16, 0.14, 0.12, 0.10, 0.09, 0.08, 0.07, 0.05, 0.04,
    )  # fmt: skip
    # The tables as arrays (np.interp would convert the tuples on every call).
    _volts: np.ndarray = field(init=False, repr=False, compare=False)
    _metres: np.ndarray = field(init=False, repr=False, compare=False)
    _metres_asc: np.ndarray = field(init=False, repr=False, compare=False)
    _volts_for_metres_asc: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.volts_table, dtype=np.float64)
        m = np.asarray(self.metres_table, dtype=np.float64)
        object.__setattr__(self, "_volts", v)
        object.__setattr__(self, "_metres", m)
        object.__setattr__(self, "_metres_asc", m[::-1].copy())
        object.__setattr__(self, "_volts_for_metres_asc", v[::-1].copy())
        if v.shape != m.shape or v.size < 2:
            raise ValueError("volts_table and metres_table must have the same length >= 2")
        if np.any(np.diff(v) <= 0) or np.any(np.diff(m) >= 0):
            raise ValueError("IR characteristic: volts must ascend and metres descend")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(f"need 0 <= min_range < max_range: {self.min_range}, {self.max_range}")
        if self.n_sensors < 1 or self.noise_std_volts < 0.0:
            raise ValueError("need n_sensors >= 1 and noise_std_volts >= 0")


def distance_to_volts(d: np.ndarray, spec: IRSpec) -> np.ndarray:
    """Sensor voltage for a distance in m: the inverse of the characteristic (clamped at ends)."""
    return np.interp(d, spec._metres_asc, spec._volts_for_metres_asc)


def volts_to_distance(v: np.ndarray, spec: IRSpec) -> np.ndarray:
    """Distance in m for a sensor voltage: the characteristic, clipped to [min_range, max_range]."""
    d = np.interp(v, spec._volts, spec._metres)
    return np.clip(d, spec.min_range, spec.max_range)


class IRSensors:
    """The IR sensors of every robot, cast in one batch.

    Sensor k of a robot with heading phi points at phi + k * spacing and its ray starts on the
    body surface, so readings are distances from the surface; the robot's own disc is excluded.
    Work buffers are kept between reads (rebuilt when the geometry or circle count changes).
    """

    def __init__(
        self, spec: IRSpec, n_robots: int, mount_radius: np.ndarray | float | None = None
    ) -> None:
        self.spec = spec
        self.n_robots = int(n_robots)
        radius = spec.mount_radius if mount_radius is None else mount_radius
        self.mount_radius = np.broadcast_to(
            np.asarray(radius, dtype=np.float64), (self.n_robots,)
        ).copy()  # (N,) m
        self.offsets = np.arange(spec.n_sensors) * spec.spacing  # (K,) rad, body frame
        self._forward = np.zeros(self.n_robots)  # the rays start on the body, about its centre
        self.ray_owner = np.repeat(np.arange(self.n_robots), spec.n_sensors)  # (N*K,)
        self._angles = np.empty((self.n_robots, spec.n_sensors))
        self._batch: _RayBatch | None = None

    def __getstate__(self) -> dict[str, object]:
        """Pickle without the work buffers (their views would not survive a copy)."""
        state = self.__dict__.copy()
        state["_batch"] = None
        return state

    def _batch_for(self, geometry: StaticGeometry, n_circles: int) -> _RayBatch:
        """The work buffers for this geometry and circle count (built on first use)."""
        b = self._batch
        if b is None or b.geometry is not geometry or b.n_circles != n_circles:
            if n_circles < self.n_robots:
                raise ValueError(f"need >= {self.n_robots} circles (robot i is circle i)")
            b = _RayBatch(geometry, self.ray_owner.size, n_circles)
            b.set_owner(self.ray_owner)
            self._batch = b
        return b

    def read(
        self,
        poses: np.ndarray,
        geometry: StaticGeometry,
        circle_centers: np.ndarray,
        circle_radii: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Distances (N, K) in m from each body surface, clipped to [min_range, max_range].

        poses (N, 3) = x, y, phi of the robots whose sensors are read (robot i is circle i in
        circle_centers).  With noise_std_volts > 0 and an rng, Gaussian noise is added to the
        voltage and mapped back through the characteristic.
        """
        poses = np.asarray(poses, dtype=np.float64)
        n, k = self.n_robots, self.spec.n_sensors
        if poses.shape != (n, 3):
            raise ValueError(f"poses must have shape ({n}, 3), got {poses.shape}")
        centers = np.asarray(circle_centers, dtype=np.float64).reshape(-1, 2)
        radii = np.asarray(circle_radii, dtype=np.float64).reshape(-1)
        batch = self._batch_for(geometry, centers.shape[0])
        # Directions and origins go straight into the feature rows, as (2, N, K) views.
        f = batch.feats
        dirs = f[_DX : _DY + 1].reshape(2, n, k)
        origins = f[_OX : _OY + 1].reshape(2, n, k)
        np.add(poses[:, 2:3], self.offsets, out=self._angles)
        np.cos(self._angles, out=dirs[0])
        np.sin(self._angles, out=dirs[1])
        np.multiply(dirs, self.mount_radius[:, None], out=origins)
        origins += poses[:, :2].T[:, :, None]
        batch.fill_products()
        batch.set_circles(centers, radii)
        dist = batch.cast(self.spec.max_range).reshape(n, k)
        return self._finish_reading(dist, rng)

    def read_arenas(
        self,
        poses: np.ndarray,
        arena_first: np.ndarray,
        geometry: ArenaGeometry,
        radii: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Distances (M, K) in m for robots of many arenas, each seeing only its own arena.

        This IRSensors must be built for all M robots (``n_robots`` = M).  Robot rows
        ``arena_first[a]:arena_first[a + 1]`` (arena_first (A+1,), from 0 to M) belong to arena
        a; poses (M, 3) are in each arena's local frame; radii (M,) are the body radii (the
        circles the other robots of the arena see).  Each robot's rays are cast against its
        arena's segments and the other robots of its arena, exactly as ``read`` would for that
        arena alone; noise as in ``read`` (one (M, K) draw, in robot order, the same numbers as
        one ``read`` per arena in arena order with the same rng).  Compiled with numba (one
        kernel, no Python loop per robot; tests/reference.py has the numpy reference, one
        ``read`` per arena).
        """
        poses, first, radii = self._check_arena_args(poses, arena_first, geometry, radii)
        dist = np.empty((self.n_robots, self.spec.n_sensors))
        _arenas_kernel(poses, first, geometry.segments, geometry.count, radii, self._forward,
                       self.mount_radius, self.offsets, float(self.spec.max_range), 0.0,
                       BRUTE_FORCE_MAX, dist)
        return self._finish_reading(dist, rng)

    def _check_arena_args(
        self, poses: np.ndarray, arena_first: np.ndarray, geometry: ArenaGeometry,
        radii: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _check_arena_args(self.n_robots, poses, arena_first, geometry, radii)

    def _finish_reading(self, dist: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Noise and clipping of raw distances min(hit, max_range), for ``read`` and the rest."""
        if rng is not None and self.spec.noise_std_volts > 0.0:
            volts = distance_to_volts(dist, self.spec)
            volts += rng.normal(0.0, self.spec.noise_std_volts, size=volts.shape)
            return volts_to_distance(volts, self.spec)
        return np.maximum(dist, self.spec.min_range, out=dist)



# The Hokuyo URG-04LX(-UG01), the laser scanner Festo offers for the Robotino: 1024 steps per
# turn, steps 44..725 measured with step 384 straight ahead (682 beams over about 240 degrees),
# 20 mm to 5.6 m, one scan per 100 ms (the figures of its data sheet and of the ROS urg_node)
_URG_STEP = 2.0 * math.pi / 1024.0
MAX_LASER_BEAMS = 4096  # a bigger scan is a mistake (and a reply of more than 64 KiB)


@dataclass(frozen=True)
class LaserSpec:
    """A 2D laser scanner on the robot (the Robotino's common option); SI units.

    Beam k points at ``angle_min + k * resolution`` (body frame, 0 = forward, counter-clockwise)
    for k = 0 .. n_beams - 1, the last at or before ``angle_max``.  Rays start ``mount_x`` m
    ahead of the robot's centre on its heading (the scanner sits above the body, so the robot's
    own disc is not seen).  A reading is the distance to the first wall, obstacle or other
    robot, with Gaussian ``noise_std`` (m), clipped to [min_range, max_range]; max_range means
    no return.  Defaults: the Hokuyo URG-04LX; ``mount_x`` 0.12 m is an assumption (the front
    of the chassis).
    """

    angle_min: float = -340 * _URG_STEP  # rad, about -119.5 deg
    angle_max: float = 341 * _URG_STEP  # rad, about +119.9 deg
    resolution: float = _URG_STEP  # rad between beams, 0.352 deg
    min_range: float = 0.02  # m
    max_range: float = 5.6  # m
    noise_std: float = 0.01  # m (data sheet: +-30 mm up to 1 m, 3 % of the distance beyond)
    mount_x: float = 0.12  # m ahead of the centre (unconfirmed)
    scan_time: float = 0.1  # s per scan (10 Hz)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value)):
                raise ValueError(f"LaserSpec.{f.name} must be a finite number, got {value!r}")
        if not self.angle_min < self.angle_max <= self.angle_min + 2.0 * math.pi:
            raise ValueError("LaserSpec needs angle_min < angle_max <= angle_min + 2 pi, got "
                             f"{self.angle_min!r}, {self.angle_max!r}")
        if not 0.0 < self.resolution <= self.angle_max - self.angle_min:
            raise ValueError(f"LaserSpec.resolution must be > 0 and at most the angle range, "
                             f"got {self.resolution!r}")
        if self.n_beams > MAX_LASER_BEAMS:
            raise ValueError(f"LaserSpec gives {self.n_beams} beams, at most {MAX_LASER_BEAMS}: "
                             "choose a coarser resolution")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(f"LaserSpec needs 0 <= min_range < max_range, got "
                             f"{self.min_range!r}, {self.max_range!r}")
        if self.noise_std < 0.0 or self.scan_time <= 0.0:
            raise ValueError("LaserSpec needs noise_std >= 0 and scan_time > 0")

    @property
    def n_beams(self) -> int:
        """Number of beams (1e-9 of slack: a range that is a whole number of steps keeps its
        last beam despite rounding)."""
        return int(math.floor((self.angle_max - self.angle_min) / self.resolution + 1e-9)) + 1

    @property
    def angles(self) -> np.ndarray:
        """(n_beams,) beam angles in the body frame, rad."""
        return self.angle_min + np.arange(self.n_beams) * self.resolution


class LaserScanner:
    """The laser scanners of every robot, cast with the IR sensors' compiled kernel.

    ``scan_arenas`` takes the arena layout of :meth:`IRSensors.read_arenas` (robots of many
    arenas, each seeing its own); ``scan`` is the one-arena case.  Without numba, one numpy
    ``cast_rays`` per arena (the reference).
    """

    def __init__(self, spec: LaserSpec, n_robots: int) -> None:
        self.spec = spec
        self.n_robots = int(n_robots)
        self.angles = spec.angles  # (B,) rad, body frame
        self._forward = np.full(self.n_robots, float(spec.mount_x))
        self._mount = np.zeros(self.n_robots)
        self._single: tuple[StaticGeometry, ArenaGeometry] | None = None

    def scan(self, poses: np.ndarray, geometry: StaticGeometry, radii: np.ndarray | float,
             rng: np.random.Generator | None = None) -> np.ndarray:
        """Ranges (N, B) in m of N robots in one arena (robot i is circle i, radius radii[i])."""
        if self._single is None or self._single[0] is not geometry:
            self._single = (geometry, ArenaGeometry.from_geometries([geometry]))
        first = np.array([0, self.n_robots])
        return self.scan_arenas(poses, first, self._single[1], radii, rng)

    def scan_arenas(self, poses: np.ndarray, arena_first: np.ndarray, geometry: ArenaGeometry,
                    radii: np.ndarray | float,
                    rng: np.random.Generator | None = None) -> np.ndarray:
        """Ranges (M, B) in m, noise (with an rng) and clipping as in :class:`LaserSpec`."""
        poses, first, radii = _check_arena_args(self.n_robots, poses, arena_first, geometry,
                                                radii)
        spec = self.spec
        ranges = np.empty((self.n_robots, self.angles.size))
        _arenas_kernel(poses, first, geometry.segments, geometry.count, radii, self._forward,
                       self._mount, self.angles, float(spec.max_range), 0.0, BRUTE_FORCE_MAX,
                       ranges)
        if rng is not None and spec.noise_std > 0.0:
            ranges += rng.normal(0.0, spec.noise_std, size=ranges.shape)
        return np.clip(ranges, spec.min_range, spec.max_range, out=ranges)


def bumper_contact(
    poses_xy: np.ndarray,
    radii: np.ndarray,
    geometry: StaticGeometry,
    circle_centers: np.ndarray,
    circle_radii: np.ndarray,
    margin: float = 0.005,
    owner: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) bool: robot disc within ``margin`` (m) of any segment or of another robot's disc.

    The Robotino bumper is one switching strip round the whole body.  ``owner`` (N,) is the index
    of each robot's own circle in circle_centers, excluded (-1 = none); default: robot i is
    circle i.
    """
    p = np.asarray(poses_xy, dtype=np.float64).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (p.shape[0],))
    reach = r + margin
    touch = np.zeros(p.shape[0], dtype=bool)

    if geometry.n_segments:
        # Closest point a + u e with u = clip((p - a) . e / |e|^2, 0, 1).
        rel_x = p[:, :1] - geometry.seg_a[:, 0]  # (N, S)
        rel_y = p[:, 1:] - geometry.seg_a[:, 1]
        ex, ey = geometry.edge[:, 0], geometry.edge[:, 1]
        u = np.clip((rel_x * ex + rel_y * ey) * geometry.inv_len2, 0.0, 1.0)
        gx = rel_x - u * ex
        gy = rel_y - u * ey
        touch |= np.any(gx * gx + gy * gy <= (reach * reach)[:, None], axis=1)

    centers = np.asarray(circle_centers, dtype=np.float64).reshape(-1, 2)
    if centers.shape[0]:
        cr = np.asarray(circle_radii, dtype=np.float64).reshape(-1)
        dx = p[:, :1] - centers[:, 0]
        dy = p[:, 1:] - centers[:, 1]
        lim = reach[:, None] + cr
        close = dx * dx + dy * dy <= lim * lim
        own = np.arange(p.shape[0]) if owner is None else np.asarray(owner, dtype=np.intp)
        rows = np.flatnonzero((own >= 0) & (own < centers.shape[0]))
        close[rows, own[rows]] = False
        touch |= np.any(close, axis=1)
    return touch
