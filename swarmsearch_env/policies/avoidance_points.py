"""Compiled kernels of the avoidance layer (:mod:`.avoidance`): obstacle points, IR noise.

Loops over robots and points in place of the vectorised numpy of
``ObstacleAvoidance._constraints`` and ``noise_estimate``: no (N, P, K, 2) temporaries
and no thousands of small numpy calls per step. Each kernel does the floating-point
operations of the numpy original in the same order (a 2-vector's norm is
``sqrt(x*x + y*y)``, as ``np.linalg.norm``; sums as ``np.sum`` adds, pairwise along a
contiguous axis; cosines and sines come from numpy), so the results are the same bit for
bit; ``tests/reference_avoidance.py`` keeps the numpy original.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def _obstacle_points(points: np.ndarray, seen: np.ndarray, idx: np.ndarray,
                     position: np.ndarray, radius: np.ndarray, neighbours: np.ndarray,
                     slot: np.ndarray, floor: np.ndarray, static_gap: np.ndarray,
                     static_direction: np.ndarray, directions: np.ndarray, gaps: np.ndarray,
                     inferred: np.ndarray, neighbour: np.ndarray,
                     hard: np.ndarray) -> None:  # pragma: no cover - compiled
    """The constraint arrays of robots ``idx`` from their memory (``points``, ``seen``: the
    state arrays) and neighbours (N, B, 5); sets ``static_gap`` and ``static_direction``.

    Point p of robot i is memory slot ``p // K``, entry ``p % K`` (K = 2 * 9: the 9 ray
    hits, then the 9 inferred points); the B neighbours follow (their gap is taken between
    two bodies of the robot's radius: a neighbour's is not told). A remembered point (not
    of the current ``slot``) within ``radius + 0.08`` of a valid neighbour is dropped (it is
    stale: the neighbour moves, the neighbour term covers it); a point on a neighbour is
    never the nearest static one (``static_gap`` and the unit vector toward it, zero when
    there is none, for a search that follows walls; the first nearest, NaN propagating as
    ``np.min``/``np.argmin``).
    """
    n = idx.size
    t, kk = points.shape[1], points.shape[2]
    k = floor.shape[1]
    m = t * kk
    b = neighbours.shape[1]
    for i in range(n):
        r = idx[i]
        px, py = position[i, 0], position[i, 1]
        rad = radius[i]
        near = rad + 0.08
        low = np.inf
        low_p = 0
        for s in range(t):
            current = s == slot[i]
            for q in range(kk):
                p = s * kk + q
                rx = points[r, s, q, 0] - px
                ry = points[r, s, q, 1] - py
                on = False
                for j in range(b if seen[r, s, q] else 0):  # only a seen point can be stale
                    if neighbours[i, j, 4] > 0.5:
                        dx = rx - neighbours[i, j, 0]
                        dy = ry - neighbours[i, j, 1]
                        if math.sqrt(dx * dx + dy * dy) < near:
                            on = True
                            break
                ok = seen[r, s, q] and (current or not on)
                dist = math.sqrt(rx * rx + ry * ry)
                gap = dist - rad if ok else np.inf
                gaps[i, p] = gap
                static = gap if ok and not on else np.inf
                if p == 0 or (not math.isnan(low) and (math.isnan(static) or static < low)):
                    low, low_p = static, p
                scale = 1e-9 if dist < 1e-9 else dist  # np.maximum: NaN stays NaN
                directions[i, p, 0] = rx / scale
                directions[i, p, 1] = ry / scale
                inferred[i, p] = q >= k
                neighbour[i, p] = False
                hard[i, p] = current and q < k and floor[i, q] and ok
        static_gap[r] = low
        if m:
            s, q = low_p // kk, low_p % kk
            tx = points[r, s, q, 0] - px
            ty = points[r, s, q, 1] - py
            norm = math.sqrt(tx * tx + ty * ty)
            scale = 1e-9 if norm < 1e-9 else norm
            finite = math.isfinite(low)
            static_direction[r, 0] = tx / scale if finite else 0.0
            static_direction[r, 1] = ty / scale if finite else 0.0
        for j in range(b):
            p = m + j
            nx, ny = neighbours[i, j, 0], neighbours[i, j, 1]
            dist = math.sqrt(nx * nx + ny * ny)
            gaps[i, p] = dist - 2.0 * rad if neighbours[i, j, 4] > 0.5 else np.inf
            scale = 1e-9 if dist < 1e-9 else dist
            directions[i, p, 0] = nx / scale
            directions[i, p, 1] = ny / scale
            inferred[i, p] = False
            neighbour[i, p] = True
            hard[i, p] = False


obstacle_points_kernel = njit(cache=True, nogil=True)(_obstacle_points)


@njit(cache=True, nogil=True)
def _through(x: float, y: float, ox: float, oy: float, c: float, s: float, reach: float,
             radius: float, width: float, margin: float) -> bool:  # pragma: no cover - compiled
    """A ray from ``(ox, oy)`` along ``(c, s)``, free from ``radius`` to ``reach - margin``,
    passed within ``width`` of ``(x, y)``: the refutation of an inferred point (in numpy,
    ``refuted_reference`` in tests/reference.py)."""
    w0 = x - ox
    w1 = y - oy
    along = w0 * c + w1 * s
    return along > radius and along < reach - margin and abs(w0 * s - w1 * c) < width


@njit(cache=True, nogil=True)
def _face_ends(r: int, px: float, py: float, hits: np.ndarray, measured: np.ndarray,
               hit: np.ndarray, reach: np.ndarray, cos: np.ndarray, sin: np.ndarray,
               points: np.ndarray, seen: np.ndarray, floor_hit: np.ndarray, calls: int,
               face_scans: int, tolerance: float, out: np.ndarray,
               ok: np.ndarray) -> None:  # pragma: no cover - compiled
    """Where the face each ray of robot (state row) ``r`` at ``(px, py)`` sees must end: into
    ``out`` (9, 2) a point between ray j and j + 1, into ``ok`` (9,) whether there is one.

    As the robot moves, ray j's hits of the last ``face_scans`` scans trace the face it sees;
    three of them on a line give the face's line. A free neighbour ray crosses that line at
    a point the face cannot reach (the ray went on past it), so the face ends, a box's
    corner stands, before the crossing: the crossing is taken as the corner. ``measured``:
    the rays whose hit can show a face (not at the minimum range, not on a neighbour);
    ``hit``: the rays that are not free (any hit beyond the minimum range).
    """
    t = points.shape[1]
    k = hits.shape[0]
    along = np.empty((k, 2))
    line_ok = np.empty(k, dtype=np.bool_)
    for j in range(k):
        hx, hy = hits[j, 0], hits[j, 1]
        # the oldest hit far enough away sets the line, the ones between must lie on it
        last = face_scans - 1
        far = False
        for s in range(face_scans - 1, -1, -1):
            b = (calls - (s + 1)) % t
            if seen[r, b, j] and not floor_hit[r, b, j] and calls > s:
                dx, dy = points[r, b, j, 0] - hx, points[r, b, j, 1] - hy
                if math.sqrt(dx * dx + dy * dy) > 0.03:
                    last, far = s, True
                    break
        b = (calls - (last + 1)) % t
        dx, dy = points[r, b, j, 0] - hx, points[r, b, j, 1] - hy
        length = math.sqrt(dx * dx + dy * dy)
        length = 1e-9 if length < 1e-9 else length
        along[j, 0], along[j, 1] = dx / length, dy / length
        on, off = False, False
        for s in range(last):
            b = (calls - (s + 1)) % t
            if seen[r, b, j] and not floor_hit[r, b, j] and calls > s:
                dx, dy = points[r, b, j, 0] - hx, points[r, b, j, 1] - hy
                if math.sqrt(dx * dx + dy * dy) > 0.005:
                    if abs(dx * along[j, 1] - dy * along[j, 0]) < tolerance:
                        on = True
                    else:
                        off = True
        line_ok[j] = measured[j] and far and on and not off
    for j in range(k):
        out[j, 0], out[j, 1], ok[j] = 0.0, 0.0, False
    # the line of ray j against the free ray j + 1 (corner after j) or of ray j + 1 against
    # the free ray j (corner before j + 1)
    for second in range(2):
        for j in range(k):
            mine, other = (j, (j + 1) % k) if second == 0 else ((j + 1) % k, j)
            if ok[j] or not line_ok[mine] or hit[other] or not reach[other] > 0:
                continue
            d0, d1 = along[mine, 0], along[mine, 1]
            e0, e1 = cos[other], sin[other]
            det = d0 * e1 - d1 * e0
            if not abs(det) > 1e-6:
                continue
            w0, w1 = hits[mine, 0] - px, hits[mine, 1] - py
            s_ray = (d0 * w1 - d1 * w0) / -det
            if s_ray > 0:
                out[j, 0], out[j, 1], ok[j] = px + s_ray * e0, py + s_ray * e1, True


@njit(cache=True, nogil=True)
def _flat_pair(r: int, ax: float, ay: float, bx: float, by: float, al0: float, al1: float,
               length: float, hits: np.ndarray, seen_now: np.ndarray, points: np.ndarray,
               seen: np.ndarray, bounds: np.ndarray, tolerance: float,
               extension: float) -> bool:  # pragma: no cover - compiled
    """The segment from hit ``a`` to hit ``b`` (unit ``al``, ``length`` long) continues a flat
    surface: a known hit (this scan's, the memory's) within ``tolerance`` of its line, more
    than ``extension`` beyond either end (in numpy, ``flat_reference`` in tests/reference.py),
    or both hits on one arena wall."""
    t = points.shape[1]
    k = hits.shape[0]
    for m in range(k * (t + 1)):
        if m < k:
            if not seen_now[m]:
                continue
            qx, qy = hits[m, 0], hits[m, 1]
        else:
            s, q = (m - k) // k, (m - k) % k
            if not seen[r, s, q]:
                continue
            qx, qy = points[r, s, q, 0], points[r, s, q, 1]
        r0, r1 = qx - ax, qy - ay
        along = r0 * al0 + r1 * al1
        if along < -extension or along > length + extension:
            if abs(r0 * al1 - r1 * al0) < tolerance:
                return True
    for column in range(4):
        wall = bounds[column]
        if column < 2:
            if abs(ax - wall) < tolerance and abs(bx - wall) < tolerance:
                return True
        elif abs(ay - wall) < tolerance and abs(by - wall) < tolerance:
            return True
    return False


@njit(cache=True, nogil=True)
def _between(r: int, px: float, py: float, hits: np.ndarray, measured: np.ndarray,
             seen_now: np.ndarray, on_neighbour: np.ndarray, ir: np.ndarray, reach: np.ndarray,
             cos_corner: np.ndarray, sin_corner: np.ndarray, points: np.ndarray,
             seen: np.ndarray, bounds: np.ndarray, face: np.ndarray, face_ok: np.ndarray,
             tolerance: float, extension: float,
             tight_gap: float, corner_gap: float, out: np.ndarray,
             out_seen: np.ndarray) -> None:  # pragma: no cover - compiled
    """The point inferred in the 40 degree gap after each ray of robot (state row) ``r`` at
    ``(px, py)``: into ``out`` (9, 2), and whether there is one into ``out_seen`` (9,).

    Both rays hit (beyond the minimum range, their chord clear of the body): the nearest
    point of the segment between them where it continues a flat surface
    (:func:`_flat_pair`), else the point of the Thales circle over them nearest to the robot
    (a right-angle corner that may hide between the rays), at ``tight_gap`` from the body
    at the nearest. One ray hits, nearer than ``corner_gap``, or sees a face that ends
    (``face``, ``face_ok`` of :func:`_face_ends`): a corner between them. A hit on a
    neighbour (``on_neighbour``; not in ``measured``) makes no corner with anything.
    """
    k = hits.shape[0]
    for j in range(k):
        nj = (j + 1) % k
        ax, ay, bx, by = hits[j, 0], hits[j, 1], hits[nj, 0], hits[nj, 1]
        ex, ey = bx - ax, by - ay
        length = math.sqrt(ex * ex + ey * ey)
        length = 1e-9 if length < 1e-9 else length
        al0, al1 = ex / length, ey / length
        u = ((px - ax) * al0 + (py - ay) * al1) / length
        if not math.isnan(u):  # np.clip: NaN stays NaN, -0.0 becomes 0.0
            u = u if u > 0.0 else 0.0
            u = u if u < 1.0 else 1.0
        sx, sy = ax + u * ex, ay + u * ey
        # hits whose chord crosses the body lie on two obstacles: no corner between them
        body = reach[j] - ir[j]
        cx, cy = sx - px, sy - py
        chord_clear = math.sqrt(cx * cx + cy * cy) > body + tight_gap
        both = measured[j] and measured[nj] and chord_clear
        out_seen[j] = both
        if both:
            if _flat_pair(r, ax, ay, bx, by, al0, al1, length, hits, seen_now, points, seen,
                          bounds, tolerance, extension):
                out[j, 0], out[j, 1] = sx, sy
                continue
            mx, my = 0.5 * (ax + bx), 0.5 * (ay + by)
            tx, ty = px - mx, py - my
            norm = math.sqrt(tx * tx + ty * ty)
            norm = 1e-9 if norm < 1e-9 else norm
            tx, ty = tx / norm, ty / norm
            thx, thy = mx + 0.5 * length * tx, my + 0.5 * length * ty
            # a corner cannot lie inside the body: nearer than tight_gap, it is put at tight_gap
            ox, oy = thx - px, thy - py
            distance = math.sqrt(ox * ox + oy * oy)
            distance = 1e-9 if distance < 1e-9 else distance
            scale = (body + tight_gap) / distance
            scale = 1.0 if scale < 1.0 else scale
            out[j, 0], out[j, 1] = px + ox * scale, py + oy * scale
            continue
        corner_here = (ir[j] < corner_gap and seen_now[j] and not on_neighbour[j]
                       and not seen_now[nj])
        corner_next = (ir[nj] < corner_gap and seen_now[nj] and not on_neighbour[nj]
                       and not seen_now[j])
        if face_ok[j]:
            qx, qy = face[j, 0], face[j, 1]
        else:
            side = 0 if corner_here else 1
            distance = reach[j] if corner_here else reach[nj]
            qx = px + distance * cos_corner[side, j]
            qy = py + distance * sin_corner[side, j]
        single = seen_now[j] != seen_now[nj]
        out[j, 0], out[j, 1] = qx, qy
        out_seen[j] = corner_here or corner_next or (face_ok[j] and single)


# m beyond its own radius: an IR hit this near a neighbour's told centre is on that neighbour
NEIGHBOUR_MARGIN = 0.05


def _scan(idx: np.ndarray, position: np.ndarray, radius: np.ndarray, ir: np.ndarray,
          cos: np.ndarray, sin: np.ndarray, cos_corner: np.ndarray, sin_corner: np.ndarray,
          angles: np.ndarray, believed: np.ndarray, floor: np.ndarray, confirmed: np.ndarray,
          neighbours: np.ndarray, bounds: np.ndarray, memory_cos: np.ndarray,
          memory_sin: np.ndarray, points: np.ndarray, seen: np.ndarray,
          floor_hit: np.ndarray, ray_origin: np.ndarray,
          ray_angle: np.ndarray, ray_reach: np.ndarray, calls: np.ndarray, face_scans: int,
          flat_tolerance: float, flat_extension: float, tight_gap: float, corner_gap: float,
          refute_width: float, refute_margin: float,
          confirm_steps: int) -> None:  # pragma: no cover - compiled
    """One IR scan of robots ``idx`` into their memory (the state arrays ``points`` ...
    ``calls``): the hits, the point inferred after each ray (:func:`_between`, with the face
    ends of :func:`_face_ends`), the rays (origin, angle, free range); inferred points that
    a ray passed through dropped (the new ones against every remembered ray, the remembered
    ones against the new rays); the earlier hits of a run of candidates just ``confirmed``
    believed too.

    ``neighbours`` (N, B, 5): as the observation tells them (dx, dy, dvx, dvy, valid), so
    that hits on a neighbour's body infer no corners. ``cos``/``sin`` (N, 9): of the rays
    (numpy's); ``cos_corner``/``sin_corner``
    (N, 2, 9): half a spacing after each ray and before the next; ``memory_cos``/``memory_sin``
    (N, T, 9): of the remembered rays before this scan; ``bounds`` (N, 4), NaN: no walls.
    """
    n = idx.size
    t, kk = points.shape[1], points.shape[2]
    k = ir.shape[1]
    hits = np.empty((k, 2))
    reach = np.empty(k)
    measured = np.empty(k, dtype=np.bool_)
    any_hit = np.empty(k, dtype=np.bool_)
    on_neighbour = np.empty(k, dtype=np.bool_)
    between = np.empty((k, 2))
    between_seen = np.empty(k, dtype=np.bool_)
    face = np.empty((k, 2))
    face_ok = np.empty(k, dtype=np.bool_)
    for i in range(n):
        r = idx[i]
        px, py = position[i, 0], position[i, 1]
        near = radius[i] + NEIGHBOUR_MARGIN
        for j in range(k):
            reach[j] = radius[i] + ir[i, j]
            hits[j, 0] = px + reach[j] * cos[i, j]
            hits[j, 1] = py + reach[j] * sin[i, j]
            any_hit[j] = believed[i, j] and not floor[i, j]
            # a hit on a neighbour's body (where it is told to be): a round robot, no corner
            on = False
            for b in range(neighbours.shape[1]):
                if neighbours[i, b, 4] > 0.5:
                    dx = reach[j] * cos[i, j] - neighbours[i, b, 0]
                    dy = reach[j] * sin[i, j] - neighbours[i, b, 1]
                    if math.sqrt(dx * dx + dy * dy) < near:
                        on = True
                        break
            on_neighbour[j] = believed[i, j] and on
            measured[j] = any_hit[j] and not on
        slot = calls[r] % t
        _face_ends(r, px, py, hits, measured, any_hit, reach, cos[i], sin[i], points, seen,
                   floor_hit, calls[r], face_scans, flat_tolerance, face, face_ok)
        _between(r, px, py, hits, measured, believed[i], on_neighbour, ir[i], reach,
                 cos_corner[i], sin_corner[i], points, seen, bounds[i], face, face_ok,
                 flat_tolerance, flat_extension, tight_gap, corner_gap, between,
                 between_seen)
        for j in range(k):
            points[r, slot, j, 0], points[r, slot, j, 1] = hits[j, 0], hits[j, 1]
            points[r, slot, k + j, 0], points[r, slot, k + j, 1] = between[j, 0], between[j, 1]
            seen[r, slot, j] = believed[i, j]
            seen[r, slot, k + j] = between_seen[j]
            floor_hit[r, slot, j] = floor[i, j]
            ray_angle[r, slot, j] = angles[i, j]
            ray_reach[r, slot, j] = reach[j]
        ray_origin[r, slot, 0], ray_origin[r, slot, 1] = px, py
        # an inferred corner where a ray of the last memory seconds went on freely is not
        # there: the new ones against every remembered ray (this scan's included)
        for q in range(k):
            if not seen[r, slot, k + q]:
                continue  # refuting only drops points
            hit = False
            for s in range(t):
                ox, oy = ray_origin[r, s, 0], ray_origin[r, s, 1]
                for j in range(k):
                    c = cos[i, j] if s == slot else memory_cos[i, s, j]
                    e = sin[i, j] if s == slot else memory_sin[i, s, j]
                    if _through(between[q, 0], between[q, 1], ox, oy, c, e, ray_reach[r, s, j],
                                radius[i], refute_width, refute_margin):
                        hit = True
                        break
                if hit:
                    break
            if hit:
                seen[r, slot, k + q] = False
        # the remembered inferred points (this scan's included) against the new rays
        for s in range(t):
            for q in range(k, kk):
                if not seen[r, s, q]:
                    continue
                for j in range(k):
                    if _through(points[r, s, q, 0], points[r, s, q, 1], px, py, cos[i, j],
                                sin[i, j], reach[j], radius[i], refute_width,
                                refute_margin):
                        seen[r, s, q] = False
                        break
        for back in range(1, min(confirm_steps, t)):
            earlier = (calls[r] - back) % t
            for j in range(k):
                if confirmed[i, j]:
                    seen[r, earlier, j] = True
        calls[r] += 1


scan_kernel = njit(cache=True, nogil=True)(_scan)


# An empty view reads V0 + max(0, n) volts, n ~ N(0, sigma^2) (clipped at "nothing seen", V0):
# the 75th percentile of its excess over V0 is sigma * Phi^-1(3/4) (the median would be 0).
CLIPPED_EXCESS_Q75 = 0.6745


# numpy's pairwise summation, written in both kernel modules on purpose: numba's on-disk
# cache checks only the kernel's own file, so a helper shared across files would go stale
@njit(cache=True, nogil=True)
def _block_sum(a: np.ndarray, start: int, n: int) -> float:  # pragma: no cover - compiled
    """numpy's sum of up to 128 contiguous values ``a[start:start + n]``: 8 accumulators."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[start + i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[start + i]
        r1 += a[start + i + 1]
        r2 += a[start + i + 2]
        r3 += a[start + i + 3]
        r4 += a[start + i + 4]
        r5 += a[start + i + 5]
        r6 += a[start + i + 6]
        r7 += a[start + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a: np.ndarray, n: int) -> float:  # pragma: no cover - compiled
    """The sum of ``a[:n]`` as ``np.sum`` adds a contiguous axis: halves (a multiple of 8
    long) summed pairwise down to blocks of 128 (:func:`_block_sum`). numpy recurses; this
    walks the same tree with a stack (a cached numba function that recurses crashes)."""
    starts = np.empty(64, np.int64)
    sizes = np.empty(64, np.int64)
    phase = np.empty(64, np.int64)
    values = np.empty(64)
    starts[0], sizes[0], phase[0] = 0, n, 0
    top, count = 1, 0
    while top:
        start, size = starts[top - 1], sizes[top - 1]
        half = size // 2
        half -= half % 8
        if size <= 128:
            values[count] = _block_sum(a, start, size)
            count += 1
            top -= 1
        elif phase[top - 1] < 2:  # push the first half, then the second
            second = phase[top - 1]
            phase[top - 1] += 1
            starts[top] = start + half * second
            sizes[top] = size - half if second else half
            phase[top] = 0
            top += 1
        else:
            count -= 1
            values[count - 1] = values[count - 1] + values[count]
            top -= 1
    return values[0]


@njit(cache=True, nogil=True)
def _clip_cap(values: np.ndarray,
              buf: np.ndarray) -> tuple[float, int]:  # pragma: no cover - compiled
    """The cap of the robust noise std (4 std from the interpolated 75th percentile of the
    finite ``values``; ``clipped_noise_std`` and ``nan_quantile`` of
    tests/reference_avoidance.py in numpy) and their count."""
    count = 0
    for v in values:
        if math.isfinite(v):
            buf[count] = v
            count += 1
    ordered = np.sort(buf[:count])
    top = max(count - 1, 0)
    pos = 0.75 * top
    lo = int(math.floor(pos))
    hi = min(lo + 1, top)
    a = ordered[lo] if count > 0 else 0.0
    b = ordered[hi] if count > 0 else 0.0
    return 4.0 * (a + (pos - lo) * (b - a)) / CLIPPED_EXCESS_Q75, count


@njit(cache=True, nogil=True)
def _estimate(samples: np.ndarray, start: float, prior: float, min_samples: int,
              buf: np.ndarray, squares: np.ndarray,
              out: np.ndarray) -> None:  # pragma: no cover - compiled
    """The noise estimate of one robot: into ``out`` (9,) its sensors' noise std,
    V, from its ``samples`` (T, 9) now: the robust std of the clipped excess voltages
    (``clipped_noise_std`` of tests/reference_avoidance.py: the rms of the samples under a cap
    of 4 std from their 75th percentile, :func:`_clip_cap`) of each sensor's
    (summed along T in order, as numpy adds a strided axis) and of all together (summed
    pairwise, as numpy adds a contiguous axis), or the early rms (``start``: from the first
    two readings, NaN: none)."""
    t, k = samples.shape
    pooled = samples.reshape(t * k)
    cap, total = _clip_cap(pooled, buf)
    kept = 0
    for p in range(t * k):
        v = pooled[p]
        take = math.isfinite(v) and v <= cap
        kept += take
        squares[p] = v * v if take else 0.0
    robot = math.sqrt(2.0 * (0.0 + _pairwise_sum(squares, t * k)) / max(kept, 1))
    # few samples yet: their rms, efficient (E[max(0, n)^2] = sigma^2 / 2) if less robust, or
    # the estimate from the start if higher (noise_prior before the second reading). Noise
    # flickers half the samples; one glimpse of an obstacle is not noise.
    flickers = 0
    for p in range(t * k):
        v = pooled[p] if math.isfinite(pooled[p]) else 0.0
        flickers += v > 0
        squares[p] = v * v
    rms = math.sqrt(2.0 * (0.0 + _pairwise_sum(squares, t * k)) / max(total, 1))
    if not (flickers >= 2 and flickers >= 0.25 * total):
        rms = 0.0
    start = prior if math.isnan(start) else start
    early = rms if rms >= start else start
    if total < min_samples:
        robot = early
    for j in range(k):
        own_cap, count = _clip_cap(samples[:, j], buf)
        square = 0.0
        kept = 0
        for s in range(t):
            v = samples[s, j]
            take = math.isfinite(v) and v <= own_cap
            square += v * v if take else 0.0
            kept += take
        own = math.sqrt(2.0 * square / max(kept, 1)) if count >= min_samples else 0.0
        out[j] = own if own >= robot else robot


def _noise(idx: np.ndarray, volts: np.ndarray, last_volts: np.ndarray,
           previous_volts: np.ndarray, flicker: np.ndarray, start_noise: np.ndarray,
           noise: np.ndarray, calls: np.ndarray, free_volts: float, band: float, fixed: float,
           prior: float, min_samples: int, update_steps: int,
           out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``ObstacleAvoidance.noise_estimate`` (its docstring says how): feeds robots ``idx``
    their readings ``volts`` (N, 9) (the state arrays ``last_volts`` ... ``noise``) and puts
    the noise std in use into ``out`` (N, 9): ``fixed`` when it is not NaN, else the
    estimate (:func:`_estimate`), recomputed while samples are few, every ``update_steps``
    calls, and at the first."""
    t, k = flicker.shape[1], flicker.shape[2]
    buf = np.empty(t * k)
    squares = np.empty(t * k)
    changes = np.empty(k)
    for i in range(idx.size):
        r = idx[i]
        slot = calls[r] % t
        pairs = 0
        for j in range(k):
            v, last, before = volts[i, j], last_volts[r, j], previous_volts[r, j]
            excess = last - free_volts
            # the last reading, between two "nothing seen" ones: in an empty view it is noise
            # (comparisons with NaN, before the first readings, are False)
            if before <= free_volts + 1e-9 and v <= free_volts + 1e-9 and excess <= band:
                flicker[r, slot, j] = excess if excess >= 0.0 else 0.0
            else:
                flicker[r, slot, j] = np.nan
            # the first two readings, the robot still at rest: a change is noise (of pairs with
            # one reading at V0, 1/3 do not change, 2/3 change by |n|: E[change^2] = 2/3 sigma^2)
            pair = False
            if not (math.isnan(v) or math.isnan(last)):
                low, high = (v, last) if v < last else (last, v)
                pair = low <= free_volts + 1e-9 and high <= free_volts + band
            changes[j] = (v - last) * (v - last) if pair else 0.0
            pairs += pair
        if calls[r] == 1:
            start_noise[r] = math.sqrt(1.5 * (0.0 + _pairwise_sum(changes, k)) / max(pairs, 1))
        for j in range(k):
            previous_volts[r, j] = last_volts[r, j]
            last_volts[r, j] = volts[i, j]
        if not math.isnan(fixed):
            for j in range(k):
                noise[r, j] = fixed
        else:
            total = 0
            for s in range(t):
                for j in range(k):
                    total += math.isfinite(flicker[r, s, j])
            # the noise changes slowly: with enough samples, recomputed every update_steps
            if (total < min_samples or calls[r] % update_steps == 0
                    or math.isnan(noise[r, 0])):
                _estimate(flicker[r], start_noise[r], prior, min_samples, buf, squares,
                          noise[r])
        for j in range(k):
            out[i, j] = noise[r, j]


noise_kernel = njit(cache=True, nogil=True)(_noise)
