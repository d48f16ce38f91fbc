"""The compiled safe-velocity stage of the avoidance layer (``policies/avoidance.py``).

Given the obstacle points of one avoidance step (:class:`~.avoidance.Constraints`), the
kernels here do, robot by robot, what :meth:`~.avoidance.ObstacleAvoidance.safe_velocity`
does after building them: the limits of the two levels, the retreat, the exact projections
onto the polygons of safe velocities, the tight level, boundary following, dead ends and
yielding, with the robots' state updated in place. They repeat the numpy layer's
floating-point operations one by one (``tests/reference_avoidance.py`` is that layer;
``tests/test_avoidance_compiled.py`` compares the two bit for bit): products and sums of
2-vectors in the same order, ``np.linalg.norm`` of a 2-vector as ``sqrt(x0 x0 + x1 x1)``,
the sum of the intrusions pairwise as ``np.sum`` does, the einsum over the points
sequentially as numpy's does, and ``np.maximum``/``np.minimum``/``np.clip`` with their NaN
propagation. No fastmath (no fused multiply-adds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _maximum(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.maximum`` of two floats: NaN when either is."""
    return a if (a >= b or a != a) else b


@njit(cache=True, nogil=True)
def _minimum(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.minimum`` of two floats: NaN when either is."""
    return a if (a <= b or a != a) else b


@njit(cache=True, nogil=True)
def _argmin(values: np.ndarray) -> int:  # pragma: no cover - compiled
    """``np.argmin`` of a 1-D array: the first minimum; the first NaN if there is one."""
    best, at = values[0], 0
    if best != best:
        return 0
    for m in range(1, values.shape[0]):
        x = values[m]
        if x != x:
            return m
        if x < best:
            best, at = x, m
    return at


# numpy's pairwise summation, written in both kernel modules on purpose: numba's on-disk
# cache checks only the kernel's own file, so a helper shared across files would go stale
@njit(cache=True, nogil=True)
def _block_sum(a: np.ndarray, start: int, n: int) -> float:  # pragma: no cover - compiled
    """numpy's ``pairwise_sum`` of ``a[start:start + n]``, ``n <= 128``: a plain loop below 8,
    else 8 accumulators, combined pairwise, and the rest added one by one."""
    if n < 8:
        res = 0.0
        for k in range(start, start + n):
            res += a[k]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    full = n - n % 8
    for k in range(start + 8, start + full, 8):
        r0 += a[k]
        r1 += a[k + 1]
        r2 += a[k + 2]
        r3 += a[k + 3]
        r4 += a[k + 4]
        r5 += a[k + 5]
        r6 += a[k + 6]
        r7 += a[k + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for k in range(start + full, start + n):
        res += a[k]
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a: np.ndarray) -> float:  # pragma: no cover - compiled
    """``np.sum`` of a 1-D array in numpy's order, so that the bits agree: blocks of at most
    128 (:func:`_block_sum`), a longer range the sum of its halves (the first a multiple of
    8 long). Without recursion (numba's cache does not load recursive functions safely): a
    post-order walk of the halving tree with an explicit stack."""
    n = a.shape[0]
    if n <= 128:
        return _block_sum(a, 0, n)
    starts = np.empty(64, np.int64)
    counts = np.empty(64, np.int64)
    lefts = np.empty(64)  # the sum of the first half, once done
    right = np.zeros(64, np.bool_)  # at work on the second half
    depth = 0
    starts[0], counts[0] = 0, n
    while True:
        if counts[depth] > 128:  # split: the first half first
            half = counts[depth] // 2
            half -= half % 8
            right[depth] = False
            starts[depth + 1], counts[depth + 1] = starts[depth], half
            depth += 1
            continue
        result = _block_sum(a, starts[depth], counts[depth])
        depth -= 1
        while depth >= 0 and right[depth]:  # both halves done
            result = lefts[depth] + result
            depth -= 1
        if depth < 0:
            return result
        lefts[depth] = result
        right[depth] = True
        half = counts[depth] // 2
        half -= half % 8
        starts[depth + 1], counts[depth + 1] = starts[depth] + half, counts[depth] - half
        depth += 1


@njit(cache=True, nogil=True)
def _is_safe(dx: float, dy: float, directions: np.ndarray,
             limits: np.ndarray) -> bool:  # pragma: no cover - compiled
    """The query ``(dx, dy)`` keeps every half-plane ``v . u_m <= b_m`` of one robot."""
    for j in range(limits.shape[0]):
        if directions[j, 0] * dx + directions[j, 1] * dy > limits[j]:
            return False
    return True


@njit(cache=True, nogil=True)
def _polygon(directions: np.ndarray, limits: np.ndarray, half: float, xs: np.ndarray,
             ys: np.ndarray, nx: np.ndarray, ny: np.ndarray) -> int:  # pragma: no cover - compiled
    """One robot's polygon of safe velocities, into ``xs``/``ys``; its vertex count.

    The square of half side ``half`` clipped with each half-plane that reaches into it
    (Sutherland-Hodgman; a convex polygon gains at most one vertex a cut).
    """
    xs[0], ys[0], xs[1], ys[1] = -half, -half, half, -half
    xs[2], ys[2], xs[3], ys[3] = half, half, -half, half
    count = 4
    for j in range(limits.shape[0]):
        ux, uy, b = directions[j, 0], directions[j, 1], limits[j]
        if not b < 1.5 * half:  # inf, or too far to cut the square
            continue
        kept = 0
        for v in range(count):
            w = v + 1 if v + 1 < count else 0
            sp = ux * xs[v] + uy * ys[v] - b
            sq = ux * xs[w] + uy * ys[w] - b
            if sp <= 0.0:
                nx[kept], ny[kept] = xs[v], ys[v]
                kept += 1
            if (sp <= 0.0) != (sq <= 0.0):
                t = sp / (sp - sq)
                nx[kept] = xs[v] + t * (xs[w] - xs[v])
                ny[kept] = ys[v] + t * (ys[w] - ys[v])
                kept += 1
        for v in range(kept):
            xs[v], ys[v] = nx[v], ny[v]
        count = kept
        if count == 0:
            break
    return count


@njit(cache=True, nogil=True)
def _nearest(dx: float, dy: float, xs: np.ndarray, ys: np.ndarray,
             count: int) -> tuple[float, float]:  # pragma: no cover - compiled
    """The point of the polygon's boundary (``count`` vertices) nearest to ``(dx, dy)``."""
    best, bx, by = np.inf, 0.0, 0.0
    for v in range(count):
        w = v + 1 if v + 1 < count else 0
        ex, ey = xs[w] - xs[v], ys[w] - ys[v]
        length2 = ex * ex + ey * ey
        t = 0.0
        if length2 > 0.0:
            t = min(1.0, max(0.0, ((dx - xs[v]) * ex + (dy - ys[v]) * ey) / length2))
        px, py = xs[v] + t * ex, ys[v] + t * ey
        d2 = (px - dx) ** 2 + (py - dy) ** 2
        if d2 < best:
            best, bx, by = d2, px, py
    return bx, by


@njit(cache=True, nogil=True)
def project_queries(queries: np.ndarray, directions: np.ndarray, limits: np.ndarray,
                    out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Exact projection of each robot's query velocities onto its polygon of safe velocities.

    Robot i's safe set is ``{v : v . u_m <= b_m}`` (``directions[i, m]``, ``limits[i, m]``,
    every ``b_m >= 0``, so it holds ``v = 0``). A query that is safe is returned as it is;
    otherwise the polygon is built by clipping a square that holds every candidate (the
    projection is no longer than the query, the polygon holds 0) with each half-plane that
    reaches into it (:func:`_polygon`), and the nearest point of its boundary is returned.
    No iteration, no final rescaling.
    """
    n, m = limits.shape
    q = queries.shape[1]
    cap = m + 5
    xs = np.empty(cap)
    ys = np.empty(cap)
    nx = np.empty(cap)
    ny = np.empty(cap)
    for i in range(n):
        reach = 0.0
        for k in range(q):
            reach = max(reach, math.hypot(queries[i, k, 0], queries[i, k, 1]))
        half = 2.0 * reach + 1e-3
        count = -1  # the polygon is built at the first query that is not safe
        for k in range(q):
            dx, dy = queries[i, k, 0], queries[i, k, 1]
            if _is_safe(dx, dy, directions[i], limits[i]):
                out[i, k, 0], out[i, k, 1] = dx, dy
                continue
            if count < 0:
                count = _polygon(directions[i], limits[i], half, xs, ys, nx, ny)
            out[i, k, 0], out[i, k, 1] = _nearest(dx, dy, xs, ys, count)


@njit(cache=True, nogil=True)
def _project_one(dx: float, dy: float, directions: np.ndarray, limits: np.ndarray,
                 xs: np.ndarray, ys: np.ndarray, nx: np.ndarray,
                 ny: np.ndarray) -> tuple[float, float]:  # pragma: no cover - compiled
    """:func:`project_queries` of one query of one robot (``limits`` already at least 0)."""
    if _is_safe(dx, dy, directions, limits):
        return dx, dy
    half = 2.0 * max(0.0, math.hypot(dx, dy)) + 1e-3
    count = _polygon(directions, limits, half, xs, ys, nx, ny)
    return _nearest(dx, dy, xs, ys, count)


@njit(cache=True, nogil=True)
def _braking(room: float, a_tau: float, a_tau2: float,
             two_a: float) -> float:  # pragma: no cover - compiled
    """``braking_limit(room, 0.0, ...)`` of one gap: the speed that stops within ``room``
    after the reaction time (``a_tau`` is brake_accel * reaction_time, ``a_tau2`` its square,
    ``two_a`` 2 brake_accel)."""
    return -a_tau + math.sqrt(a_tau2 + two_a * _maximum(room - 0.0, 0.0))


@njit(cache=True, nogil=True)
def _level_limits(directions: np.ndarray, gaps: np.ndarray, inferred: np.ndarray,
                  neighbour: np.ndarray, hard: np.ndarray, tight: bool, hx: float, hy: float,
                  radius: float, stop_gap: float, tight_gap: float, creep_speed: float,
                  share: float, beside_cosine: float, a_tau: float, a_tau2: float,
                  two_a: float,
                  out: np.ndarray) -> None:  # pragma: no cover - compiled
    """One robot's allowed speeds toward its points (``ReferenceAvoidance._level_limits`` of
    the tests with ``Constraints.limits``), at least 0 as the projection takes them: keeping
    ``stop_gap`` (``tight`` False), or on the tight level for motion along ``(hx, hy)``:
    beside the way (more than 60 degrees off it, or off the path a body of ``radius`` sweeps
    along it by ``tight_gap`` or more) ``tight_gap``, a hard point beside it where it
    reads, an inferred one ``creep_speed``."""
    for m in range(gaps.shape[0]):
        along = directions[m, 0] * hx + directions[m, 1] * hy
        # beside the way: far off the motion, or off the path the body sweeps: a point (or a
        # neighbour's body, taken of the robot's radius) that the robot moving straight along
        # the way passes at tight_gap or more (the walls of a slot ahead)
        reach = radius + radius if neighbour[m] else radius
        beside = tight and (along < beside_cosine or (
            (gaps[m] + reach) * abs(directions[m, 0] * hy - directions[m, 1] * hx)
            >= reach + tight_gap))
        keep = tight_gap if beside else stop_gap
        g = gaps[m]
        if inferred[m]:  # taken at the gap kept or farther: no retreat from a guess
            g = _maximum(g, keep)
        room = _maximum(g - keep, 0.0)
        if neighbour[m]:  # it brakes too
            room = share * room
        limit = _braking(room, a_tau, a_tau2, two_a) if np.isfinite(g) else np.inf
        if tight and inferred[m]:
            limit = _maximum(limit, creep_speed)
        if hard[m] and not beside:
            limit = 0.0
        out[m] = _maximum(limit, 0.0)


@njit(cache=True, nogil=True)
def _retreat(directions: np.ndarray, measured: np.ndarray, keep: float, gain: float,
             intrusion: np.ndarray) -> tuple[float, float]:  # pragma: no cover - compiled
    """``retreat_velocity`` of one robot: away from its measured points inside ``keep``,
    ``gain`` per metre of the deepest intrusion (``intrusion`` is scratch)."""
    m = measured.shape[0]
    deepest = -np.inf
    for k in range(m):
        x = _maximum(keep - measured[k], 0.0) if np.isfinite(measured[k]) else 0.0
        intrusion[k] = x
        deepest = _maximum(deepest, x)
    total = _maximum(_pairwise_sum(intrusion), 1e-12)
    s0, s1 = 0.0, 0.0
    for k in range(m):
        w = intrusion[k] / total
        s0 += w * directions[k, 0]
        s1 += w * directions[k, 1]
    scale = gain * deepest
    return scale * -s0, scale * -s1


@njit(cache=True, nogil=True)
def _in_passage(directions: np.ndarray, gaps: np.ndarray, inferred: np.ndarray, hx: float,
                hy: float, beside_cosine: float,
                passage_gap: float) -> bool:  # pragma: no cover - compiled
    """Measured points within ``passage_gap`` beside the way along ``(hx, hy)`` on both of its
    sides (``ObstacleAvoidance._in_passage`` of one robot)."""
    left, right = False, False
    for m in range(gaps.shape[0]):
        d0, d1 = directions[m, 0], directions[m, 1]
        if d0 * hx + d1 * hy < beside_cosine and gaps[m] < passage_gap and not inferred[m]:
            cross = hx * d1 - hy * d0
            if cross > 0.0:
                left = True
            elif cross < 0.0:
                right = True
            if left and right:
                return True
    return False


@njit(cache=True, nogil=True, error_model="numpy")
def safe_stage(idx: np.ndarray, radius: np.ndarray, directions: np.ndarray, gaps: np.ndarray,
               inferred: np.ndarray, neighbour: np.ndarray, hard: np.ndarray,
               desired: np.ndarray, time: np.ndarray, side: np.ndarray,
               follow_until: np.ndarray, yield_until: np.ndarray, turned_back: np.ndarray,
               follow_tangent: np.ndarray, dead_end: np.ndarray, dead_ends: np.ndarray,
               stuck: np.ndarray, blocked: np.ndarray, squeezing: np.ndarray,
               min_gap: np.ndarray,
               params: tuple, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``ObstacleAvoidance.safe_velocity`` after its constraints, robot by robot: the safe
    velocity of robot ``idx[i]`` (its points ``directions[i]`` ... ``hard[i]``, its
    desired velocity and clock ``time[i]``, its body radius ``radius[i]``) into
    ``out[i]``, its following and yielding state (the arrays over all robots) updated in
    place. The same operations as the numpy layer's (module docstring); ``params`` the
    configuration (see ``ObstacleAvoidance``)."""
    (stop_gap, tight_gap, creep_speed, share, beside_cosine, passage_gap, a_tau, a_tau2,
     two_a, retreat_gain, blocked_ratio, follow_range, follow_hold, default_side, yield_range,
     follow_speed_max, yield_hold, turn_back_after) = params
    n, m = gaps.shape
    comfort = np.empty(m)
    scratch = np.empty(m)  # the tight limits of one projection
    measured = np.empty(m)
    intrusion = np.empty(m)
    ahead_gaps = np.empty(m)
    nb_gaps = np.empty(m)
    xs = np.empty(m + 5)
    ys = np.empty(m + 5)
    nx = np.empty(m + 5)
    ny = np.empty(m + 5)
    for i in range(n):
        r = idx[i]
        rad = radius[i]
        t = time[i]
        u, g = directions[i], gaps[i]
        inf_, nbr, hrd = inferred[i], neighbour[i], hard[i]
        dx, dy = desired[i, 0], desired[i, 1]
        speed = math.sqrt(dx * dx + dy * dy)
        norm = _maximum(speed, 1e-9)
        ux, uy = dx / norm, dy / norm
        _level_limits(u, g, inf_, nbr, hrd, False, 0.0, 0.0, rad, stop_gap, tight_gap, creep_speed,
                      share, beside_cosine, a_tau, a_tau2, two_a, comfort)
        # backing off what is measured inside the gap kept (not inferred corners)
        for k in range(m):
            measured[k] = np.inf if (inf_[k] or nbr[k]) else (0.0 if hrd[k] else g[k])
        rx, ry = _retreat(u, measured, stop_gap, retreat_gain, intrusion)
        vx, vy = _project_one(dx + rx, dy + ry, u, comfort, xs, ys, nx, ny)
        moving = speed > 1e-3
        progress = vx * ux + vy * uy
        # the tight level where keeping stop_gap makes no progress in a passage (each
        # projection is computed only where the numpy layer's result would be used)
        squeeze = False
        if (moving and progress < blocked_ratio * speed
                and _in_passage(u, g, inf_, ux, uy, beside_cosine, passage_gap)):
            _level_limits(u, g, inf_, nbr, hrd, True, ux, uy, rad, stop_gap, tight_gap,
                          creep_speed, share, beside_cosine, a_tau, a_tau2, two_a, scratch)
            rx, ry = _retreat(u, measured, tight_gap, retreat_gain, intrusion)
            tx, ty = _project_one(dx + rx, dy + ry, u, scratch, xs, ys, nx, ny)
            progress_tight = tx * ux + ty * uy
            if progress_tight > progress + 0.05 * speed:
                squeeze = True
                vx, vy, progress = tx, ty, progress_tight

        nearest = _argmin(g)
        gap = g[nearest]
        block = moving and progress < blocked_ratio * speed and gap < follow_range
        # a new blocked episode picks the side that turns toward the desired direction, round
        # the nearest obstacle ahead
        for k in range(m):
            ahead_gaps[k] = g[k] if u[k, 0] * ux + u[k, 1] * uy > 0.0 else np.inf
        blocking = _argmin(ahead_gaps)
        if not u[blocking, 0] * ux + u[blocking, 1] * uy > 0.0:
            blocking = nearest
        lean = -u[blocking, 1] * ux + u[blocking, 0] * uy
        starting = t > follow_until[r]
        if block and starting:
            if abs(lean) > 0.2:
                side[r] = 1.0 if lean > 0.0 else (-1.0 if lean < 0.0 else lean)
            else:
                side[r] = default_side
        if block:
            follow_until[r] = t + follow_hold
        following = t <= follow_until[r] and gap < follow_range
        wx, wy = u[nearest, 0], u[nearest, 1]
        ax_, ay_ = side[r] * -wy, side[r] * wx  # the tangent
        # the way along the boundary is kept: where the nearest point jumps to an obstacle on
        # the robot's other side (a slot or a corridor: two faces at about the same gap), the
        # tangent would reverse, so the side does (the robot goes on the way it went)
        if (following and not (block and starting)
                and ax_ * follow_tangent[r, 0] + ay_ * follow_tangent[r, 1] < -0.5):
            side[r] = -side[r]
            ax_, ay_ = -ax_, -ay_

        # the nearest neighbour, and whether it is in the way this robot wants to go
        for k in range(m):
            nb_gaps[k] = g[k] if nbr[k] else np.inf
        nb = _argmin(nb_gaps)
        ox, oy = u[nb, 0], u[nb, 1]
        in_the_way = nb_gaps[nb] < yield_range and ox * ux + oy * uy > 0.3
        # round an obstacle no faster than the robot could stop short of the nearest point;
        # keeping stop_gap where that leaves a way, closely (the tight level) where not
        fs = _minimum(_maximum(_braking(_maximum(gap - tight_gap, 0.0), a_tau, a_tau2, two_a),
                               0.05), follow_speed_max)
        end = False
        if following:
            fx, fy = vx + fs * ax_, vy + fs * ay_
            vx, vy = _project_one(fx, fy, u, comfort, xs, ys, nx, ny)
            passage_tangent = _in_passage(u, g, inf_, ax_, ay_, beside_cosine, passage_gap)
            if not (math.sqrt(vx * vx + vy * vy) >= 0.25 * speed or not passage_tangent):
                _level_limits(u, g, inf_, nbr, hrd, True, ax_, ay_, rad, stop_gap, tight_gap,
                              creep_speed, share, beside_cosine, a_tau, a_tau2, two_a, scratch)
                vx, vy = _project_one(fx, fy, u, scratch, xs, ys, nx, ny)
            # the boundary runs into a dead end (a concave corner): follow it the other way,
            # at most once every turn_back_after seconds
            end = math.sqrt(vx * vx + vy * vy) < 0.25 * _minimum(speed, fs)
            # in the open the first dead end of a side is taken for a convex corner come too
            # close: the robot backs off the boundary, still rounding it, and follows on; a
            # second dead end turns it back
            dead_ends[r] = dead_ends[r] + (end and not dead_end[r])
            if end and not passage_tangent and dead_ends[r] <= 1:
                vx, vy = _project_one(fs * (0.5 * ax_ - wx), fs * (0.5 * ay_ - wy), u,
                                      comfort, xs, ys, nx, ny)
            elif end and t - turned_back[r] > turn_back_after:
                side[r] = -side[r]
                turned_back[r] = t
                dead_ends[r] = 0
                ax_, ay_ = -ax_, -ay_
            follow_tangent[r, 0], follow_tangent[r, 1] = ax_, ay_
        else:
            dead_ends[r] = 0
            follow_tangent[r, 0], follow_tangent[r, 1] = 0.0, 0.0
        dead_end[r] = end
        # head-on in a passage where going round is blocked too: the tie-break picks the one
        # that yields; it backs away and to its right
        gives_way = ox > 0.0 if abs(ox) >= abs(oy) else oy > 0.0
        if in_the_way and ((end and gives_way and moving
                            and _in_passage(u, g, inf_, ux, uy, beside_cosine, passage_gap))
                           or t <= yield_until[r]):
            yield_until[r] = t + yield_hold
        if t <= yield_until[r]:
            bx, by = -ox + 0.5 * oy, -oy + 0.5 * -ox
            length = math.sqrt(bx * bx + by * by)
            bx, by = bx / length, by / length
            qx, qy = follow_speed_max * bx, follow_speed_max * by
            yx, yy = _project_one(qx, qy, u, comfort, xs, ys, nx, ny)
            if not (math.sqrt(yx * yx + yy * yy) >= 0.25 * follow_speed_max
                    or not _in_passage(u, g, inf_, bx, by, beside_cosine, passage_gap)):
                _level_limits(u, g, inf_, nbr, hrd, True, bx, by, rad, stop_gap, tight_gap,
                              creep_speed, share, beside_cosine, a_tau, a_tau2, two_a, scratch)
                yx, yy = _project_one(qx, qy, u, scratch, xs, ys, nx, ny)
            # a robot that cannot back off (cornered) makes no room by yielding: it does not
            # yield, and moves as it would have (else both would stand for good)
            if math.sqrt(yx * yx + yy * yy) >= 0.25 * follow_speed_max:
                vx, vy = yx, yy
            else:
                yield_until[r] = -np.inf
        stuck[r] = moving and math.sqrt(vx * vx + vy * vy) < 0.25 * speed and gap < follow_range
        blocked[r] = block
        squeezing[r] = squeeze
        min_gap[r] = gap
        out[i, 0], out[i, 1] = vx, vy
