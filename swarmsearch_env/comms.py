"""Information sharing in the swarm: personal bests, the swarm or neighbourhood best.

The paper's robots report to an "evaluation center" that keeps the swarm best
and tells it to every robot; for large swarms it proposes a neighbourhood mode
in which a robot only learns the bests of robots within communication range
(eq. 28, x_nhood). Both are modelled here with independent packet loss per
message (globally, and per robot for link faults) and a fixed delay, vectorised over
robots and, for the batched env, over arenas: every array has the leading
``batch_shape`` (``()`` for one arena, ``(A,)`` for A arenas, each with its own
evaluation centre). Fitness is minimised.

What the centre does with the bests of a robot that stops reporting (dropped, or
its radio down) is ``CommsSpec.failed_bests``: "keep" holds the record of every
report ever received (a failed robot's best stays the swarm best until beaten);
"forget" keeps a table of each robot's last report and broadcasts the best of those
heard within ``forget_after`` s; "drop" the best of those heard in this step, so the
swarm is the robots that report (the paper's "only three robots remain as particle
swarm", Sec. 4.2). Under "forget" and "drop" the broadcast can get worse, and a robot
takes what it is told (it still knows its own best); with packet loss, "drop" also
forgets a robot for the steps its report is lost.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numba import njit

from .cells import BRUTE_FORCE_MAX, bin_points, box_pad, cell_of
from .scenario import CommsSpec


class Comms:
    """Personal bests and what each robot has been told of the others' bests."""

    def __init__(self, spec: CommsSpec, n_robots: int, batch_shape: tuple[int, ...] = (),
                 control_dt: float = 0.1) -> None:
        self.spec = spec
        # control steps a report counts for after it arrived ("drop": the step it arrived)
        self._fresh_steps = {"keep": -1, "drop": 0,
                             "forget": math.ceil(spec.forget_after / control_dt - 1e-9)
                             }[spec.failed_bests]
        self.n = n_robots
        self.batch_shape = tuple(batch_shape)
        shape = self.batch_shape + (n_robots,)
        self.self_best_position = np.zeros(shape + (2,))
        self.self_best_value = np.full(shape, np.inf)
        self.known_best_position = np.zeros(shape + (2,))  # swarm or neighbourhood best, as told
        self.known_best_value = np.full(shape, np.inf)
        self.centre_best_position = np.zeros(self.batch_shape + (2,))  # the centre's record
        self.centre_best_value = np.full(self.batch_shape, np.inf)
        # the centre's table of each robot's last report ("forget", "drop"); age in steps
        self.report_value = np.full(shape, np.inf)
        self.report_position = np.zeros(shape + (2,))
        self.report_age = np.full(shape, np.iinfo(np.int64).max // 2, dtype=np.int64)
        self.sent = np.zeros(self.batch_shape, dtype=np.int64)  # per arena
        self.lost = np.zeros(self.batch_shape, dtype=np.int64)
        self._queue: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._link_loss: np.ndarray | None = None
        self._sharing: np.ndarray | None = None

    @property
    def messages_sent(self) -> int:
        """Messages sent in the episode (all arenas together)."""
        return int(self.sent.sum())

    @property
    def messages_lost(self) -> int:
        """Messages lost in the episode (all arenas together)."""
        return int(self.lost.sum())

    def reset(self, positions: np.ndarray, fitness: np.ndarray, linked: np.ndarray,
              rng: np.random.Generator, link_loss: np.ndarray | None = None,
              arenas: np.ndarray | None = None) -> None:
        """Start of an episode: each robot's first reading is its personal best.

        ``arenas`` (batch_shape bool) restarts only those arenas; the others keep their
        state (the batched env resets arenas one by one). Arrays are all the arenas'.
        """
        where = np.ones(self.batch_shape, bool) if arenas is None else np.asarray(arenas, bool)
        rows = where[..., None]
        fitness = fitness.astype(float)
        self.self_best_position = np.where(rows[..., None], positions, self.self_best_position)
        self.self_best_value = np.where(rows, fitness, self.self_best_value)
        self.known_best_position = np.where(rows[..., None], positions, self.known_best_position)
        self.known_best_value = np.where(rows, fitness, self.known_best_value)
        self.centre_best_position = np.where(where[..., None], 0.0, self.centre_best_position)
        self.centre_best_value = np.where(where, np.inf, self.centre_best_value)
        self.report_value = np.where(rows, np.inf, self.report_value)
        self.report_age = np.where(rows, np.iinfo(np.int64).max // 2, self.report_age)
        self.sent = np.where(where, 0, self.sent)
        self.lost = np.where(where, 0, self.lost)
        for value, _position, _linked in self._queue:  # nothing in flight survives a restart
            np.copyto(value, np.inf, where=rows)
        if arenas is None or where.all():
            # the queue holds delay_steps messages in flight, from the start: the first
            # report is heard delay_steps steps after the reset
            self._queue.clear()
            for _ in range(self.spec.delay_steps):
                self._queue.append(self._nothing())
        self.update(positions, fitness, linked, rng, link_loss, arenas=where)

    def _nothing(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A message slot that carries nothing to anyone."""
        shape = self.batch_shape + (self.n,)
        return np.full(shape, np.inf), np.zeros(shape + (2,)), np.zeros(shape, bool)

    def _delivered(self, shape: tuple[int, ...], rng: np.random.Generator,
                   link_loss: np.ndarray | None = None) -> np.ndarray:
        """Which of a batch of messages arrive (independent loss per message).

        ``link_loss`` (broadcastable to ``shape``) is the extra loss on each
        message's own links (a comm_loss fault with ``packet_loss``).
        """
        loss: float | np.ndarray = self.spec.packet_loss
        if link_loss is not None:
            loss = loss + (1.0 - loss) * link_loss  # exactly the global loss where no link fault
        elif loss <= 0.0:
            return np.ones(shape, dtype=bool)
        arrived = rng.random(shape) >= loss
        return arrived

    def update(self, positions: np.ndarray, fitness: np.ndarray, linked: np.ndarray,
               rng: np.random.Generator, link_loss: np.ndarray | None = None,
               arenas: np.ndarray | None = None) -> None:
        """One control step of sharing.

        ``positions`` (..., N, 2) and ``fitness`` (..., N) are each robot's own
        reading; ``linked`` (..., N) is False for robots whose radio is down
        (they keep their own bests but neither send nor receive); ``link_loss``
        (..., N) is each robot's own packet loss probability on top of the
        global one. ``arenas`` (batch_shape bool): only those arenas share.
        """
        self._link_loss = link_loss if link_loss is not None and link_loss.any() else None
        self._sharing = None if arenas is None else np.asarray(arenas, bool)[..., None]
        if arenas is not None:
            linked = linked & np.asarray(arenas, bool)[..., None]  # the others neither send
        better = fitness < self.self_best_value  # personal best needs no radio
        if arenas is not None:
            better &= np.asarray(arenas, bool)[..., None]
        self.self_best_value = np.where(better, fitness, self.self_best_value)
        self.self_best_position = np.where(better[..., None], positions, self.self_best_position)

        if self.spec.mode == "swarm":
            told_value, told_position = self._via_centre(linked, rng)
        else:
            told_value, told_position = self._via_neighbours(positions, linked, rng)

        if arenas is None or np.all(arenas):
            self._queue.append((told_value, told_position, linked.copy()))
            value, position, was_linked = self._queue.popleft()
        elif self._queue:
            # some arenas restart while the others are mid-episode: the others' messages
            # stay where they are; the restarted ones' first report takes the newest slot
            rows = np.asarray(arenas, bool)[..., None]
            newest_value, newest_position, newest_linked = self._queue[-1]
            np.copyto(newest_value, told_value, where=rows)
            np.copyto(newest_position, told_position, where=rows[..., None])
            np.copyto(newest_linked, linked, where=rows)
            return
        else:  # no delay: heard at once (the other arenas send nothing now)
            value, position, was_linked = told_value, told_position, linked
        if self._fresh_steps < 0:  # "keep": the broadcast only improves; take a better one
            take = was_linked & (value < self.known_best_value)
        else:  # the broadcast may get worse (a robot forgotten): take what arrived
            take = was_linked & np.isfinite(value)
        self.known_best_value = np.where(take, value, self.known_best_value)
        self.known_best_position = np.where(take[..., None], position, self.known_best_position)
        # a robot always knows at least its own best
        own = self.self_best_value < self.known_best_value
        self.known_best_value = np.where(own, self.self_best_value, self.known_best_value)
        self.known_best_position = np.where(
            own[..., None], self.self_best_position, self.known_best_position
        )

    def _via_centre(self, linked: np.ndarray, rng: np.random.Generator) -> tuple[
        np.ndarray, np.ndarray
    ]:
        """Robots report personal bests to the evaluation centre, which broadcasts its best."""
        n_linked = linked.sum(axis=-1)
        up = linked & self._delivered(linked.shape, rng, self._link_loss)
        self.sent += n_linked
        self.lost += n_linked - up.sum(axis=-1)
        if self._fresh_steps < 0:  # "keep": the record of every report received
            values = np.where(up, self.self_best_value, np.inf)
            k = np.argmin(values, axis=-1)[..., None]
            best = np.take_along_axis(values, k, axis=-1)[..., 0]
            better = best < self.centre_best_value  # no report arrived: inf, never better
            best_position = np.take_along_axis(self.self_best_position, k[..., None],
                                               axis=-2)[..., 0, :]
            self.centre_best_value = np.where(better, best, self.centre_best_value)
            self.centre_best_position = np.where(better[..., None], best_position,
                                                 self.centre_best_position)
        else:  # the best of the robots heard within the last _fresh_steps steps
            self.report_value = np.where(up, self.self_best_value, self.report_value)
            self.report_position = np.where(up[..., None], self.self_best_position,
                                            self.report_position)
            older = self.report_age + 1
            if self._sharing is not None:  # arenas that do not share now: their clocks wait
                older = np.where(self._sharing, older, self.report_age)
            self.report_age = np.where(up, 0, older)
            values = np.where(self.report_age <= self._fresh_steps, self.report_value, np.inf)
            k = np.argmin(values, axis=-1)[..., None]
            self.centre_best_value = np.take_along_axis(values, k, axis=-1)[..., 0]
            self.centre_best_position = np.take_along_axis(self.report_position, k[..., None],
                                                           axis=-2)[..., 0, :]
        down = linked & self._delivered(linked.shape, rng, self._link_loss)
        self.sent += n_linked
        self.lost += n_linked - down.sum(axis=-1)
        value = np.where(down, self.centre_best_value[..., None], np.inf)
        position = np.broadcast_to(self.centre_best_position[..., None, :],
                                   linked.shape + (2,)).copy()
        return value, position

    def _via_neighbours(self, positions: np.ndarray, linked: np.ndarray,
                        rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Each robot hears the personal bests of linked robots within range."""
        diff = positions[..., :, None, :] - positions[..., None, :, :]
        distance = np.sqrt(np.einsum("...k,...k->...", diff, diff))
        link = (distance <= self.spec.comm_range) & linked[..., :, None] & linked[..., None, :]
        link &= ~np.eye(self.n, dtype=bool)
        n_links = link.sum(axis=(-2, -1))
        pair_loss = None
        if self._link_loss is not None:  # a message crosses the sender's and the receiver's link
            li = self._link_loss
            pair_loss = (li[..., :, None] + li[..., None, :]
                         - li[..., :, None] * li[..., None, :])
        arrived = link & self._delivered(link.shape, rng, pair_loss)
        self.sent += n_links
        self.lost += n_links - arrived.sum(axis=(-2, -1))
        heard = np.where(arrived, self.self_best_value[..., None, :], np.inf)  # [recv, sender]
        k = np.argmin(heard, axis=-1)[..., None]
        value = np.take_along_axis(heard, k, axis=-1)[..., 0]
        position = np.take_along_axis(self.self_best_position, k, axis=-2)
        return value, position


def nearest_neighbours(
    positions: np.ndarray,
    velocities: np.ndarray,
    present: np.ndarray,
    k: int,
    comm_range: float,
) -> np.ndarray:
    """(..., N, k, 5) for each robot: the k nearest present robots within range.

    Each entry is (dx, dy, dvx, dvy, valid) relative to the robot, in the arena
    frame, nearest first (equal distances: lower index first); unused entries
    are zero with valid = 0. Leading dimensions (arenas) are kept apart: a robot
    only sees its own arena's. Compiled with numba; ``nearest_neighbours_numpy`` in
    tests/reference.py is the reference.
    """
    n = positions.shape[-2]
    batch = positions.shape[:-2]
    out = np.zeros(batch + (n, k, 5))
    if k == 0 or n < 2:
        return out
    _nearest_kernel(np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, n, 2),
                    np.ascontiguousarray(velocities, dtype=np.float64).reshape(-1, n, 2),
                    np.ascontiguousarray(present, dtype=np.bool_).reshape(-1, n),
                    float(comm_range), out.reshape(-1, n, k, 5))
    return out


def _nearest(positions, velocities, present, comm_range, out):  # pragma: no cover - compiled
    """The k nearest present robots within range of every robot of every arena, into ``out``.

    Arenas of more than ``BRUTE_FORCE_MAX`` robots are binned into a grid (``cells``) and
    searched ring of cells by ring outwards from each robot's cell, until the rings searched
    hold every robot that could be nearer than the k-th found (or within range): O(N k) per
    arena for spread robots rather than O(N^2). The result is the pair-by-pair search's
    (``_nearest_all_pairs``, run for the small arenas) bit for bit: the same distances,
    computed alike, ordered by (distance, index).
    """
    n_arenas, n = positions.shape[0], positions.shape[1]
    m_max = min(out.shape[2], n - 1)
    if m_max <= 0:
        return
    distance = np.empty(n)
    if n <= BRUTE_FORCE_MAX:  # small arenas: no grid to build
        for a in range(n_arenas):
            _nearest_all_pairs(positions, velocities, present, comm_range, out, a, distance)
        return
    use = np.empty(n, np.bool_)
    items = np.empty(n, np.int64)
    start = np.empty(n // 2 + 2, np.int64)  # room for n // 2 + 1 cells
    near_d = np.empty(m_max)  # the nearest found so far, by (distance, index)
    near_j = np.empty(m_max, np.int64)
    for a in range(n_arenas):
        n_use = 0
        for j in range(n):
            use[j] = (present[a, j] and math.isfinite(positions[a, j, 0])
                      and math.isfinite(positions[a, j, 1]))  # the others are never neighbours
            n_use += use[j]
        x0 = y0 = inv = 0.0
        nx = ny = 0
        if n_use > 0 and comm_range >= 0.0:  # else NaN range or nobody to find: pair by pair
            # about two robots a cell over the robots' bounding box
            x0, y0, inv, nx, ny = bin_points(positions[a], use, 0.0, n_use // 2 + 1, items,
                                             start)
        if nx == 0:
            _nearest_all_pairs(positions, velocities, present, comm_range, out, a, distance)
            continue
        for i in range(n):
            xi = positions[a, i, 0]
            yi = positions[a, i, 1]
            if not (math.isfinite(xi) and math.isfinite(yi)):
                continue  # all its distances are NaN or inf: no neighbours
            ci = cell_of(xi, x0, inv, nx)
            cj = cell_of(yi, y0, inv, ny)
            count = 0
            r = 0
            while True:
                # ring r: the cells at Chebyshev distance r from (ci, cj), grid row by grid row;
                # its first and last rows in full (one run of items), the others' end cells
                for cy in range(max(cj - r, 0), min(cj + r, ny - 1) + 1):
                    row = cy * nx
                    if cy == cj - r or cy == cj + r:
                        lo = row + max(ci - r, 0)
                        hi = row + min(ci + r, nx - 1)
                        runs = ((lo, hi), (0, -1))
                    else:  # (0, -1): no cells
                        left = (row + ci - r, row + ci - r) if ci - r >= 0 else (0, -1)
                        right = (row + ci + r, row + ci + r) if ci + r < nx else (0, -1)
                        runs = (left, right)
                    for first, last in runs:
                        for s in range(start[first], start[last + 1]):
                            j = items[s]
                            if j == i:
                                continue
                            dx = positions[a, j, 0] - xi
                            dy = positions[a, j, 1] - yi
                            d = math.sqrt(dx * dx + dy * dy)
                            if not (d <= comm_range and d < math.inf):
                                continue
                            # insertion into the nearest found, ordered by (distance, index)
                            p = count if count < m_max else m_max - 1
                            if count == m_max and not (d < near_d[p] or (d == near_d[p]
                                                                         and j < near_j[p])):
                                continue
                            while p > 0 and (d < near_d[p - 1] or (d == near_d[p - 1]
                                                                   and j < near_j[p - 1])):
                                near_d[p] = near_d[p - 1]
                                near_j[p] = near_j[p - 1]
                                p -= 1
                            near_d[p] = d
                            near_j[p] = j
                            count = min(count + 1, m_max)
                if ci - r <= 0 and ci + r >= nx - 1 and cj - r <= 0 and cj + r >= ny - 1:
                    break  # the whole grid searched
                # done when every robot within the k-th distance found (or the range) is in
                # the rings searched: the cells of that box around the robot
                bound = comm_range
                if count == m_max:
                    bound = min(bound, near_d[m_max - 1])
                if bound < math.inf:
                    half = box_pad(xi, yi, bound)
                    if (cell_of(xi - half, x0, inv, nx) >= ci - r
                            and cell_of(xi + half, x0, inv, nx) <= ci + r
                            and cell_of(yi - half, y0, inv, ny) >= cj - r
                            and cell_of(yi + half, y0, inv, ny) <= cj + r):
                        break
                r += 1
            for m in range(count):
                best = near_j[m]
                out[a, i, m, 0] = positions[a, best, 0] - positions[a, i, 0]
                out[a, i, m, 1] = positions[a, best, 1] - positions[a, i, 1]
                out[a, i, m, 2] = velocities[a, best, 0] - velocities[a, i, 0]
                out[a, i, m, 3] = velocities[a, best, 1] - velocities[a, i, 1]
                out[a, i, m, 4] = 1.0


def _nearest_all_pairs(positions, velocities, present, comm_range, out, a,
                       distance):  # pragma: no cover - compiled
    """``_nearest`` for arena ``a`` pair by pair (``distance``: an (N,) work buffer)."""
    n = positions.shape[1]
    k = out.shape[2]
    for i in range(n):
        for j in range(n):
            dx = positions[a, j, 0] - positions[a, i, 0]
            dy = positions[a, j, 1] - positions[a, i, 1]
            d = math.sqrt(dx * dx + dy * dy)
            usable = j != i and present[a, j] and d <= comm_range
            distance[j] = d if usable else math.inf
        for m in range(min(k, n - 1)):  # selection: the m-th nearest, ties by index
            best = -1
            for j in range(n):
                if distance[j] < math.inf and (best < 0 or distance[j] < distance[best]):
                    best = j
            if best < 0:
                break
            distance[best] = math.inf
            out[a, i, m, 0] = positions[a, best, 0] - positions[a, i, 0]
            out[a, i, m, 1] = positions[a, best, 1] - positions[a, i, 1]
            out[a, i, m, 2] = velocities[a, best, 0] - velocities[a, i, 0]
            out[a, i, m, 3] = velocities[a, best, 1] - velocities[a, i, 1]
            out[a, i, m, 4] = 1.0


_nearest_all_pairs = njit(cache=True, nogil=True)(_nearest_all_pairs)
_nearest_kernel = njit(cache=True, nogil=True)(_nearest)
