"""What a robot can remember: the observation's memory fields (``EnvConfig(memory=True)``).

A policy without state (an MLP) cannot tell a robot that has searched in vain for a
minute from one that has just started, nor one that circles in a pocket from one that
makes progress. Mechanical PSO keeps such state itself (its stagnation clock and walks);
these fields give a learned policy the same kind of knowledge, computed only from what a
real Robotino has: its own fitness readings and position estimate, and the bests it is told.

- ``since_swarm_best``, ``since_self_best``: time since the swarm best it knows, and its own
  best, last improved (/ ``SINCE_SCALE``, at most 1);
- ``fitness_history``: its fitness ``FITNESS_LAGS`` control steps ago minus now;
- ``displacement``: its position estimate now minus ``DISPLACEMENT_LAG`` steps ago;
- ``visits``: the time it spent in the 3 x 3 cells of ``VISIT_CELL`` round its own, on a
  map of its own estimates (/ ``VISIT_SCALE``, at most 1; cells outside the arena read 1).

All arrays are (A, N, ...) over arenas and robots, updated once per control step.
"""

from __future__ import annotations

import math

import numpy as np

SINCE_SCALE = 30.0  # s, the time since an improvement reads 1 from here on
FITNESS_LAGS = (10, 20, 40, 80)  # control steps (1, 2, 4 and 8 s at 10 Hz)
DISPLACEMENT_LAG = 50  # control steps (5 s at 10 Hz)
VISIT_CELL = 0.5  # m, the side of a cell of the visit map
VISIT_SCALE = 20.0  # s, the time in a cell that reads 1
IMPROVEMENT = 1e-6  # relative decrease of a best that counts as an improvement


class RobotMemory:
    """The memory of A x N robots (see the module docstring)."""

    def __init__(self, n_arenas: int, n_robots: int, bounds: np.ndarray,
                 control_dt: float) -> None:
        """Memory for ``n_arenas`` arenas of ``n_robots``, arenas ``bounds`` (A, 4) as
        ``(xmin, xmax, ymin, ymax)``, m; call :meth:`start` before use."""
        A, N = int(n_arenas), int(n_robots)
        self.dt = float(control_dt)
        self.bounds = np.array(bounds, dtype=float).reshape(A, 4)
        spans = np.maximum(self.bounds[:, 1] - self.bounds[:, 0],
                           self.bounds[:, 3] - self.bounds[:, 2])
        self.cells = max(1, math.ceil(float(spans.max()) / VISIT_CELL - 1e-9))
        self.history = max(max(FITNESS_LAGS), DISPLACEMENT_LAG) + 1
        self.head = 0  # ring index of the newest entry
        self.since_swarm = np.zeros((A, N))
        self.since_self = np.zeros((A, N))
        self.swarm_value = np.full((A, N), np.inf)
        self.self_value = np.full((A, N), np.inf)
        self.fitness = np.zeros((A, N, self.history))
        self.position = np.zeros((A, N, self.history, 2))
        self.visits = np.zeros((A, N, self.cells, self.cells))

    def start(self, arenas: np.ndarray, estimate: np.ndarray, fitness: np.ndarray,
              swarm_value: np.ndarray, self_value: np.ndarray,
              bounds: np.ndarray | None = None) -> None:
        """Forget everything in the (A,) bool ``arenas``: their histories read the first
        readings, their clocks 0, their maps empty (``bounds`` (A, 4) replaces theirs)."""
        rows = np.asarray(arenas, dtype=bool)
        if bounds is not None:
            self.bounds[rows] = np.asarray(bounds, dtype=float)[rows]
        self.since_swarm[rows] = 0.0
        self.since_self[rows] = 0.0
        self.swarm_value[rows] = swarm_value[rows]
        self.self_value[rows] = self_value[rows]
        self.fitness[rows] = fitness[rows][..., None]
        self.position[rows] = estimate[rows][:, :, None, :]
        self.visits[rows] = 0.0

    def update(self, live: np.ndarray, estimate: np.ndarray, fitness: np.ndarray,
               swarm_value: np.ndarray, self_value: np.ndarray) -> None:
        """One control step of the (A,) bool ``live`` arenas (the others stand still)."""
        step = np.asarray(live, dtype=bool)[:, None]
        for since, known, value in ((self.since_swarm, self.swarm_value, swarm_value),
                                    (self.since_self, self.self_value, self_value)):
            better = value < known - IMPROVEMENT * np.maximum(1.0, np.abs(known))
            since[:] = np.where(step, np.where(better, 0.0, since + self.dt), since)
            known[:] = np.where(step, np.minimum(known, value), known)
        head = (self.head + 1) % self.history
        self.fitness[:, :, head] = np.where(step, fitness, self.fitness[:, :, self.head])
        self.position[:, :, head] = np.where(step[..., None], estimate,
                                             self.position[:, :, self.head])
        self.head = head
        ix, iy = self._cell(estimate)
        A, N = ix.shape
        a, n = np.meshgrid(np.arange(A), np.arange(N), indexing="ij")
        self.visits[a, n, ix, iy] += self.dt * step

    def _cell(self, estimate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A, N) int cell indices (x, y) of ``estimate`` on each arena's map, clipped."""
        b = self.bounds
        ix = np.floor((estimate[..., 0] - b[:, None, 0]) / VISIT_CELL).astype(int)
        iy = np.floor((estimate[..., 1] - b[:, None, 2]) / VISIT_CELL).astype(int)
        top = self.cells - 1
        return np.clip(ix, 0, top), np.clip(iy, 0, top)

    def fields(self, estimate: np.ndarray) -> dict[str, np.ndarray]:
        """The memory fields by name (observation.MEMORY_FIELDS), each (A, N, size)."""
        now = self.fitness[:, :, self.head]
        lagged = [self.fitness[:, :, (self.head - lag) % self.history] for lag in FITNESS_LAGS]
        then = self.position[:, :, (self.head - DISPLACEMENT_LAG) % self.history]
        ix, iy = self._cell(estimate)
        b = self.bounds
        nx = np.ceil((b[:, 1] - b[:, 0]) / VISIT_CELL - 1e-9).astype(int)[:, None]
        ny = np.ceil((b[:, 3] - b[:, 2]) / VISIT_CELL - 1e-9).astype(int)[:, None]
        A, N = ix.shape
        a, n = np.meshgrid(np.arange(A), np.arange(N), indexing="ij")
        visits = []
        for dy in (-1, 0, 1):  # row by row from -x -y
            for dx in (-1, 0, 1):
                cx, cy = ix + dx, iy + dy
                inside = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
                seen = self.visits[a, n, np.clip(cx, 0, self.cells - 1),
                                   np.clip(cy, 0, self.cells - 1)]
                visits.append(np.where(inside, np.minimum(seen / VISIT_SCALE, 1.0), 1.0))
        return {
            "since_swarm_best": np.minimum(self.since_swarm / SINCE_SCALE, 1.0)[..., None],
            "since_self_best": np.minimum(self.since_self / SINCE_SCALE, 1.0)[..., None],
            "fitness_history": np.stack([x - now for x in lagged], axis=-1),
            "displacement": estimate - then,
            "visits": np.stack(visits, axis=-1),
        }
