"""Scenarios as data: arena, obstacles, target field, robots, timing, comms and faults.

A scenario is a tree of frozen dataclasses (SI units: metres, seconds, radians). It is
written as YAML, read with a ``yaml.SafeLoader`` only (one that refuses a key given twice in
a mapping, which YAML would let the last one win), and checked strictly: an unknown key, a
wrong type or an impossible layout raises :class:`ScenarioError` whose message names the
source (file or ``"<dict>"``), the dotted field path and the bad value, so that a typo in a
scenario file never silently becomes a default. Headings are wrapped to [-pi, pi).

Named scenarios ship as YAML files in ``swarmsearch_env/scenarios/`` (see
:func:`list_scenarios` and :func:`get_scenario`) and are grouped into benchmark suites
(:data:`SUITES`, :func:`get_suite`): "paper" (the paper's set-ups) and "hard" (traps,
corridors, clutter, shadows, decoys and noise that tell search policies apart);
:func:`random_layout` makes seeded random arenas. The paper's set-up (Tang & Eberhard 2013,
Sec. 4.1) is a 3 m x 3 m arena centred on the origin with the target at (-0.5, 0.45) m and
five obstacles.

A scenario must be solvable: :func:`validate` rejects one whose target no robot can reach
(a flood fill of the configuration space on a 1 cm grid, see :func:`reachable_robots`) and
warns about single robots that cannot reach it.
"""

from __future__ import annotations

import difflib
import functools
import importlib.resources
import math
import os
import re
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlparse

import numpy as np
import yaml

from .fields import FIELDS, make_field
from .robotino import PRESETS as _ROBOT_PRESETS
from .robotino import RobotinoParams, make_params
from .sensors import LaserSpec

if TYPE_CHECKING:  # importlib.resources.abc is new in Python 3.11
    from importlib.resources.abc import Traversable

__all__ = [
    "COMMS_MODES",
    "FAILED_BESTS",
    "FAULT_KINDS",
    "FAULT_SELECTS",
    "FAULT_TRIGGERS",
    "FIELD_KINDS",
    "LAYOUT_FIELDS",
    "PRESETS",
    "ROBOT_KINDS",
    "SUITES",
    "Arena",
    "Box",
    "CommsSpec",
    "FaultSpec",
    "FieldSpec",
    "LaserSpec",
    "Obstacle",
    "Polygon",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "Timing",
    "get_scenario",
    "get_suite",
    "list_scenarios",
    "load_robot_params",
    "load_scenario",
    "random_layout",
    "reachable_robots",
    "save_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "validate",
]

PRESETS = tuple(_ROBOT_PRESETS)  # robot parameter presets (robotino.PRESETS)
ROBOT_KINDS = ("sim", "real")
FIELD_KINDS = tuple(FIELDS)  # the field kinds at import; validation reads FIELDS itself
COMMS_MODES = ("swarm", "neighbourhood")
# the evaluation centre and a robot that stops reporting: keep its bests (the record of
# every report), forget them forget_after s after its last report, or drop them at once
# (the swarm is the robots that report: "only three robots remain as particle swarm")
FAILED_BESTS = ("keep", "forget", "drop")
# fields that random_layout can give its layouts ("mixed": one of the others, from the seed)
LAYOUT_FIELDS = ("distance", "noisy-distance", "occluded-light", "multi-source", "mixed")
FAULT_KINDS = ("dropout", "comm_loss", "actuator", "sensor", "localisation")

_ROBOT_PARAM_NAMES = tuple(f.name for f in fields(RobotinoParams))
_PACKAGE = "swarmsearch_env"
_EPS = 1e-9  # m, tolerance of the geometric checks (touching is allowed, overlapping is not)
_CLEARANCE = 0.02  # m, extra gap kept by random placement so bodies do not start in contact
_MAX_POINT_TRIES = 2000  # rejection-sampling tries per robot or target, drawn in batches
_BATCH = 100  # candidate points tested at once
_MAX_BOX_TRIES = 300  # per box: a jammed layout is cheaper to restart than to fill
_MAX_LAYOUT_ATTEMPTS = 100  # restarts of a whole layout or robot placement
_GRID_CELL = 0.01  # m, cell of the configuration-space grid of the reachability check
# rad: a larger heading is a mistake (wrapping it to [-pi, pi) would keep only rounding noise)
MAX_HEADING = 1000.0
# control steps: the comms hold this many reports in flight from the reset on, so a bigger
# delay costs memory and reset time and exceeds any episode (10000 steps = 1000 s at 10 Hz)
MAX_DELAY_STEPS = 10_000
MAX_FORGET_AFTER = 1e6  # s: comms.forget_after beyond any episode is "keep"; a bound, not a use
# bounds on what a scenario may ask, so that a typo fails at once instead of exhausting memory
# or time (the reachability grid has 1 cm cells: a 50 m arena is 25 M of them)
MAX_ARENA_SIDE = 50.0  # m
MAX_OBSTACLES = 2000
MAX_POLYGON_VERTICES = 64
MAX_ROBOTS = 4096
MAX_SUBSTEPS = 100  # physics substeps per control step
MIN_CONTROL_DT, MAX_CONTROL_DT = 1e-3, 1.0  # s
MAX_EPISODE_STEPS = 1_000_000  # control steps of max_time
MAX_NAME_LENGTH = 64
_NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]+")  # robot names: safe in URLs, files and logs
MAX_FAULT_RATE = 10.0  # failures per robot-second
MAX_DRIFT = 1.0  # m/s of a localisation fault


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names source, field path and value."""


# ---------------------------------------------------------------------------------------------
# Data


class _FrozenMap(Mapping[str, Any]):
    """Read-only, hashable and picklable mapping for ``params`` fields.

    ``types.MappingProxyType`` would be read-only too, but it cannot be pickled (scenarios
    travel to worker processes in sweeps) nor hashed (frozen dataclasses hash their fields).
    List values are stored as tuples so that the mapping stays hashable.
    """

    __slots__ = ("_data",)

    def __init__(self, data: Mapping[str, Any] | Iterable[tuple[str, Any]] = ()) -> None:
        items = dict(data)
        self._data = {k: tuple(v) if isinstance(v, list) else v for k, v in items.items()}

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __hash__(self) -> int:
        return hash(frozenset(self._data.items()))

    def __repr__(self) -> str:
        return repr(self._data)


@dataclass(frozen=True)
class Arena:
    """Rectangular arena centred on the origin, walled on all four sides (paper: 3 m x 3 m)."""

    width: float = 3.0  # m, x in [-width/2, width/2]
    height: float = 3.0  # m, y in [-height/2, height/2]

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) in metres.

        Returns:
            ``(xmin, xmax, ymin, ymax)``, m (the arena is centred on the origin).
        """
        return (-self.width / 2, self.width / 2, -self.height / 2, self.height / 2)


@dataclass(frozen=True)
class Box:
    """Rectangular obstacle: centre, size before rotation, counter-clockwise rotation."""

    center: tuple[float, float]  # m
    size: tuple[float, float]  # m, (width along x, height along y) before rotation
    angle: float = 0.0  # rad, counter-clockwise

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", tuple(self.center))
        object.__setattr__(self, "size", tuple(self.size))

    def vertices(self) -> np.ndarray:
        """Corners, shape (4, 2), counter-clockwise, float64.

        Returns:
            (4, 2) float64 corners x, y, m, arena frame, counter-clockwise.
        """
        hw, hh = self.size[0] / 2, self.size[1] / 2
        local = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]], dtype=np.float64)
        c, s = math.cos(self.angle), math.sin(self.angle)
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center, dtype=np.float64)


@dataclass(frozen=True)
class Polygon:
    """Convex polygon obstacle, vertices in either orientation."""

    vertices_xy: tuple[tuple[float, float], ...]  # m

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices_xy", tuple(tuple(v) for v in self.vertices_xy))

    def vertices(self) -> np.ndarray:
        """Vertices, shape (K, 2), counter-clockwise (reversed if given clockwise), float64.

        Returns:
            (K, 2) float64 vertices x, y, m, arena frame, counter-clockwise.
        """
        v = np.asarray(self.vertices_xy, dtype=np.float64).reshape(-1, 2)
        return v[::-1].copy() if _signed_area(v) < 0 else v


Obstacle = Box | Polygon  # a runtime union (Python >= 3.10): isinstance(x, Obstacle) works


@dataclass(frozen=True)
class RobotSpec:
    """One robot: agent name, initial pose, parameter preset and overrides, sim or real."""

    name: str  # agent name, e.g. "robot_1"
    pose: tuple[float, float, float]  # x, y (m), phi (rad), arena frame
    preset: str = "robotino2"  # one of PRESETS
    # overrides of RobotinoParams fields, e.g. {"mass": 12.0}; read-only
    params: Mapping[str, float | tuple[float, ...]] = field(default_factory=_FrozenMap)
    kind: str = "sim"  # one of ROBOT_KINDS
    url: str | None = None  # kind == "real": base URL of the robot's REST interface

    def __post_init__(self) -> None:
        pose = tuple(self.pose)
        if len(pose) == 3 and _is_number(pose[2]) and abs(pose[2]) <= MAX_HEADING:
            pose = (*pose[:2], _wrap_angle(float(pose[2])))  # bad headings: validate() says so
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "params", _FrozenMap(self.params))


@dataclass(frozen=True)
class FieldSpec:
    """The fitness field: distance to the unknown target (the paper's) or a light field
    (plain, shaded by the obstacles, or with decoy sources); see fields.FIELDS."""

    kind: str = "distance"  # a kind of fields.FIELDS (FIELD_KINDS)
    target: tuple[float, float] = (-0.5, 0.45)  # m, paper Sec. 4.1
    params: Mapping[str, float] = field(default_factory=_FrozenMap)  # kind-specific

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", tuple(self.target))
        object.__setattr__(self, "params", _FrozenMap(self.params))


@dataclass(frozen=True)
class Timing:
    """Control rate, physics substeps and episode length."""

    control_dt: float = 0.1  # s, 10 Hz control
    substeps: int = 5  # physics substeps per control step
    max_time: float = 300.0  # s, episode truncation


@dataclass(frozen=True)
class CommsSpec:
    """How best positions are shared: through the evaluation centre or within a range."""

    mode: str = "swarm"  # one of COMMS_MODES
    comm_range: float = math.inf  # m, neighbourhood mode and "nearest k robots" observations
    packet_loss: float = 0.0  # probability in [0, 1] that one message is lost
    delay_steps: int = 0  # control steps of delay of shared information
    # what the evaluation centre does with the bests of a robot that stops reporting (a
    # dropped robot, a radio down): one of FAILED_BESTS; "forget" after forget_after s
    failed_bests: str = "keep"
    forget_after: float = 10.0  # s, for failed_bests "forget"


@dataclass(frozen=True)
class FaultSpec:
    """One fault to inject: what, to whom (None = random), when (None = random), how long."""

    kind: str  # one of FAULT_KINDS
    robot: str | None = None  # robot name, or None for a random choice by the injector
    time: float | None = None  # s, scheduled time; None = random
    duration: float | None = None  # s; None = for good
    params: Mapping[str, Any] = field(default_factory=_FrozenMap)  # float, str or tuple values

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", _FrozenMap(self.params))


@dataclass(frozen=True)
class Scenario:
    """A complete description of one search task (call validate() on hand-built ones)."""

    name: str
    arena: Arena = Arena()
    obstacles: tuple[Obstacle, ...] = ()
    robots: tuple[RobotSpec, ...] = ()
    field: FieldSpec = FieldSpec()
    target_radius: float = 0.2  # m, found when a robot centre is within this of the target
    timing: Timing = Timing()
    comms: CommsSpec = CommsSpec()
    faults: tuple[FaultSpec, ...] = ()
    description: str = ""
    robot_radius: float = 0.185  # m, body radius for placement checks (Robotino 2)
    # the robots' laser scanner (one spec for all); None: the scenario names none, and the env
    # option laser=True and the emulator's /data/scan0 then use LaserSpec()
    laser: LaserSpec | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "robots", tuple(self.robots))
        object.__setattr__(self, "faults", tuple(self.faults))

    def with_robots(
        self, n: int, seed: int, min_target_distance: float = 1.0, preset: str = "robotino2"
    ) -> Scenario:
        """Copy with the robots replaced by n simulated robots robot_1..robot_n.

        Poses are seeded random (numpy Generator): each disc lies inside the arena, clear of
        obstacles and of the other robots, and at least min_target_distance (m) from the
        target. The result is validated (a fault naming a robot beyond n is an error).

        Args:
            n: the number of robots, >= 1.
            seed: the seed of the poses.
            min_target_distance: the least distance of a robot centre from the target, m.
            preset: the robots' preset (a key of the robot presets, e.g. "robotino2").

        Returns:
            The new Scenario.

        Raises:
            ScenarioError: for a bad ``n``, robots that cannot be placed, or a result that
                does not validate.
        """
        source = f"{self.name}.with_robots({n}, seed={seed})"
        robots = _random_robots(self, n, seed, min_target_distance, preset, source)
        result = replace(self, robots=robots)
        validate(result, source)
        return result


# ---------------------------------------------------------------------------------------------
# Geometry (convex polygons as (K, 2) counter-clockwise arrays)


def _signed_area(v: np.ndarray) -> float:
    """Shoelace area, positive for counter-clockwise vertex order."""
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _convexity_problem(v: np.ndarray) -> str | None:
    """Why v (K, 2) is not a convex, non-degenerate polygon, or None if it is one."""
    if len(v) < 3:
        return "a polygon needs at least 3 vertices"
    area = _signed_area(v)
    if abs(area) < _EPS:
        return "polygon has zero area"
    if area < 0:
        v = v[::-1]
    edges = np.roll(v, -1, axis=0) - v
    if np.any(np.hypot(edges[:, 0], edges[:, 1]) < _EPS):
        return "polygon repeats a vertex"
    # every vertex lies left of (or on) every edge of a convex counter-clockwise polygon;
    # this also rejects self-intersecting "stars", whose edges all turn the same way
    rel = v[None, :, :] - v[:, None, :]  # rel[i, j] = v[j] - v[i]
    cross = edges[:, None, 0] * rel[:, :, 1] - edges[:, None, 1] * rel[:, :, 0]
    if np.any(cross < -_EPS):
        return "polygon is not convex"
    return None


def _points_polygon_distance(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distances (P,) from the points p (P, 2) to the convex polygon v; 0 inside or on it."""
    ab = np.roll(v, -1, axis=0) - v
    ap = p[:, None, :] - v[None, :, :]  # (P, K, 2)
    inside = np.all(ab[:, 0] * ap[..., 1] - ab[:, 1] * ap[..., 0] >= 0.0, axis=1)
    t = np.clip(np.sum(ap * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.where(inside, 0.0, np.hypot(d[..., 0], d[..., 1]).min(axis=1))


def _point_polygon_distance(p: Sequence[float], v: np.ndarray) -> float:
    """Distance from one point to the convex polygon v; 0 inside or on the boundary."""
    return float(_points_polygon_distance(np.asarray(p, dtype=np.float64).reshape(1, 2), v)[0])


def _separated(a: np.ndarray, b: np.ndarray) -> bool:
    """True if an edge normal of a or b separates the convex polygons (separating axes)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        pa, pb = a @ normals.T, b @ normals.T
        if np.any(pa.max(axis=0) < pb.min(axis=0)) or np.any(pb.max(axis=0) < pa.min(axis=0)):
            return True
    return False


def _polygon_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between two convex polygons; 0 if they touch or overlap."""
    if not _separated(a, b):
        return 0.0
    # disjoint convex polygons are closest between a vertex of one and an edge of the other
    return float(min(_points_polygon_distance(a, b).min(), _points_polygon_distance(b, a).min()))


# ---------------------------------------------------------------------------------------------
# Semantic validation


def _error(source: str, path: str, value: object, message: str) -> ScenarioError:
    text = repr(value)
    if len(text) > 200:  # a huge value (a typo's list of 10,000 points): its start
        text = text[:160] + f"... ({len(text)} characters)"
    return ScenarioError(f"{source}: {path}: {text}: {message}")


def _suggest(word: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    return f"did you mean {close[0]!r}? " if close else ""


def _check_choice(source: str, path: str, value: object, choices: Sequence[str]) -> None:
    if value not in choices:
        hint = _suggest(value, choices) if isinstance(value, str) else ""
        raise _error(source, path, value, f"{hint}expected one of {', '.join(choices)}")


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _wrap_angle(phi: float) -> float:
    """phi (rad) wrapped to [-pi, pi)."""
    wrapped = (phi + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if wrapped >= math.pi else wrapped


def _check_finite(source: str, path: str, value: object) -> None:
    if not (_is_number(value) and math.isfinite(value)):  # type: ignore[arg-type]
        raise _error(source, path, value, "expected a finite number")


def _check_positive(source: str, path: str, value: object) -> None:
    _check_finite(source, path, value)
    if value <= 0:  # type: ignore[operator]
        raise _error(source, path, value, "must be positive")


def _check_vector(source: str, path: str, value: object, n: int) -> None:
    if not (isinstance(value, tuple) and len(value) == n):
        raise _error(source, path, value, f"expected {n} numbers")
    for x in value:
        _check_finite(source, path, x)


def _check_params(source: str, path: str, params: Mapping[str, Any], text: bool) -> None:
    """Keys are strings; values finite numbers or tuples of them (and strings, if text)."""
    for key, value in params.items():
        where = f"{path}.{key}"
        if not isinstance(key, str):
            raise _error(source, path, key, "parameter names must be strings")
        for x in value if isinstance(value, tuple) else (value,):
            if not ((text and isinstance(x, str)) or (_is_number(x) and math.isfinite(x))):
                kinds = "a number, a string or a list of those" if text else "a number or a list"
                raise _error(source, where, value, f"expected {kinds}")


def _check_world(s: Scenario, source: str) -> list[np.ndarray]:
    """Check name, arena, radii, obstacles and field; return the obstacles' vertices."""
    if not (isinstance(s.name, str) and s.name):
        raise _error(source, "name", s.name, "expected a non-empty string")
    if not isinstance(s.description, str):
        raise _error(source, "description", s.description, "expected a string")
    _check_positive(source, "arena.width", s.arena.width)
    _check_positive(source, "arena.height", s.arena.height)
    for side in ("width", "height"):
        if getattr(s.arena, side) > MAX_ARENA_SIDE:
            raise _error(source, f"arena.{side}", getattr(s.arena, side),
                         f"at most {MAX_ARENA_SIDE:g} m (the package models a lab arena)")
    if len(s.obstacles) > MAX_OBSTACLES:
        raise _error(source, "obstacles", f"{len(s.obstacles)} obstacles",
                     f"at most {MAX_OBSTACLES}")
    _check_positive(source, "target_radius", s.target_radius)
    _check_positive(source, "robot_radius", s.robot_radius)
    half = min(s.arena.width, s.arena.height) / 2
    if s.target_radius >= half:
        raise _error(source, "target_radius", s.target_radius,
                     f"must be smaller than half the arena's shorter side ({half:g} m): a "
                     "disc that wide spans the arena, so every robot finds the target at once")
    xmin, xmax, ymin, ymax = s.arena.bounds()

    polys = []
    for i, ob in enumerate(s.obstacles):
        path = f"obstacles[{i}]"
        if isinstance(ob, Box):
            _check_vector(source, f"{path}.center", ob.center, 2)
            _check_vector(source, f"{path}.size", ob.size, 2)
            if min(ob.size) <= 0:
                raise _error(source, f"{path}.size", ob.size, "sizes must be positive")
            _check_finite(source, f"{path}.angle", ob.angle)
        elif isinstance(ob, Polygon):
            if len(ob.vertices_xy) > MAX_POLYGON_VERTICES:
                raise _error(source, f"{path}.vertices_xy", f"{len(ob.vertices_xy)} vertices",
                             f"at most {MAX_POLYGON_VERTICES} (split the shape into convex "
                             "polygons)")
            for j, vertex in enumerate(ob.vertices_xy):
                _check_vector(source, f"{path}.vertices_xy[{j}]", vertex, 2)
            problem = _convexity_problem(np.asarray(ob.vertices_xy, dtype=np.float64))
            if problem:
                raise _error(source, f"{path}.vertices_xy", ob.vertices_xy, problem)
        else:
            raise _error(source, path, ob, "expected a Box or a Polygon")
        v = ob.vertices()
        if (
            v[:, 0].min() < xmin - _EPS
            or v[:, 0].max() > xmax + _EPS
            or v[:, 1].min() < ymin - _EPS
            or v[:, 1].max() > ymax + _EPS
        ):
            raise _error(
                source,
                path,
                ob,
                f"not entirely inside the arena x, y in [{xmin}, {xmax}] x [{ymin}, {ymax}]",
            )
        polys.append(v)

    f = s.field
    _check_choice(source, "field.kind", f.kind, tuple(FIELDS))
    _check_vector(source, "field.target", f.target, 2)
    _check_params(source, "field.params", f.params, text=False)
    tx, ty = f.target
    if not (xmin <= tx <= xmax and ymin <= ty <= ymax):
        raise _error(source, "field.target", f.target, "target outside the arena")
    for i, v in enumerate(polys):
        if _point_polygon_distance(f.target, v) == 0.0:
            raise _error(source, "field.target", f.target, f"target inside obstacles[{i}]")
    try:  # the field's own checks: known params, valid values (cheap: no grid, no cache)
        make_field(f.kind, f.target, f.params, obstacles=polys)
    except ValueError as exc:
        raise _error(source, "field.params", dict(f.params), str(exc)) from None
    return polys


def _start_clearance(robots: Sequence[RobotSpec], polys: Sequence[np.ndarray]) -> np.ndarray:
    """(N, K) distance (m) of each robot's start position from each obstacle polygon (0 on or
    inside it); NaN for an entry that is not a robot with a finite position (its own check,
    which comes first, reports it)."""
    xy = np.full((len(robots), 2), np.nan)
    for i, robot in enumerate(robots):
        try:
            x, y = float(robot.pose[0]), float(robot.pose[1])
        except (AttributeError, TypeError, ValueError, IndexError):
            continue
        if math.isfinite(x) and math.isfinite(y):
            xy[i] = x, y
    out = np.full((len(robots), len(polys)), np.nan)
    known = ~np.isnan(xy[:, 0])
    for j, v in enumerate(polys):
        out[known, j] = _points_polygon_distance(xy[known], v)
    return out


def _check_robots(s: Scenario, source: str, polys: list[np.ndarray]) -> None:
    if not s.robots:
        raise _error(source, "robots", s.robots, "a scenario needs at least 1 robot")
    if len(s.robots) > MAX_ROBOTS:
        raise _error(source, "robots", f"{len(s.robots)} robots", f"at most {MAX_ROBOTS}")
    xmin, xmax, ymin, ymax = s.arena.bounds()
    r = s.robot_radius
    seen: dict[str, int] = {}
    clearance: np.ndarray | None = None
    for i, robot in enumerate(s.robots):
        path = f"robots[{i}]"
        if not isinstance(robot, RobotSpec):
            raise _error(source, path, robot, "expected a RobotSpec")
        if not (isinstance(robot.name, str) and robot.name):
            raise _error(source, f"{path}.name", robot.name, "expected a non-empty string")
        if len(robot.name) > MAX_NAME_LENGTH or not _NAME_PATTERN.fullmatch(robot.name):
            raise _error(source, f"{path}.name", robot.name[:80],
                         f"expected up to {MAX_NAME_LENGTH} letters, digits, '_', '.' or '-' "
                         "(names go into URLs, file names and logs)")
        if robot.name in seen:
            raise _error(
                source, f"{path}.name", robot.name, f"duplicate name (robots[{seen[robot.name]}])"
            )
        seen[robot.name] = i
        _check_vector(source, f"{path}.pose", robot.pose, 3)
        if abs(robot.pose[2]) > MAX_HEADING:
            raise _error(source, f"{path}.pose", robot.pose,
                         f"heading beyond +-{MAX_HEADING:g} rad (headings are radians, wrapped "
                         "to [-pi, pi))")
        _check_choice(source, f"{path}.preset", robot.preset, PRESETS)
        _check_choice(source, f"{path}.kind", robot.kind, ROBOT_KINDS)
        _check_params(source, f"{path}.params", robot.params, text=False)
        for key in robot.params:
            if key not in _ROBOT_PARAM_NAMES:
                hint = _suggest(key, _ROBOT_PARAM_NAMES)
                raise _error(
                    source,
                    f"{path}.params.{key}",
                    robot.params[key],
                    f"unknown robot parameter; {hint}see RobotinoParams",
                )
        _check_robot_params(source, path, robot)
        if robot.url is not None and not isinstance(robot.url, str):
            raise _error(source, f"{path}.url", robot.url, "expected a string or null")
        if robot.kind == "real":
            if not robot.url:
                raise _error(source, f"{path}.url", robot.url, "kind 'real' needs the robot's url")
            url = urlparse(robot.url)
            if url.scheme not in ("http", "https") or not url.netloc:
                raise _error(source, f"{path}.url", robot.url, "expected an http(s):// URL")
        x, y = robot.pose[0], robot.pose[1]
        if x - r < xmin - _EPS or x + r > xmax + _EPS or y - r < ymin - _EPS or y + r > ymax + _EPS:
            raise _error(
                source,
                f"{path}.pose",
                robot.pose,
                f"robot disc (radius {r} m) not inside the arena",
            )
        if clearance is None:  # every robot against every obstacle at once, at the first
            clearance = _start_clearance(s.robots, polys)
        for j in range(len(polys)):
            if clearance[i, j] < r - _EPS:
                raise _error(
                    source,
                    f"{path}.pose",
                    robot.pose,
                    f"robot disc (radius {r} m) overlaps obstacles[{j}]",
                )

    xy = np.array([robot.pose[:2] for robot in s.robots], dtype=np.float64)
    to_target = np.hypot(*(xy - np.asarray(s.field.target, dtype=np.float64)).T)
    inside = [f"{robot.name} ({d:.3f} m)" for robot, d in zip(s.robots, to_target, strict=True)
              if d <= s.target_radius]
    if inside:  # a warning: the episode is well defined (found in its first step)
        warnings.warn(f"{source}: scenario {s.name!r}: {', '.join(inside)} start(s) within "
                      f"target_radius {s.target_radius:g} m of the target: found in the first "
                      "step", UserWarning, stacklevel=4)
    dist = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    dist[np.tril_indices(len(xy))] = np.inf
    if np.any(dist < 2 * r - _EPS):
        i, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
        raise _error(
            source,
            f"robots[{j}].pose",
            s.robots[j].pose,
            f"robot disc (radius {r} m) overlaps robots[{i}] ({s.robots[i].name!r}): centres "
            f"{dist[i, j]:.3f} m apart",
        )


def _check_robot_params(source: str, path: str, robot: RobotSpec,
                        prefix: str | None = None) -> None:
    """The robot's preset with its params must make valid RobotinoParams (mass > 0, ...)."""
    where = f"{path}.params" if prefix is None else prefix
    try:
        make_params(robot.preset, robot.params)
    except (ValueError, TypeError) as exc:
        for key, value in robot.params.items():  # name the culprit when one param alone is
            try:
                make_params(robot.preset, {key: value})
            except (ValueError, TypeError):
                raise _error(source, _join(where, key), value, str(exc)) from None
        raise _error(source, where or "params", dict(robot.params), str(exc)) from None


def _check_settings(s: Scenario, source: str) -> None:
    t = s.timing
    _check_positive(source, "timing.control_dt", t.control_dt)
    if not MIN_CONTROL_DT <= t.control_dt <= MAX_CONTROL_DT:
        raise _error(source, "timing.control_dt", t.control_dt,
                     f"expected {MIN_CONTROL_DT:g}-{MAX_CONTROL_DT:g} s")
    if not isinstance(t.substeps, (int, np.integer)) or isinstance(t.substeps, bool):
        raise _error(source, "timing.substeps", t.substeps, "expected an integer")
    if t.substeps < 1:
        raise _error(source, "timing.substeps", t.substeps, "must be positive")
    if t.substeps > MAX_SUBSTEPS:
        raise _error(source, "timing.substeps", t.substeps, f"at most {MAX_SUBSTEPS}")
    _check_positive(source, "timing.max_time", t.max_time)
    if t.max_time < t.control_dt:
        raise _error(source, "timing.max_time", t.max_time, "shorter than one control step")
    if t.max_time / t.control_dt > MAX_EPISODE_STEPS:
        raise _error(source, "timing.max_time", t.max_time,
                     f"at most {MAX_EPISODE_STEPS} control steps of {t.control_dt:g} s")

    c = s.comms
    _check_choice(source, "comms.mode", c.mode, COMMS_MODES)
    if not (_is_number(c.comm_range) and c.comm_range > 0):
        raise _error(source, "comms.comm_range", c.comm_range, "expected a positive number or inf")
    if not (_is_number(c.packet_loss) and 0.0 <= c.packet_loss <= 1.0):
        raise _error(source, "comms.packet_loss", c.packet_loss, "expected a probability in [0, 1]")
    if not isinstance(c.delay_steps, (int, np.integer)) or isinstance(c.delay_steps, bool):
        raise _error(source, "comms.delay_steps", c.delay_steps, "expected an integer")
    if c.delay_steps < 0:
        raise _error(source, "comms.delay_steps", c.delay_steps, "must not be negative")
    _check_choice(source, "comms.failed_bests", c.failed_bests, FAILED_BESTS)
    if c.failed_bests != "keep" and c.mode != "swarm":
        raise _error(source, "comms.failed_bests", c.failed_bests,
                     "only the evaluation centre (comms.mode: swarm) forgets; neighbourhood "
                     "mode keeps what each robot heard")
    if not (_is_number(c.forget_after) and 0.0 <= c.forget_after <= MAX_FORGET_AFTER):
        raise _error(source, "comms.forget_after", c.forget_after,
                     f"expected a number of seconds in [0, {MAX_FORGET_AFTER:g}]")
    if c.delay_steps > MAX_DELAY_STEPS:
        raise _error(source, "comms.delay_steps", c.delay_steps,
                     f"at most {MAX_DELAY_STEPS} (the comms hold every report in flight from "
                     f"the reset on; {MAX_DELAY_STEPS} steps outlast any episode)")
    if s.laser is not None and not isinstance(s.laser, LaserSpec):
        raise _error(source, "laser", s.laser, "expected a LaserSpec or None")


def _check_faults(s: Scenario, source: str) -> None:
    names = [robot.name for robot in s.robots]
    for i, fault in enumerate(s.faults):
        path = f"faults[{i}]"
        if not isinstance(fault, FaultSpec):
            raise _error(source, path, fault, "expected a FaultSpec")
        _check_choice(source, f"{path}.kind", fault.kind, FAULT_KINDS)
        if fault.robot is not None and fault.robot not in names:
            hint = _suggest(fault.robot, names) if isinstance(fault.robot, str) else ""
            raise _error(
                source,
                f"{path}.robot",
                fault.robot,
                f"no such robot; {hint}robots are {', '.join(names)}",
            )
        if fault.time is not None:
            _check_finite(source, f"{path}.time", fault.time)
            if fault.time < 0:
                raise _error(source, f"{path}.time", fault.time, "must not be negative")
        if fault.duration is not None:
            _check_positive(source, f"{path}.duration", fault.duration)
        _check_params(source, f"{path}.params", fault.params, text=True)
    check_fault_specs(s.faults, names, f"{source}: faults")


def validate(s: Scenario, source: str = "<scenario>") -> None:
    """Raise ScenarioError if s is not a usable scenario; source labels the messages.

    Checks: positive sizes; convex obstacles entirely inside the arena (obstacles may overlap
    each other, to build composite shapes); target inside the arena and outside obstacles;
    at least one robot, unique names, each robot disc inside the arena and clear of obstacles
    and other robots (touching is allowed); known preset, kind, field kind and params, comms
    mode and fault kind; a url for real robots; positive timing; packet_loss in [0, 1];
    delay_steps at most MAX_DELAY_STEPS; a laser that is a LaserSpec (its own checks run when it
    is made); headings within MAX_HEADING rad; robot params
    that make valid RobotinoParams (mass > 0, ...); faults naming existing robots, with
    params the injector takes; a target_radius below half the arena's shorter side; and
    that some robot can reach the target (see :func:`reachable_robots`; a UserWarning
    names the robots that cannot, if others can). A robot that starts within
    target_radius of the target gets a UserWarning (it finds the target in the first step).

    Args:
        s: the scenario.
        source: the label of the messages (e.g. the file it came from).

    Raises:
        ScenarioError: naming the field path and value of the first problem found.
    """
    _validate(s, source)


def _validate(
    s: Scenario, source: str, reach: tuple[np.ndarray, np.ndarray] | None = None
) -> None:
    """validate(s, source), with the result of _reachable if the caller has it already."""
    polys = _check_world(s, source)
    _check_robots(s, source, polys)
    _check_settings(s, source)
    _check_faults(s, source)
    _check_reachable(s, source, _reachable(s, polys) if reach is None else reach)


# ---------------------------------------------------------------------------------------------
# Reachability: a flood fill of the configuration space on a grid


def _free_cells(
    arena: Arena, polys: Sequence[np.ndarray], radius: float, cell: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid (H, W) of cells whose centre is at least radius from walls and obstacles.

    Returns (free, x, y) with the cell centres x (W,) and y (H,). Each obstacle is tested
    only on the cells of its bounding box grown by radius, so the cost grows with the
    obstacles' area, not with the arena's.
    """
    xmin, xmax, ymin, ymax = arena.bounds()
    x = np.arange(xmin + cell / 2, xmax, cell)
    y = np.arange(ymin + cell / 2, ymax, cell)
    free = (
        ((y >= ymin + radius) & (y <= ymax - radius))[:, None]
        & ((x >= xmin + radius) & (x <= xmax - radius))[None, :]
    )
    for v in polys:
        lo, hi = v.min(axis=0) - radius, v.max(axis=0) + radius
        i0, i1 = np.searchsorted(y, [lo[1], hi[1]])
        j0, j1 = np.searchsorted(x, [lo[0], hi[0]])
        if i0 >= i1 or j0 >= j1:
            continue
        free[i0:i1, j0:j1] &= ~_near_polygon(x[j0:j1], y[i0:i1], v, radius)
    return free, x, y


def _near_polygon(x: np.ndarray, y: np.ndarray, v: np.ndarray, radius: float) -> np.ndarray:
    """(H, W) bool: grid points (x (W,), y (H,)) closer than radius to the convex polygon v
    (counter-clockwise), or inside it; one edge at a time on the broadcast grid."""
    inside = np.ones((len(y), len(x)), dtype=bool)
    near = np.zeros_like(inside)
    r2 = radius * radius
    for a, b in zip(v, np.roll(v, -1, axis=0), strict=True):
        ex, ey = b - a
        dx, dy = (x - a[0])[None, :], (y - a[1])[:, None]
        inside &= ex * dy - ey * dx >= 0.0
        t = np.clip((dx * ex + dy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        qx, qy = dx - t * ex, dy - t * ey
        near |= qx * qx + qy * qy < r2
    return inside | near


def _run_labels(free: np.ndarray) -> np.ndarray:
    """Label of the run of free cells along each row that every cell belongs to; blocked
    cells get the label one past the last run (never reached)."""
    start = free.copy()
    start[:, 1:] &= ~free[:, :-1]
    labels = np.cumsum(start.ravel(), dtype=np.int32).reshape(free.shape) - 1
    labels[~free] = int(start.sum())
    return labels


def _flood(free: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Free cells 4-connected to the seed cells (both (H, W) bool).

    Alternate sweeps along rows and columns: a run of free cells is reached as a whole once
    one of its cells is, so the number of sweeps grows with the turns of the paths, not with
    their length (a handful for the shipped scenarios, each sweep a few numpy operations).
    """
    rows, cols = _run_labels(free), _run_labels(free.T).T
    reached = seed & free
    count = int(reached.sum())
    while True:
        for labels in (rows, cols):
            hit = np.zeros(int(labels.max()) + 1, dtype=bool)
            hit[labels[reached]] = True
            reached = hit[labels]
        new = int(reached.sum())
        if new == count:
            return reached
        count = new


_REACHED_CACHE: dict[tuple[Any, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _reached_cells(
    arena: Arena, polys: Sequence[np.ndarray], radius: float, target: np.ndarray,
    target_radius: float, cell: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reached (H, W) bool, x (W,), y (H,)): the free cells from which a robot of ``radius``
    reaches the target, and the cell centres.

    The grid depends on the arena, obstacles, radius and target, not on the robots' poses,
    so it is kept for the last few geometries: a sweep validates one arena with thousands of
    random layouts, each a flood fill otherwise. The arrays are read-only.
    """
    key = (arena.bounds(), tuple((v.shape, v.tobytes()) for v in polys), radius,
           tuple(target.tolist()), target_radius, cell)
    if key in _REACHED_CACHE:
        return _REACHED_CACHE[key]
    free, x, y = _free_cells(arena, polys, radius, cell)
    # found: a robot centre within target_radius of the target
    goal = np.zeros_like(free)
    i0, i1, j0, j1 = _window(x, y, target, target_radius)
    goal[i0:i1, j0:j1] = (
        np.hypot(x[None, j0:j1] - target[0], y[i0:i1, None] - target[1]) <= target_radius
    )
    reached = _flood(free, goal)
    for a in (reached, x, y):
        a.flags.writeable = False
    if len(_REACHED_CACHE) >= 16:
        _REACHED_CACHE.pop(next(iter(_REACHED_CACHE)))
    _REACHED_CACHE[key] = (reached, x, y)
    return reached, x, y


def _robot_radii(s: Scenario) -> np.ndarray:
    """(N,) the body radius (m) of each robot, as simulated: its preset and overrides."""
    radii = []
    for robot in s.robots:
        try:
            radii.append(make_params(robot.preset, robot.params).body_radius)
        except (ValueError, TypeError):
            radii.append(s.robot_radius)  # bad params are reported by _check_robots
    return np.array(radii, dtype=np.float64)


def _reachable(
    s: Scenario, polys: Sequence[np.ndarray], cell: float = _GRID_CELL
) -> tuple[np.ndarray, np.ndarray]:
    """((N,) bool can robot i reach the target, (N,) its radius) for a checked scenario."""
    radii = _robot_radii(s)
    ok = np.zeros(len(s.robots), dtype=bool)
    target = np.asarray(s.field.target, dtype=np.float64)
    for radius in np.unique(radii):
        reached, x, y = _reached_cells(s.arena, polys, float(radius), target,
                                       float(s.target_radius), cell)
        for i in np.flatnonzero(radii == radius):
            # the free cells within 1.5 cells of the start: a robot that touches an obstacle
            # (allowed) may sit on a blocked cell but can move off it
            p = np.asarray(s.robots[i].pose[:2], dtype=np.float64)
            i0, i1, j0, j1 = _window(x, y, p, 1.5 * cell)
            near = np.hypot(x[None, j0:j1] - p[0], y[i0:i1, None] - p[1]) <= 1.5 * cell
            ok[i] = bool(np.any(reached[i0:i1, j0:j1] & near))
    return ok, radii


def _window(x: np.ndarray, y: np.ndarray, p: np.ndarray, r: float) -> tuple[int, ...]:
    """Index ranges (i0, i1, j0, j1) of the grid rows y and columns x within r of p's box."""
    j0, j1 = np.searchsorted(x, [p[0] - r, p[0] + r])
    i0, i1 = np.searchsorted(y, [p[1] - r, p[1] + r])
    return int(i0), int(i1), int(j0), int(j1)


def reachable_robots(s: Scenario) -> np.ndarray:
    """(N,) bool: which robots can drive from their start to within target_radius of the target.

    A flood fill of the configuration space on a 1 cm grid: walls and obstacles are grown by
    each robot's body radius (its preset and params), and a robot can reach the target when
    the free cells around its start connect (4-neighbours) to a free cell within
    target_radius of the target. Gaps narrower than the robot's diameter block it; gaps
    within ~1.5 cm (the grid) of the diameter may be judged either way.

    Args:
        s: the scenario (its arena, obstacles and field must be valid).

    Returns:
        (N,) bool, in the order of ``s.robots``.

    Raises:
        ScenarioError: if the scenario's arena, obstacles or field are not valid.
    """
    polys = _check_world(s, "<scenario>")
    return _reachable(s, polys)[0]


def _check_reachable(s: Scenario, source: str, result: tuple[np.ndarray, np.ndarray]) -> None:
    ok, radii = result
    names = [robot.name for robot in s.robots]
    r = ", ".join(f"{x:g}" for x in np.unique(radii))
    if not ok.any():
        raise _error(
            source,
            "field.target",
            s.field.target,
            f"scenario {s.name!r}: no robot can reach the target (robot radius {r} m): every "
            "path to it is blocked by walls, obstacles or gaps narrower than a robot's "
            f"diameter (configuration-space flood fill, {_GRID_CELL * 100:g} cm grid)",
        )
    if not ok.all():
        stuck = ", ".join(n for n, good in zip(names, ok, strict=True) if not good)
        warnings.warn(
            f"{source}: scenario {s.name!r}: {stuck} cannot reach the target (robot radius "
            f"{r} m); the other robots can",
            UserWarning,
            stacklevel=4,
        )


# ---------------------------------------------------------------------------------------------
# Random placement


def _random_robots(
    s: Scenario, n: int, seed: int, min_target_distance: float, preset: str, source: str
) -> tuple[RobotSpec, ...]:
    """n simulated robots at seeded random free poses in s (whose world must be valid)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise _error(source, "robots.count", n, "expected a positive integer")
    polys = _check_world(s, source)
    rng = np.random.default_rng(seed)
    target = np.asarray(s.field.target, dtype=np.float64)
    for _ in range(_MAX_LAYOUT_ATTEMPTS):  # random sequential placement can jam: start again
        poses = _place_robots(
            rng, s.arena, polys, target, int(n), s.robot_radius, min_target_distance
        )
        if poses is not None:
            break
    if poses is None:
        raise _error(
            source,
            "robots.count",
            n,
            f"could not place {n} robots (radius {s.robot_radius} m, at least "
            f"{min_target_distance} m from the target) in {_MAX_LAYOUT_ATTEMPTS} attempts; use "
            "fewer robots, a smaller min_target_distance or a bigger arena",
        )
    return tuple(
        RobotSpec(name=f"robot_{k + 1}", pose=pose, preset=preset) for k, pose in enumerate(poses)
    )


def _place_robots(
    rng: np.random.Generator,
    arena: Arena,
    polys: list[np.ndarray],
    target: np.ndarray,
    n: int,
    radius: float,
    min_target_distance: float,
) -> list[tuple[float, float, float]] | None:
    """Rejection-sample n robot poses (mm / mrad resolution); None if a robot does not fit."""
    xmin, xmax, ymin, ymax = arena.bounds()
    margin = radius + _CLEARANCE
    lo, hi = np.array([xmin + margin, ymin + margin]), np.array([xmax - margin, ymax - margin])
    if np.any(lo > hi):
        return None
    placed = np.empty((0, 2))
    poses = []
    for _ in range(n):
        keep_away = [(target[None, :], min_target_distance), (placed, 2 * radius + _CLEARANCE)]
        p = _sample_free_point(rng, lo, hi, polys, margin, keep_away)
        if p is None:
            return None
        placed = np.vstack([placed, p])
        poses.append((float(p[0]), float(p[1]), round(float(rng.uniform(-math.pi, math.pi)), 3)))
    return poses


def _sample_free_point(
    rng: np.random.Generator,
    lo: np.ndarray,
    hi: np.ndarray,
    polys: list[np.ndarray],
    clearance: float,
    keep_away: Sequence[tuple[np.ndarray, float]] = (),
) -> np.ndarray | None:
    """First of up to _MAX_POINT_TRIES uniform points in [lo, hi] (on a mm grid) at least
    clearance from every polygon and at least d from all points of each (points, d) in
    keep_away; None if there is none. Candidates are tested in vectorised batches."""
    for _ in range(_MAX_POINT_TRIES // _BATCH):
        p = np.round(rng.uniform(lo, hi, size=(_BATCH, 2)), 3)
        ok = np.ones(len(p), dtype=bool)
        for v in polys:
            ok &= _points_polygon_distance(p, v) >= clearance
        for points, d in keep_away:
            gaps = np.hypot(*(p[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
            ok &= np.all(gaps >= d, axis=1)
        if ok.any():
            return p[int(np.argmax(ok))]
    return None


def random_layout(
    seed: int,
    n_robots: int = 8,
    n_obstacles: int = 5,
    size_range: tuple[float, float] = (0.2, 0.6),
    arena: Arena = Arena(),
    min_gap: float = 0.45,
    field: str = "distance",
) -> Scenario:
    """Seeded random scenario "random-{seed}" with box obstacles, a free target and robots.

    Boxes have uniform random sizes in size_range (m, per side), angles and centres; each is
    at least min_gap (m) from the walls and from every other box, so with min_gap above a
    robot's diameter (0.37 m) every passage is passable and the free space is connected.
    The target is at least 0.3 m from obstacles and walls; robots are clear of everything
    and at least 1.0 m from the target; a layout where some robot cannot reach the target
    (possible only with min_gap below a robot's diameter) is drawn again. Same seed, same
    scenario.

    ``field`` (one of LAYOUT_FIELDS) is the fitness field: "distance" (the paper's),
    "noisy-distance" (noise_std 0.05 m), "occluded-light" (the obstacles cast shadows),
    "multi-source" (two weaker decoy lights at free random points) or "mixed" (one of these
    four, drawn from the seed). The field is drawn from a generator of its own, so the
    obstacles, target and robots of a seed are the same for every ``field``.

    Args:
        seed: the layout's seed.
        n_robots, n_obstacles: how many robots and boxes.
        size_range: (min, max) side of a box, m.
        arena: the arena.
        min_gap: m between boxes and from the walls.
        field: one of LAYOUT_FIELDS.

    Returns:
        The Scenario; ScenarioError if no layout fits.
    """
    source = f"random_layout(seed={seed})"
    _check_choice(source, "field", field, LAYOUT_FIELDS)
    lo, hi = size_range
    if not (0 < lo <= hi):
        raise _error(source, "size_range", size_range, "expected 0 < min <= max")
    if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, int) or n_obstacles < 0:
        raise _error(source, "n_obstacles", n_obstacles, "expected an integer >= 0")
    if isinstance(n_robots, bool) or not isinstance(n_robots, int) or n_robots < 1:
        raise _error(source, "n_robots", n_robots, "expected a positive integer")
    if not min_gap >= 0:
        raise _error(source, "min_gap", min_gap, "must not be negative")
    _check_positive(source, "arena.width", arena.width)
    _check_positive(source, "arena.height", arena.height)
    # boxes grown by min_gap / 2 are disjoint and lie in the arena shrunk by min_gap / 2
    need = n_obstacles * (lo * lo + 2 * lo * min_gap + math.pi * min_gap**2 / 4)
    room = max(arena.width - min_gap, 0.0) * max(arena.height - min_gap, 0.0)
    if n_obstacles and need > room:
        raise _error(
            source,
            "n_obstacles",
            n_obstacles,
            f"boxes of side >= {lo} m, {min_gap} m apart, need {need:.2f} m^2 of the "
            f"{room:.2f} m^2 available",
        )
    target_clearance, min_target_distance = 0.3, 1.0
    base = Scenario(name=f"random-{seed}", arena=arena)
    xmin, xmax, ymin, ymax = arena.bounds()
    rng = np.random.default_rng(seed)

    for _ in range(_MAX_LAYOUT_ATTEMPTS):
        boxes = _place_boxes(rng, arena, n_obstacles, size_range, min_gap)
        if boxes is None:
            continue
        polys = [b.vertices() for b in boxes]
        m = target_clearance
        t = _sample_free_point(
            rng, np.array([xmin + m, ymin + m]), np.array([xmax - m, ymax - m]), polys, m
        )
        if t is None:
            continue
        poses = _place_robots(
            rng, arena, polys, t, n_robots, base.robot_radius, min_target_distance
        )
        if poses is None:
            continue
        target = (float(t[0]), float(t[1]))
        spec = FieldSpec(target=target)
        if field != "distance":
            spec = _layout_field(field, seed, arena, polys, target)
        s = replace(
            base,
            obstacles=tuple(boxes),
            robots=tuple(RobotSpec(f"robot_{k + 1}", pose) for k, pose in enumerate(poses)),
            field=spec,
            description=(
                f"Random layout, seed {seed}: {n_obstacles} boxes of side {lo}-{hi} m at least "
                f"{min_gap} m apart and from the walls; {n_robots} robots at least "
                f"{min_target_distance} m from the target."
                + ("" if field == "distance" else f" Field: {_describe_field(spec)}.")
            ),
        )
        reach = _reachable(s, polys)
        if not reach[0].all():
            continue
        _validate(s, source, reach)
        return s
    raise ScenarioError(
        f"{source}: could not fit {n_obstacles} boxes (side {lo}-{hi} m, gap {min_gap} m), a "
        f"target and {n_robots} robots into a {arena.width} m x {arena.height} m arena after "
        f"{_MAX_LAYOUT_ATTEMPTS} attempts; use fewer or smaller obstacles, fewer robots or a "
        "smaller min_gap"
    )


# the params of the fields that random_layout draws; "multi-source" adds decoys to its light
_NOISY_DISTANCE = {"noise_std": 0.05}  # m
_OCCLUDED_LIGHT = {"intensity": 1.0, "core_radius": 0.3, "ambient": 0.02, "shadow": 0.1}
_MULTI_SOURCE = {"intensity": 1.0, "core_radius": 0.3, "ambient": 0.02}
_DECOY_STRENGTHS = (0.6, 0.4)  # of the target's intensity 1.0
_DECOY_SPACING = 1.0  # m, from the target and from each other: each decoy is a local maximum


def _layout_field(
    kind: str, seed: int, arena: Arena, polys: list[np.ndarray], target: tuple[float, float]
) -> FieldSpec:
    """The field of random layout ``seed`` for a LAYOUT_FIELDS kind other than "distance".

    Drawn from a generator seeded with (seed, 1), not from the layout's, so that the
    layout itself does not depend on the field.
    """
    rng = np.random.default_rng([seed, 1])
    if kind == "mixed":
        kind = LAYOUT_FIELDS[int(rng.integers(4))]
    if kind == "distance":
        return FieldSpec(target=target)
    if kind == "noisy-distance":
        return FieldSpec("distance", target, _NOISY_DISTANCE)
    if kind == "occluded-light":
        return FieldSpec("occluded-light", target, _OCCLUDED_LIGHT)
    xmin, xmax, ymin, ymax = arena.bounds()
    m = 0.3  # m, decoys clear of walls and obstacles, as the target is
    lo, hi = np.array([xmin + m, ymin + m]), np.array([xmax - m, ymax - m])
    points = np.array([target], dtype=np.float64)
    strengths: list[float] = []
    for strength in _DECOY_STRENGTHS:
        p = _sample_free_point(rng, lo, hi, polys, m, [(points, _DECOY_SPACING)])
        if p is None:
            break  # a crowded layout gets fewer decoys
        points = np.vstack([points, p])
        strengths.append(strength)
    sources = tuple(float(x) for x in points[1:].ravel())
    return FieldSpec(
        "multi-source", target, {**_MULTI_SOURCE, "sources": sources, "strengths": strengths}
    )


def _describe_field(spec: FieldSpec) -> str:
    params = ", ".join(f"{k} {v}" for k, v in spec.params.items())
    return f"{spec.kind}" + (f" ({params})" if params else "")


def _place_boxes(
    rng: np.random.Generator,
    arena: Arena,
    n: int,
    size_range: tuple[float, float],
    min_gap: float,
) -> list[Box] | None:
    """Rejection-sample n boxes min_gap apart and from the walls; None if one does not fit."""
    xmin, xmax, ymin, ymax = arena.bounds()
    boxes: list[Box] = []
    polys: list[np.ndarray] = []
    for _ in range(n):
        for _ in range(_MAX_BOX_TRIES):
            w, h = (float(x) for x in np.round(rng.uniform(*size_range, size=2), 3))
            angle = round(float(rng.uniform(0.0, math.pi)), 3)
            c, s = abs(math.cos(angle)), abs(math.sin(angle))
            ex, ey = (w * c + h * s) / 2 + min_gap, (w * s + h * c) / 2 + min_gap
            if xmin + ex > xmax - ex or ymin + ey > ymax - ey:
                continue
            center = np.round(rng.uniform([xmin + ex, ymin + ey], [xmax - ex, ymax - ey]), 3)
            box = Box((float(center[0]), float(center[1])), (w, h), angle)
            v = box.vertices()
            if v[:, 0].min() < xmin + min_gap or v[:, 0].max() > xmax - min_gap:
                continue  # the rounded centre moved the box into the wall gap
            if v[:, 1].min() < ymin + min_gap or v[:, 1].max() > ymax - min_gap:
                continue
            if any(_closer_than(box, v, b, u, min_gap) for b, u in zip(boxes, polys, strict=True)):
                continue
            break
        else:
            return None
        boxes.append(box)
        polys.append(v)
    return boxes


def _closer_than(a: Box, va: np.ndarray, b: Box, vb: np.ndarray, gap: float) -> bool:
    """True if boxes a and b (vertices va, vb) are less than gap apart; circle tests first."""
    d = math.dist(a.center, b.center)
    if d >= (math.hypot(*a.size) + math.hypot(*b.size)) / 2 + gap:
        return False  # even the circumscribed circles are gap apart
    if d < (min(a.size) + min(b.size)) / 2 + gap:
        return True  # the inscribed circles are already closer than gap
    return _polygon_gap(va, vb) < gap


# ---------------------------------------------------------------------------------------------
# Reading plain data (YAML) strictly

_TOP_KEYS = (
    "name",
    "description",
    "arena",
    "field",
    "target_radius",
    "robot_radius",
    "timing",
    "comms",
    "obstacles",
    "robots",
    "faults",
    "laser",
)
_LASER_KEYS = tuple(f.name for f in fields(LaserSpec))
_ARENA_KEYS = ("width", "height")
_OBSTACLE_KINDS = ("box", "polygon")
_BOX_KEYS = ("center", "size", "angle")
_ROBOT_KEYS = ("name", "pose", "preset", "params", "kind", "url")
_ROBOTS_SHORTHAND_KEYS = ("count", "seed", "min_target_distance")
_FIELD_KEYS = ("kind", "target", "params")
_TIMING_KEYS = ("control_dt", "substeps", "max_time")
_COMMS_KEYS = ("mode", "comm_range", "packet_loss", "delay_steps", "failed_bests",
               "forget_after")
_FAULT_KEYS = ("kind", "robot", "time", "duration", "params")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


class _Reader:
    """Converts plain data to typed values; every error names the source and the path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, value: object, message: str) -> ScenarioError:
        return _error(self.source, path or "(top level)", value, message)

    def mapping(
        self, value: object, path: str, allowed: Sequence[str], required: Sequence[str] = ()
    ) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, value, f"expected a mapping with keys {', '.join(allowed)}")
        for key in value:
            if key not in allowed:
                hint = _suggest(key, allowed) if isinstance(key, str) else ""
                raise ScenarioError(
                    f"{self.source}: {_join(path, str(key))}: unknown key {key!r}; "
                    f"{hint}valid keys: {', '.join(allowed)}"
                )
        for key in required:
            if key not in value:
                raise ScenarioError(
                    f"{self.source}: {path or '(top level)'}: missing required key {key!r}"
                )
        return value

    def sequence(self, value: object, path: str) -> list[Any]:
        if value is None:
            return []
        if not isinstance(value, (list, tuple)):
            raise self.fail(path, value, "expected a list")
        return list(value)

    def number(self, value: object, path: str, allow_inf: bool = False) -> float:
        if isinstance(value, str) and value.strip().lower() in ("inf", ".inf", "+inf", "+.inf"):
            value = math.inf
        if not _is_number(value):
            hint = ""
            if isinstance(value, str):
                try:
                    float(value)
                    hint = " (YAML reads a float with an exponent but no dot, e.g. 1e-3, as "
                    hint += "text: write 1.0e-3)"
                except ValueError:
                    pass
            raise self.fail(path, value, f"expected a number{hint}")
        x = float(value)  # type: ignore[arg-type]
        if math.isnan(x) or (math.isinf(x) and not allow_inf):
            raise self.fail(path, value, "expected a finite number")
        return x

    def integer(self, value: object, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, value, "expected an integer")
        return value

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, value, "expected a string")
        return value

    def vector(self, value: object, path: str, n: int) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.fail(path, value, f"expected a list of {n} numbers")
        return tuple(self.number(x, f"{path}[{i}]") for i, x in enumerate(value))

    def params(self, value: object, path: str, text: bool = False) -> dict[str, Any]:
        """Numbers and flat lists of numbers (and, if text, strings in both places)."""
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            raise self.fail(path, value, "expected a mapping of parameter names to values")
        out: dict[str, Any] = {}
        for key, x in value.items():
            where = _join(path, str(key))
            if not isinstance(key, str):
                raise self.fail(where, key, "parameter names must be strings")
            if isinstance(x, (list, tuple)):
                out[key] = tuple(
                    y if text and isinstance(y, str) else self.number(y, f"{where}[{i}]")
                    for i, y in enumerate(x)
                )
            elif text and isinstance(x, str):
                out[key] = x
            else:
                out[key] = self.number(x, where)
        return out

    def choice_string(self, value: object, path: str, choices: Sequence[str]) -> str:
        text = self.string(value, path)
        _check_choice(self.source, path, text, choices)
        return text

    # sections -------------------------------------------------------------------------------

    def arena(self, value: object) -> Arena:
        d = self.mapping({} if value is None else value, "arena", _ARENA_KEYS)
        return Arena(**{k: self.number(d[k], f"arena.{k}") for k in _ARENA_KEYS if k in d})

    def obstacle(self, value: object, path: str) -> Obstacle:
        d = self.mapping(value, path, _OBSTACLE_KINDS)
        if len(d) != 1:
            raise self.fail(path, value, "expected exactly one key: box or polygon")
        if "box" in d:
            where = f"{path}.box"
            b = self.mapping(d["box"], where, _BOX_KEYS, required=("center", "size"))
            return Box(
                center=self.vector(b["center"], f"{where}.center", 2),  # type: ignore[arg-type]
                size=self.vector(b["size"], f"{where}.size", 2),  # type: ignore[arg-type]
                angle=self.number(b.get("angle", 0.0), f"{where}.angle"),
            )
        where = f"{path}.polygon"
        points = self.sequence(d["polygon"], where)
        return Polygon(
            tuple(self.vector(p, f"{where}[{i}]", 2) for i, p in enumerate(points))  # type: ignore[misc]
        )

    def robot(self, value: object, path: str) -> RobotSpec:
        d = self.mapping(value, path, _ROBOT_KEYS, required=("name", "pose"))
        kwargs: dict[str, Any] = {
            "name": self.string(d["name"], f"{path}.name"),
            "pose": self.vector(d["pose"], f"{path}.pose", 3),
        }
        if "preset" in d:
            kwargs["preset"] = self.choice_string(d["preset"], f"{path}.preset", PRESETS)
        if "kind" in d:
            kwargs["kind"] = self.choice_string(d["kind"], f"{path}.kind", ROBOT_KINDS)
        if "params" in d:
            kwargs["params"] = self.params(d["params"], f"{path}.params")
        if d.get("url") is not None:
            kwargs["url"] = self.string(d["url"], f"{path}.url")
        return RobotSpec(**kwargs)

    def field_spec(self, value: object) -> FieldSpec:
        d = self.mapping({} if value is None else value, "field", _FIELD_KEYS)
        kwargs: dict[str, Any] = {}
        if "kind" in d:
            kwargs["kind"] = self.choice_string(d["kind"], "field.kind", tuple(FIELDS))
        if "target" in d:
            kwargs["target"] = self.vector(d["target"], "field.target", 2)
        if "params" in d:
            kwargs["params"] = self.params(d["params"], "field.params")
        return FieldSpec(**kwargs)

    def timing(self, value: object) -> Timing:
        d = self.mapping({} if value is None else value, "timing", _TIMING_KEYS)
        kwargs: dict[str, Any] = {}
        for key in ("control_dt", "max_time"):
            if key in d:
                kwargs[key] = self.number(d[key], f"timing.{key}")
        if "substeps" in d:
            kwargs["substeps"] = self.integer(d["substeps"], "timing.substeps")
        return Timing(**kwargs)

    def comms(self, value: object) -> CommsSpec:
        d = self.mapping({} if value is None else value, "comms", _COMMS_KEYS)
        kwargs: dict[str, Any] = {}
        if "mode" in d:
            kwargs["mode"] = self.choice_string(d["mode"], "comms.mode", COMMS_MODES)
        if "comm_range" in d:
            r = d["comm_range"]
            kwargs["comm_range"] = (
                math.inf if r is None else self.number(r, "comms.comm_range", allow_inf=True)
            )
        if "packet_loss" in d:
            kwargs["packet_loss"] = self.number(d["packet_loss"], "comms.packet_loss")
        if "delay_steps" in d:
            kwargs["delay_steps"] = self.integer(d["delay_steps"], "comms.delay_steps")
        if "failed_bests" in d:
            kwargs["failed_bests"] = self.choice_string(d["failed_bests"], "comms.failed_bests",
                                                        FAILED_BESTS)
        if "forget_after" in d:
            kwargs["forget_after"] = self.number(d["forget_after"], "comms.forget_after")
        return CommsSpec(**kwargs)

    def laser(self, value: object) -> LaserSpec | None:
        if value is None:
            return None
        d = self.mapping(value, "laser", _LASER_KEYS)
        kwargs = {k: self.number(d[k], f"laser.{k}") for k in _LASER_KEYS if k in d}
        try:
            return LaserSpec(**kwargs)
        except ValueError as exc:
            raise self.fail("laser", dict(d), str(exc)) from None

    def fault(self, value: object, path: str) -> FaultSpec:
        d = self.mapping(value, path, _FAULT_KEYS, required=("kind",))
        kwargs: dict[str, Any] = {
            "kind": self.choice_string(d["kind"], f"{path}.kind", FAULT_KINDS),
            "params": self.params(d.get("params"), f"{path}.params", text=True),
        }
        if d.get("robot") is not None:
            kwargs["robot"] = self.string(d["robot"], f"{path}.robot")
        for key in ("time", "duration"):
            if d.get(key) is not None:
                kwargs[key] = self.number(d[key], f"{path}.{key}")
        return FaultSpec(**kwargs)


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Build and validate a Scenario from plain data (the YAML layout); strict about keys.

    ``robots`` is a list of robot mappings or the shorthand ``{count: n, seed: s}`` (and
    optionally ``min_target_distance``), which places robots as Scenario.with_robots does.

    Args:
        data: the mapping (a YAML file's content).
        source: the name in error messages (a file's path).

    Returns:
        The Scenario; a bad field is a ScenarioError naming ``source`` and the field.
    """
    r = _Reader(source)
    d = r.mapping(data, "", _TOP_KEYS, required=("name",))
    kwargs: dict[str, Any] = {
        "name": r.string(d["name"], "name"),
        "arena": r.arena(d.get("arena")),
        "field": r.field_spec(d.get("field")),
        "timing": r.timing(d.get("timing")),
        "comms": r.comms(d.get("comms")),
        "obstacles": tuple(
            r.obstacle(o, f"obstacles[{i}]")
            for i, o in enumerate(r.sequence(d.get("obstacles"), "obstacles"))
        ),
        "faults": tuple(
            r.fault(f, f"faults[{i}]") for i, f in enumerate(r.sequence(d.get("faults"), "faults"))
        ),
    }
    if "description" in d:
        kwargs["description"] = r.string(d["description"], "description")
    if "laser" in d:
        kwargs["laser"] = r.laser(d["laser"])
    for key in ("target_radius", "robot_radius"):
        if key in d:
            kwargs[key] = r.number(d[key], key)

    robots = d.get("robots")
    if isinstance(robots, Mapping):
        shorthand = r.mapping(robots, "robots", _ROBOTS_SHORTHAND_KEYS, required=("count",))
        count = r.integer(shorthand["count"], "robots.count")
        seed = r.integer(shorthand.get("seed", 0), "robots.seed")
        gap = r.number(shorthand.get("min_target_distance", 1.0), "robots.min_target_distance")
        s = Scenario(**kwargs)
        s = replace(s, robots=_random_robots(s, count, seed, gap, "robotino2", source))
    else:
        kwargs["robots"] = tuple(
            r.robot(x, f"robots[{i}]") for i, x in enumerate(r.sequence(robots, "robots"))
        )
        s = Scenario(**kwargs)
    validate(s, source)
    return s


# ---------------------------------------------------------------------------------------------
# Writing plain data


def _plain(value: Any) -> Any:
    """Python floats, strings and lists only (YAML-safe; numpy scalars are not)."""
    if isinstance(value, (tuple, list)):
        return [_plain(x) for x in value]
    if isinstance(value, str) or value is None:
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    return float(value)


def _obstacle_to_dict(ob: Obstacle) -> dict[str, Any]:
    if isinstance(ob, Box):
        return {
            "box": {"center": _plain(ob.center), "size": _plain(ob.size), "angle": _plain(ob.angle)}
        }
    return {"polygon": _plain(ob.vertices_xy)}


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """Plain, YAML-safe data that scenario_from_dict turns back into an equal Scenario.

    Args:
        s: the scenario.

    Returns:
        A dict of plain Python values (str, float, int, list, dict, None).
    """
    return {
        "name": s.name,
        "description": s.description,
        "arena": {"width": _plain(s.arena.width), "height": _plain(s.arena.height)},
        "field": {
            "kind": s.field.kind,
            "target": _plain(s.field.target),
            "params": {k: _plain(v) for k, v in s.field.params.items()},
        },
        "target_radius": _plain(s.target_radius),
        "robot_radius": _plain(s.robot_radius),
        "timing": {
            "control_dt": _plain(s.timing.control_dt),
            "substeps": int(s.timing.substeps),
            "max_time": _plain(s.timing.max_time),
        },
        "comms": {
            "mode": s.comms.mode,
            "comm_range": _plain(s.comms.comm_range),
            "packet_loss": _plain(s.comms.packet_loss),
            "delay_steps": int(s.comms.delay_steps),
            "failed_bests": s.comms.failed_bests,
            "forget_after": _plain(s.comms.forget_after),
        },
        "obstacles": [_obstacle_to_dict(ob) for ob in s.obstacles],
        "robots": [
            {
                "name": robot.name,
                "pose": _plain(robot.pose),
                "preset": robot.preset,
                "kind": robot.kind,
                "url": robot.url,
                "params": {k: _plain(v) for k, v in robot.params.items()},
            }
            for robot in s.robots
        ],
        "faults": [
            {
                "kind": fault.kind,
                "robot": fault.robot,
                "time": _plain(fault.time),
                "duration": _plain(fault.duration),
                "params": {k: _plain(v) for k, v in fault.params.items()},
            }
            for fault in s.faults
        ],
        "laser": None if s.laser is None else {
            f.name: _plain(getattr(s.laser, f.name)) for f in fields(LaserSpec)
        },
    }


def save_scenario(s: Scenario, path: str | os.PathLike[str]) -> None:
    """Validate a scenario and write it as YAML.

    Args:
        s: the Scenario.
        path: the file to write (read back by :func:`load_scenario`).
    """
    validate(s, str(path))
    text = yaml.safe_dump(scenario_to_dict(s), sort_keys=False, default_flow_style=None)
    Path(path).write_text(text, encoding="utf-8")


class StrictSafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a mapping with a key given twice (YAML keeps the last)."""


def _construct_mapping(loader: StrictSafeLoader, node: yaml.MappingNode,
                       deep: bool = False) -> dict[Any, Any]:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            first = seen.get(key)
        except TypeError:  # an unhashable key: the base class reports it
            continue
        if first is not None:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {first})", key_node.start_mark)
        seen[key] = key_node.start_mark.line + 1
    return loader.construct_mapping(node, deep=deep)


StrictSafeLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                                 _construct_mapping)


def load_yaml(text: str, source: str, error: type[ValueError] = ValueError) -> Any:
    """Plain data of YAML ``text`` (StrictSafeLoader); ``error`` naming ``source`` if bad."""
    try:
        return yaml.load(text, Loader=StrictSafeLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        raise error(f"{source}: invalid YAML: {exc}") from None
    except RecursionError:
        raise error(f"{source}: invalid YAML: lists or mappings nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise error(f"{source}: invalid YAML: {exc}") from None


def _from_yaml_text(text: str, source: str) -> Scenario:
    return scenario_from_dict(load_yaml(text, source, ScenarioError), source)


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario YAML file (a SafeLoader only, see StrictSafeLoader).

    Args:
        path: the file.

    Returns:
        The Scenario; a malformed file raises ScenarioError naming the file and the field,
        a missing or unreadable one ScenarioError naming the file.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {str(path)!r}: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(f"scenario file {str(path)!r}: a folder, not a file") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"scenario file {str(path)!r}: not UTF-8 text (byte {exc.start}: "
                            f"{exc.object[exc.start:exc.start + 1]!r})") from None
    return _from_yaml_text(text, str(path))


def check_robot_params(params: Mapping[str, Any], preset: str = "robotino2",
                       source: str = "<params>", path: str = "") -> None:
    """Robot parameter overrides must be known RobotinoParams fields with valid values on
    ``preset``; ScenarioError naming ``source``, the field (under ``path``) and the value."""
    params = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
    _check_params(source, path or "params", params, text=False)
    for key in params:
        if key not in _ROBOT_PARAM_NAMES:
            raise _error(source, _join(path, key), params[key],
                         f"unknown robot parameter; {_suggest(key, _ROBOT_PARAM_NAMES)}see "
                         "RobotinoParams")
    _check_robot_params(source, path, RobotSpec("robot", (0.0, 0.0, 0.0), preset, params),
                        prefix=path)


def load_robot_params(path: str | os.PathLike[str], preset: str = "robotino2") -> dict[str, Any]:
    """Robot parameter overrides from a YAML file, in the format of a scenario robot's
    ``params`` (a mapping of RobotinoParams fields to numbers, or lists for
    ``wheel_angles_deg``), as ``swarmsearch calibrate`` writes them. An unknown field or a
    bad value is a ScenarioError naming the file and the field.

    Args:
        path: the YAML file.
        preset: the preset the overrides apply to (checked against it).

    Returns:
        The overrides, RobotinoParams field name -> value (an empty dict for an empty file).

    Raises:
        ScenarioError: for bad YAML, an unknown field or a bad value.
    """
    source = str(path)
    data = load_yaml(Path(path).read_text(encoding="utf-8"), source, ScenarioError)
    params = _Reader(source).params({} if data is None else data, "")
    check_robot_params(params, preset, source)
    return params


# ---------------------------------------------------------------------------------------------
# Registry of named scenarios


# Benchmark suites: named groups of shipped scenarios, run together to compare policies.
SUITES: dict[str, tuple[str, ...]] = {
    # the paper's set-ups (Tang & Eberhard 2013, Sec. 4)
    "paper": ("paper-arena", "paper-interaction-4", "paper-mixed-8"),
    # layouts and fields where greedy descent of the fitness fails: local minima behind
    # walls, narrow passages, clutter, wedged starts, shadows, decoys and noise
    "hard": (
        "hard-pocket",
        "hard-u-trap",
        "hard-corridor",
        "hard-staggered",
        "hard-clutter",
        "hard-room",
        "hard-corners",
        "hard-shadow",
        "hard-multi-source",
        "hard-noisy",
    ),
}


def get_suite(name: str) -> tuple[str, ...]:
    """The scenario names of a benchmark suite.

    Args:
        name: a key of :data:`SUITES` ("paper", "hard").

    Returns:
        The names, in the suite's order; an unknown suite raises ValueError.
    """
    if name not in SUITES:
        known = ", ".join(sorted(SUITES))
        raise ValueError(f"unknown suite {name!r}; {_suggest(name, list(SUITES))}known suites: "
                         f"{known}")
    return SUITES[name]


def _scenario_dir() -> Traversable:
    return importlib.resources.files(_PACKAGE).joinpath("scenarios")


def list_scenarios() -> list[str]:
    """Names of the scenarios shipped in swarmsearch_env/scenarios/, sorted.

    Returns:
        The names (file names without ``.yaml``), sorted.
    """
    return sorted(
        entry.name[: -len(".yaml")]
        for entry in _scenario_dir().iterdir()
        if entry.name.endswith(".yaml")
    )


def get_scenario(name: str) -> Scenario:
    """A shipped scenario by name, or a scenario file by path.

    Args:
        name: a name of :func:`list_scenarios`, or the path of a *.yaml / *.yml file.

    Returns:
        The Scenario; an unknown name raises ScenarioError suggesting the nearest.
    """
    if name.endswith((".yaml", ".yml")) or Path(name).is_file():
        return load_scenario(name)
    resource = _scenario_dir().joinpath(f"{name}.yaml")
    if not resource.is_file():
        known = list_scenarios()
        raise ScenarioError(
            f"unknown scenario {name!r}; {_suggest(name, known)}known scenarios: "
            f"{', '.join(known)} (or give the path of a .yaml file)"
        )
    return _shipped_scenario(name)


@functools.lru_cache(maxsize=64)
def _shipped_scenario(name: str) -> Scenario:
    """A shipped scenario, parsed and validated once per process (Scenarios are frozen)."""
    source = f"{_PACKAGE}/scenarios/{name}.yaml"
    return _from_yaml_text(_scenario_dir().joinpath(f"{name}.yaml").read_text(encoding="utf-8"),
                           source)


# ---------------------------------------------------------------------- fault specs
FAULT_KINDS = ("dropout", "comm_loss", "actuator", "sensor", "localisation")
SENSOR_MODES = ("dead", "stuck", "noisy")
_CHOICE_PARAMS = ("fraction", "count", "rate")  # how random robots are drawn
# who a fault hits (chosen as it starts, but "random": drawn at reset) and what starts it
FAULT_SELECTS = ("random", "swarm_best", "nearest_target", "passage")
FAULT_TRIGGERS = ("time", "swarm_best_near")
_WHEN_PARAMS = ("select", "trigger", "trigger_distance", "passage_width")
_KIND_PARAMS: dict[str, tuple[str, ...]] = {
    "dropout": (),
    "comm_loss": ("packet_loss",),
    "actuator": ("wheel", "factor"),
    "sensor": ("sensors", "mode", "std"),
    "localisation": ("drift", "angle"),
}


def _finite_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_fault_specs(specs: Sequence[FaultSpec], names: Sequence[str],
                      source: str = "faults") -> None:
    """Raise ScenarioError naming the fault and field if a spec cannot be injected."""
    for k, spec in enumerate(specs):
        where = f"{source}[{k}] ({spec.kind})"
        if spec.kind not in FAULT_KINDS:
            raise ScenarioError(f"{where}: unknown fault kind; known: {', '.join(FAULT_KINDS)}")
        if spec.robot is not None and spec.robot not in names:
            raise ScenarioError(f"{where}: names robot {spec.robot!r}, which is not in the "
                                f"swarm ({', '.join(names)})")
        params = dict(spec.params)
        allowed = ("window", *_CHOICE_PARAMS, *_WHEN_PARAMS, *_KIND_PARAMS[spec.kind])
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise ScenarioError(f"{where}: unknown params {unknown}; allowed: {list(allowed)}")
        choices = [p for p in _CHOICE_PARAMS if p in params]
        if len(choices) > 1 or (choices and spec.robot is not None):
            raise ScenarioError(f"{where}: give one of robot, fraction, count or rate, got "
                                f"{(['robot'] if spec.robot is not None else []) + choices}")
        if params.get("select", "random") != "random" and spec.robot is not None:
            raise ScenarioError(f"{where}: names robot {spec.robot!r} and params.select "
                                f"{params['select']!r}; give one")
        if "count" in params and _finite_number(params["count"]) and (
                params["count"] > len(names)):
            raise ScenarioError(f"{where}: params.count = {params['count']!r}, more robots "
                                f"than the swarm has ({len(names)})")
        if "rate" in params and spec.time is not None:
            raise ScenarioError(f"{where}: rate draws the times; do not give a time too")
        if spec.kind == "dropout" and spec.duration is not None:
            raise ScenarioError(f"{where}: a dropout is for good; it takes no duration")
        _check_ranges(where, params)


def _check_ranges(where: str, params: dict[str, Any]) -> None:
    def bad(key: str, expected: str) -> ScenarioError:
        return ScenarioError(f"{where}: params.{key} = {params[key]!r}, expected {expected}")

    for key in ("fraction", "packet_loss"):
        if key in params and not (_finite_number(params[key]) and 0.0 <= params[key] <= 1.0):
            raise bad(key, "a number in [0, 1]")
    for key in ("rate", "factor", "std", "drift"):
        if key in params and not (_finite_number(params[key]) and params[key] >= 0.0):
            raise bad(key, "a number >= 0")
    if "count" in params and not (_finite_number(params["count"]) and params["count"] >= 0
                                  and float(params["count"]).is_integer()):
        raise bad("count", "a whole number >= 0")
    if "rate" in params and params["rate"] > MAX_FAULT_RATE:
        raise bad("rate", f"at most {MAX_FAULT_RATE:g} failures per robot-second")
    if "drift" in params and params["drift"] > MAX_DRIFT:
        raise bad("drift", f"at most {MAX_DRIFT:g} m/s")
    if "wheel" in params and params["wheel"] not in (1, 2, 3):
        raise bad("wheel", "1, 2 or 3")
    if "angle" in params and not _finite_number(params["angle"]):
        raise bad("angle", "a number (rad)")
    if "select" in params and params["select"] not in FAULT_SELECTS:
        raise bad("select", "one of " + ", ".join(FAULT_SELECTS))
    if "trigger" in params and params["trigger"] not in FAULT_TRIGGERS:
        raise bad("trigger", "one of " + ", ".join(FAULT_TRIGGERS))
    for key in ("trigger_distance", "passage_width"):
        if key in params and not (_finite_number(params[key]) and params[key] > 0.0):
            raise bad(key, "a number > 0 (m)")
    if "mode" in params and params["mode"] not in SENSOR_MODES:
        raise bad("mode", " or ".join(SENSOR_MODES))
    if "sensors" in params:
        sensors = params["sensors"]
        sensors = sensors if isinstance(sensors, (tuple, list)) else (sensors,)
        if not sensors or any(s not in range(1, 10) for s in sensors):
            raise bad("sensors", "a list of sensor numbers 1-9")
    if "window" in params:
        w = params["window"]
        if not (isinstance(w, (tuple, list)) and len(w) == 2 and all(_finite_number(x) for x in w)
                and 0.0 <= w[0] <= w[1]):
            raise bad("window", "[t0, t1] s with 0 <= t0 <= t1")
