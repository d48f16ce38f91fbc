"""Procedurally generated trap layouts: the seeded scenario families "traps" and "traps-heldout".

The hand-made "hard" suite (``scenarios/hard-*.yaml``) shows the structures that defeat greedy
descent of the fitness: a target behind a wall, in a pocket, a U-trap or a room, past a
corridor or staggered walls, or in clutter. :func:`trap_layout` draws such layouts from a seed,
so that policies can be trained on many of them ("traps") and measured on layouts of sizes and
combinations they never saw ("traps-heldout").

Each layout draws one structure kind, uniformly (:data:`TRAP_KINDS`; "traps-heldout" also the
two-structure combinations of :data:`HELDOUT_COMBOS`), and builds it of thin walls (Box
obstacles) in a local frame in which the robots are on the -y side and the target on the +y
side, behind the structure. The frame is rotated by a random angle (and mirrored with
probability 1/2) and placed in the arena; walls that cross the arena (corridor, staggered,
room+wall) are clipped to the arena walls, so the only ways past them are their openings.
Both families add 0-2 random boxes elsewhere, at least 0.45 m from the walls, the structure
and each other (so they never close a passage) and 0.6 m from the target. The robots start on
the robots' side of the structure, clear of everything and at least 1.0 m from the target; a
layout where some robot cannot reach the target (the configuration-space flood fill of
:func:`~.scenario.reachable_robots`) is drawn again from the same generator. Same seed and
family, same scenario; "traps" draws from ``np.random.default_rng(seed)``, "traps-heldout" from
``np.random.default_rng([seed, 2])``, so that the two families' seeds are not correlated.

Parameters (m; ``a-b`` is drawn uniformly, ``|`` joins two bands, drawn in proportion to their
widths)::

    parameter                             traps          traps-heldout
    wall thickness                        0.06-0.10      0.06-0.10 (shared)
    pocket width (side-wall axes)         1.0-1.6        0.8-1.0 | 1.6-1.9
    pocket depth (longer side wall)       0.6-0.9        0.9-1.1
    pocket back (target to back wall)     0.38-0.5       0.38-0.5 (shared)
    u-trap width (arm axes)               1.4-2.0        1.0-1.4 | 2.0-2.2
    u-trap depth (arms)                   0.5-0.8        0.3-0.5
    u-trap back (target to closed end)    0.38-0.6       0.38-0.6 (shared)
    room width (inside)                   1.0-1.4        0.7-1.0 | 1.4-1.7
    room depth (inside)                   0.7-1.0        0.6-0.7 | 1.0-1.2
    room door (clear)                     0.5-0.65       0.42-0.5
    corridor width (clear)                0.45-0.8       0.40-0.45 | 0.8-1.0
    corridor length                       0.6-1.2        0.35-0.6 | 1.2-1.4
    staggered gap (clear, each wall)      0.55-0.75      0.45-0.55 | 0.75-0.9
    staggered lane (clear)                0.6-0.85       0.5-0.6 | 0.85-1.0
    clutter post side                     0.12-0.2       0.2-0.28
    clutter gap (clear, between posts)    0.45-0.65      0.42-0.45 | 0.65-0.75
    clutter depth (in front of target)    0.6-0.9        0.45-0.6 | 0.9-1.1
    room+wall room width x depth          -              0.7-1.0 x 0.6-0.7
    room+wall lane (wall to room)         -              0.45-0.6
    extra box side                        0.15-0.3       0.3-0.4
    extra boxes                           0-2            0-2 (shared)
    structures per layout                 1              1 or 2 (combinations, 1/3 of them)
    rotation; mirrored                    0-360 deg; 1/2 (shared)

The kinds: "pocket", a U of walls around the target that opens away from the robots (the
straight approach ends at its back wall; its side walls differ in length); "u-trap", a U
whose mouth faces the robots, the target behind its closed end; "room", a closed room with one
door in the wall facing away from the robots; "corridor", a wall across the arena whose only
opening is a corridor, the target beside the corridor and above the wall; "staggered", two
walls across the arena with gaps at opposite ends (each gap measured square to the arena wall
that its wall runs into), the target above the second wall, away from its gap; "clutter",
square posts in a staggered grid (rows one pitch apart, every other shifted by half a pitch,
so that no gap is narrower than the clutter gap) filling the arena from ``depth`` in front of
the target to the walls behind it. The combinations, family "traps-heldout" only:
"u-trap+clutter" and "corridor+clutter" (posts, with the clutter parameters, around the
target behind the U or beyond the corridor's wall, a clutter gap from every wall) and
"room+wall" (a small room behind a wall across the arena with a staggered gap at one end).
Compact structures (pocket, U, room) keep a 0.45 m strip free of the arena walls above them
and beside them on one side, so that no arena wall closes the way in.

The field (``field``, one of LAYOUT_FIELDS) is drawn as :func:`~.scenario.random_layout` draws
it, from a generator of its own: the obstacles, target and robots of a seed are the same for
every field.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from dataclasses import field as _field

import numpy as np

from .scenario import (
    _CLEARANCE,
    LAYOUT_FIELDS,
    Arena,
    Box,
    FieldSpec,
    RobotSpec,
    Scenario,
    ScenarioError,
    _check_choice,
    _check_positive,
    _closer_than,
    _error,
    _layout_field,
    _place_robots,
    _points_polygon_distance,
    _reachable,
    _validate,
    _wrap_angle,
)

__all__ = [
    "HELDOUT_COMBOS",
    "SHARED_PARAMS",
    "TRAP_FAMILIES",
    "TRAP_KINDS",
    "TrapInfo",
    "trap_layout",
    "trap_layout_info",
]

TRAP_FAMILIES = ("traps", "traps-heldout")
TRAP_KINDS = ("pocket", "u-trap", "room", "corridor", "staggered", "clutter")
# two structures in one layout: family "traps-heldout" only
HELDOUT_COMBOS = ("u-trap+clutter", "corridor+clutter", "room+wall")

Band = tuple[float, float]
Rect = tuple[float, float, float, float]  # local frame, axis-aligned: x0, y0, x1, y1

# the parameter ranges of the families (see the table above): bands (lo, hi), m
_TRAIN: dict[str, tuple[Band, ...]] = {
    "thickness": ((0.06, 0.10),),
    "pocket.width": ((1.0, 1.6),),
    "pocket.depth": ((0.6, 0.9),),
    "pocket.back": ((0.38, 0.5),),
    "u-trap.width": ((1.4, 2.0),),
    "u-trap.depth": ((0.5, 0.8),),
    "u-trap.back": ((0.38, 0.6),),
    "room.width": ((1.0, 1.4),),
    "room.depth": ((0.7, 1.0),),
    "room.door": ((0.5, 0.65),),
    "corridor.width": ((0.45, 0.8),),
    "corridor.length": ((0.6, 1.2),),
    "staggered.gap": ((0.55, 0.75),),
    "staggered.lane": ((0.6, 0.85),),
    "clutter.side": ((0.12, 0.2),),
    "clutter.gap": ((0.45, 0.65),),
    "clutter.depth": ((0.6, 0.9),),
    "extra.side": ((0.15, 0.3),),
}
_HELDOUT: dict[str, tuple[Band, ...]] = {
    "thickness": ((0.06, 0.10),),
    "pocket.width": ((0.8, 1.0), (1.6, 1.9)),
    "pocket.depth": ((0.9, 1.1),),
    "pocket.back": ((0.38, 0.5),),
    "u-trap.width": ((1.0, 1.4), (2.0, 2.2)),
    "u-trap.depth": ((0.3, 0.5),),
    "u-trap.back": ((0.38, 0.6),),
    "room.width": ((0.7, 1.0), (1.4, 1.7)),
    "room.depth": ((0.6, 0.7), (1.0, 1.2)),
    "room.door": ((0.42, 0.5),),
    "corridor.width": ((0.40, 0.45), (0.8, 1.0)),
    "corridor.length": ((0.35, 0.6), (1.2, 1.4)),
    "staggered.gap": ((0.45, 0.55), (0.75, 0.9)),
    "staggered.lane": ((0.5, 0.6), (0.85, 1.0)),
    "clutter.side": ((0.2, 0.28),),
    "clutter.gap": ((0.42, 0.45), (0.65, 0.75)),
    "clutter.depth": ((0.45, 0.6), (0.9, 1.1)),
    "extra.side": ((0.3, 0.4),),
    # room+wall: a small room behind a wall (the wall's gap: staggered.gap)
    "room+wall.width": ((0.7, 1.0),),
    "room+wall.depth": ((0.6, 0.7),),
    "room+wall.lane": ((0.45, 0.6),),
}
_RANGES = {"traps": _TRAIN, "traps-heldout": _HELDOUT}
# parameters that both families draw from the same range
SHARED_PARAMS = ("thickness", "pocket.back", "u-trap.back")

_TARGET_CLEARANCE = 0.3  # m, target from walls and obstacles (as random_layout's)
_MIN_TARGET_DISTANCE = 1.0  # m, robots from the target
_EXTRA_GAP = 0.45  # m, extra boxes from everything: wider than a robot, so no passage closes
_EXTRA_TARGET_GAP = 0.6  # m, extra boxes from the target
_MAX_EXTRA = 2
_MARGIN = 0.001  # m, walls clipped this far inside the arena (rounding to 0.1 mm stays inside)
_MAX_ATTEMPTS = 200  # draws of one layout; most fail cheaply, before the flood fill
# the robots' side of a crossing wall: m^2 of room for the robots' centres, per robot (8
# robots fit a 2.6 m x 0.5 m band in 92 % of the draws) plus a base for the part of it near
# the target
_ROBOT_AREA = 0.17
_ROBOT_AREA_BASE = 0.4
_PASSAGE = 0.45  # m, free strips kept inside the arena beside compact structures
_MIN_POSTS = 5  # posts of a clutter layout
_FAR = 50.0  # m, "infinity" of the local frame (the robots' half-plane)


# ---------------------------------------------------------------------------------------------
# The local frame


@dataclass(frozen=True)
class _Frame:
    """Local frame -> arena: mirror x (optionally), rotate by angle, translate by origin."""

    angle: float
    mirror: bool
    origin: tuple[float, float] = (0.0, 0.0)

    def to_arena(self, p: Sequence[float] | np.ndarray) -> np.ndarray:
        """(K, 2) arena points of the local points p."""
        q = np.asarray(p, dtype=np.float64).reshape(-1, 2) * (-1.0 if self.mirror else 1.0, 1.0)
        c, s = math.cos(self.angle), math.sin(self.angle)
        return q @ np.array([[c, s], [-s, c]]) + np.asarray(self.origin)

    def normal(self) -> np.ndarray:
        """The arena direction of local +y (from the robots towards the target)."""
        return np.array([-math.sin(self.angle), math.cos(self.angle)])

    def box(self, r: Rect) -> Box:
        """The Box of the local rectangle r, rounded to 0.1 mm and 0.1 mrad."""
        x0, y0, x1, y1 = r
        c = self.to_arena(((x0 + x1) / 2, (y0 + y1) / 2))[0]
        return Box(
            (round(float(c[0]), 4), round(float(c[1]), 4)),
            (round(float(abs(x1 - x0)), 4), round(float(abs(y1 - y0)), 4)),
            round(_wrap_angle(self.angle), 4),
        )

    def half_plane(self, y: float) -> np.ndarray:
        """Counter-clockwise polygon (4, 2) of the local half-plane above y (a big square)."""
        v = self.to_arena(((-_FAR, y), (_FAR, y), (_FAR, y + _FAR), (-_FAR, y + _FAR)))
        return v[::-1].copy() if self.mirror else v


def _shift(rects: Sequence[Rect], dx: float, dy: float) -> list[Rect]:
    return [(x0 + dx, y0 + dy, x1 + dx, y1 + dy) for x0, y0, x1, y1 in rects]


def _inner_bounds(arena: Arena, margin: float) -> tuple[float, float, float, float]:
    xmin, xmax, ymin, ymax = arena.bounds()
    return xmin + margin, xmax - margin, ymin + margin, ymax - margin


def _span(frame: _Frame, arena: Arena, y: float, t: float) -> tuple[float, float] | None:
    """Local x range (a, b) of a wall of thickness t along local y that crosses the arena,
    clipped _MARGIN inside the arena walls; None if it crosses less than 1 m of it."""
    xmin, xmax, ymin, ymax = _inner_bounds(arena, _MARGIN)
    lo, hi = -math.inf, math.inf
    for off in (-t / 2, t / 2):
        p0, p1 = frame.to_arena(((0.0, y + off), (1.0, y + off)))
        d = p1 - p0
        for k, (bl, bh) in enumerate(((xmin, xmax), (ymin, ymax))):
            if abs(d[k]) < 1e-12:
                if not bl <= p0[k] <= bh:
                    return None
                continue
            x1, x2 = (bl - p0[k]) / d[k], (bh - p0[k]) / d[k]
            lo, hi = max(lo, min(x1, x2)), min(hi, max(x1, x2))
    return (lo, hi) if hi - lo >= 1.0 else None


def _wall_clearance(points: np.ndarray, arena: Arena) -> float:
    """Smallest distance of the points (K, 2) from the arena walls."""
    xmin, xmax, ymin, ymax = arena.bounds()
    x, y = points[:, 0], points[:, 1]
    return float(np.min(np.minimum(np.minimum(x - xmin, xmax - x), np.minimum(y - ymin, ymax - y))))


def _end_for_gap(
    frame: _Frame, arena: Arena, y: float, t: float, span: tuple[float, float], gap: float,
    high: bool,
) -> float | None:
    """Local x where a crossing wall (axis y, thickness t, clipped to span) must end to leave a
    clear gap (m) between its end and the arena wall it runs into at its high (or low) end;
    None if the wall is too short for that gap.

    The gap is measured square to that arena wall, so at an oblique wall the crossing wall
    ends further in than ``gap`` along itself.
    """
    xmin, xmax, ymin, ymax = arena.bounds()
    outer = span[1] if high else span[0]
    px, py = frame.to_arena((outer, y))[0]
    side = int(np.argmin([px - xmin, xmax - px, py - ymin, ymax - py]))  # the wall run into

    def clearance(x: float) -> float:
        q = frame.to_arena(((x, y - t / 2), (x, y + t / 2)))
        d = (q[:, 0] - xmin, xmax - q[:, 0], q[:, 1] - ymin, ymax - q[:, 1])[side]
        return float(d.min())

    inner = (span[0] + span[1]) / 2
    if clearance(inner) < gap:
        return None
    for _ in range(40):  # the clearance is linear along the wall's end: bisection
        mid = (inner + outer) / 2
        if clearance(mid) >= gap:
            inner = mid
        else:
            outer = mid
    return inner


# ---------------------------------------------------------------------------------------------
# Placement of the frame


def _place_compact(
    rng: np.random.Generator, arena: Arena, angle: float, mirror: bool, rects: Sequence[Rect],
    target: tuple[float, float], free: Sequence[Rect] = (),
) -> _Frame | None:
    """A frame that puts the walls (rects), the free passages around them (free: local
    rectangles kept inside the arena, so that no arena wall closes the way in) and the target
    (with _TARGET_CLEARANCE around it) inside the arena, shifted at random towards the target
    side to leave the robots room; None if they do not fit."""
    frame = _Frame(angle, mirror)
    tx, ty = target
    k = _TARGET_CLEARANCE
    pts = [(tx - k, ty - k), (tx + k, ty - k), (tx + k, ty + k), (tx - k, ty + k)]
    for x0, y0, x1, y1 in (*rects, *free):
        pts += [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    p = frame.to_arena(pts)
    xmin, xmax, ymin, ymax = _inner_bounds(arena, _MARGIN)
    lo = np.array([xmin, ymin]) - p.min(axis=0)
    hi = np.array([xmax, ymax]) - p.max(axis=0)
    if np.any(lo > hi):
        return None
    u = rng.uniform(lo, hi)
    far = np.where(frame.normal() >= 0, hi, lo)  # the corner furthest towards the target side
    o = u + rng.uniform(0.2, 0.9) * (far - u)
    return replace(frame, origin=(float(o[0]), float(o[1])))


def _clip_area(poly: np.ndarray, n: np.ndarray, s: float) -> float:
    """Area of the part of the convex polygon (K, 2) where p . n <= s (Sutherland-Hodgman)."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        da, db = a @ n - s, b @ n - s
        if da <= 0:
            out.append(a)
        if da * db < 0:
            out.append(a + (b - a) * da / (da - db))
    if len(out) < 3:
        return 0.0
    v = np.array(out)
    return 0.5 * abs(float(np.dot(v[:, 0], np.roll(v[:, 1], -1))
                           - np.dot(v[:, 1], np.roll(v[:, 0], -1))))


def _robot_area(n_robots: int) -> float:
    """m^2 of room that the centres of n_robots robots need on the robots' side."""
    return _ROBOT_AREA * n_robots + _ROBOT_AREA_BASE


def _centre_room(arena: Arena, radius: float) -> np.ndarray:
    """(4, 2) counter-clockwise: the rectangle of the arena where robot centres can be."""
    xmin, xmax, ymin, ymax = _inner_bounds(arena, radius + _CLEARANCE)
    return np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])


def _place_spanning(
    rng: np.random.Generator, arena: Arena, angle: float, mirror: bool, t: float,
    beyond: float, n_robots: int, radius: float, spread: float = 1.0,
) -> _Frame | None:
    """A frame whose local line y = 0 (the first crossing wall) leaves the robots room on its
    -y side for n_robots and ``beyond`` (m) of arena on its +y side; None if it cannot. The
    line is drawn in the first ``spread`` of the range that fits, from the robots' side."""
    frame = _Frame(angle, mirror)
    n = frame.normal()
    h = (arena.width * abs(n[0]) + arena.height * abs(n[1])) / 2  # arena half-extent along n
    m = radius + _CLEARANCE
    room = _centre_room(arena, radius)
    need = _robot_area(n_robots)
    lo, hi = -h, h
    if _clip_area(room, n, hi - t / 2 - m) < need:
        return None
    for _ in range(30):  # smallest offset s with room for the robots below the wall
        mid = (lo + hi) / 2
        if _clip_area(room, n, mid - t / 2 - m) >= need:
            hi = mid
        else:
            lo = mid
    s_max = h - beyond
    if hi > s_max:
        return None
    s = float(hi + rng.uniform(0.0, spread) * (s_max - hi))
    return replace(frame, origin=(float(s * n[0]), float(s * n[1])))


# ---------------------------------------------------------------------------------------------
# The structures


@dataclass
class _Part:
    """A structure in its frame: walls and posts (local rectangles), target and the robots'
    limit (robots stay below local y = front)."""

    frame: _Frame
    rects: list[Rect]
    target: tuple[float, float]
    front: float
    structures: int = 1
    posts: int = 0
    corridor: tuple[int, int] | None = None  # indices of a corridor's walls in rects


@dataclass
class _Context:
    """What a structure builder draws with and for, and the parameters it drew."""

    rng: np.random.Generator
    ranges: dict[str, tuple[Band, ...]]
    arena: Arena
    angle: float  # rad, of the local frame
    mirror: bool
    n_robots: int
    radius: float  # robot radius, m
    t: float = 0.0  # wall thickness, m
    drawn: dict[str, list[float]] = _field(default_factory=dict)

    def draw(self, name: str) -> float:
        """A parameter from the family's range (logged in drawn)."""
        value = _uniform(self.rng, self.ranges[name])
        self.drawn.setdefault(name, []).append(value)
        return value


def _pick_target(
    c: _Context, frame: _Frame, xs: tuple[float, float], ys: tuple[float, float]
) -> tuple[float, float] | None:
    """A local target in xs x ys at least _TARGET_CLEARANCE from the arena walls (30 tries)."""
    if xs[0] > xs[1] or ys[0] > ys[1]:
        return None
    for _ in range(30):
        p = (float(c.rng.uniform(*xs)), float(c.rng.uniform(*ys)))
        if _wall_clearance(frame.to_arena(p), c.arena) >= _TARGET_CLEARANCE + _MARGIN:
            return p
    return None


def _side_passage(c: _Context, x: float, y0: float, y1: float) -> Rect:
    """A free strip _PASSAGE wide beside a structure whose half width is x, on a random side."""
    if c.rng.random() < 0.5:
        return (x, y0, x + _PASSAGE, y1)
    return (-x - _PASSAGE, y0, -x, y1)


def _pocket(c: _Context) -> _Part | None:
    """A U of walls around the target that opens away from the robots."""
    t = c.t
    w, b = c.draw("pocket.width"), c.draw("pocket.back")
    d1, d2 = c.draw("pocket.depth"), c.draw("pocket.depth")  # the side walls differ
    tx = float(c.rng.uniform(-1, 1)) * max(0.0, w / 2 - t / 2 - _TARGET_CLEARANCE - 0.05)
    top = -b + max(d1, d2)
    rects = [
        (-w / 2 - t / 2, -b - t / 2, w / 2 + t / 2, -b + t / 2),  # back wall, faces the robots
        (-w / 2 - t / 2, -b - t / 2, -w / 2 + t / 2, -b + d1),
        (w / 2 - t / 2, -b - t / 2, w / 2 + t / 2, -b + d2),
    ]
    free = [(-w / 2 - t / 2, top, w / 2 + t / 2, top + _PASSAGE),  # the way in, from above
            _side_passage(c, w / 2 + t / 2, -b - t / 2, top + _PASSAGE)]
    frame = _place_compact(c.rng, c.arena, c.angle, c.mirror, rects, (tx, 0.0), free)
    if frame is None:
        return None
    return _Part(frame, rects, (tx, 0.0), -b - t / 2)


def _u_trap(c: _Context) -> _Part | None:
    """A U whose mouth faces the robots, the target behind its closed end."""
    t = c.t
    w, d, g = c.draw("u-trap.width"), c.draw("u-trap.depth"), c.draw("u-trap.back")
    tx = float(c.rng.uniform(-1, 1)) * w / 4
    rects = [
        (-w / 2 - t / 2, -g - t / 2, w / 2 + t / 2, -g + t / 2),  # closed end
        (-w / 2 - t / 2, -g - d, -w / 2 + t / 2, -g + t / 2),
        (w / 2 - t / 2, -g - d, w / 2 + t / 2, -g + t / 2),
    ]
    free = [_side_passage(c, w / 2 + t / 2, -g - d, _TARGET_CLEARANCE)]  # around an arm
    frame = _place_compact(c.rng, c.arena, c.angle, c.mirror, rects, (tx, 0.0), free)
    if frame is None:
        return None
    return _Part(frame, rects, (tx, 0.0), -g - d)


def _room_walls(
    c: _Context, key: str
) -> tuple[list[Rect], list[Rect], tuple[float, float], float]:
    """A closed room centred on the local origin, its door in the +y wall (params key.width,
    key.depth, room.door): walls, free passages (above and beside it), target, outer half
    depth."""
    t = c.t
    w, h, door = c.draw(f"{key}.width"), c.draw(f"{key}.depth"), c.draw("room.door")
    xd = float(c.rng.uniform(-w / 2 + door / 2, w / 2 - door / 2))
    m = _TARGET_CLEARANCE + 0.01
    tx = float(c.rng.uniform(-1, 1)) * max(0.0, w / 2 - m)
    ty = float(c.rng.uniform(-1, 1)) * max(0.0, h / 2 - m)
    ox, oy = w / 2 + t, h / 2 + t  # outer half sizes
    rects = [
        (-ox, -oy, ox, -h / 2),  # faces the robots
        (-ox, -oy, -w / 2, oy),
        (w / 2, -oy, ox, oy),
        (-ox, h / 2, xd - door / 2, oy),  # the door: x in xd -+ door / 2
        (xd + door / 2, h / 2, ox, oy),
    ]
    free = [(-ox, oy, ox, oy + _PASSAGE), _side_passage(c, ox, -oy, oy + _PASSAGE)]
    return rects, free, (tx, ty), oy


def _room(c: _Context) -> _Part | None:
    """A closed room whose only door faces away from the robots."""
    rects, free, target, _ = _room_walls(c, "room")
    frame = _place_compact(c.rng, c.arena, c.angle, c.mirror, rects, target, free)
    if frame is None:
        return None
    return _Part(frame, rects, target, rects[0][1])


def _corridor(c: _Context, spread: float = 1.0) -> _Part | None:
    """A wall across the arena whose only opening is a corridor; the target beside its end."""
    t = c.t
    cw, length = c.draw("corridor.width"), c.draw("corridor.length")
    frame = _place_spanning(c.rng, c.arena, c.angle, c.mirror, t, length + 0.6, c.n_robots,
                            c.radius, spread)
    span = None if frame is None else _span(frame, c.arena, 0.0, t)
    if frame is None or span is None:
        return None
    a, b = span
    half = cw / 2 + t  # the corridor's outer half width
    offset = half + 0.4  # the target's least distance beside the corridor's axis
    for _ in range(20):  # a corridor inside the arena
        xc = float(c.rng.uniform(a + half, b - half)) if b - a > 2 * half else a - 1.0
        walls = [(xc - cw / 2 - t, -t / 2, xc - cw / 2, length),  # cw apart
                 (xc + cw / 2, -t / 2, xc + cw / 2 + t, length)]
        exit_ = (xc - cw / 2 - t, length, xc + cw / 2 + t, length + _PASSAGE)  # kept free
        if xc > a and all(_inside(frame.box(r).vertices(), c.arena) for r in (*walls, exit_)):
            break
    else:
        return None
    if c.rng.random() < 0.5:  # the target on one side of the corridor, the other if no room
        sides = [(a + _TARGET_CLEARANCE, xc - offset), (xc + offset, b - _TARGET_CLEARANCE)]
    else:
        sides = [(xc + offset, b - _TARGET_CLEARANCE), (a + _TARGET_CLEARANCE, xc - offset)]
    ys = (t / 2 + _TARGET_CLEARANCE, t / 2 + length + 0.2)
    target = _pick_target(c, frame, sides[0], ys) or _pick_target(c, frame, sides[1], ys)
    if target is None:
        return None
    rects = [*walls,
             (a, -t / 2, xc - cw / 2 - t / 2, t / 2),  # the crossing wall, up to the corridor
             (xc + cw / 2 + t / 2, -t / 2, b, t / 2)]
    return _Part(frame, rects, target, -t / 2, corridor=(0, 1))


def _staggered(c: _Context) -> _Part | None:
    """Two walls across the arena with gaps at opposite ends; the target above the second wall
    far from its gap."""
    t = c.t
    g1, g2, lane = c.draw("staggered.gap"), c.draw("staggered.gap"), c.draw("staggered.lane")
    y2 = lane + t  # the second wall's axis
    frame = _place_spanning(c.rng, c.arena, c.angle, c.mirror, t, y2 + t / 2 + 0.8, c.n_robots,
                            c.radius)
    if frame is None:
        return None
    s1, s2 = _span(frame, c.arena, 0.0, t), _span(frame, c.arena, y2, t)
    if s1 is None or s2 is None:
        return None
    e1 = _end_for_gap(frame, c.arena, 0.0, t, s1, g1, high=True)
    e2 = _end_for_gap(frame, c.arena, y2, t, s2, g2, high=False)
    if e1 is None or e2 is None:
        return None
    xs = (max(e2 + 0.6, (s2[0] + s2[1]) / 2 - 0.3), s2[1] - _TARGET_CLEARANCE)
    target = _pick_target(c, frame, xs, (y2 + t / 2 + _TARGET_CLEARANCE, y2 + t / 2 + 0.6))
    if target is None:
        return None
    rects = [(s1[0], -t / 2, e1, t / 2), (e2, y2 - t / 2, s2[1], y2 + t / 2)]
    return _Part(frame, rects, target, -t / 2)


def _posts(c: _Context, part: _Part, y_min: float) -> list[Rect]:
    """Square posts (clutter params) on a staggered grid through the part's target, filling the
    local half-plane y >= y_min inside the arena: at least _TARGET_CLEARANCE from the target
    and the gap param from the part's walls, as from each other."""
    side, gap = c.draw("clutter.side"), c.draw("clutter.gap")
    pitch = side + gap  # along a row; rows pitch apart, every other shifted by pitch / 2
    phase = c.rng.uniform(0.0, pitch, size=2)
    tx, ty = part.target
    k = int(math.hypot(c.arena.width, c.arena.height) / pitch) + 2
    row, col = np.meshgrid(np.arange(-k, k + 1), np.arange(-k - 1, k + 2), indexing="ij")
    x = (tx + phase[0] + (col + (row % 2) / 2) * pitch).ravel()
    y = (ty + phase[1] + row * pitch).ravel()
    p = part.frame.to_arena(np.column_stack([x, y]))
    e = side / 2 * (abs(math.cos(c.angle)) + abs(math.sin(c.angle)))  # half extent in the arena
    xmin, xmax, ymin, ymax = _inner_bounds(c.arena, _MARGIN)
    dx, dy = np.maximum(abs(x - tx) - side / 2, 0.0), np.maximum(abs(y - ty) - side / 2, 0.0)
    ok = ((y - side / 2 >= y_min) & (np.hypot(dx, dy) >= _TARGET_CLEARANCE)
          & (p[:, 0] - e >= xmin) & (p[:, 0] + e <= xmax)
          & (p[:, 1] - e >= ymin) & (p[:, 1] + e <= ymax))
    for x0, y0, x1, y1 in part.rects:  # gaps between axis-aligned rectangles, local frame
        gx = np.maximum(abs(x - (x0 + x1) / 2) - (abs(x1 - x0) + side) / 2, 0.0)
        gy = np.maximum(abs(y - (y0 + y1) / 2) - (abs(y1 - y0) + side) / 2, 0.0)
        ok &= np.hypot(gx, gy) >= gap
    s = side / 2
    return [(float(a) - s, float(b) - s, float(a) + s, float(b) + s)
            for a, b in zip(x[ok], y[ok], strict=True)]


def _clutter(c: _Context) -> _Part | None:
    """Square posts in a staggered grid around the target, from ``depth`` in front of it (on
    the robots' side) to the arena walls behind it."""
    depth = c.draw("clutter.depth")
    frame = _place_spanning(c.rng, c.arena, c.angle, c.mirror, 0.0, depth + 0.5, c.n_robots,
                            c.radius, spread=0.3)  # room for many posts
    span = None if frame is None else _span(frame, c.arena, depth, 0.0)
    if frame is None or span is None:
        return None
    target = _pick_target(c, frame, (span[0] + _TARGET_CLEARANCE, span[1] - _TARGET_CLEARANCE),
                          (depth, depth))
    if target is None:
        return None
    part = _Part(frame, [], target, 0.0)
    part.rects = _posts(c, part, 0.0)
    part.posts = len(part.rects)
    return part if part.posts >= _MIN_POSTS else None


def _with_posts(c: _Context, part: _Part | None, y_min: float) -> _Part | None:
    """The part with clutter posts behind local y_min (a second structure); None if < 3."""
    if part is None:
        return None
    posts = _posts(c, part, y_min)
    if len(posts) < 3:
        return None
    part.rects += posts
    part.posts = len(posts)
    part.structures = 2
    return part


def _u_trap_clutter(c: _Context) -> _Part | None:
    """A U-trap with posts around the target behind its closed end."""
    part = _u_trap(c)
    return None if part is None else _with_posts(c, part, part.rects[0][3])


def _corridor_clutter(c: _Context) -> _Part | None:
    """A corridor with posts around the target beyond it."""
    return _with_posts(c, _corridor(c, spread=0.3), c.t / 2)  # room for the posts


def _room_wall(c: _Context) -> _Part | None:
    """A room (door away from the robots) behind a wall across the arena with a gap at one
    end (room+wall params, staggered gap)."""
    t = c.t
    rects, free, target, oy = _room_walls(c, "room+wall")
    gap, lane = c.draw("staggered.gap"), c.draw("room+wall.lane")
    yr = t / 2 + lane + oy  # the room's centre above the wall
    frame = _place_spanning(c.rng, c.arena, c.angle, c.mirror, t, yr + oy + _PASSAGE,
                            c.n_robots, c.radius, spread=0.3)
    span = None if frame is None else _span(frame, c.arena, 0.0, t)
    if frame is None or span is None:
        return None
    end = _end_for_gap(frame, c.arena, 0.0, t, span, gap, high=True)
    if end is None:
        return None
    for _ in range(20):  # the room and the passages around it inside the arena
        xr = float(c.rng.uniform(span[0], span[1]))
        room = _shift([*rects, *free], xr, yr)
        if all(_inside(frame.box(r).vertices(), c.arena) for r in room):
            break
    else:
        return None
    walls = [(span[0], -t / 2, end, t / 2), *room[: len(rects)]]
    return _Part(frame, walls, (target[0] + xr, target[1] + yr), -t / 2, structures=2)


_BUILDERS: dict[str, Callable[[_Context], _Part | None]] = {
    "pocket": _pocket,
    "u-trap": _u_trap,
    "room": _room,
    "corridor": _corridor,
    "staggered": _staggered,
    "clutter": _clutter,
    "u-trap+clutter": _u_trap_clutter,
    "corridor+clutter": _corridor_clutter,
    "room+wall": _room_wall,
}


def _uniform(rng: np.random.Generator, bands: Sequence[Band]) -> float:
    """A uniform draw from the union of the bands (one random number)."""
    u = float(rng.uniform(0.0, sum(hi - lo for lo, hi in bands)))
    for lo, hi in bands:
        if u < hi - lo:
            return lo + u
        u -= hi - lo
    return bands[-1][1]  # only by rounding


# ---------------------------------------------------------------------------------------------
# A whole layout


@dataclass(frozen=True)
class TrapInfo:
    """What a trap layout was drawn with: kind, rotation, parameters and counts."""

    kind: str
    angle: float  # rad
    mirror: bool
    # every parameter drawn for the layout (keys as in the ranges, e.g. "corridor.width"), m,
    # in the order drawn (the pocket's two side walls, the staggered walls' two gaps, ...)
    params: dict[str, tuple[float, ...]]
    structures: int  # 2 for the combinations
    posts: int  # clutter posts
    extra_boxes: int
    corridor: tuple[int, int] | None  # obstacle indices of the corridor's two walls


def _inside(v: np.ndarray, arena: Arena) -> bool:
    xmin, xmax, ymin, ymax = arena.bounds()
    return bool(v[:, 0].min() >= xmin and v[:, 0].max() <= xmax and v[:, 1].min() >= ymin
                and v[:, 1].max() <= ymax)


def _extra_boxes(
    c: _Context, count: int, boxes: list[Box], polys: list[np.ndarray], target: np.ndarray,
) -> list[Box]:
    """Up to count boxes (side extra.side) _EXTRA_GAP from the walls and every box,
    _EXTRA_TARGET_GAP from the target (a box that does not fit in 50 tries is left out)."""
    rng = c.rng
    xmin, xmax, ymin, ymax = _inner_bounds(c.arena, _EXTRA_GAP)
    boxes, polys, out = list(boxes), list(polys), []
    for _ in range(count):
        for _ in range(50):
            w, h = _uniform(rng, c.ranges["extra.side"]), _uniform(rng, c.ranges["extra.side"])
            cx, cy = rng.uniform((xmin, ymin), (xmax, ymax))
            box = Box((round(float(cx), 4), round(float(cy), 4)), (round(w, 4), round(h, 4)),
                      round(float(rng.uniform(0.0, math.pi)), 4))
            v = box.vertices()
            if (v[:, 0].min() < xmin or v[:, 0].max() > xmax or v[:, 1].min() < ymin
                    or v[:, 1].max() > ymax):
                continue
            if _points_polygon_distance(target[None, :], v)[0] < _EXTRA_TARGET_GAP:
                continue
            if any(_closer_than(box, v, b, u, _EXTRA_GAP) for b, u in zip(boxes, polys,
                                                                        strict=True)):
                continue
            boxes.append(box)
            polys.append(v)
            out.append(box)
            c.drawn.setdefault("extra.side", []).extend((w, h))  # the boxes placed only
            break
    return out


def _attempt(
    rng: np.random.Generator, kind: str, ranges: dict[str, tuple[Band, ...]], arena: Arena,
    n_robots: int, radius: float,
) -> tuple[list[Box], tuple[float, float], list[tuple[float, float, float]], TrapInfo] | None:
    """One draw of a layout: obstacles, target, robot poses and info; None if it fails before
    the reachability check."""
    angle = float(rng.uniform(0.0, 2 * math.pi))
    mirror = bool(rng.random() < 0.5)
    c = _Context(rng, ranges, arena, angle, mirror, n_robots, radius)
    c.t = c.draw("thickness")
    part = _BUILDERS[kind](c)
    if part is None:
        return None
    boxes = [part.frame.box(r) for r in part.rects]
    polys = [b.vertices() for b in boxes]
    if not all(_inside(v, arena) for v in polys):
        return None
    tp = part.frame.to_arena(part.target)[0]
    target = (round(float(tp[0]), 4), round(float(tp[1]), 4))
    tarr = np.array(target)
    if _wall_clearance(tarr[None, :], arena) < _TARGET_CLEARANCE or any(
        _points_polygon_distance(tarr[None, :], v)[0] < _TARGET_CLEARANCE for v in polys
    ):
        return None
    extras = _extra_boxes(c, int(rng.integers(_MAX_EXTRA + 1)), boxes, polys, tarr)
    polys += [b.vertices() for b in extras]
    zone = part.frame.half_plane(part.front)  # robots stay on their side of the structure
    n = part.frame.normal()
    room = _clip_area(_centre_room(arena, radius), n,
                      float(np.dot(part.frame.to_arena((0.0, part.front))[0], n))
                      - radius - _CLEARANCE)
    if room < _robot_area(n_robots):  # cheaper than failing to place them
        return None
    poses = _place_robots(rng, arena, [*polys, zone], tarr, n_robots, radius,
                          _MIN_TARGET_DISTANCE)
    if poses is None:
        return None
    params = {k: tuple(v) for k, v in c.drawn.items()}
    info = TrapInfo(kind, angle, mirror, params, part.structures, part.posts, len(extras),
                    part.corridor)
    return boxes + extras, target, poses, info


def _field_name(spec: FieldSpec) -> str:
    if spec.kind == "distance" and "noise_std" in spec.params:
        return "noisy-distance"
    return spec.kind


def trap_layout_info(
    seed: int,
    n_robots: int = 8,
    field: str = "distance",
    family: str = "traps",
    arena: Arena = Arena(),  # noqa: B008 (frozen, as random_layout's)
    *,
    kind: str | None = None,
) -> tuple[Scenario, TrapInfo]:
    """:func:`trap_layout` and what it was drawn with (kind, rotation, parameters).

    Args:
        seed, n_robots, field, family, arena: as :func:`trap_layout` takes them.
        kind: force this structure (one of the family's kinds) instead of drawing one.

    Returns:
        ``(scenario, info)``: the layout and the :class:`TrapInfo` of its draw.
    """
    source = f"trap_layout(seed={seed}, family={family!r})"
    _check_choice(source, "family", family, TRAP_FAMILIES)
    _check_choice(source, "field", field, LAYOUT_FIELDS)
    kinds = TRAP_KINDS if family == "traps" else TRAP_KINDS + HELDOUT_COMBOS
    if kind is not None:
        _check_choice(source, "kind", kind, kinds)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise _error(source, "seed", seed, "expected an integer >= 0")
    if isinstance(n_robots, bool) or not isinstance(n_robots, (int, np.integer)) or n_robots < 1:
        raise _error(source, "n_robots", n_robots, "expected a positive integer")
    _check_positive(source, "arena.width", arena.width)
    _check_positive(source, "arena.height", arena.height)
    seed, n_robots = int(seed), int(n_robots)
    # "traps-heldout" has a stream of its own: its seeds are not correlated with the training's
    rng = np.random.default_rng(seed if family == "traps" else [seed, 2])
    chosen = kinds[int(rng.integers(len(kinds)))]
    if kind is not None:
        chosen = kind
    name = f"{family}-{seed}" if kind is None else f"{family}-{kind}-{seed}"
    base = Scenario(name=name, arena=arena)
    if _robot_area(n_robots) > _clip_area(_centre_room(arena, base.robot_radius),
                                          np.array([0.0, 1.0]), math.inf):
        raise _error(source, "n_robots", n_robots,
                     f"too many robots for a {arena.width} m x {arena.height} m arena (each "
                     f"needs about {_ROBOT_AREA} m^2 of it on the robots' side)")
    remaining = list(kinds)
    while True:
        for _ in range(_MAX_ATTEMPTS):
            drawn = _attempt(rng, chosen, _RANGES[family], arena, n_robots, base.robot_radius)
            if drawn is None:
                continue
            boxes, target, poses, info = drawn
            s = replace(
                base,
                obstacles=tuple(boxes),
                robots=tuple(RobotSpec(f"robot_{k + 1}", pose) for k, pose in enumerate(poses)),
                field=FieldSpec(target=target),
            )
            polys = [b.vertices() for b in boxes]
            reach = _reachable(s, polys)
            if not reach[0].all():
                continue
            spec = s.field if field == "distance" else _layout_field(field, seed, arena, polys,
                                                                     target)
            s = replace(s, field=spec, description=_describe(info, spec, family, seed, n_robots))
            _validate(s, source, reach)
            return s, info
        # a kind that does not fit (many robots, a small arena) gives way to another one
        remaining.remove(chosen)
        if kind is not None or not remaining:
            break
        chosen = remaining[int(rng.integers(len(remaining)))]
    what = f"a {kind} trap" if kind is not None else "any trap"
    raise ScenarioError(
        f"{source}: could not fit {what} and {n_robots} robots (at least "
        f"{_MIN_TARGET_DISTANCE} m from the target) into a {arena.width} m x {arena.height} m "
        f"arena in {_MAX_ATTEMPTS} attempts per kind; use fewer robots or a bigger arena"
    )


def _describe(info: TrapInfo, spec: FieldSpec, family: str, seed: int, n_robots: int) -> str:
    turn = f"rotated {math.degrees(info.angle):.0f} deg" + (", mirrored" if info.mirror else "")
    params = ", ".join(f"{k} " + "/".join(f"{v:.3f}" for v in values) + " m"
                       for k, values in info.params.items() if k != "extra.side")
    extra = f"{info.extra_boxes} extra box" + ("" if info.extra_boxes == 1 else "es")
    return (
        f"trap layout: {info.kind} ({turn}), field {_field_name(spec)}; {params}; {extra}; "
        f"{n_robots} robots in front of the structure, at least {_MIN_TARGET_DISTANCE} m from "
        f"the target (family {family}, seed {seed})."
    )


def trap_layout(
    seed: int,
    n_robots: int = 8,
    field: str = "distance",
    family: str = "traps",
    arena: Arena = Arena(),  # noqa: B008 (frozen, as random_layout's)
    *,
    kind: str | None = None,
) -> Scenario:
    """Seeded trap layout "traps-{seed}" / "traps-heldout-{seed}": same seed, same scenario.

    The layout draws a structure kind (TRAP_KINDS; "traps-heldout" also HELDOUT_COMBOS) and
    its parameters from the family's ranges (see the module docstring), rotates and places it
    with the target behind it from the robots' side, and places n_robots robots there; every
    robot can reach the target. A drawn kind that does not fit in 200 draws (many robots, a
    small arena) gives way to another kind, drawn from the same generator.

    Args:
        seed: the layout's seed, an integer >= 0.
        n_robots: how many robots.
        field: one of LAYOUT_FIELDS (drawn as random_layout draws it; the layout itself does
            not depend on it).
        family: one of TRAP_FAMILIES.
        arena: the arena.
        kind: force this structure kind (default: drawn from the seed); the name is then
            ``"{family}-{kind}-{seed}"``.

    Returns:
        The validated Scenario.

    Raises:
        ScenarioError: for an unknown family, kind or field, bad arguments, or when no layout
            fits in the bounded number of draws.
    """
    return trap_layout_info(seed, n_robots, field, family, arena, kind=kind)[0]
