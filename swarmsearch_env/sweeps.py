"""Fault-tolerance sweeps: a grid of searches, resumable, on local processes or Ray.

A sweep spec (YAML, read with a SafeLoader that refuses duplicate keys, and
checked strictly) names a grid over scenario, swarm size, policy, fault kind
and failure fraction, and the seeds to run in every cell::

    name: dropout-tolerance
    grid:
      scenario: [paper-arena]        # named scenarios or .yaml paths
      n_robots: [8, 16]              # null = the scenario's own robots
      policy: [mechanical-pso, classic-pso]
      fault_kind: [dropout]          # dropout, comm_loss, actuator, sensor, localisation
      fault_fraction: [0.0, 0.25, 0.5, 0.75]
    seeds: 50                        # a count (from seed_start) or a list of seeds
    max_time: 300.0                  # s per episode (default: the scenario's)
    layout: per_seed                 # scenario (its start poses) or per_seed (random poses)
    fault_window: [0.0, 20.0]        # s, random fault times uniform in it (default: episode)
    fault_timing: seconds            # or search: fault_window in fractions of the cell's
                                     # fault-free median search time
    fault_params: {actuator: {wheel: 1, factor: 0.0}}   # per fault kind
    policy_params: {mechanical-pso: {max_speed: 0.5}}   # per policy
    faults: []                       # extra faults in every episode, as in a scenario file
    env_options: {}                  # other EnvConfig options (k_neighbours, ...)
    out: results/dropout.jsonl

In each cell the fault is ``FaultSpec(kind, params={fraction, window,
**fault_params[kind]})``: that fraction of the swarm, drawn from the seed,
fails at random times. A fault kind ``KIND:HOW`` picks its robots or its moment
adversarially (``dropout:swarm_best``, ``dropout:nearest_target``,
``dropout:passage``: ``params.select``; ``dropout:swarm_best_near``:
``params.trigger``; see :mod:`~swarmsearch_env.faults`). The fault-free cells
(fraction 0) run once for each scenario, swarm size and policy, with fault kind
"none" (so sweeps that share a results file share them); the report shows them at
0 % for every kind. With
``fault_timing: search`` the sweep first runs the fault-free cells, then gives
each faulted cell the window ``fault_window`` times that cell's fault-free median
search time (a run that does not find the target counting as its episode's
length), so that failures come during the search whatever its length; the rows
record it (``fault_window``, ``reference_time``). Every episode becomes one row of the results file
(JSON lines): its parameters, ``key`` (a hash of the parameters and seed),
``status`` ("ok" or "error", with ``error``), ``wall_time`` (s), the code that
ran it (``swarmsearch_version``, and ``git_commit`` when the package runs from a
git checkout, else null), and every metric of
:meth:`SwarmSearchEnv.episode_metrics`, flattened (dicts to dotted keys, lists to
JSON text, non-finite numbers to null); the env's "faults" is ``fault_events``,
with the counts ``n_failed`` (robots dropped out) and ``n_faults`` (faults
started).

A sweep is resumable: rows are appended, flushed and fsynced one by one; a
re-run skips every key already in the file and runs only the missing episodes.
A last line that is not a JSON row (a kill mid-write) is cut off, and said so
on stderr; a bad line before it, or a row that is not a JSON object, stops the
sweep with the line's number (delete that line to go on). A re-run by other
code (another version or commit than the rows already there) warns on stderr:
its rows would mix with theirs. An episode that raises records an error row and
the sweep goes on; error rows count as done (delete them from the file to run
those episodes again).

Policies are names of :data:`swarmsearch_env.policies.POLICIES` (``NAME@PRESET`` for a
preset, e.g. ``mechanical-pso@paper``), learned models (``ppo-shielded:PATH``) or
``import:module:factory``, a callable ``factory(env, **params) -> policy``.

On a Ray cluster (``--address``) the driver ships its swarmsearch_env to the workers
and the text of the spec's scenario files with every task; the module of an
``import:`` policy must be installed on every node. A task whose worker or node
dies is run again on another (up to :data:`RAY_MAX_RETRIES` times), so a lost node
costs only its running episodes' time; rows are written as they arrive.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import functools
import hashlib
import inspect
import json
import math
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import EnvConfig, split_options
from .scenario import (
    FAULT_KINDS,
    Scenario,
    ScenarioError,
    get_scenario,
    load_yaml,
    scenario_from_dict,
    scenario_to_dict,
)

GRID_AXES = ("scenario", "n_robots", "policy", "fault_kind", "fault_fraction")
LAYOUTS = ("scenario", "per_seed")
FAULT_TIMINGS = ("seconds", "search")  # fault_window in s, or in fractions of the search
NO_FAULT = "none"  # the fault kind of the fault-free cells' rows (fraction 0)
BACKENDS = ("local", "ray")
_SPEC_KEYS = ("name", "grid", "seeds", "seed_start", "max_time", "layout", "fault_window",
              "fault_timing", "fault_duration", "fault_params", "policy_params", "faults",
              "env_options", "out")
# env options that the sweep itself sets, or that would drop the scenario's faults
_RESERVED_ENV_OPTIONS = ("self", "scenario", "n_robots", "max_time", "layout_seed",
                         "randomize_layout", "render_mode", "render_size")
_IMPORT_PREFIX = "import:"
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class SweepSpecError(ValueError):
    """A sweep spec that cannot run; the message names the source and the field."""


@dataclass(frozen=True)
class SweepSpec:
    """What to run: a grid of cells, each for every seed (see the module docstring)."""

    name: str = "sweep"
    scenarios: tuple[str, ...] = ("paper-arena",)
    n_robots: tuple[int | None, ...] = (None,)
    policies: tuple[str, ...] = ("mechanical-pso",)
    fault_kinds: tuple[str, ...] = ("dropout",)
    fault_fractions: tuple[float, ...] = (0.0,)
    seeds: tuple[int, ...] = (0,)
    max_time: float | None = None
    layout: str = "scenario"
    fault_window: tuple[float, float] | None = None
    fault_timing: str = "seconds"  # one of FAULT_TIMINGS
    fault_duration: float | None = None
    fault_params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    policy_params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    faults: tuple[Mapping[str, Any], ...] = ()
    env_options: Mapping[str, Any] = field(default_factory=dict)
    out: str | None = None

    def cells(self) -> list[dict[str, Any]]:
        """The grid cells, as dicts of the five grid axes.

        Returns:
            One dict per cell, keys ``scenario``, ``n_robots``, ``policy``, ``fault_kind``
            and ``fault_fraction`` (the product of the axes, in that nesting order).
        """
        return [{"scenario": s, "n_robots": n, "policy": p, "fault_kind": k, "fault_fraction": f}
                for s in self.scenarios for n in self.n_robots for p in self.policies
                for k in self.fault_kinds for f in self.fault_fractions]

    def tasks(self, reference_times: Mapping[tuple, float] | None = None
              ) -> list[dict[str, Any]]:
        """One JSON-safe task per episode (seed-major, so early rows cover every cell).

        The fault-free cells (fraction 0) come once per scenario, swarm size and policy,
        with fault kind "none". With ``fault_timing`` "search", the faulted cells need
        ``reference_times``, (scenario, n_robots, policy) -> the fault-free median search
        time, s (see :func:`reference_times`); without them only the fault-free tasks come.

        Args:
            reference_times: as above, or None.

        Returns:
            One dict per (seed, cell): ``{"key": task_key(params), "sweep": name,
            "params": params}``, params the cell's axes, the seed and the sweep's settings.
        """
        out = []
        search = self.fault_timing == "search"
        for seed in self.seeds:
            seen: set[str] = set()
            for cell in self.cells():
                faulted = cell["fault_fraction"] > 0
                if not faulted:  # the same episodes under every kind: once, as kind "none"
                    cell = {**cell, "fault_kind": NO_FAULT}
                window = list(self.fault_window) if self.fault_window and faulted else None
                extra: dict[str, Any] = {}
                if search and faulted:
                    if reference_times is None or (cell["scenario"], cell["n_robots"],
                                                     cell["policy"]) not in reference_times:
                        continue  # no fault-free run to time it by (yet)
                    else:
                        ref = reference_times[(cell["scenario"], cell["n_robots"],
                                               cell["policy"])]
                        fractions = window or [0.0, 1.0]
                        window = [round(f * ref, 6) for f in fractions]
                        extra = {"fault_timing": "search", "fault_window_search": fractions,
                                 "reference_time": ref}
                kind, _, how = cell["fault_kind"].partition(":")
                params = {
                    **cell,
                    "seed": seed,
                    "max_time": self.max_time,
                    "layout": self.layout,
                    "fault_window": window,
                    "fault_duration": self.fault_duration,
                    "fault_params": ({**self.fault_params.get(kind, {}), **_how(how)}
                                     if faulted else {}),
                    "policy_params": dict(self.policy_params.get(cell["policy"], {})),
                    "faults": [dict(f) for f in self.faults],
                    "env_options": dict(self.env_options),
                    **extra,
                }
                key = task_key(params)
                if key not in seen:
                    seen.add(key)
                    out.append({"key": key, "sweep": self.name, "params": params})
        return out

    def env_config(self) -> EnvConfig:
        """The episodes' :class:`~swarmsearch_env.config.EnvConfig`: ``max_time`` and the
        ``env_options`` that are its fields (checked, naming the field).

        Returns:
            The checked :class:`~swarmsearch_env.config.EnvConfig`.

        Raises:
            ValueError: for a bad option value (naming the field).
        """
        return task_env_config({"max_time": self.max_time, "env_options": self.env_options})


def _how(how: str) -> dict[str, Any]:
    """The fault params of the ``HOW`` of a ``KIND:HOW`` fault kind."""
    from .scenario import FAULT_SELECTS, FAULT_TRIGGERS

    if not how:
        return {}
    if how in FAULT_SELECTS:
        return {"select": how}
    if how in FAULT_TRIGGERS:
        return {"trigger": how}
    raise ValueError(f"unknown fault mode {how!r}; known: "
                     f"{', '.join(FAULT_SELECTS[1:] + FAULT_TRIGGERS[1:])}")


def reference_times(tasks: Iterable[Mapping[str, Any]], rows: Iterable[Mapping[str, Any]]
                    ) -> dict[tuple, float]:
    """(scenario, n_robots, policy) -> the median search time of its fault-free episodes, s
    (a run that did not find the target counting as its episode's length, ``time``).

    Args:
        tasks: the fault-free tasks (of :meth:`SweepSpec.tasks` without reference times).
        rows: results rows; the tasks' rows with status "ok" count.

    Returns:
        The medians, by cell (the cells with no such row are left out).
    """
    by_key = {row["key"]: row for row in rows if row.get("status") == "ok"}
    times: dict[tuple, list[float]] = {}
    for task in tasks:
        p, row = task["params"], by_key.get(task["key"])
        if row is not None and not p["fault_fraction"]:
            key = (p["scenario"], p["n_robots"], p["policy"])
            times.setdefault(key, []).append(float(row["time"]))
    return {key: float(np.median(v)) for key, v in times.items()}


def task_env_config(params: Mapping[str, Any]) -> EnvConfig:
    """The EnvConfig of one episode's parameters (its ``max_time`` and ``env_options``).

    Args:
        params: a task's ``params`` (at least ``max_time``, s or None, and ``env_options``;
            the options that are not EnvConfig fields are left out).

    Returns:
        The checked :class:`~swarmsearch_env.config.EnvConfig`.

    Raises:
        ValueError: for a bad option value (naming the field).
    """
    from .policies.sb3 import learned_env_options

    fields, _ = split_options(params["env_options"])
    # a learned policy's env observes as the model was trained, unless the sweep says otherwise
    learned = learned_env_options(str(params.get("policy", "")))
    return EnvConfig.build(max_time=params["max_time"], **{**learned, **fields})


def task_key(params: Mapping[str, Any]) -> str:
    """The row key: a hash of an episode's parameters and seed (not of the sweep name).

    Args:
        params: a task's ``params`` (JSON-able; others are hashed by their ``str``).

    Returns:
        20 hex digits of the SHA-1 of the parameters' sorted JSON.
    """
    text = json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:20]


# ------------------------------------------------------------------------------ spec reading
class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, value: object, message: str) -> SweepSpecError:
        return SweepSpecError(f"{self.source}: {path} = {value!r}: {message}")

    def mapping(self, value: object, path: str, keys: Sequence[str] | None = None
                ) -> dict[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            raise self.fail(path, value, "expected a mapping")
        if keys is not None:
            unknown = [k for k in value if k not in keys]
            if unknown:
                raise self.fail(f"{path}.{unknown[0]}" if path else str(unknown[0]), value[
                    unknown[0]], f"unknown key; known keys: {', '.join(keys)}")
        return dict(value)

    def axis(self, value: object, path: str, check: Callable[[Any, str], Any]) -> tuple:
        items = list(value) if isinstance(value, (list, tuple)) else [value]
        if not items:
            raise self.fail(path, value, "empty: the grid would have no cells")
        checked = tuple(check(x, f"{path}[{i}]") for i, x in enumerate(items))
        if len(set(checked)) != len(checked):
            raise self.fail(path, value, "repeated values")
        return checked

    def string(self, x: object, path: str) -> str:
        if not isinstance(x, str) or not x:
            raise self.fail(path, x, "expected a non-empty string")
        return x

    def integer(self, x: object, path: str, minimum: int) -> int:
        if isinstance(x, bool) or not isinstance(x, int) or x < minimum:
            raise self.fail(path, x, f"expected a whole number >= {minimum}")
        return int(x)

    def number(self, x: object, path: str, lo: float = -math.inf, hi: float = math.inf,
               positive: bool = False) -> float:
        ok = isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
        if not ok or not lo <= x <= hi or (positive and x <= 0):  # type: ignore[operator]
            bounds = "> 0" if positive else f"in [{lo}, {hi}]"
            raise self.fail(path, x, f"expected a finite number {bounds}")
        return float(x)  # type: ignore[arg-type]

    def n_robots(self, x: object, path: str) -> int | None:
        return None if x is None else self.integer(x, path, 1)

    def fault_kind(self, x: object, path: str) -> str:
        kind, _, how = str(x).partition(":")
        if not isinstance(x, str) or kind not in FAULT_KINDS:
            raise self.fail(path, x, f"unknown fault kind; known: {', '.join(FAULT_KINDS)}, "
                            "each optionally :HOW (e.g. dropout:swarm_best)")
        try:
            _how(how)
        except ValueError as exc:
            raise self.fail(path, x, str(exc)) from None
        return x

    def fraction(self, x: object, path: str) -> float:
        return self.number(x, path, 0.0, 1.0)

    def plain(self, x: object, path: str) -> Any:
        """A JSON-safe parameter value: number, string, bool, null, or lists/dicts of those."""
        if isinstance(x, Mapping):
            return {self.string(k, f"{path}"): self.plain(v, f"{path}.{k}") for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [self.plain(v, f"{path}[{i}]") for i, v in enumerate(x)]
        if x is None or isinstance(x, (str, bool, int)):
            return x
        if isinstance(x, float) and math.isfinite(x):
            return x
        raise self.fail(path, x, "expected a number, string, bool or a list/mapping of those")


def sweep_spec_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> SweepSpec:
    """Read and check a sweep spec from plain data (as YAML gives it).

    Args:
        data: the mapping (a YAML file's content).
        source: the name in error messages.

    Returns:
        The SweepSpec; a bad field is a SweepSpecError naming ``source`` and the field.
    """
    r = _Reader(source)
    d = r.mapping(data, "", _SPEC_KEYS)
    if not d:
        raise r.fail("spec", data, "empty sweep spec")
    if "grid" not in d:
        raise r.fail("grid", None, f"missing; give the grid axes {', '.join(GRID_AXES)}")
    grid = r.mapping(d["grid"], "grid", GRID_AXES)
    if not grid:
        raise r.fail("grid", d["grid"], "empty grid: give at least one axis")
    kw: dict[str, Any] = {}
    if "name" in d:
        kw["name"] = r.string(d["name"], "name")
    axes = {"scenario": ("scenarios", r.string), "n_robots": ("n_robots", r.n_robots),
            "policy": ("policies", r.string), "fault_kind": ("fault_kinds", r.fault_kind),
            "fault_fraction": ("fault_fractions", r.fraction)}
    for axis, (name, check) in axes.items():
        if axis in grid:
            kw[name] = r.axis(grid[axis], f"grid.{axis}", check)
    seeds = d.get("seeds", 1)
    if isinstance(seeds, (list, tuple)):
        kw["seeds"] = r.axis(seeds, "seeds", lambda x, p: r.integer(x, p, 0))
        if "seed_start" in d:
            raise r.fail("seed_start", d["seed_start"], "only with a seed count, not a list")
    else:
        count = r.integer(seeds, "seeds", 1)
        start = r.integer(d.get("seed_start", 0), "seed_start", 0)
        kw["seeds"] = tuple(range(start, start + count))
    if d.get("max_time") is not None:
        kw["max_time"] = r.number(d["max_time"], "max_time", positive=True)
    if "layout" in d:
        if d["layout"] not in LAYOUTS:
            raise r.fail("layout", d["layout"], f"expected one of {', '.join(LAYOUTS)}")
        kw["layout"] = d["layout"]
    if d.get("fault_window") is not None:
        w = d["fault_window"]
        if not (isinstance(w, (list, tuple)) and len(w) == 2):
            raise r.fail("fault_window", w, "expected [t0, t1] in seconds")
        t0, t1 = (r.number(x, f"fault_window[{i}]", 0.0) for i, x in enumerate(w))
        if t1 < t0:
            raise r.fail("fault_window", w, "t1 must not be before t0")
        kw["fault_window"] = (t0, t1)
    if "fault_timing" in d:
        if d["fault_timing"] not in FAULT_TIMINGS:
            raise r.fail("fault_timing", d["fault_timing"],
                         f"expected one of {', '.join(FAULT_TIMINGS)}")
        kw["fault_timing"] = d["fault_timing"]
        if kw["fault_timing"] == "search":
            if 0.0 not in kw.get("fault_fractions", SweepSpec.fault_fractions):
                raise r.fail("fault_timing", "search", "needs fault_fraction 0 in the grid "
                             "(the fault-free cells give the search times)")
            w = kw.get("fault_window")
            if w is not None and w[1] > 1.0:
                raise r.fail("fault_window", list(w), "with fault_timing search, fractions "
                             "of the search time in [0, 1]")
    if d.get("fault_duration") is not None:
        kw["fault_duration"] = r.number(d["fault_duration"], "fault_duration", positive=True)
    fault_params = r.mapping(d.get("fault_params"), "fault_params", FAULT_KINDS)
    kw["fault_params"] = {k: r.plain(r.mapping(v, f"fault_params.{k}"), f"fault_params.{k}")
                          for k, v in fault_params.items()}
    policies = kw.get("policies", SweepSpec.policies)
    policy_params = r.mapping(d.get("policy_params"), "policy_params", policies)
    kw["policy_params"] = {k: r.plain(r.mapping(v, f"policy_params.{k}"), f"policy_params.{k}")
                           for k, v in policy_params.items()}
    faults = d.get("faults") or []
    if not isinstance(faults, (list, tuple)):
        raise r.fail("faults", faults, "expected a list of faults (as in a scenario file)")
    kw["faults"] = tuple(r.plain(r.mapping(f, f"faults[{i}]"), f"faults[{i}]")
                         for i, f in enumerate(faults))
    kw["env_options"] = r.plain(r.mapping(d.get("env_options"), "env_options"), "env_options")
    if d.get("out") is not None:
        kw["out"] = r.string(d["out"], "out")
    spec = SweepSpec(**kw)
    check_spec(spec, source)
    return spec


def load_sweep_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and check a sweep spec YAML file; relative paths in it are from its folder.

    Args:
        path: the file.

    Returns:
        The SweepSpec (see :func:`sweep_spec_from_dict`).
    """
    path = Path(path)
    data = load_yaml(path.read_text(encoding="utf-8"), str(path), SweepSpecError)
    if not isinstance(data, Mapping):
        raise SweepSpecError(f"{path}: expected a mapping of sweep settings, got {data!r}")
    data = dict(data)
    grid = data.get("grid")
    if isinstance(grid, Mapping) and "scenario" in grid:  # scenario files beside the spec
        values = grid["scenario"] if isinstance(grid["scenario"], list) else [grid["scenario"]]
        grid = {**grid, "scenario": [_beside(path, v) for v in values]}
        data["grid"] = grid
    if isinstance(data.get("out"), str):
        data["out"] = os.path.normpath(path.parent / data["out"])
    return sweep_spec_from_dict(data, str(path))


def _beside(spec_path: Path, scenario: Any) -> Any:
    if isinstance(scenario, str) and scenario.endswith((".yaml", ".yml")):
        candidate = spec_path.parent / scenario
        if not Path(scenario).is_absolute() and candidate.is_file():
            return str(candidate)
    return scenario


def check_spec(spec: SweepSpec, source: str = "<spec>") -> None:
    """Everything that can fail before an episode runs: scenarios, faults, policies, options.

    Each cell is probed with its first seed.

    Args:
        spec: the sweep spec.
        source: the label of the messages (e.g. the spec's file).

    Raises:
        SweepSpecError: for an empty grid, an env option not allowed, a cell whose scenario,
            faults or ``max_time`` fail, or a policy (or its parameters) that does not load.
    """
    from .env import SwarmSearchEnv
    from .scenario import check_fault_specs

    if not spec.cells() or not spec.seeds:
        raise SweepSpecError(f"{source}: empty grid or no seeds: the sweep would run nothing")
    plumbing = set(inspect.signature(SwarmSearchEnv.__init__).parameters) - {"config",
                                                                             "options"}
    known_options = set(EnvConfig.field_names()) | plumbing
    for key in spec.env_options:
        if key in _RESERVED_ENV_OPTIONS or key not in known_options:
            allowed = sorted(known_options - set(_RESERVED_ENV_OPTIONS))
            raise SweepSpecError(f"{source}: env_options.{key}: not allowed here; allowed: "
                                 f"{', '.join(allowed)} (the grid sets scenario and n_robots)")
    try:
        spec.env_config()
    except (ValueError, TypeError) as exc:
        raise SweepSpecError(f"{source}: env_options: {exc}") from exc
    # the first seed of every cell (faulted cells of fault_timing "search" timed by 1 s)
    placeholder = {(c["scenario"], c["n_robots"], c["policy"]): 1.0 for c in spec.cells()}
    try:
        probe = [t for t in spec.tasks(placeholder) if t["params"]["seed"] == spec.seeds[0]]
    except ValueError as exc:  # a fault kind's :HOW
        raise SweepSpecError(f"{source}: grid.fault_kind: {exc}") from exc
    for task in probe:
        params = task["params"]
        where = (f"{source}: cell scenario={params['scenario']}, n_robots={params['n_robots']}, "
                 f"fault_kind={params['fault_kind']}")
        try:
            scenario = task_scenario(params)
            check_fault_specs(scenario.faults, [r.name for r in scenario.robots])
            max_time, dt = params["max_time"], scenario.timing.control_dt
            if max_time is not None and round(max_time / dt) < 1:
                raise ValueError(f"max_time: {max_time!r} is shorter than one control step "
                                 f"({dt:g} s)")
        except (ValueError, FileNotFoundError) as exc:
            raise SweepSpecError(f"{where}: {exc}") from exc
    for name in spec.policies:
        try:
            _check_policy(name, spec.policy_params.get(name, {}))
        except (ValueError, ImportError, AttributeError) as exc:
            raise SweepSpecError(f"{source}: policy {name!r}: {exc}") from exc


def _check_policy(name: str, params: Mapping[str, Any]) -> None:
    if name.startswith(_IMPORT_PREFIX):
        from .policies import import_factory

        import_factory(name)
        return
    from .policies.sb3 import is_learned, shipped_models

    if is_learned(name):
        where = name.partition(":")[2]
        if not Path(where).exists() and where not in shipped_models():
            raise ValueError(f"no model file at {where}, and no model of that name ships with "
                             f"the package (shipped: {sorted(shipped_models())})")
        return
    from .policies import make_config

    name, params = split_policy(name, params)
    make_config(name, **params)


# ------------------------------------------------------------------------------ one episode
def task_scenario(params: Mapping[str, Any], scenario_yaml: str | None = None) -> Scenario:
    """The scenario of one episode: layout and faults of its cell applied (its max_time is
    the episode's :func:`task_env_config`'s, not written into the scenario).

    ``scenario_yaml`` is the text of the cell's scenario file, read by the driver, for
    a worker on a machine that does not have the file.

    Args:
        params: a task's ``params`` (scenario, n_robots, layout, seed, the fault fields).
        scenario_yaml: the scenario file's text, or None to look the scenario up by name or
            path.

    Returns:
        The validated Scenario of the episode.

    Raises:
        ScenarioError: for an unknown scenario, or one whose robots or faults are not
            valid.
    """
    if scenario_yaml is None:
        base = get_scenario(params["scenario"])
    else:
        source = str(params["scenario"])
        base = scenario_from_dict(load_yaml(scenario_yaml, source, ScenarioError), source)
    n = params["n_robots"]
    if params["layout"] == "per_seed":
        base = base.with_robots(n or len(base.robots), int(params["seed"]))
    elif n is not None and n != len(base.robots):
        base = base.with_robots(n, 0)
    data = scenario_to_dict(base)
    faults = list(data.get("faults") or []) + [dict(f) for f in params["faults"]]
    if params["fault_fraction"] > 0:
        fault_params = {"fraction": params["fault_fraction"], **params["fault_params"]}
        if params["fault_window"] is not None:
            fault_params["window"] = list(params["fault_window"])
        faults.append({"kind": params["fault_kind"].partition(":")[0],
                       "duration": params["fault_duration"],
                       "params": fault_params})
    data["faults"] = faults
    return scenario_from_dict(data, f"{params['scenario']} (sweep cell)")


@functools.lru_cache(maxsize=1)
def code_version() -> dict[str, str | None]:
    """The code that runs episodes: the package version and its git commit (or None).

    The commit is ``git rev-parse HEAD`` in the package's folder, when that folder's
    files are tracked by git (a checkout), so that an install inside some other
    repository does not report that repository's commit.
    """
    import swarmsearch_env

    here = Path(swarmsearch_env.__file__).resolve().parent
    commit = None
    try:
        tracked = subprocess.run(["git", "ls-files", "--error-unmatch", "__init__.py"],
                                 cwd=here, capture_output=True, timeout=10)
        if tracked.returncode == 0:
            head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                  text=True, timeout=10)
            commit = (head.stdout.strip() or None) if head.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):  # no git
        commit = None
    return {"swarmsearch_version": swarmsearch_env.__version__, "git_commit": commit}


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one episode of a sweep and return its row (an error row if it raises).

    Top level and argument-only, so that spawned processes and Ray workers can run it.

    Args:
        task: one task of :meth:`SweepSpec.tasks` (``key``, ``sweep``, ``params``; and
            ``scenario_yaml`` where the driver shipped the scenario file's text).

    Returns:
        The row: the flattened parameters and metrics, ``status``, ``error`` and
        ``wall_time`` (s).
    """
    from .env import parallel_env
    from .experiments import run_episode

    params = task["params"]
    start = time.perf_counter()
    try:
        scenario = task_scenario(params, task.get("scenario_yaml"))
        _, plumbing = split_options(params["env_options"])
        env = parallel_env(scenario, config=task_env_config(params), **plumbing)
        policy = make_task_policy(params["policy"], env, params["policy_params"])
        result = run_episode(env, policy, int(params["seed"]))
        env.close()
        row = _episode_row(task, result.metrics, scenario.name)
    except Exception as exc:  # one bad episode must not stop the sweep
        row = _failed_row(task, exc)
    row["wall_time"] = time.perf_counter() - start
    return row


def run_job(tasks: Sequence[Mapping[str, Any]], arenas: int | None = None
            ) -> list[dict[str, Any]]:
    """Run the episodes of one job and return their rows, in order (see :func:`make_jobs`).

    A job of one task is :func:`run_task`. A job of several (episodes of one cell, seeds
    apart, with a hand-written policy) runs them side by side, ``arenas`` at a time, on one
    :class:`~swarmsearch_env.core.SwarmCore`, an arena that ends taking the next episode,
    the policy acting on arrays
    (:func:`~swarmsearch_env.experiments.run_batched_episodes`). Each episode is seeded as
    :func:`run_task` seeds it, and its row is that of :func:`run_task` (bit for bit but
    where a robot's several contacts are solved in another order: energy may then differ
    in the last bits, see :mod:`~swarmsearch_env.world`).
    A job that raises runs its episodes again one by one, so that errors get their rows.

    Args:
        tasks: the tasks of one job (episodes of one cell, as :func:`make_jobs` groups them).
        arenas: the episodes side by side (default: all of the job's).

    Returns:
        One row per task, in the order of ``tasks``.

    Raises:
        ValueError: for ``arenas`` below 1.
    """
    from .experiments import run_batched_episodes

    if arenas is not None and (isinstance(arenas, bool) or not isinstance(arenas, int)
                               or arenas < 1):
        raise ValueError(f"arenas must be None or an integer >= 1, got {arenas!r}")
    if len(tasks) == 1 or not _batchable(tasks[0]["params"]):
        return [run_task(task) for task in tasks]
    first = tasks[0]["params"]
    try:
        scenarios = [task_scenario(t["params"], t.get("scenario_yaml")) for t in tasks]
        policy, params = split_policy(first["policy"], first["policy_params"])
        preset = params.pop("preset", None)
        metrics = run_batched_episodes(
            policy, [int(t["params"]["seed"]) for t in tasks],
            n_arenas=min(len(tasks), arenas or len(tasks)),
            preset=preset, policy_params=params, scenarios=scenarios,
            config=task_env_config(first))
    except Exception:  # the episodes again, alone: each error gets its own row
        return [run_task(task) for task in tasks]
    rows = []
    for task, scenario, m in zip(tasks, scenarios, metrics, strict=True):
        row = _episode_row(task, m, scenario.name)
        row["wall_time"] = m.get("wall_time")
        rows.append(row)
    return rows


def _batchable(params: Mapping[str, Any]) -> bool:
    """Whether a cell's episodes can share a core: a hand-written or learned policy (not an
    imported one), simulated robots."""
    from .policies import POLICIES
    from .policies.sb3 import is_learned

    _, plumbing = split_options(params["env_options"])
    policy, _ = split_policy(params["policy"], {})
    return (policy in POLICIES or is_learned(policy)) and not plumbing


JOB_ROUNDS = 4  # a job holds up to this many arenas' worth of episodes
MIN_JOBS_PER_CELL = 2  # a cell's episodes split into at least this many jobs (if > arenas)


def make_jobs(tasks: Sequence[dict[str, Any]], arenas: int) -> list[list[dict[str, Any]]]:
    """The tasks grouped into jobs of episodes of one cell (same parameters but the seed), in
    the order of their first task; ``arenas`` 1: one job per task.

    A job runs ``arenas`` episodes at a time, an arena that ends taking the next (see
    :func:`run_job`), so that few arenas idle while the last episodes finish; it holds up
    to ``JOB_ROUNDS * arenas`` episodes (a killed sweep reruns the running jobs whole), and
    a cell of more than ``arenas`` episodes makes at least ``MIN_JOBS_PER_CELL`` jobs. A
    cell whose episodes cannot share a core (a learned or imported policy) gets a job per
    episode. The jobs do not depend on the number of workers, so neither do the rows: an
    episode runs in the same arena of the same job whatever runs the jobs. A sweep with
    fewer jobs than workers leaves workers idle: lower ``arenas`` for small sweeps.

    Args:
        tasks: the tasks to run (of :meth:`SweepSpec.tasks`).
        arenas: the episodes side by side in one job.

    Returns:
        The jobs, each a list of tasks.
    """
    if arenas <= 1:
        return [[t] for t in tasks]
    cells: dict[str, list[dict[str, Any]]] = {}
    for task in tasks:
        cell = {k: v for k, v in task["params"].items() if k != "seed"}
        cells.setdefault(task_key(cell), []).append(task)
    jobs: list[list[dict[str, Any]]] = []
    for group in cells.values():
        if _batchable(group[0]["params"]):
            # at least MIN_JOBS_PER_CELL jobs of a cell that fills more than one arena set,
            # so that a small sweep keeps two workers busy
            size = min(JOB_ROUNDS * arenas, max(arenas, -(-len(group) // MIN_JOBS_PER_CELL)))
            jobs += [group[i:i + size] for i in range(0, len(group), size)]
        else:  # learned or imported policies run one env per episode: a job each
            jobs += [[task] for task in group]
    order = {t["key"]: k for k, t in enumerate(tasks)}
    return sorted(jobs, key=lambda job: order[job[0]["key"]])


def _episode_row(task: Mapping[str, Any], episode: Mapping[str, Any],
                 scenario_name: str) -> dict[str, Any]:
    """A sweep row of one episode's metrics (dicts flattened to dotted keys)."""
    params = task["params"]
    row: dict[str, Any] = {"key": task["key"], "sweep": task["sweep"], **flatten(params),
                           **code_version()}
    metrics = dict(episode)
    for key in ("wall_time", "policy", "seed"):
        metrics.pop(key, None)
    metrics["scenario_name"] = metrics.pop("scenario", scenario_name)
    if row["n_robots"] is None:  # the scenario's own swarm: record its size
        row["n_robots"] = metrics.get("n_robots")
    metrics.pop("n_robots", None)
    metrics["fault_events"] = metrics.pop("faults", [])
    metrics["n_failed"] = len(metrics.get("failed", []))
    metrics["n_faults"] = sum(e.get("phase") == "start" for e in metrics["fault_events"])
    row["status"] = "ok"
    row["error"] = None
    for key, value in flatten(metrics).items():
        row[key if key not in row else f"metric.{key}"] = value
    return row


def _failed_row(task: Mapping[str, Any], exc: Exception) -> dict[str, Any]:
    """The row of an episode that raised ``exc``."""
    row: dict[str, Any] = {"key": task["key"], "sweep": task["sweep"],
                           **flatten(task["params"]), **code_version()}
    row["status"] = "error"
    row["error"] = f"{type(exc).__name__}: {exc}"
    row["traceback"] = "".join(traceback.format_exception(exc)[-6:])
    return row


def split_policy(name: str, params: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """A grid's policy ``NAME@PRESET`` (e.g. ``mechanical-pso@paper``) as the registered name
    and its params with ``preset``; other names as they are.

    Args:
        name: the grid's policy.
        params: its ``policy_params``.

    Returns:
        ``(name, params)``.
    """
    if name.startswith(_IMPORT_PREFIX) or "@" not in name or ":" in name:
        return name, dict(params)
    base, _, preset = name.partition("@")
    return base, {**params, "preset": preset}


def make_task_policy(name: str, env: Any, params: Mapping[str, Any]) -> Any:
    """A policy by registered name (``NAME@PRESET`` too), or ``import:module:factory``."""
    from .policies import make_policy

    name, params = split_policy(name, params)
    return make_policy(name, env, **params)


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flat JSON-safe copy: dicts to dotted keys, lists to JSON text, inf/NaN to None.

    Args:
        data: a mapping, nested or not.
        prefix: put before every key (``"a."`` for the items of ``a``).

    Returns:
        A flat dict of JSON-safe values (numpy values made plain, others by their ``str``).
    """
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, (list, tuple, np.ndarray)):
            out[name] = json.dumps(_json_safe(value), separators=(",", ":"))
        else:
            out[name] = _json_safe(value)
    return out


def _json_safe(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if value is None or isinstance(value, (str, bool, int)):
        return value
    return str(value)


# ------------------------------------------------------------------------------ results file
class ResultsFile:
    """A JSON-lines results file: append + flush + fsync per row; repairs a killed last line."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        """The results file at ``path`` (not opened or read yet).

        Args:
            path: the JSON-lines file (need not exist).
        """
        self.path = Path(path)
        self._file: Any = None

    def read(self, repair: bool = False) -> list[dict[str, Any]]:
        """All rows (see the module docstring for what is repaired and what refused).

        A last line that is not JSON (a kill mid-write) is dropped, and with ``repair``
        cut from the file (said on stderr), as is the newline a whole last row lacks
        added; a bad line before it, or a row that is not a JSON object, raises
        ValueError naming the line.

        Args:
            repair: also fix the file as above.

        Returns:
            The rows, in file order (an empty list if the file does not exist).

        Raises:
            ValueError: for a bad line that is not the last, or a row that is not an object.
        """
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        starts = np.cumsum([0] + [len(line) + 1 for line in lines[:-1]]).tolist()
        numbered = [(k + 1, line) for k, line in enumerate(lines) if line.strip()]
        rows = []
        for index, (number, line) in enumerate(numbered):
            try:
                row = json.loads(line)
            except ValueError as exc:
                if index < len(numbered) - 1:
                    raise ValueError(
                        f"{self.path}:{number}: corrupt results line ({exc}); only the last "
                        "line may be partial (a kill mid-write), so this file was edited or "
                        f"written by two sweeps at once: delete line {number} to go on"
                    ) from exc
                if repair:
                    self._cut(starts[number - 1], number, line)
                break
            if not isinstance(row, dict):
                raise ValueError(
                    f"{self.path}:{number}: a results row must be a JSON object, got "
                    f"{type(row).__name__} {line[:80].decode(errors='replace')!r}: delete "
                    f"line {number} to go on")
            rows.append(row)
        else:
            if repair and data and not data.endswith(b"\n"):  # a whole row, newline missing
                with open(self.path, "ab") as f:
                    f.write(b"\n")
                    f.flush()
                    os.fsync(f.fileno())
        return rows

    def _cut(self, offset: int, number: int, line: bytes) -> None:
        """Cut the file at ``offset``, the start of its partial last line ``number``."""
        with open(self.path, "r+b") as f:
            f.truncate(offset)
            f.flush()
            os.fsync(f.fileno())
        print(f"swarmsearch sweep: {self.path}:{number}: dropped a last line that is not a "
              f"whole row (a sweep killed mid-write?): {line[:80].decode(errors='replace')!r}",
              file=sys.stderr)

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "a", encoding="utf-8")  # closed in close()
        try:
            import fcntl

            fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not on Windows
            pass
        except OSError as exc:
            self._file.close()
            raise RuntimeError(f"{self.path} is being written by another sweep") from exc

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one row as a JSON line, flushed and fsynced (the file must be open).

        Args:
            row: a JSON-safe mapping (finite numbers only, see :func:`flatten`).

        Raises:
            ValueError: if ``row`` holds inf or NaN.
        """
        self._file.write(json.dumps(row, allow_nan=False, separators=(",", ":")) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


# ------------------------------------------------------------------------------ running
@dataclass
class SweepSummary:
    """What a run of a sweep did, and all of the spec's rows in the file afterwards."""

    path: Path
    total: int  # episodes in the spec
    done_before: int  # already in the file
    ran: int  # run now
    errors: int  # error rows among all of the spec's rows
    wall_time: float  # s of this run
    rows: list[dict[str, Any]]

    @property
    def episodes_per_second(self) -> float:
        return self.ran / self.wall_time if self.wall_time > 0 else 0.0


def run_sweep(spec: SweepSpec, out: str | os.PathLike[str] | None = None, *,
              backend: str = "local", workers: int | None = None, address: str | None = None,
              progress: bool = True, arenas: int = 8) -> SweepSummary:
    """Run the episodes of ``spec`` missing from ``out`` and append their rows.

    Args:
        spec: the sweep.
        out: the results file (JSON lines; default: the spec's ``out``, else NAME.jsonl).
        backend: "local" (spawned processes) or "ray".
        workers: processes or Ray CPUs (see below).
        address: a Ray cluster's HEAD:PORT.
        progress: a progress bar on stderr.
        arenas: episodes of a cell side by side per job (see below; default 8, 1 for one
            env per episode).

    Returns:
        The :class:`SweepSummary` (counts, wall time, the spec's rows).

    ``workers`` defaults to all cores (local) or the cluster's CPUs (Ray); 1
    runs in this process. Local workers are spawned processes, so a script that
    calls this needs the usual ``if __name__ == "__main__":`` guard; they exit
    when this process dies, however it dies (SIGKILL included). ``arenas`` > 1 runs up
    to that many episodes of a cell side by side in one core per job (:func:`run_job`;
    hand-written and learned policies), several times faster per worker; their rows are those of one
    env per episode (:func:`run_job`), and the same whatever ``workers``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if isinstance(arenas, bool) or not isinstance(arenas, int) or arenas < 1:
        raise ValueError(f"arenas must be an integer >= 1, got {arenas!r}")
    check_spec(spec)  # a hand-built spec gets the checks a YAML one had
    if backend == "ray":
        _import_ray()  # a clear error before the results file is touched
    path = Path(out or spec.out or f"{spec.name}.jsonl")
    results = ResultsFile(path)
    tasks = spec.tasks()  # with fault_timing "search": the fault-free ones first
    search = spec.fault_timing == "search"
    total = len(tasks) + (len(spec.seeds) * sum(c["fault_fraction"] > 0 for c in spec.cells())
                          if search else 0)
    keys = {t["key"] for t in tasks}
    results.open()  # lock first, then read: no other sweep can append meanwhile
    try:
        every = results.read(repair=True)
        existing = [row for row in every if row.get("key") in keys]
        if search:
            later = spec.tasks(reference_times(tasks, existing))  # known if phase 1 was done
            existing += [row for row in every if row.get("key") in
                         {t["key"] for t in later} - keys]
        _warn_other_code(path, existing)
        done = {row["key"] for row in existing}
        todo = [t for t in tasks if t["key"] not in done]
        start = time.perf_counter()
        bar = _progress_bar(spec.name, total, len(done), progress)
        errors = 0

        def on_row(row: dict[str, Any]) -> None:
            nonlocal errors
            if row.get("key") in done:  # an episode of a partly done job, run again
                return
            results.append(row)
            errors += row.get("status") != "ok"
            bar.update(1)
            bar.set_postfix(errors=errors, refresh=False)

        try:
            # the jobs of the whole sweep, so that a resumed sweep runs each episode in
            # the arena and job it had: a partly done job runs whole, writing only the
            # rows it lacked (the same rows as an uninterrupted sweep)
            def run(batch: list[dict[str, Any]]) -> None:
                jobs = [job for job in make_jobs(batch, arenas)
                        if any(t["key"] not in done for t in job)]
                if not jobs:
                    return
                if backend == "ray":
                    _run_ray(jobs, workers, address, on_row, arenas)
                else:
                    _run_local(jobs, workers or os.cpu_count() or 1, on_row, arenas)

            run(tasks)
            if search:  # phase 2: the faulted cells, timed by the fault-free searches
                first = [row for row in _unique(results.read()) if row.get("key") in keys]
                refs = reference_times(tasks, first)
                untimed = sorted({(c["scenario"], c["n_robots"], c["policy"])
                                  for c in spec.cells() if c["fault_fraction"] > 0} - set(refs),
                                 key=str)
                if untimed:  # every fault-free episode of the cell recorded an error
                    print(f"swarmsearch sweep: no fault-free episode of {untimed} ran without "
                          "error, so their faulted cells have no search time to be timed by "
                          "and are not run", file=sys.stderr)
                faulted = spec.tasks(refs)
                faulted = [t for t in faulted if t["params"]["fault_fraction"] > 0]
                todo += [t for t in faulted if t["key"] not in done]
                keys |= {t["key"] for t in faulted}
                run(faulted)
        finally:
            bar.close()
        wall = time.perf_counter() - start
    finally:
        results.close()
    rows = [row for row in _unique(results.read()) if row.get("key") in keys]
    return SweepSummary(path, total, len(done), len(todo),
                        sum(row.get("status") != "ok" for row in rows), wall, rows)


def _warn_other_code(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Say on stderr if rows already in the file were run by other code than this."""
    ours = code_version()
    fields = tuple(ours)
    theirs: dict[tuple, int] = {}
    for row in rows:
        version = tuple(row.get(f) for f in fields)
        if version != tuple(ours.values()):
            theirs[version] = theirs.get(version, 0) + 1
    if not theirs:
        return

    def name(version: tuple) -> str:
        if version == (None, None):
            return "no recorded version"
        return f"swarmsearch {version[0]}, commit {version[1] or 'unknown'}"

    listing = "; ".join(f"{n} rows by {name(v)}" for v, n in sorted(theirs.items(), key=str))
    print(f"swarmsearch sweep: warning: {path} has rows of this sweep run by other code "
          f"({listing}); this is {name(tuple(ours.values()))}. The new rows would mix with "
          "them: give another results file (--out) to keep them apart", file=sys.stderr)


def _unique(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    seen: set[Any] = set()
    out = []
    for row in rows:
        if row.get("key") not in seen:
            seen.add(row.get("key"))
            out.append(row)
    return out


def _progress_bar(name: str, total: int, initial: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="ep", disable=not enabled,
                dynamic_ncols=True, smoothing=0.05, file=sys.stderr)


def _error_row(task: Mapping[str, Any], message: str) -> dict[str, Any]:
    return {"key": task["key"], "sweep": task["sweep"], **flatten(task["params"]),
            **code_version(), "status": "error", "error": message, "wall_time": None}


def _run_local(jobs: list[list[dict[str, Any]]], workers: int,
               on_row: Callable[[dict[str, Any]], None], arenas: int = 1) -> None:
    """Spawned worker processes; a job whose process dies is retried alone, then recorded."""
    if workers <= 1:
        for job in jobs:
            for row in run_job(job, arenas):
                on_row(row)
        return
    with _single_threaded_children():
        _run_pool(jobs, workers, on_row, arenas)


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """One BLAS thread per spawned worker (unless the user set one), as Ray does.

    The env's small matrix products gain nothing from threads, and N workers x N
    threads oversubscribe the cores (half the episodes/s on 2 cores).
    """
    saved = {name: os.environ.get(name) for name in _THREAD_VARIABLES}
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_WATCH_PERIOD = 0.5  # s between a worker's checks that the sweep's process is alive


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: end this worker when the sweep's process ``parent`` dies.

    A killed sweep (even SIGKILL, which runs no cleanup) must not leave its workers
    running. On Linux the kernel kills the worker when its parent dies (prctl
    PR_SET_PDEATHSIG); everywhere, a daemon thread also checks every 0.5 s that the
    worker's parent is still ``parent`` (an orphan is adopted by another process).
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(_WATCH_PERIOD)
        os._exit(1)

    if os.getppid() != parent:  # died before the prctl took effect
        os._exit(1)
    threading.Thread(target=watch, name="sweep-parent-watchdog", daemon=True).start()


def _pool(workers: int, context: Any) -> ProcessPoolExecutor:
    """Spawned worker processes that exit when this process dies."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=context,
                               initializer=_exit_with_parent, initargs=(os.getpid(),))


def _run_pool(jobs: list[list[dict[str, Any]]], workers: int,
              on_row: Callable[[dict[str, Any]], None], arenas: int = 1) -> None:
    context = multiprocessing.get_context("spawn")
    queue = deque(jobs)
    while queue:
        suspects: list[list[dict[str, Any]]] = []
        pool = _pool(min(workers, len(queue)), context)
        running: dict[Future, list[dict[str, Any]]] = {}
        broken = False
        try:
            while (queue or running) and not (suspects or broken):
                while queue and len(running) < 2 * workers and not broken:
                    job = queue.popleft()
                    try:
                        running[pool.submit(run_job, job, arenas)] = job
                    except BrokenProcessPool:
                        queue.appendleft(job)
                        broken = True
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    job = running.pop(future)
                    try:
                        rows = future.result()
                    except BrokenProcessPool:
                        suspects.append(job)
                        continue
                    for row in rows:
                        on_row(row)
            suspects.extend(running.values())  # the pool broke: every running job is a suspect
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        for job in suspects:  # one task at a time: a process that dies now was killed by it
            for task in job:
                _run_alone(task, context, on_row)


def _run_alone(task: dict[str, Any], context: Any,
               on_row: Callable[[dict[str, Any]], None]) -> None:
    with _pool(1, context) as pool:
        try:
            on_row(pool.submit(run_task, task).result())
        except BrokenProcessPool:
            on_row(_error_row(task, "worker process died running this episode"))


def _import_ray() -> Any:
    from .extras import install_hint

    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(f"the ray backend needs Ray, the 'ray' extra: {install_hint('ray')}, "
                           "or pip install 'ray[default]>=2.30'; or use --backend local") from exc
    return ray


RAY_MAX_RETRIES = 3  # a task whose worker process or node dies runs again, up to 3 times


def _run_ray(jobs: list[list[dict[str, Any]]], workers: int | None, address: str | None,
             on_row: Callable[[dict[str, Any]], None], arenas: int = 1) -> None:
    """Ray tasks on a running instance, a cluster at ``address``, or a new local instance.

    To a cluster the driver ships its own swarmsearch_env (:func:`ray_runtime_env`), so
    the other machines need Ray and swarmsearch's dependencies, not swarmsearch. A task
    whose worker process or node dies is run again elsewhere (``max_retries``); rows are
    written as they arrive, so a sweep killed with its driver resumes from the file.
    """
    ray = _import_ray()
    started = False
    shipped = False
    if not ray.is_initialized():
        if address:
            with tempfile.TemporaryDirectory(prefix="swarmsearch-ray-") as empty:
                ray.init(address=address, log_to_driver=False,
                         runtime_env=ray_runtime_env(empty))
            shipped = True
        else:
            here = str(Path(__file__).resolve().parent.parent)
            path = os.pathsep.join([here, *filter(None, [os.environ.get("PYTHONPATH")])])
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     runtime_env={"env_vars": {"PYTHONPATH": path}})
        started = True
    try:
        # run_job never raises (an episode's exception is its error row): retry only on
        # the loss of its worker or node, never on an exception
        remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES,
                            retry_exceptions=False)(run_job)
        version = code_version()  # the shipped code is the driver's
        queue = deque(_with_scenario_files(job) for job in jobs)
        running: dict[Any, list[dict[str, Any]]] = {}
        while queue or running:
            # two jobs per CPU in flight, counting the CPUs now (nodes come and go)
            slots = max(1, int(workers or ray.cluster_resources().get("CPU", 1)))
            while queue and len(running) < 2 * slots:
                job = queue.popleft()
                running[remote.remote(job, arenas)] = job
            finished, _ = ray.wait(list(running), num_returns=1)
            for ref in finished:
                job = running.pop(ref)
                try:
                    rows = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    rows = [_error_row(task, f"ray: {type(exc).__name__}: {exc}"[:2000])
                            for task in job]
                for row in rows:
                    on_row({**row, **version} if shipped else row)
    finally:
        if started:
            ray.shutdown()


def ray_runtime_env(working_dir: str) -> dict[str, Any]:
    """The runtime environment that ships this swarmsearch_env to a cluster's workers.

    ``py_modules`` uploads the package folder; the workers import it from Ray's
    runtime-env cache. ``working_dir`` must be an empty folder: without one, Ray puts
    the driver's current folder first on the workers' path, and a checkout at that
    path on another machine would be imported instead of the shipped code.
    """
    package = str(Path(__file__).resolve().parent)
    return {"py_modules": [package], "working_dir": working_dir,
            "excludes": ["__pycache__/", "*.pyc"]}


def _with_scenario_files(tasks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Tasks carrying the text of their scenario files, which other machines lack."""
    texts: dict[str, str] = {}
    out = []
    for task in tasks:
        name = task["params"]["scenario"]
        if _is_scenario_file(name):
            if name not in texts:
                texts[name] = Path(name).read_text(encoding="utf-8")
            task = {**task, "scenario_yaml": texts[name]}
        out.append(task)
    return out


def _is_scenario_file(name: str) -> bool:
    return name.endswith((".yaml", ".yml")) or Path(name).is_file()


# ------------------------------------------------------------------------------ report
_GROUP = ("scenario", "fault_kind", "n_robots", "policy", "fault_fraction")


def summarize(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One line per cell: episodes, errors, success rate (95 % Wilson interval), search times,
    the failures scheduled and realised.

    The fault-free cells (fault kind "none") are shown for every fault kind of the rows.

    Args:
        rows: results rows (of :class:`ResultsFile`); error rows count as ``errors`` only.

    Returns:
        One dict per cell (scenario, fault_kind, n_robots, policy, fault_fraction), sorted,
        with ``episodes``, ``errors``, ``success_rate`` and its ``success_lo95`` /
        ``success_hi95``, ``search_time_mean`` / ``_median`` / ``_p90`` (s, successful runs),
        ``failed_mean``, ``scheduled_fraction`` (the fraction rounded to whole robots),
        ``realised_fraction`` (None where there is nothing to count), ``unfired`` and
        ``pending`` (faults whose trigger never came, and whose time never came, per run).
    """
    rows = list(rows)
    cells: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in rows:
        cells.setdefault(tuple(row.get(k) for k in _GROUP), []).append(row)
    kinds = sorted({row.get("fault_kind") for row in rows} - {NO_FAULT}, key=_sort_key)
    for (scenario, kind, n, policy, fraction), group in list(cells.items()):
        if kind == NO_FAULT and kinds:  # the fault-free runs, for every kind
            del cells[(scenario, kind, n, policy, fraction)]
            for other in kinds:
                cells.setdefault((scenario, other, n, policy, fraction), group)
    table = []
    for cell, group in sorted(cells.items(), key=lambda kv: tuple(map(_sort_key, kv[0]))):
        ok = [r for r in group if r.get("status") == "ok"]
        wins = [r for r in ok if r.get("success")]
        times = np.array([r["search_time"] for r in wins if r.get("search_time") is not None])
        lo, hi = _wilson(len(wins), len(ok))
        n = ok[0].get("n_robots") if ok else None
        fraction = cell[-1] or 0.0
        table.append({
            **dict(zip(_GROUP, cell, strict=True)),
            "episodes": len(ok),
            "errors": len(group) - len(ok),
            "success_rate": len(wins) / len(ok) if ok else None,
            "success_lo95": lo,
            "success_hi95": hi,
            "search_time_mean": float(times.mean()) if times.size else None,
            "search_time_median": float(np.median(times)) if times.size else None,
            "search_time_p90": float(np.percentile(times, 90)) if times.size else None,
            "failed_mean": float(np.mean([r.get("n_failed", 0) for r in ok])) if ok else None,
            "scheduled_fraction": round(fraction * n) / n if n else None,
            "realised_fraction": _mean_realised(ok) if fraction else (0.0 if ok else None),
            "unfired": _mean_of(ok, "fault_plan.unfired") if fraction else None,
            "pending": _mean_of(ok, "fault_plan.pending") if fraction else None,
        })
    return table


def _mean_of(rows: Sequence[Mapping[str, Any]], key: str) -> float | None:
    values = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(values)) if values and len(values) == len(rows) else None


def realised_fraction(row: Mapping[str, Any]) -> float | None:
    """The share of the swarm that the cell's fault hit in this run, or None if unknown.

    The scheduled fraction is rounded to whole robots, and a robot due to fail after
    the search ended never does: the robots that dropped out (the row's ``failed``) for
    dropout, the robots whose fault of the cell's kind started (``fault_events``) else.
    The scenario's own faults count too (e.g. Sec. 4.2's robot 4).
    """
    n = row.get("n_robots")
    if not n:
        return None
    kind = str(row.get("fault_kind") or "").partition(":")[0]
    if kind == "dropout":
        failed = row.get("failed")
        return None if failed is None else len(set(json.loads(failed))) / n
    events = row.get("fault_events")
    if events is None:
        return None
    hit = {e.get("robot") for e in json.loads(events)
           if e.get("kind") == kind and e.get("phase") == "start"}
    return len(hit) / n


def _mean_realised(rows: Sequence[Mapping[str, Any]]) -> float | None:
    values = [v for v in map(realised_fraction, rows) if v is not None]
    return float(np.mean(values)) if values and len(values) == len(rows) else None


def _sort_key(value: Any) -> tuple:
    return (value is None, str(type(value)), value if value is not None else 0)


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float | None, float | None]:
    if n == 0:
        return None, None
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def markdown_table(table: Sequence[Mapping[str, Any]]) -> str:
    """The summary as a Markdown table.

    Args:
        table: the lines of :func:`summarize`.

    Returns:
        The table's Markdown text, a line per cell ("-" for None).
    """
    columns = [*_GROUP, "episodes", "errors", "success_rate", "success_lo95", "success_hi95",
               "search_time_mean", "search_time_median", "failed_mean", "scheduled_fraction",
               "realised_fraction", "unfired", "pending"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for line in table:
        lines.append("| " + " | ".join(_fmt(line.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"


_MARKERS = "osD^vP"
_DASHES = ("-", "--", "-.", ":")


def _column(group: Sequence[Mapping[str, Any]], name: str) -> np.ndarray:
    return np.array([np.nan if g[name] is None else g[name] for g in group], dtype=float)


def write_report(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike[str],
                 title: str = "sweep") -> dict[str, Path]:
    """Plot success rate and search time against the share failed, as small multiples (a
    panel per scenario, a line per policy); write the table (MD, CSV).

    Args:
        rows: results rows.
        out_dir: the folder to write to (made if missing).
        title: the report's title.

    Returns:
        The files written: ``"markdown"`` (summary.md), ``"csv"`` (summary.csv), ``"plot"``
        (success_vs_failures.png, the first fault kind and swarm size) and, for each other
        pair, ``"plot:KIND:N"`` (success_vs_failures-KIND-N.png).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = summarize(rows)
    paths = {"markdown": out / "summary.md", "csv": out / "summary.csv",
             "plot": out / "success_vs_failures.png"}
    paths["markdown"].write_text(f"# {title}\n\n" + markdown_table(table), encoding="utf-8")
    with open(paths["csv"], "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(table[0]) if table else list(_GROUP))
        writer.writeheader()
        writer.writerows(table)

    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for line in table:
        groups.setdefault((line["fault_kind"], line["n_robots"]), []).append(line)
    for k, ((kind, n), group) in enumerate(groups.items()):
        name = "plot" if k == 0 else f"plot:{kind}:{n}"
        file = ("success_vs_failures.png" if k == 0 else
                f"success_vs_failures-{str(kind).replace(':', '-')}-{n}.png")
        paths[name] = out / file
        _small_multiples(group, paths[name], f"{title}: {kind}, {n} robots")
    return paths


def _small_multiples(table: Sequence[Mapping[str, Any]], path: Path, title: str) -> None:
    """A panel per scenario (success above, median search time below), a line per policy
    with its 95 % band, against the share of the swarm failed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = sorted({t["scenario"] for t in table}, key=_sort_key)
    policies = sorted({t["policy"] for t in table}, key=_sort_key)
    realised = all(t["realised_fraction"] is not None for t in table)
    cols = len(scenarios)
    fig, axes = plt.subplots(2, cols, figsize=(2.9 * cols + 1.2, 5.6), squeeze=False,
                             sharex=True)
    step = 0.8 if len(policies) > 1 else 0.0  # points: lines that coincide both show
    for c, scenario in enumerate(scenarios):
        ax_s, ax_t = axes[0, c], axes[1, c]
        for k, policy in enumerate(policies):
            line = sorted((t for t in table if t["scenario"] == scenario
                           and t["policy"] == policy), key=lambda t: t["fault_fraction"])
            if not line:
                continue
            x = 100 * _column(line, "realised_fraction" if realised else "scheduled_fraction")
            x = x + step * (k - (len(policies) - 1) / 2)
            rate = 100 * _column(line, "success_rate")
            low, high = 100 * _column(line, "success_lo95"), 100 * _column(line, "success_hi95")
            style = {"marker": _MARKERS[k % len(_MARKERS)], "ls": _DASHES[k % len(_DASHES)],
                     "color": f"C{k % 10}", "ms": 4, "label": str(policy)}
            ax_s.fill_between(x, low, high, color=f"C{k % 10}", alpha=0.12, lw=0)
            ax_s.plot(x, rate, **style)
            ax_t.plot(x, _column(line, "search_time_median"), **style)
        ax_s.set_title(str(scenario), fontsize=9)
        ax_s.set_ylim(-2, 104)
        ax_t.set_ylim(bottom=0)
        for ax in (ax_s, ax_t):
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=8)
        ax_t.set_xlabel("failed, % of the swarm", fontsize=8)
    axes[0, 0].set_ylabel("success, % (95 % band)", fontsize=8)
    axes[1, 0].set_ylabel("median search time, s\n(runs that found it)", fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=8, frameon=False)
    note = ("x: the share that failed, mean of each cell's runs" if realised
            else "x: the share scheduled to fail, rounded to whole robots")
    fig.suptitle(title, fontsize=10)
    if step:
        note += (f"; lines shifted by up to \u00b1{step * (len(policies) - 1) / 2:.1f} points "
                 "so that lines that coincide both show")
    fig.text(0.01, 0.01, note, fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.03, 1 - 1.3 / (2.9 * cols + 1.2), 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------ command line
def main_sweep(args: Any) -> int:
    """``swarmsearch sweep SPEC.yaml``: 0 if every episode ran, 1 if some recorded errors.

    Args:
        args: the parsed command line (``spec``, ``out``, ``workers``, ``backend``,
            ``address``, ``report`` and optionally ``arenas``).

    Returns:
        The exit code: 0, 1, or 2 if the sweep could not run (Ray missing, the results
        file locked by another sweep).

    Raises:
        ValueError: if ``--workers`` is below 1.
    """
    spec = load_sweep_spec(args.spec)
    out = args.out or spec.out or str(Path(args.spec).with_suffix(".jsonl"))
    if Path(out).is_dir():
        raise ValueError(f"--out {out}: a folder; give the results file (JSON lines), e.g. "
                         f"{Path(out) / (spec.name + '.jsonl')}")
    workers = args.workers
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    try:
        summary = run_sweep(spec, out, backend=args.backend, workers=workers,
                            address=args.address, progress=True,
                            arenas=getattr(args, "arenas", 8))
    except RuntimeError as exc:  # Ray missing, results file locked by another sweep
        print(f"swarmsearch sweep: error: {exc}", file=sys.stderr)
        return 2
    print(f"{spec.name}: {summary.total} episodes, {summary.done_before} already done, "
          f"{summary.ran} run now in {summary.wall_time:.1f} s "
          f"({summary.episodes_per_second:.2f} episodes/s, {args.backend}); "
          f"{summary.errors} errors; results in {summary.path}")
    if args.report:
        paths = write_report(summary.rows, args.report, title=spec.name)
        print(markdown_table(summarize(summary.rows)))
        print("report: " + ", ".join(str(p) for p in paths.values()))
    return 1 if summary.errors else 0


__all__ = [
    "BACKENDS",
    "FAULT_TIMINGS",
    "NO_FAULT",
    "GRID_AXES",
    "LAYOUTS",
    "ResultsFile",
    "SweepSpec",
    "SweepSpecError",
    "SweepSummary",
    "check_spec",
    "flatten",
    "load_sweep_spec",
    "main_sweep",
    "markdown_table",
    "reference_times",
    "split_policy",
    "make_jobs",
    "run_job",
    "run_sweep",
    "run_task",
    "summarize",
    "sweep_spec_from_dict",
    "task_env_config",
    "task_key",
    "task_scenario",
    "write_report",
]
