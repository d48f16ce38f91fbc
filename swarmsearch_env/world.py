"""The pymunk world: arena walls, static obstacles and Robotino bodies (eqs. 5-8).

A :class:`World` is built from a :class:`~swarmsearch_env.scenario.Scenario`
and stepped one control period at a time. Each control step runs several
physics substeps; at every substep the drive model (command delay, onboard PI, DC
motors, traction limit; :mod:`swarmsearch_env.robotino`) turns the held
omnidrive commands into wheel forces, which become a body force and torque (eqs. 6-7)
applied to a pymunk body whose mass matrix is M of eq. (5). Robot state is read
and forces written with pymunk's batch API, one call for all robots.

Robots of kind "real" are kinematic bodies that follow a measured pose set
from outside (:meth:`World.set_external_pose`): simulated robots collide with
them but cannot push them.

A world can hold several arenas (``World([scenario_a, scenario_b, ...])``):
they share one pymunk Space, laid out side by side far enough apart that
nothing crosses between them, so one batch read, one drive kernel call and one
``space.step`` serve every robot of every arena (the simulation core of
:mod:`swarmsearch_env.core`). Arena ``a`` sits at the same place of the grid
whatever the number of arenas (``ARENA_COLUMNS``), so it computes the same
numbers in any World. The grid starts at ``SPACE_BASE`` (4096 m) and its cells
are whole metres, so every arena lies in one binade of the doubles, where two
arenas' numbers are the same numbers shifted by whole metres: an episode's
poses are bit for bit the same in whichever arena it runs (pymunk meets the
arbiters of all arenas in one order, so where a robot has several contacts its
solver may sum them in another order: velocities and energy then differ in the
last bits). A World of one arena sits there too, so it is any arena's run.
Positions are then resolved to 2^-40 m (9e-13 m). Poses are always given and
reported in each arena's own frame; :meth:`World.reset_arena` restarts one
arena in place.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pmb
from numba import njit

from . import drive_kernel
from .robotino import DriveModel, DriveState, RobotinoParams, make_params
from .scenario import Scenario

WALL_THICKNESS = 0.2  # m, walls are boxes outside the arena so nothing tunnels through
ROBOT_FRICTION = 0.3  # bumper strip against walls, obstacles and other robots (unconfirmed)
STATIC_FRICTION = 0.5
COLLISION_SLOP = 5e-4  # m; pymunk's default (0.1) assumes pixels, not metres
ARENA_GAP = 1.0  # m of empty space between the walls of neighbouring arenas
SPACE_BASE = 4096.0  # m, where the arenas' grid starts in the shared Space
ARENA_COLUMNS = 16  # arenas per row of the grid (a fixed count: an arena's place is its own)

_ROBOT_TYPE = 1
_STATIC_TYPE = 2
_REAL_TYPE = 3  # robots of kind "real": kinematic bodies
_ARBITER_FIELDS = (pmb.ArbiterFields.BODY_A_ID | pmb.ArbiterFields.BODY_B_ID
                   | pmb.ArbiterFields.IS_FIRST_CONTACT | pmb.ArbiterFields.CONTACT_COUNT)

_READ_FIELDS = pmb.BodyFields.ANGLE | pmb.BodyFields.VELOCITY | pmb.BodyFields.ANGULAR_VELOCITY
_STATE_FIELDS = pmb.BodyFields.POSITION | _READ_FIELDS
_FORCE_FIELDS = pmb.BodyFields.FORCE | pmb.BodyFields.TORQUE


class Buffer(pmb.Buffer):
    """pymunk's batch Buffer whose C arrays are freed with it.

    pymunk 7.4 allocates two C arrays per ``pymunk.batch.Buffer`` and never frees
    them: ~1 kB lost with every World (a new one each episode), so a long run's RSS
    grew ~0.2 MB per 100 episodes. ``set_float_buf`` / ``set_int_buf`` point an array
    at memory that Python owns; the memory pymunk allocated for it is kept to be freed.
    A Buffer is either read into (``get_space_*``) or set, never both (as pymunk needs).
    """

    def __init__(self) -> None:
        super().__init__()
        self._allocated: dict[str, object] = {}  # pymunk's arrays that a set_*_buf replaced
        weakref.finalize(self, _free_buffer, self._float_arr, self._int_arr, self._allocated)

    def set_float_buf(self, buffer: object) -> None:
        self._allocated.setdefault("float", self._float_arr.arr)
        super().set_float_buf(buffer)

    def set_int_buf(self, buffer: object) -> None:
        self._allocated.setdefault("int", self._int_arr.arr)
        super().set_int_buf(buffer)


def _free_buffer(float_arr: object, int_arr: object, allocated: dict[str, object]) -> None:
    """Free a Buffer's C arrays and the memory pymunk allocated for them (not Python's)."""
    from pymunk._chipmunk import lib

    if "float" in allocated:
        float_arr.arr = allocated["float"]  # type: ignore[attr-defined]
    if "int" in allocated:
        int_arr.arr = allocated["int"]  # type: ignore[attr-defined]
    lib.pmFloatArrayFree(float_arr)
    lib.pmIntArrayFree(int_arr)


def _batch_columns(fields: pmb.BodyFields, names: tuple[str, ...]) -> np.ndarray | None:
    """Columns of ``names`` in a batch read of ``fields``, probed on a one-body space.

    pymunk versions order the fields of a batch read differently (7.4 puts the
    angle before the position), so the order is read off, not assumed. None
    when it is already ``names``' order.
    """
    probe = {"x": 11.0, "y": 12.0, "phi": 13.0, "vx": 14.0, "vy": 15.0, "omega": 16.0}
    space = pymunk.Space()
    body = pymunk.Body(1.0, 1.0)
    body.position = (probe["x"], probe["y"])
    body.angle = probe["phi"]
    body.velocity = (probe["vx"], probe["vy"])
    body.angular_velocity = probe["omega"]
    space.add(body, pymunk.Circle(body, 0.1))
    buffer = Buffer()
    pmb.get_space_bodies(space, fields, buffer)
    row = np.frombuffer(buffer.float_buf(), dtype=np.float64)
    columns = np.array([int(np.flatnonzero(row == probe[n])[0]) for n in names])
    return None if np.array_equal(columns, np.arange(len(names))) else columns


_READ_COLUMNS = _batch_columns(_READ_FIELDS, ("phi", "vx", "vy", "omega"))
_STATE_COLUMNS = _batch_columns(_STATE_FIELDS, ("x", "y", "phi", "vx", "vy", "omega"))


def _arbiter_columns() -> np.ndarray:
    """Columns [body a id, body b id, first contact, contact count] of a batch arbiter read.

    Probed, as for the bodies: a box resting on a static box makes one arbiter
    with two contact points in its first step.
    """
    space = pymunk.Space()
    body = pymunk.Body(1.0, 1.0)
    body.position = (0.0, 0.0)
    space.add(body, pymunk.Poly.create_box(body, (1.0, 1.0)),
              pymunk.Poly(space.static_body, [(-2, -2), (2, -2), (2, -0.49), (-2, -0.49)]))
    space.step(0.01)
    buffer = Buffer()
    pmb.get_space_arbiters(space, _ARBITER_FIELDS, buffer)
    row = [int(v) for v in np.frombuffer(buffer.int_buf(), dtype=np.uintp)]
    ids = {body.id, space.static_body.id}
    id_columns = [k for k in range(len(row)) if row[k] in ids]
    rest = [k for k in range(len(row)) if k not in id_columns]
    if len(row) != 4 or len(id_columns) != 2 or sorted(row[k] for k in rest) != [1, 2]:
        raise RuntimeError(f"unexpected pymunk arbiter batch layout: {row}")
    first, count = sorted(rest, key=lambda k: row[k])
    return np.array(id_columns + [first, count], dtype=np.intp)


_ARBITER_COLUMNS = _arbiter_columns()


def _count_contacts(ints, columns, sorted_ids, robot_of_sorted, static_events, robot_events,
                    touching, touched):  # pragma: no cover - compiled
    """Contact bookkeeping from one batch read of the Space's arbiters.

    ``ints`` holds (body a id, body b id, first contact, contact count) per
    arbiter; a body that is not a robot is the static body (walls, obstacles).
    Cached arbiters of shapes that no longer touch (count 0) are skipped, and
    so are those of two bodies of infinite mass (a real robot against a wall
    or another real robot), which pymunk does not solve: the World counts
    those with callbacks.
    """
    touching[:] = 0
    n_ids = sorted_ids.shape[0]
    pair = np.empty(2, np.int64)
    for k in range(ints.shape[0] // 4):
        row = ints[4 * k: 4 * k + 4]
        if row[columns[3]] == 0:
            continue
        first = row[columns[2]] != 0
        robots = 0
        for side in range(2):
            key = row[columns[side]]
            j = np.searchsorted(sorted_ids, key)
            if j < n_ids and sorted_ids[j] == key:
                pair[robots] = robot_of_sorted[j]
                robots += 1
        for m in range(robots):
            i = pair[m]
            touching[i] += 1
            touched[i] = True
            if first:
                if robots == 2:
                    robot_events[i] += 1
                else:
                    static_events[i] += 1


count_contacts = njit(cache=True, nogil=True)(_count_contacts)


@dataclass
class Contacts:
    """Contact bookkeeping per robot, read off the Space's arbiters after every substep."""

    touching: np.ndarray  # (N,) int, shapes currently in contact
    static_events: np.ndarray  # (N,) int, contacts begun with walls or obstacles
    robot_events: np.ndarray  # (N,) int, contacts begun with other robots
    touched: np.ndarray  # (N,) bool, in contact at any substep of the last control step


def _restore(state: DriveState, kept: DriveState, rows: np.ndarray) -> None:
    """Put ``rows`` (N,) bool of every field of ``state`` back to ``kept``'s."""
    for f in dataclasses.fields(state):
        getattr(state, f.name)[rows] = getattr(kept, f.name)[rows]


class World:
    """Arenas with their robots, simulated through pymunk and the Robotino drive model.

    ``scenario`` is one Scenario (one arena) or a sequence of them (one arena
    each, same timing); robots are numbered arena by arena, those of arena
    ``a`` being ``arena_first[a]:arena_first[a + 1]``.
    """

    def __init__(
        self,
        scenario: Scenario | Sequence[Scenario],
        params: Sequence[RobotinoParams] | None = None,
        *,
        full_electrical: bool = False,
    ) -> None:
        scenarios = (scenario,) if isinstance(scenario, Scenario) else tuple(scenario)
        if not scenarios:
            raise ValueError("a World needs at least one scenario")
        timings = {(s.timing.control_dt, s.timing.substeps) for s in scenarios}
        if len(timings) > 1:
            raise ValueError(f"the arenas of one World need the same timing, got {sorted(timings)}")
        self.scenarios: tuple[Scenario, ...] = scenarios
        self.scenario = scenarios[0]
        self.n_arenas = len(scenarios)
        counts = [len(s.robots) for s in scenarios]
        self.arena_first = np.concatenate([[0], np.cumsum(counts)]).astype(np.intp)
        self.arena_of = np.repeat(np.arange(self.n_arenas), counts)
        if params is None:
            params = [make_params(r.preset, r.params) for s in scenarios for r in s.robots]
        if len(params) != self.arena_first[-1]:
            raise ValueError(
                f"got {len(params)} robot parameter sets for {self.arena_first[-1]} robots"
            )
        self.params: tuple[RobotinoParams, ...] = tuple(params)
        self.names: tuple[str, ...] = tuple(r.name for s in scenarios for r in s.robots)
        self.n_robots = len(self.params)
        self.control_dt = float(self.scenario.timing.control_dt)
        self.substeps = int(self.scenario.timing.substeps)
        self.dt = self.control_dt / self.substeps
        self.drive = DriveModel(self.params, full_electrical=full_electrical)
        self.drive_state = DriveState.zeros(self.n_robots, self.drive.history_length(self.dt))
        # (N,) drive updates per substep: more than one where a speed loop is faster than it
        self.micro_steps = self.drive.micro_steps(self.dt)
        # the fused, compiled substep (drive_kernel); the numpy DriveModel stepping the same
        # equations is the tests' reference (tests/reference.py)
        self._kernel_params = drive_kernel.parameter_matrix(self.drive)
        alpha = self.drive.alpha  # cos and sin of the wheel angles, for the kernel
        self._alpha_trig = np.ascontiguousarray(np.stack([np.cos(alpha), np.sin(alpha)], -1))
        self._ones = np.ones((self.n_robots, 3))
        self._coupling = np.ascontiguousarray(self.drive.coupling)
        self.external = np.array([r.kind == "real" for s in scenarios for r in s.robots],
                                 dtype=bool)
        self.simulated = ~self.external
        self.body_radius = np.array([p.body_radius for p in self.params])
        self.time = 0.0
        self._layout_offsets()
        self._build_space()
        self.poses = np.zeros((self.n_robots, 3))
        self.velocities = np.zeros((self.n_robots, 3))
        self._read_state()

    def _layout_offsets(self) -> None:
        """Place the arenas on a grid of equal cells of whole metres from ``SPACE_BASE``.

        The grid has ARENA_COLUMNS columns whatever the number of arenas, so that arena
        ``a`` sits at the same place (and computes the same numbers) in any World; all
        arenas lie in [SPACE_BASE, 2 SPACE_BASE) while 16 cells and the rows fit in 4096 m
        (arenas up to 250 m, 16 000 arenas of 3 m), where shifting an arena by whole metres
        is exact (module docstring). Beyond that they run as well, to rounding.
        """
        spans = [max(x1 - x0, y1 - y0) for x0, x1, y0, y1 in
                 (s.arena.bounds() for s in self.scenarios)]
        self.cell = float(math.ceil(max(spans) + 2 * WALL_THICKNESS + ARENA_GAP))
        columns = ARENA_COLUMNS
        a = np.arange(self.n_arenas)
        base = SPACE_BASE + math.ceil(self.cell / 2)
        self.arena_offsets = base + self.cell * np.column_stack(
            [a % columns, a // columns]).astype(float)
        self.offsets = self.arena_offsets[self.arena_of]  # (N, 2), per robot

    # ------------------------------------------------------------------ build
    def _build_space(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.collision_slop = COLLISION_SLOP
        space.iterations = 10
        self.space = space
        self._static_shapes: list[list[pymunk.Shape]] = [[] for _ in range(self.n_arenas)]
        for a in range(self.n_arenas):
            self._add_statics(a, self.scenarios[a])

        self.bodies: list[pymunk.Body] = [self._add_robot(i) for i in range(self.n_robots)]

        n = self.n_robots
        self.contacts = Contacts(
            np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64),
            np.zeros(n, bool)
        )
        # pymunk does not solve contacts of two infinite masses (a real robot, kinematic,
        # against a wall or another real robot): their arbiters have no contact points,
        # so those few contacts are counted by callbacks
        self._rigid_touching = np.zeros(n, np.int64) if self.external.any() else None
        space.on_collision(_REAL_TYPE, _STATIC_TYPE, begin=self._begin_rigid,
                           separate=self._separate_rigid)
        space.on_collision(_REAL_TYPE, _REAL_TYPE, begin=self._begin_rigid,
                           separate=self._separate_rigid)
        self._new_buffers()
        self._index_rows()

    def _add_robot(self, i: int) -> pymunk.Body:
        """A new body and shape for robot ``i`` at its start pose, at rest, in the Space."""
        if self.external[i]:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        else:
            body = pymunk.Body(float(self.drive.body_mass[i]), float(self.drive.body_inertia[i]))
        pose = self._spec_pose(i)
        body.position = (float(pose[0] + self.offsets[i, 0]), float(pose[1] + self.offsets[i, 1]))
        body.angle = float(pose[2])
        shape = pymunk.Circle(body, self.params[i].body_radius)
        shape.friction = ROBOT_FRICTION
        shape.elasticity = 0.0
        shape.collision_type = _REAL_TYPE if self.external[i] else _ROBOT_TYPE
        shape.robot_index = i  # read back by the real robots' contact callbacks
        self.space.add(body, shape)
        return body

    def _rigid_robots(self, arbiter: pymunk.Arbiter) -> list[int]:
        return [s.robot_index for s in arbiter.shapes  # type: ignore[attr-defined]
                if s.collision_type == _REAL_TYPE]

    def _begin_rigid(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        robots = self._rigid_robots(arbiter)
        events = self.contacts.robot_events if len(robots) == 2 else self.contacts.static_events
        for i in robots:
            self._rigid_touching[i] += 1
            events[i] += 1
            self.contacts.touched[i] = True

    def _separate_rigid(self, arbiter: pymunk.Arbiter, space: pymunk.Space,
                        data: object) -> None:
        for i in self._rigid_robots(arbiter):
            self._rigid_touching[i] = max(0, self._rigid_touching[i] - 1)

    def _spec_pose(self, i: int) -> np.ndarray:
        a = int(self.arena_of[i])
        return np.asarray(self.scenarios[a].robots[i - self.arena_first[a]].pose, dtype=float)

    def _add_statics(self, a: int, scenario: Scenario) -> None:
        """Arena ``a``'s walls (boxes outside it) and obstacles, offset to its grid cell."""
        xmin, xmax, ymin, ymax = scenario.arena.bounds()
        t = WALL_THICKNESS
        walls = [
            [(xmin - t, ymin - t), (xmax + t, ymin - t), (xmax + t, ymin), (xmin - t, ymin)],
            [(xmin - t, ymax), (xmax + t, ymax), (xmax + t, ymax + t), (xmin - t, ymax + t)],
            [(xmin - t, ymin), (xmin, ymin), (xmin, ymax), (xmin - t, ymax)],
            [(xmax, ymin), (xmax + t, ymin), (xmax + t, ymax), (xmax, ymax)],
        ]
        polygons = walls + [np.asarray(o.vertices()).tolist() for o in scenario.obstacles]
        ox, oy = self.arena_offsets[a]
        for verts in polygons:
            shape = pymunk.Poly(self.space.static_body,
                                [(float(x) + ox, float(y) + oy) for x, y in verts], radius=0.0)
            shape.friction = STATIC_FRICTION
            shape.elasticity = 0.0
            shape.collision_type = _STATIC_TYPE
            self.space.add(shape)
            self._static_shapes[a].append(shape)

    def _new_buffers(self) -> None:
        """The batch buffers: one read into for bodies, one for arbiters, one set for forces."""
        self._buffer = Buffer()
        self._arbiter_buffer = Buffer()
        self._force_buffer = Buffer()

    def _index_rows(self) -> None:
        """Map the batch API's body order (which includes the static body) to robot indices."""
        pmb.get_space_bodies(self.space, pmb.BodyFields.BODY_ID, self._buffer)
        ids = np.frombuffer(self._buffer.int_buf(), dtype=np.uintp).copy()
        self._buffer.clear()
        n = self.n_robots
        if getattr(self, "_body_ids", None) is None:  # kept up to date by reset_arena
            self._body_ids = np.array([b.id for b in self.bodies], dtype=np.uintp)
        self._n_rows = len(ids)
        order = np.argsort(ids, kind="stable")
        self._robot_rows = order[np.searchsorted(ids[order], self._body_ids)]
        # usually the robots come first and the static body last: then rows are a slice
        self._prefix_rows = bool(np.array_equal(self._robot_rows, np.arange(n)))
        self._forces = np.zeros((self._n_rows, 3))
        order = np.argsort(self._body_ids)
        self._sorted_ids = self._body_ids[order]
        self._robot_of_sorted = order.astype(np.int64)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in ("_buffer", "_force_buffer", "_arbiter_buffer"):  # cffi: rebuilt on unpickling
            state.pop(key)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._new_buffers()
        self._body_ids = None  # ids are not kept across a pickle
        self._index_rows()  # an unpickled Space may list its bodies in another order

    # ------------------------------------------------------------------ state
    def _rows(self, flat: np.ndarray, width: int) -> np.ndarray:
        rows = flat.reshape(self._n_rows, width)
        return rows[: self.n_robots] if self._prefix_rows else rows[self._robot_rows]

    def _read_state(self) -> None:
        buf = self._buffer
        buf.clear()
        pmb.get_space_bodies(self.space, _STATE_FIELDS, buf)
        rows = self._rows(np.frombuffer(buf.float_buf(), dtype=np.float64), 6)
        if _STATE_COLUMNS is not None:
            rows = rows[:, _STATE_COLUMNS]
        self.poses = rows[:, 0:3].copy()
        self.poses[:, :2] -= self.offsets  # each arena in its own frame
        self.velocities = rows[:, 3:6].copy()

    @property
    def bumper(self) -> np.ndarray:
        """(N,) bool: the bumper strip touched something during the last control step."""
        return self.contacts.touched | (self.contacts.touching > 0)

    def body_velocities(self) -> np.ndarray:
        """Body-frame [vx, vy, omega] of every robot (N, 3), as odometry reports it."""
        phi = self.poses[:, 2]
        c, s = np.cos(phi), np.sin(phi)
        v = self.velocities
        return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])

    # ------------------------------------------------------------------ stepping
    def set_external_pose(self, index: int, pose: Sequence[float]) -> None:
        """Pose (x, y, phi) that a "real" robot's body reaches at the end of the next step."""
        if not self.external[index]:
            raise ValueError(f"robot {self.names[index]!r} is simulated, not external")
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"external pose for {self.names[index]!r} must be 3 finite numbers")
        body = self.bodies[index]
        dphi = (pose[2] - body.angle + np.pi) % (2 * np.pi) - np.pi
        ox, oy = self.offsets[index]
        body.velocity = (
            (pose[0] + ox - body.position.x) / self.control_dt,
            (pose[1] + oy - body.position.y) / self.control_dt,
        )
        body.angular_velocity = dphi / self.control_dt

    def reset_arena(self, a: int, scenario: Scenario | None = None) -> None:
        """Restart arena ``a`` in place: robots back at their start poses, at rest.

        With ``scenario`` (same robots and timing) the arena takes its layout and
        start poses. The arena's robots get new bodies, so no solver state or
        contact of the last episode survives into the next.
        """
        if scenario is not None:
            old = self.scenarios[a]
            if len(scenario.robots) != len(old.robots):
                raise ValueError(f"arena {a} has {len(old.robots)} robots, the new scenario "
                                 f"{len(scenario.robots)}")
            if (scenario.timing.control_dt, scenario.timing.substeps) != (
                    old.timing.control_dt, old.timing.substeps):
                raise ValueError("the new scenario's timing differs from the world's")
            x0, x1, y0, y1 = scenario.arena.bounds()
            if max(x1 - x0, y1 - y0) + 2 * WALL_THICKNESS + ARENA_GAP > self.cell + 1e-9:
                raise ValueError(f"the new arena {scenario.arena.bounds()} does not fit the "
                                 f"world's {self.cell} m grid cell")
            if (scenario.arena, scenario.obstacles) != (old.arena, old.obstacles):
                self.space.remove(*self._static_shapes[a])
                self._static_shapes[a] = []
                self._add_statics(a, scenario)
            scenarios = list(self.scenarios)
            scenarios[a] = scenario
            self.scenarios = tuple(scenarios)
            self.scenario = self.scenarios[0]
        # new bodies: pymunk keeps solver state (bias velocities, cached contacts) in a body
        for i in range(self.arena_first[a], self.arena_first[a + 1]):
            self.space.remove(self.bodies[i], *self.bodies[i].shapes)
            self.bodies[i] = self._add_robot(i)
            self._body_ids[i] = self.bodies[i].id
        sl = slice(self.arena_first[a], self.arena_first[a + 1])
        for record in (self.contacts, self.drive_state):
            for f in dataclasses.fields(record):
                getattr(record, f.name)[sl] = 0
        if self._rigid_touching is not None:
            self._rigid_touching[sl] = 0
        self._index_rows()
        self._read_state()

    def _read_motion(self) -> np.ndarray:
        """(N, 4) [phi, vx, vy, omega] of every robot, one batch read."""
        buf = self._buffer
        buf.clear()
        pmb.get_space_bodies(self.space, _READ_FIELDS, buf)
        rows = self._rows(np.frombuffer(buf.float_buf(), dtype=np.float64), 4)
        return rows if _READ_COLUMNS is None else rows[:, _READ_COLUMNS]

    def _force_rows(self) -> np.ndarray:
        """(N, 3) array for the robots' [fx, fy, torque]; a view of the batch buffer if possible."""
        if self._prefix_rows:
            return self._forces[: self.n_robots]
        return np.empty((self.n_robots, 3))

    def _apply_and_step(self, out: np.ndarray) -> None:
        """Write the robots' forces with one batch call and advance pymunk by one substep."""
        forces = self._forces
        if not self._prefix_rows:
            forces[self._robot_rows] = out
        self._force_buffer.set_float_buf(forces.ravel())
        pmb.set_space_bodies(self.space, _FORCE_FIELDS, self._force_buffer)
        self.space.step(self.dt)
        buf = self._arbiter_buffer
        buf.clear()
        pmb.get_space_arbiters(self.space, _ARBITER_FIELDS, buf)
        c = self.contacts
        count_contacts(np.frombuffer(buf.int_buf(), dtype=np.uintp), _ARBITER_COLUMNS,
                       self._sorted_ids, self._robot_of_sorted, c.static_events,
                       c.robot_events, c.touching, c.touched)
        if self._rigid_touching is not None:  # real robots against walls and each other
            c.touching += self._rigid_touching

    def _substeps(self, inputs: np.ndarray, use_pi: bool, mask: np.ndarray) -> None:
        """The control period as substeps of the fused drive kernel (same model, compiled)."""
        state, dt = self.drive_state, self.dt
        scale = self.drive.current_scale if self.drive.current_scale is not None else self._ones
        out = self._force_rows()
        inputs = np.ascontiguousarray(inputs, dtype=np.float64)
        scale = np.ascontiguousarray(scale, dtype=np.float64)
        kernel, params, alpha_trig = drive_kernel.substep, self._kernel_params, self._alpha_trig
        full = self.drive.full_electrical
        for _ in range(self.substeps):
            rows = self._read_motion()
            kernel(rows, alpha_trig, params, inputs, use_pi, mask, scale, full, dt,
                   self.micro_steps, self._coupling, state.history, state.head,
                   state.wheel_speed, state.integrator, state.current, state.voltage,
                   state.slipping, state.slip_direction, state.energy, state.power, out)
            self._apply_and_step(out)

    def step(
        self,
        commands: np.ndarray,
        *,
        voltages: bool = False,
        active: np.ndarray | None = None,
    ) -> None:
        """Advance one control period holding ``commands`` (N, 3).

        By default the commands are omnidrive commands [vx, vy, omega] in each
        robot's body frame (m/s, rad/s), tracked by the onboard PI; with
        ``voltages=True`` they are the three motor voltages, applied directly
        (saturated at the battery voltage). ``active`` (N,) bool masks robots
        whose drive runs; inactive and external robots get no drive force.
        Commands are not clipped here (the env does that); non-finite values
        raise ValueError before anything moves.
        """
        commands = np.asarray(commands, dtype=float)
        if commands.shape != (self.n_robots, 3):
            raise ValueError(f"commands must have shape ({self.n_robots}, 3), got {commands.shape}")
        if not np.all(np.isfinite(commands)):
            bad = [self.names[i] for i in np.flatnonzero(~np.all(np.isfinite(commands), axis=1))]
            raise ValueError(f"non-finite commands for {bad}")
        mask = self.simulated if active is None else (self.simulated & np.asarray(active, bool))
        drive = self.drive
        if voltages:
            held_voltage = np.clip(commands, -drive.u_max, drive.u_max)
            setpoints = None
        else:
            held_voltage = None
            setpoints = drive.wheel_setpoints(commands)
            # a stopped drive holds the wheels at zero speed
            setpoints = np.where(mask[:, None], setpoints, 0.0)
        self.contacts.touched[:] = False
        self._substeps(held_voltage if setpoints is None else setpoints, setpoints is not None,
                       mask)
        self.time += self.control_dt
        self._read_state()
        if not np.all(np.isfinite(self.poses)):  # defensive: never hand NaN state onward
            raise FloatingPointError("physics state became non-finite")
