"""The layout of one robot's observation vector: one table of named fields.

:data:`OBSERVATION_FIELDS` lists the fields in order, each with its size, bounds and
meaning; the slices (:func:`observation_layout`), the size (:func:`observation_size`),
the bounds of the observation space (:func:`observation_bounds`), the unpacking of
hand-written policies (:class:`~swarmsearch_env.policies.base.ObservationBatch`) and the
table in the env's docstring (:func:`observation_table`, checked by a test) all derive
from it, so that the layout is written once.

Two fields repeat: ``neighbours`` once per neighbour (k of them, ``k_neighbours``) and
``laser`` once per beam (B, only with the ``laser`` option: absent when B = 0). The memory
fields (``repeat="M"``) are there only with the ``memory`` option: what a real robot can
compute from its own readings and what it is told (:mod:`~swarmsearch_env.memory`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# a bound: a number, or the name of a quantity of the env (see ``observation_bounds``)
Bound = float | str
INF = float("inf")


@dataclass(frozen=True)
class ObsField:
    """One named field of the observation vector.

    ``size`` entries (per neighbour or per beam if ``repeat`` is "k" or "B"); ``low`` and
    ``high`` a bound for every entry, or one per entry of the repeated unit (a tuple);
    a bound is a number or "ir_range", "laser_range", "span2" (twice the arena's larger
    side), "-span2".
    """

    name: str
    size: int
    low: Bound | tuple[Bound, ...]
    high: Bound | tuple[Bound, ...]
    description: str
    # None, "k" (per neighbour), "B" (per laser beam) or "M" (once, with the memory option)
    repeat: str | None = None


OBSERVATION_FIELDS: tuple[ObsField, ...] = (
    ObsField("position", 2, -INF, INF, "own x, y (localisation estimate)"),
    ObsField("heading", 2, -1.0, 1.0, "cos phi, sin phi"),
    ObsField("velocity", 3, -INF, INF, "vx, vy, omega (arena frame)"),
    ObsField("ir", 9, 0.0, "ir_range",
             "the 9 IR distances, m, 0.04-0.30 (0.30 = nothing seen)"),
    ObsField("bumper", 1, 0.0, 1.0, "1.0 if the bumper strip touched something this step"),
    ObsField("fitness", 1, -INF, INF, "own fitness reading at the current position"),
    ObsField("self_best", 2, -INF, INF, "own best position relative to itself"),
    ObsField("self_best_value", 1, -INF, INF, "its fitness"),
    ObsField("swarm_best", 2, -INF, INF,
             "swarm (or neighbourhood) best position as told, relative"),
    ObsField("swarm_best_value", 1, -INF, INF, "its fitness"),
    ObsField("neighbours", 5, ("-span2", "-span2", -INF, -INF, 0.0),
             ("span2", "span2", INF, INF, 1.0),
             "k nearest robots in comm range: dx, dy, dvx, dvy, valid", repeat="k"),
    ObsField("time_remaining", 1, 0.0, 1.0, "fraction of max_time left, 1 -> 0"),
    ObsField("laser", 1, 0.0, "laser_range",
             "with ``laser=True`` only: the B laser ranges, m, beam 0 first", repeat="B"),
    ObsField("since_swarm_best", 1, 0.0, 1.0,
             "memory: s since the swarm best it knows improved, / 30, <= 1", repeat="M"),
    ObsField("since_self_best", 1, 0.0, 1.0,
             "memory: s since its own best improved, / 30, <= 1", repeat="M"),
    ObsField("fitness_history", 4, -INF, INF,
             "memory: its fitness 1, 2, 4, 8 s ago minus now", repeat="M"),
    ObsField("displacement", 2, -INF, INF,
             "memory: its position estimate now minus 5 s ago, m", repeat="M"),
    ObsField("visits", 9, 0.0, 1.0,
             "memory: s spent in the 3 x 3 cells of 0.5 m round it, / 20, <= 1",
             repeat="M"),
)
MEMORY_FIELDS = tuple(f.name for f in OBSERVATION_FIELDS if f.repeat == "M")
FIELDS_BY_NAME: dict[str, ObsField] = {f.name: f for f in OBSERVATION_FIELDS}


def _count(f: ObsField, k: int, beams: int) -> int:
    """How many times field ``f`` repeats (1 unless it is per neighbour or per beam)."""
    return {"k": k, "B": beams}.get(f.repeat, 1) if f.repeat else 1


def _present(f: ObsField, beams: int, memory: bool) -> bool:
    if f.repeat == "B":
        return beams > 0
    return f.repeat != "M" or memory


def observation_layout(k_neighbours: int = 4, laser_beams: int = 0,
                       memory: bool = False) -> dict[str, slice]:
    """Names of the slices of one robot's observation vector (``laser`` only with beams,
    the memory fields only with ``memory``).

    Args:
        k_neighbours: k, the neighbours in the observation.
        laser_beams: B, the laser ranges appended (0: no laser).
        memory: whether the memory fields (:data:`MEMORY_FIELDS`) are appended.

    Returns:
        Field name -> its slice, in the order of :data:`OBSERVATION_FIELDS` (the table
        of the env's module docstring).
    """
    k, beams = int(k_neighbours), int(laser_beams)
    layout, start = {}, 0
    for f in OBSERVATION_FIELDS:
        if _present(f, beams, bool(memory)):
            stop = start + f.size * _count(f, k, beams)
            layout[f.name] = slice(start, stop)
            start = stop
    return layout


def observation_size(k_neighbours: int = 4, laser_beams: int = 0, memory: bool = False) -> int:
    """The length of one robot's observation vector (25 + 5 k + B, + 17 with memory)."""
    return max(s.stop for s in observation_layout(k_neighbours, laser_beams, memory).values())


def layout_size(layout: Mapping[str, slice]) -> int:
    """The length of the vectors that ``layout`` lays out."""
    return max(s.stop for s in layout.values())


def observation_bounds(k_neighbours: int, laser_beams: int, *, ir_range: float,
                       laser_range: float = INF, span: float = INF, memory: bool = False
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of one robot's observation, as the table gives them.

    ``ir_range`` and ``laser_range`` are the sensors' max ranges (m), ``span`` the arena's
    larger side (m): relative positions of neighbours lie within twice that.
    """
    named = {"ir_range": ir_range, "laser_range": laser_range, "span2": 2 * span,
             "-span2": -2 * span}
    k, beams = int(k_neighbours), int(laser_beams)
    layout = observation_layout(k, beams, memory)
    size = layout_size(layout)
    low = np.full(size, -np.inf, dtype=np.float32)
    high = np.full(size, np.inf, dtype=np.float32)
    for name, sl in layout.items():
        f = FIELDS_BY_NAME[name]
        count = _count(f, k, beams)
        for out, bound in ((low, f.low), (high, f.high)):
            unit = bound if isinstance(bound, tuple) else (bound,) * f.size
            values = [named[b] if isinstance(b, str) else b for b in unit]
            out[sl] = np.tile(np.asarray(values, dtype=np.float32), count)
    return low, high


def _offset(const: int, per_k: int, beams: bool = False) -> str:
    text = f"{const}+{per_k}k" if per_k else str(const)
    return text + "+B" if beams else text


def observation_table() -> str:
    """The Markdown table of the layout (slice, name, meaning), as the env's docstring shows it.

    Slices are written in terms of k (neighbours) and B (laser beams; the memory fields
    follow the laser's, and start at 25+5k without it).
    """
    rows = ["| slice | name | meaning |", "|---|---|---|"]
    const, per_k, after_b = 0, 0, False
    for f in OBSERVATION_FIELDS:
        start = _offset(const, per_k, after_b)
        if f.repeat == "k":
            per_k += f.size
        elif f.repeat == "B":
            after_b = True
        else:
            const += f.size
        if f.repeat == "B":
            where = f"{start}:{start}+B"
        elif f.size == 1 and f.repeat in (None, "M"):
            where = start
        else:
            where = f"{start}:{_offset(const, per_k, after_b)}"
        rows.append(f"| {where} | {f.name} | {f.description} |")
    return "\n".join(rows)
