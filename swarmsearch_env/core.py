"""The simulation core: A arenas of one configuration stepped as one, arrays in and out.

:class:`SwarmCore` owns everything a step computes: the robots' drive and bodies (one pymunk
Space, see :class:`~swarmsearch_env.world.World`), the IR sensors and laser, localisation,
the fitness field, comms, faults, rewards, termination and the episode metrics. Every
quantity has a leading arena axis (A, N, ...), the shape VMAS gives its scenarios, so that
the cost of Python is paid once per step, not once per arena. The views are thin:

- :class:`~swarmsearch_env.env.SwarmSearchEnv`, the PettingZoo ParallelEnv, is the A = 1
  view (dicts of agents, agent removal, per-step events in the infos, ``state()``, render,
  real robots);
- :class:`~swarmsearch_env.vector.BatchedVecEnv`, the SB3 VecEnv, is the A-arena view;
- the hand-written policies act on its arrays (:func:`~swarmsearch_env.policies.make_array_policy`)
  and :func:`~swarmsearch_env.experiments.run_batched_episodes` plays episodes on it.

Random streams are per arena (:func:`arena_stream`): arena ``a`` of a core reset with seed
``s`` draws everything (its random layouts, fault plans and every step's noise) from
``SeedSequence(s, spawn_key=(a,))``, and an arena restarted with an episode seed ``e``
(:meth:`SwarmCore.reset_arenas`) from ``SeedSequence(e, spawn_key=(0,))``, the stream of a
PettingZoo env reset with ``seed=e``. So an arena's trajectory does not depend on how many
arenas run beside it, nor on when the others restart: arena ``a`` sits at the same place of
the shared Space whatever A (a fixed grid), and only its own events draw from its stream.

Episode rules (shared by every view): the commands of robots that are not live (dropped out,
or in an arena that has ended) are ignored, not validated; those of live robots must be
finite real numbers and are clipped to the action space (documented clip). A dropped-out
robot stops, stays in the world as an obstacle and from the step it fails reports a zero
observation and zero reward. An arena ends when a robot centre is within the target radius
(found), at ``max_time`` (time limit) or when every robot has failed; an ended arena is held
as it ended (its robots brake, same observations, zero rewards) until it is restarted.

Real robots (one arena only) are served by a :class:`~swarmsearch_env.backends.RealRobots`
backend: each step the core hands it the commands and takes back measured poses, failures
and IR readings; pacing (real time or lockstep) is the backend's.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np

from .backends.fleet import PROXY_MODES, RealRobots
from .comms import Comms, nearest_neighbours
from .config import EnvConfig, RewardWeights, check_choice, check_seed
from .faults import FaultContext, FaultInjector
from .fields import DistanceField, Field, make_field
from .memory import RobotMemory
from .observation import layout_size, observation_bounds, observation_layout, observation_size
from .robotino import RobotinoParams, make_params
from .scenario import Scenario, ScenarioError, get_scenario, random_layout
from .sensors import (
    ArenaGeometry,
    IRSensors,
    IRSpec,
    LaserScanner,
    LaserSpec,
    StaticGeometry,
    cast_rays,
)
from .world import World

LayoutSource = Callable[[], Scenario]
LAYOUT_RETRIES = 10  # new random layouts drawn when one cannot be built
# m either way along a robot's narrowest axis's passage that must be narrow too (a corner's
# diagonal is narrow only at the corner)
PASSAGE_PROBE = 0.1
MAX_ARENAS = 65_536  # arenas of one core: beyond it a typo (each arena holds its own world)


# ---------------------------------------------------------------------- random streams
def arena_stream(seed: int, arena: int = 0) -> np.random.Generator:
    """The random stream of arena ``arena`` of a core reset with ``seed``.

    ``SeedSequence(seed, spawn_key=(arena,))`` is child ``arena`` of
    ``SeedSequence(seed).spawn(n)`` for any n, so the stream does not depend on the number
    of arenas; a single env reset with ``seed`` uses arena 0's.

    Args:
        seed: the core's (or the episode's) seed.
        arena: the arena index.

    Returns:
        A numpy Generator.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(arena,)))


class ArenaStreams:
    """One random stream per arena, drawn from as one Generator (the methods the core uses).

    A draw of ``size`` (S0, ...) splits its first axis into A equal blocks (S0 = A k: arena
    ``a``'s rows are ``a k:(a + 1) k``, e.g. (A, N, 2) or (A N, 9)) and fills each block from
    its own arena's generator. Only the arenas in :attr:`active` draw (the others' blocks
    are zero and their streams do not move), so an arena's numbers depend only on its own
    events.
    """

    def __init__(self, generators: Sequence[np.random.Generator]) -> None:
        self.generators = list(generators)
        self.active = np.ones(len(self.generators), bool)

    def _draw(self, method: str, size: Any, **kwargs: Any) -> np.ndarray:
        shape = (size,) if isinstance(size, numbers.Integral) else tuple(size)
        n = len(self.generators)
        if not shape or shape[0] % n:
            raise ValueError(f"a draw of shape {shape} does not split into {n} arenas")
        rows = shape[0] // n
        out = np.zeros(shape)
        for a in np.flatnonzero(self.active).tolist():
            out[a * rows:(a + 1) * rows] = getattr(self.generators[a], method)(
                size=(rows,) + shape[1:], **kwargs)
        return out

    def normal(self, loc: float = 0.0, scale: float = 1.0, size: Any = None) -> np.ndarray:
        """Gaussian numbers, arena by arena (``numpy.random.Generator.normal``)."""
        return self._draw("normal", size, loc=loc, scale=scale)

    def standard_normal(self, size: Any = None) -> np.ndarray:
        """Standard Gaussian numbers, arena by arena."""
        return self._draw("standard_normal", size)

    def random(self, size: Any = None) -> np.ndarray:
        """Uniform numbers in [0, 1), arena by arena."""
        return self._draw("random", size)


# ---------------------------------------------------------------------- scenarios
GENERATED = ("random", "traps", "traps-heldout")  # scenario names of generated layouts


def layout_family(scenario: Any, config: EnvConfig) -> str:
    """The layout family a scenario name plays: "random" the config's ``layout_family``,
    "traps" and "traps-heldout" their own (a config naming another family is an error)."""
    if not isinstance(scenario, str) or scenario == "random":
        return config.layout_family
    if scenario in GENERATED:
        if config.layout_family not in ("boxes", scenario):
            raise ValueError(f"scenario {scenario!r} is the layout family {scenario!r}; "
                             f"layout_family={config.layout_family!r} contradicts it")
        return scenario
    return config.layout_family


def generate_layout(seed: int, n_robots: int, field: str = "distance",
                    family: str = "boxes") -> Scenario:
    """Layout ``seed`` of a family: "boxes" (:func:`~.scenario.random_layout`) or a trap
    family (:func:`~.traps.trap_layout`)."""
    if family == "boxes":
        return random_layout(seed, n_robots=n_robots, field=field)
    from .traps import trap_layout

    return trap_layout(seed, n_robots=n_robots, field=field, family=family)


def resolve_scenario(scenario: str | Scenario, config: EnvConfig) -> Scenario:
    """The Scenario a core plays: a name, a generated layout ("random", "traps",
    "traps-heldout", seeded with ``config.layout_seed``) or a Scenario, re-placed for
    ``config.n_robots`` robots."""
    if isinstance(scenario, Scenario):
        s = scenario
    elif scenario in GENERATED:
        s = generate_layout(config.layout_seed, config.n_robots or 8, config.layout_field,
                            layout_family(scenario, config))
    else:
        s = get_scenario(scenario)
    if config.n_robots is not None and config.n_robots != len(s.robots):
        s = s.with_robots(config.n_robots, config.layout_seed)
    return s


def with_real_robots(scenario: Scenario, real_robots: Mapping[str, str]) -> Scenario:
    """The scenario with the named robots driven through their REST interface (name -> URL)."""
    names = [r.name for r in scenario.robots]
    unknown = sorted(set(real_robots) - set(names))
    if unknown:
        raise ValueError(f"real_robots names {unknown}, not in the scenario's robots {names}")
    robots = tuple(dataclasses.replace(r, kind="real", url=real_robots[r.name])
                   if r.name in real_robots else r for r in scenario.robots)
    return dataclasses.replace(scenario, robots=robots)


def draw_random_layout(rng: np.random.Generator, n_robots: int, max_time: float | None = None,
                       field: str = "distance", family: str = "boxes") -> Scenario:
    """A random layout of ``family`` seeded from ``rng``, with ``field``; one that cannot
    be built is skipped for the next draw (up to LAYOUT_RETRIES times), so runs stay
    repeatable.

    ``max_time`` (if given) replaces the layout's ``timing.max_time``; the core does not need
    it, it takes its time limit from its :class:`~.config.EnvConfig`.
    """
    for attempt in range(LAYOUT_RETRIES + 1):
        try:
            layout = generate_layout(int(rng.integers(2**31)), n_robots, field, family)
            break
        except ScenarioError:
            if attempt == LAYOUT_RETRIES:
                raise ScenarioError(f"no random layout for {n_robots} robots could be "
                                    f"built in {LAYOUT_RETRIES + 1} draws") from None
    if max_time is None:
        return layout
    return dataclasses.replace(layout, timing=dataclasses.replace(layout.timing,
                                                                  max_time=max_time))


def _all_exact_distance(fields: list[Field]) -> bool:
    """True if every field is the noise-free distance (the vectorised fast path)."""
    return all(type(f) is DistanceField and f.noise_std == 0.0 for f in fields)


def _polygons(scenario: Scenario) -> list[np.ndarray]:
    return [np.asarray(o.vertices()) for o in scenario.obstacles]


def _geometry(scenario: Scenario) -> StaticGeometry:
    return StaticGeometry.from_polygons(_polygons(scenario), scenario.arena.bounds())


def _make_field(scenario: Scenario) -> Field:
    f = scenario.field
    return make_field(f.kind, f.target, f.params, obstacles=_polygons(scenario))


# ---------------------------------------------------------------------- the step's pieces
def build_observations(
    layout: dict[str, slice],
    estimate: np.ndarray,
    poses: np.ndarray,
    velocities: np.ndarray,
    ir: np.ndarray,
    bumper: np.ndarray,
    fitness: np.ndarray,
    comms: Comms,
    neighbours: np.ndarray | None,
    elapsed: float | np.ndarray,
    laser: np.ndarray | None = None,
    memory: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Observations laid out as ``layout`` names them.

    Args:
        layout: the slices of the observation table (``observation_layout``).
        estimate: (..., N, 2) position estimates; the other per-robot arrays have the
            robots on axis -2 (-1 for scalars) after the same leading arena axes.
        comms: the personal and swarm bests.
        neighbours: (..., N, k, 5) or None without neighbours in the layout.
        elapsed: share of max_time gone, a scalar or one per arena.
        laser: (..., N, B) the scans when the layout has a ``laser`` slice.
        memory: the memory fields by name (:meth:`.memory.RobotMemory.fields`) when the
            layout has them.

    Returns:
        (..., N, obs_size) float32.
    """
    phi = poses[..., 2]
    n = estimate.shape[:-1]  # (..., N)
    remaining = np.maximum(0.0, 1.0 - np.asarray(elapsed, dtype=float))[..., None]
    values = {
        "position": estimate,
        "heading": np.stack([np.cos(phi), np.sin(phi)], axis=-1),
        "velocity": velocities,
        "ir": ir,
        "bumper": bumper[..., None],
        "fitness": fitness[..., None],
        "self_best": comms.self_best_position - estimate,
        "self_best_value": comms.self_best_value[..., None],
        "swarm_best": comms.known_best_position - estimate,
        "swarm_best_value": comms.known_best_value[..., None],
        "neighbours": (None if neighbours is None
                       else neighbours.reshape(neighbours.shape[:-2] + (-1,))),
        "time_remaining": remaining[..., None],
        "laser": laser,
        **(memory or {}),
    }
    obs = np.zeros(n + (layout_size(layout),))
    for name, where in layout.items():  # every field of the table, by name
        if values[name] is not None:
            obs[..., where] = values[name]
    return obs.astype(np.float32)


def step_rewards(w: RewardWeights, previous_fitness: np.ndarray, fitness: np.ndarray,
                 collisions: np.ndarray, energy: np.ndarray,
                 newly_found: bool | np.ndarray) -> np.ndarray:
    """Per-robot reward of one step (the terms of :class:`~.config.RewardWeights`).

    Args:
        w: the reward weights.
        previous_fitness: (..., N) each robot's fitness before the step (fitness units; m for
            the distance field).
        fitness: (..., N) each robot's fitness after the step.
        collisions: (..., N) contacts each robot began this step.
        energy: (..., N) energy each robot drew from its battery this step, J.
        newly_found: whether the target was found this step (a bool, or an array that
            broadcasts against the robots, e.g. (A, 1)).

    Returns:
        (..., N) float rewards.
    """
    reward = (w.improvement * (previous_fitness - fitness)
              - w.time - w.collision * collisions - w.energy * energy)
    return reward + w.found * np.asarray(newly_found, dtype=float)


def metrics_record(
    scenario: Scenario, names: list[str], *, found: bool, found_time: float | None,
    time: float, finder: str | None, energy: np.ndarray, static: np.ndarray,
    robot: np.ndarray, path_length: np.ndarray, dropped: np.ndarray, faults: list[dict],
    messages_sent: int, messages_lost: int, fault_plan: dict[str, int] | None = None,
) -> dict[str, Any]:
    """Per-episode figures of one arena, as ``episode_metrics`` reports them.

    Args:
        scenario: the scenario the arena played (its name is reported).
        names: the N robot names, in robot order.
        found: whether the target was found.
        found_time: when it was found, s (None if not found).
        time: the episode's simulated time so far, s.
        finder: the name of the robot that found it (None if not found).
        energy: (N,) energy each robot drew from its battery, J.
        static: (N,) contacts each robot began with walls and obstacles.
        robot: (N,) contacts each robot began with other robots.
        path_length: (N,) metres each robot travelled.
        dropped: (N,) bool, robots that dropped out (reported as ``"failed"``).
        faults: the fault log, one dict per event.
        messages_sent: messages sent this episode.
        messages_lost: messages lost this episode.
        fault_plan: the planned faults' outcome (:meth:`~.faults.FaultInjector.outcome`:
            planned, started, unfired, pending), or None for none planned.

    Returns:
        A JSON-ready dict: per-robot figures keyed by robot name, and their totals.
    """
    return {
        "scenario": scenario.name,
        "n_robots": len(names),
        "success": bool(found),
        "search_time": found_time if found else None,
        "time": time,
        "finder": finder,
        "energy": {a: float(energy[i]) for i, a in enumerate(names)},
        "energy_total": float(energy.sum()),
        "collisions_static": {a: int(static[i]) for i, a in enumerate(names)},
        "collisions_robot": {a: int(robot[i]) for i, a in enumerate(names)},
        # a robot-robot contact counts once for each of the two robots
        "collisions_total": int(static.sum() + robot.sum() // 2),
        "path_length": {a: float(path_length[i]) for i, a in enumerate(names)},
        "failed": [a for i, a in enumerate(names) if dropped[i]],
        "faults": faults,
        "fault_plan": dict(fault_plan or {"planned": 0, "started": 0, "unfired": 0,
                                          "pending": 0}),
        "messages_sent": int(messages_sent),
        "messages_lost": int(messages_lost),
    }


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def action_array(value: Any, who: str) -> np.ndarray:
    """``value`` as a float array if it holds real numbers only, else ValueError naming ``who``.

    Strings (even numeric ones), complex numbers and integers too large for a float are
    refused: numpy would turn the first into numbers and drop imaginary parts.

    Args:
        value: an array-like of actions or commands.
        who: what to call it in the error message (e.g. an agent's name).

    Returns:
        ``value`` as a float array of its own shape.

    Raises:
        ValueError: if ``value`` is ragged or holds anything but real numbers.
    """
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as exc:  # ragged
        raise ValueError(f"{who} must be an array of real numbers, got {_short(value)}") from exc
    if a.dtype.kind in "biuf":
        return a.astype(float)
    if a.dtype.kind == "O" and all(isinstance(x, numbers.Real) for x in a.ravel()):
        try:
            return a.astype(float)
        except OverflowError:
            raise ValueError(f"{who} holds a number too large for a float: "
                             f"{_short(value)}") from None
    raise ValueError(f"{who} must hold real numbers, got {a.dtype} values {_short(value)}")


def action_bounds(params: RobotinoParams, action_type: str) -> np.ndarray:
    """(3,) the largest command of a robot: motor volts, or ``[vx, vy, omega]`` limits."""
    if action_type == "voltage":
        return np.full(3, params.battery_voltage)
    return np.array([params.max_linear_speed, params.max_linear_speed,
                     params.max_angular_speed])


# ---------------------------------------------------------------------- actions of learners
def action_limits(env: Any) -> np.ndarray:
    """Elementwise largest action bound over the robots of a core or env, shape (3,)."""
    if isinstance(env, SwarmCore):
        return env.high.max(axis=0).astype(np.float32)
    return np.max([env.action_space(a).high for a in env.possible_agents], axis=0)


def unit_action_space() -> gymnasium.spaces.Box:
    """The normalised action space ``[-1, 1]^3`` of the learned policies."""
    return gymnasium.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)


def scale_actions(actions: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Normalised actions (..., 3) in [-1, 1] to env commands: clip, then times the limits."""
    return np.clip(actions, -1.0, 1.0) * limits



# ---------------------------------------------------------------------- the core
class SwarmCore:
    """A arenas of one configuration, stepped together (see the module docstring).

    The constructor's arguments are documented on ``__init__``.
    """

    def __init__(self, scenario: str | Scenario | Sequence[str | Scenario],
                 config: EnvConfig | None = None,
                 n_arenas: int = 1, *, layouts: LayoutSource | None = None,
                 real_robots: Mapping[str, str] | None = None, proxy_mode: str = "real-time",
                 proxy_options: Mapping[str, Any] | None = None) -> None:
        """The core of ``n_arenas`` arenas of ``scenario`` (call :meth:`reset` first).

        Args:
            scenario: the scenario every arena plays (a Scenario, a name or "random"), or a
                sequence of them: arena ``a`` plays the ``a % len``-th (same robots, timing
                and comms in all).
            config: the options (default: ``EnvConfig()``).
            n_arenas: A.
            layouts: a callable returning a Scenario: every arena (re)start takes a new
                layout from it (as ``config.randomize_layout`` does with layouts of its own).
            real_robots: robot name -> URL of robots driven through their REST interface
                (robots of kind "real" in the scenario are too); A = 1 only.
            proxy_mode: the real robots' pacing, "real-time" or "lockstep" (an emulator
                started with ``--lockstep``); see :class:`~.backends.fleet.RealRobots`.
            proxy_options: keyword arguments of every real robot's proxy.

        Raises:
            ValueError: for a bad config, ``n_arenas``, ``proxy_mode`` or option mix
                (e.g. ``layouts`` with ``randomize_layout``), scenarios that differ in
                robots, timing or comms, real robots with A > 1, or a ``max_time`` shorter
                than one control step.
        """
        config = EnvConfig() if config is None else config
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {config!r}")
        if isinstance(n_arenas, bool) or not isinstance(n_arenas, numbers.Integral) or (
                n_arenas < 1):
            raise ValueError(f"n_arenas must be an integer >= 1, got {n_arenas!r}")
        if n_arenas > MAX_ARENAS:
            raise ValueError(f"n_arenas must be at most {MAX_ARENAS}, got {n_arenas}")
        if layouts is not None and config.randomize_layout:
            raise ValueError("give layouts or use randomize_layout, not both")
        generated = isinstance(scenario, str) and scenario in GENERATED
        if config.layout_field != "distance" and not (generated or config.randomize_layout):
            raise ValueError("layout_field is the field of random layouts: use it with "
                             "scenario='random' or randomize_layout=True")
        if config.layout_family != "boxes" and not (generated or config.randomize_layout):
            raise ValueError("layout_family is the generator of random layouts: use it with "
                             "scenario='random' or randomize_layout=True")
        self.layout_family = layout_family(scenario, config)
        check_choice("proxy_mode", proxy_mode, PROXY_MODES)
        self.config = config
        if scenario is None or not isinstance(scenario, str | Scenario | list | tuple):
            raise TypeError(f"scenario must be a scenario name, a Scenario or a list of them, "
                            f"got {scenario!r}")
        sources = [scenario] if isinstance(scenario, str | Scenario) else list(scenario)
        if not sources:
            raise ValueError("no scenario given")
        if len(sources) > 1 and (layouts is not None or config.randomize_layout):
            raise ValueError("give several scenarios or random layouts, not both")
        played = [resolve_scenario(x, config) for x in sources]
        if real_robots:
            played = [with_real_robots(x, real_robots) for x in played]
        self.scenario = played[0]
        self.n_arenas = int(n_arenas)
        self.layouts = layouts
        s = self.scenario
        self.names = [r.name for r in s.robots]
        self.n_robots = len(self.names)
        self.robot_params: dict[str, RobotinoParams] = {
            r.name: make_params(r.preset, r.params) for r in s.robots}
        self.params = [self.robot_params[a] for a in self.names]
        self.real_indices = [i for i, r in enumerate(s.robots) if r.kind == "real"]
        self.real: RealRobots | None = None
        if self.real_indices:
            if self.n_arenas != 1:
                raise ValueError("real robots drive one arena: use n_arenas=1 (SwarmSearchEnv)")
            self.real = RealRobots(s, self.robot_params, s.timing.control_dt, proxy_mode,
                                   proxy_options)
        self.ir_spec = IRSpec(noise_std_volts=config.ir_noise_volts)
        # the laser chosen now stays for every episode (random layouts are drawn without)
        self.laser_spec: LaserSpec | None = None
        if config.laser:
            self.laser_spec = s.laser if s.laser else LaserSpec()
        beams = self.laser_spec.n_beams if self.laser_spec is not None else 0
        self.layout = observation_layout(config.k_neighbours, beams, config.memory)
        self.obs_size = observation_size(config.k_neighbours, beams, config.memory)
        self.control_dt = s.timing.control_dt
        # the time limit: the config's, else the scenario's (the scenario is not patched)
        self.max_time = s.timing.max_time if config.max_time is None else config.max_time
        self.max_steps = int(round(self.max_time / self.control_dt))
        if self.max_steps < 1:
            raise ValueError(f"max_time must be at least one control step "
                             f"({self.control_dt:g} s) once rounded to whole steps, got "
                             f"{self.max_time!r}")
        self.high = np.stack([action_bounds(p, config.action_type) for p in self.params])
        self.low = -self.high
        self.voltages = config.action_type == "voltage"
        xmin, xmax, ymin, ymax = s.arena.bounds()
        self.obs_low, self.obs_high = observation_bounds(
            config.k_neighbours, beams, ir_range=self.ir_spec.max_range,
            laser_range=self.laser_spec.max_range if self.laser_spec is not None else np.inf,
            span=max(xmax - xmin, ymax - ymin), memory=config.memory)
        for x in played[1:]:
            self._check_like(x)
        self.arena_scenarios = [played[a % len(played)] for a in range(self.n_arenas)]
        self.scenarios = list(self.arena_scenarios)
        self.streams = ArenaStreams([np.random.default_rng() for _ in range(self.n_arenas)])
        self.world: World | None = None
        self.memory: RobotMemory | None = None
        self.step_events: list[list[dict]] = [[] for _ in range(self.n_arenas)]

    def _check_like(self, x: Scenario) -> None:
        """ValueError unless ``x`` has the core's robots (names, parameters), timing, comms."""
        s = self.scenario
        if not isinstance(x, Scenario):
            raise ValueError(f"expected a Scenario, got {x!r}")
        params = {r.name: make_params(r.preset, r.params) for r in x.robots}
        timing = (x.timing.control_dt, x.timing.substeps) != (s.timing.control_dt,
                                                              s.timing.substeps)
        if params != self.robot_params or timing or x.comms != s.comms:
            raise ValueError(f"the scenarios of one core need the same robots, timing and "
                             f"comms: {x.name!r} differs from {s.name!r}")

    # ------------------------------------------------------------------ reset
    def seed(self, seed: int) -> None:
        """Seed every arena's stream: arena ``a`` from ``arena_stream(seed, a)`` (and the
        real robots' emulator seeds from ``seed``).

        Args:
            seed: an integer >= 0.

        Raises:
            ValueError: if ``seed`` is None or not an integer >= 0.
        """
        seed = check_seed(seed)
        if seed is None:
            raise ValueError("seed must be an integer >= 0, got None")
        self.streams = ArenaStreams([arena_stream(seed, a) for a in range(self.n_arenas)])
        if self.real is not None:
            self.real.seed(seed)

    def _draw_scenario(self, a: int) -> Scenario:
        if self.layouts is not None:
            return self.layouts()
        if not self.config.randomize_layout:
            return self.arena_scenarios[a]
        return draw_random_layout(self.streams.generators[a], self.n_robots,
                                  field=self.config.layout_field, family=self.layout_family)

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start every arena afresh (a new pymunk Space).

        Args:
            seed: None (continue each arena's stream) or an integer >= 0 (:meth:`seed`).

        Returns:
            (A, N, obs_size) float32 observations.
        """
        if check_seed(seed) is not None:
            self.seed(seed)
        A, N = self.n_arenas, self.n_robots
        self.streams.active[:] = True
        self.scenarios = [self._draw_scenario(a) for a in range(A)]
        self._check_comms()
        self.world = World(self.scenarios, self.params * A,
                           full_electrical=self.config.full_electrical)
        self.ir = IRSensors(self.ir_spec, A * N, mount_radius=self.world.body_radius)
        self.laser = None if self.laser_spec is None else LaserScanner(self.laser_spec, A * N)
        self.geometry = ArenaGeometry.from_geometries([_geometry(s) for s in self.scenarios])
        self.comms = Comms(self.scenarios[0].comms, N, (A,), self.control_dt)
        self.faults = [self._make_faults(a) for a in range(A)]
        self.fields: list[Field] = [_make_field(s) for s in self.scenarios]
        self.targets = np.stack([f.target for f in self.fields])
        self.target_radius = np.array([s.target_radius for s in self.scenarios])
        self._all_distance = _all_exact_distance(self.fields)
        self.steps = np.zeros(A, dtype=np.int64)
        self.found = np.zeros(A, bool)
        self.found_time = np.full(A, np.nan)
        self.finder = np.full(A, -1)
        self.alive = np.ones((A, N), bool)
        self.dying = np.zeros((A, N), bool)  # robots that dropped out in the last step
        self.drift = np.zeros((A, N, 2))
        self.path_length = np.zeros((A, N))
        self.last_ir = np.full((A, N, 9), self.ir_spec.max_range)
        self.fitness = np.zeros((A, N))
        self.done = np.zeros(A, bool)
        self.time_limit = np.zeros(A, bool)
        self._final_metrics: dict[int, dict[str, Any]] = {}
        self._fault_state()
        if self.config.memory:
            self.memory = RobotMemory(A, N, self._bounds(), self.control_dt)
        if self.real is not None:
            self.real.start(self.world)
        self._last_obs = self._start(np.ones(A, bool))
        return self._last_obs.copy()

    def arena_mask(self, arenas: Any) -> np.ndarray:
        """(A,) bool of ``arenas``: a boolean mask of length A, or integer arena indices.

        Args:
            arenas: a boolean mask of shape (A,), or a 1-D sequence of arena indices in
                [0, A) (possibly empty).

        Returns:
            A new (A,) bool mask.

        Raises:
            ValueError: if ``arenas`` is neither.
        """
        A = self.n_arenas
        try:
            a = np.asarray(arenas)
        except (ValueError, TypeError):
            a = np.asarray(None)
        if a.dtype == bool and a.shape == (A,):
            return a.copy()
        if a.size == 0 and a.ndim == 1:
            return np.zeros(A, bool)
        if a.dtype.kind in "iu" and a.ndim == 1 and np.all((a >= 0) & (a < A)):
            mask = np.zeros(A, bool)
            mask[a] = True
            return mask
        raise ValueError(f"arenas must be a boolean mask of shape ({A},) or integer arena "
                         f"indices in [0, {A}), got {arenas!r}")

    def reset_arenas(self, arenas: Any, seeds: Sequence[int] | None = None,
                     scenarios: Sequence[Scenario] | None = None) -> np.ndarray:
        """Restart some arenas in place (the others are left as they are).

        Args:
            arenas: a boolean mask (A,) or integer arena indices (e.g. ``[0, 2]``).
            seeds: one episode seed per restarted arena, in arena order: arena ``a``
                restarted with seed ``e`` plays from ``arena_stream(e)``, as a PettingZoo
                env reset with ``seed=e`` does (its layout, fault plan and noise).
            scenarios: one Scenario per restarted arena, in arena order, that it plays from
                now on (same robots, timing and comms as the core's), instead of drawing one.

        Returns:
            (A, N, obs) observations; only the rows of the restarted arenas are new (the
            others are recomputed, not advanced: use only the restarted rows).
        """
        if self.world is None:
            raise RuntimeError("call reset() before reset_arenas()")
        arenas = self.arena_mask(arenas)
        if seeds is not None:
            which = np.flatnonzero(arenas)
            seeds = [check_seed(s) for s in seeds]
            if len(seeds) != which.size or any(s is None for s in seeds):
                raise ValueError(f"seeds must be {which.size} integers >= 0, one per restarted "
                                 f"arena, got {seeds!r}")
            for a, s in zip(which, seeds, strict=True):
                self.streams.generators[a] = arena_stream(s)
        given: dict[int, Scenario] = {}
        if scenarios is not None:
            which = np.flatnonzero(arenas).tolist()
            if len(scenarios) != len(which):
                raise ValueError(f"scenarios must be {len(which)} Scenarios, one per restarted "
                                 f"arena, got {len(scenarios)}")
            for a, x in zip(which, scenarios, strict=True):
                self._check_like(x)
                self.arena_scenarios[a] = given[a] = x
        for a in np.flatnonzero(arenas):
            new = given[a] if a in given else self._draw_scenario(a)
            changed = new is not self.scenarios[a]
            self.world.reset_arena(a, new if changed else None)
            if changed:
                self.scenarios[a] = new
                self._check_comms()
                self.geometry.set_arena(a, _geometry(new))
                self.fields[a] = _make_field(new)
                self.targets[a] = self.fields[a].target
                self.target_radius[a] = new.target_radius
                self._all_distance = _all_exact_distance(self.fields)
            self.faults[a] = self._make_faults(a)
        self.steps[arenas] = 0
        self.found[arenas] = False
        self.found_time[arenas] = np.nan
        self.finder[arenas] = -1
        self.alive[arenas] = True
        self.dying[arenas] = False
        self.drift[arenas] = 0.0
        self.path_length[arenas] = 0.0
        self.last_ir[arenas] = self.ir_spec.max_range
        self.done[arenas] = False
        self.time_limit[arenas] = False
        for a in np.flatnonzero(arenas):
            self._final_metrics.pop(int(a), None)
        self._fault_state()
        obs = self._start(arenas)
        self._last_obs[arenas] = obs[arenas]
        return obs

    def _start(self, arenas: np.ndarray) -> np.ndarray:
        """The first readings of the restarted ``arenas`` (they alone draw numbers)."""
        self.streams.active = arenas.copy()
        for a in np.flatnonzero(arenas).tolist():  # faults due at t = 0 start at reset
            self.step_events[a] = [e.as_dict() for e in self.faults[a].log]
        estimate = self._estimated_positions()
        fitness = self._measure_fitness(estimate)
        self.fitness = np.where(arenas[:, None], fitness, self.fitness)
        self.comms.reset(estimate, self.fitness, self.linked, self.streams, self.link_loss,
                         arenas=arenas)
        if self.memory is not None:
            self.memory.start(arenas, estimate, self.fitness, self.comms.known_best_value,
                              self.comms.self_best_value, self._bounds())
        return self._observations(estimate, arenas)

    def _bounds(self) -> np.ndarray:
        """(A, 4) each arena's ``(xmin, xmax, ymin, ymax)``, m."""
        return np.array([s.arena.bounds() for s in self.scenarios], dtype=float)

    def _check_comms(self) -> None:
        specs = {s.comms for s in self.scenarios}
        if len(specs) > 1:
            raise ValueError(f"the arenas of a core need the same comms spec, got {specs}")

    def _make_faults(self, a: int) -> FaultInjector:
        s = self.scenarios[a]
        injector = FaultInjector(s.faults, tuple(self.names), self.max_time, self.control_dt)
        injector.reset(self.streams.generators[a])
        return injector

    def _fault_state(self) -> None:
        """Stack the arenas' fault state (arrays of zeros when no arena has faults)."""
        self.has_faults = any(f.specs for f in self.faults) or self.real is not None
        f = self.faults
        self.dropped = np.stack([x.dropped for x in f])
        self.comm_down = np.stack([x.comm_down for x in f])
        self.link_loss = np.stack([x.link_loss for x in f])
        self.drift_velocity = np.stack([x.drift_velocity for x in f])
        scale = np.stack([x.current_scale for x in f]).reshape(-1, 3)
        self.current_scale = scale if np.any(scale != 1.0) else None
        self.ir_faults = any(x.ir_noise.any() or x.ir_stuck.any() or x.ir_dead.any() for x in f)

    def _fault_context(self, a: int) -> FaultContext:
        """Arena ``a``'s state as adversarial faults and triggers read it."""
        rows = slice(int(self.world.arena_first[a]), int(self.world.arena_first[a + 1]))
        xy = self.world.poses[rows, :2].copy()
        geometry = self.geometry.geometries[a]

        def in_passage(width: float) -> np.ndarray:
            # the free width through each robot along eight axes (a passage at any angle
            # reads within 2 % of its width), walls and obstacles only, at the robot and
            # PASSAGE_PROBE m either way across its narrowest axis: a passage stays narrow
            # along itself, a corner (whose diagonal between its walls is narrow) does not
            def widths(points: np.ndarray, angles: np.ndarray) -> np.ndarray:
                k = angles.shape[1]
                rays = np.concatenate([angles, angles + np.pi], axis=1).reshape(-1)
                directions = np.column_stack([np.cos(rays), np.sin(rays)])
                d = cast_rays(np.repeat(points, 2 * k, axis=0), directions, width, geometry,
                              np.zeros((0, 2)), np.zeros(0)).reshape(len(points), 2 * k)
                return d[:, :k] + d[:, k:]

            n = len(xy)
            axes = np.tile(np.arange(8) * (np.pi / 8), (n, 1))  # (N, 8)
            free = widths(xy, axes)
            narrow = free.min(axis=1) < width
            angle = axes[np.arange(n), np.argmin(free, axis=1)]  # the narrowest axis
            along = np.column_stack([-np.sin(angle), np.cos(angle)]) * PASSAGE_PROBE
            probes = np.concatenate([xy + along, xy - along])
            beside = widths(probes, np.concatenate([angle, angle])[:, None])[:, 0]
            return narrow & (beside[:n] < width) & (beside[n:] < width)

        return FaultContext(positions=xy, target=self.targets[a].copy(),
                            self_best_value=self.comms.self_best_value[a].copy(),
                            centre_best=self.comms.centre_best_position[a].copy(),
                            passage_width=in_passage)

    @property
    def linked(self) -> np.ndarray:
        """(A, N) bool: robots whose radio works."""
        return ~self.comm_down

    # ------------------------------------------------------------------ sensing
    def _estimated_positions(self) -> np.ndarray:
        """(A, N, 2) each robot's own position estimate: truth + localisation noise + drift."""
        xy = self.world.poses[:, :2].reshape(self.n_arenas, self.n_robots, 2) + self.drift
        noise = self.config.localisation_noise
        if noise > 0:
            xy = xy + self.streams.normal(0.0, noise, size=xy.shape)
        return xy

    def _measure_fitness(self, estimate: np.ndarray) -> np.ndarray:
        # the fitness is measured where the robot really is; noise models the sensor: the
        # field's own (its noise_std, from the scenario), then the config's fitness_noise
        true_xy = self.world.poses[:, :2].reshape(self.n_arenas, self.n_robots, 2)
        if self._all_distance:
            d = true_xy - self.targets[:, None, :]
            f = np.hypot(d[..., 0], d[..., 1])
        else:
            gens, active = self.streams.generators, self.streams.active
            f = np.stack([field.fitness(xy, gens[a] if active[a] else None)
                          for a, (field, xy) in enumerate(zip(self.fields, true_xy,
                                                              strict=True))])
        noise = self.config.fitness_noise
        if noise > 0:
            f = f + self.streams.normal(0.0, noise, size=f.shape)
        return f

    def read_ir(self) -> np.ndarray:
        """(A, N, 9) IR distances of every robot, faults applied (real robots: the minimum of
        their real sensors and the simulated rays, so that they see simulated robots).

        Returns:
            (A, N, 9) IR distances, m (sensor 1 forward, then counter-clockwise).
        """
        world, spec = self.world, self.ir_spec
        rng = self.streams if spec.noise_std_volts > 0 else None
        ir = self.ir.read_arenas(world.poses, world.arena_first, self.geometry,
                                 world.body_radius, rng)
        ir = ir.reshape(self.n_arenas, self.n_robots, -1)
        if self.real is not None:
            ir[0] = self.real.ir(ir[0], self.dropped[0])
        if self.ir_faults:
            gens, active = self.streams.generators, self.streams.active
            ir = np.stack([f.corrupt_ir(x, gens[a], spec.max_range, spec.min_range)
                           if active[a] else x
                           for a, (f, x) in enumerate(zip(self.faults, ir, strict=True))])
        return ir

    def read_laser(self) -> np.ndarray | None:
        """(A, N, B) laser ranges of every robot, or None without the laser option.

        Returns:
            (A, N, B) laser ranges, m (B beams of the LaserSpec, clipped to its
            [min_range, max_range]), or None without the laser option.
        """
        if self.laser is None:
            return None
        world = self.world
        rng = self.streams if self.laser_spec.noise_std > 0 else None
        ranges = self.laser.scan_arenas(world.poses, world.arena_first, self.geometry,
                                        world.body_radius, rng)
        return ranges.reshape(self.n_arenas, self.n_robots, -1)

    def _observations(self, estimate: np.ndarray, fresh: np.ndarray | None = None) -> np.ndarray:
        """(A, N, obs_size) float32; ``fresh`` (A,) marks the arenas whose last_ir is replaced."""
        world, k = self.world, self.config.k_neighbours
        A, N = self.n_arenas, self.n_robots
        ir = self.read_ir()
        if fresh is None:
            self.last_ir = ir
        else:
            self.last_ir = np.where(fresh[:, None, None], ir, self.last_ir)
        velocities = world.velocities.reshape(A, N, 3)
        neighbours = None
        if k:
            linked = self.linked  # stopped robots are still seen and told of
            nb = nearest_neighbours(estimate, velocities[..., :2], linked, k,
                                    self.scenarios[0].comms.comm_range)
            neighbours = np.where(linked[..., None, None], nb, 0.0)
        return build_observations(self.layout, estimate, world.poses.reshape(A, N, 3),
                                  velocities, ir, world.bumper.reshape(A, N), self.fitness,
                                  self.comms, neighbours,
                                  self.steps * self.control_dt / self.max_time,
                                  self.read_laser(),
                                  None if self.memory is None else self.memory.fields(estimate))

    # ------------------------------------------------------------------ step
    @property
    def live(self) -> np.ndarray:
        """(A, N) bool: robots whose commands count (not dropped out, arena not ended)."""
        return self.alive & ~self.done[:, None]

    def clip_commands(self, commands: np.ndarray) -> np.ndarray:
        """(A, N, 3) commands clipped to the action space.

        Those of robots that are not live are ignored (zero); a non-finite one of a
        live robot raises ValueError naming the arena and robot, as do commands
        that are not real numbers.

        Args:
            commands: (A, N, 3) commands in the action space's units (m/s and rad/s, or V
                with ``action_type="voltage"``).

        Returns:
            (A, N, 3) float commands within ``[low, high]``, zero for robots not live.

        Raises:
            ValueError: for a wrong shape, values that are not real numbers, or a
                non-finite command of a live robot.
        """
        commands = action_array(commands, "commands")
        shape = (self.n_arenas, self.n_robots, 3)
        if commands.shape != shape:
            raise ValueError(f"commands must have shape {shape}, got {commands.shape}")
        live = self.live
        bad = ~np.all(np.isfinite(commands), axis=-1) & live
        if bad.any():
            where = [(int(a), self.names[i]) for a, i in zip(*np.nonzero(bad), strict=True)]
            raise ValueError(f"non-finite actions for (arena, robot) {where[:8]}")
        commands = np.where(live[..., None], commands, 0.0)  # robots not live: ignored
        return np.clip(commands, self.low, self.high)  # documented clip to the action space

    def step(self, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance every arena one control period.

        Args:
            commands: (A, N, 3) in the action space's units (clipped; see the module doc).

        Returns:
            observations (A, N, obs) float32, rewards (A, N) float64, ``done`` (A,) (target
            found, time up or every robot failed) and ``time_limit`` (A,) (done because
            time ran out). An ended arena is held as it ended until :meth:`reset_arenas`:
            its robots brake to a stop, and it reports the same observations, zero rewards
            and ``done`` again. The step's events (faults, target found, real robots' battery
            warnings) are in :attr:`step_events`, one list per arena.
        """
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        commands = self.clip_commands(commands)
        world, A, N = self.world, self.n_arenas, self.n_robots
        held = self.done.copy()  # ended arenas wait for reset_arenas, as they ended
        live = ~held
        self.streams.active = live.copy()
        events: list[list[dict]] = [[] for _ in range(A)]
        if self.has_faults:
            time_next = (self.steps + 1) * self.control_dt
            for a in np.flatnonzero(live).tolist():
                f = self.faults[a]
                context = self._fault_context(a) if f.needs_context else None
                events[a] = [e.as_dict() for e in
                             f.step(float(time_next[a]), self.last_ir[a], context)]
            self._fault_state()
        world.drive.current_scale = self.current_scale
        stopped = self.dropped
        commands[stopped | held[:, None]] = 0.0  # a dropped robot's drive holds still
        energy_before = world.drive_state.energy.copy()
        contacts_before = world.contacts.static_events + world.contacts.robot_events
        prev_xy = world.poses[:, :2].copy()
        if self.real is not None and live[0]:
            events[0].extend(self.real.exchange(world, self.faults[0], commands[0],
                                                float((self.steps[0] + 1) * self.control_dt)))
            self._fault_state()
            stopped = self.dropped
        world.step(commands.reshape(A * N, 3), voltages=self.voltages)
        if self.real is not None:
            self.real.pace()
        self.steps += live

        moved = world.poses[:, :2] - prev_xy
        self.path_length += np.hypot(moved[:, 0], moved[:, 1]).reshape(A, N) * live[:, None]
        self.drift += self.drift_velocity * self.control_dt
        estimate = self._estimated_positions()
        previous_fitness = self.fitness
        self.fitness = self._measure_fitness(estimate)
        self.comms.update(estimate, self.fitness, self.linked, self.streams, self.link_loss)
        if self.memory is not None:
            self.memory.update(live, estimate, self.fitness, self.comms.known_best_value,
                               self.comms.self_best_value)

        true_xy = world.poses[:, :2].reshape(A, N, 2) - self.targets[:, None, :]
        reached = ((np.hypot(true_xy[..., 0], true_xy[..., 1]) <= self.target_radius[:, None])
                   & ~stopped)
        newly_found = reached.any(axis=1) & ~self.found & live
        self.found |= newly_found
        self.found_time = np.where(newly_found, self.steps * self.control_dt, self.found_time)
        self.finder = np.where(newly_found, np.argmax(reached, axis=1), self.finder)
        for a in np.flatnonzero(newly_found).tolist():
            events[a].append({"time": float(self.found_time[a]),
                              "robot": self.names[int(self.finder[a])], "kind": "target_found"})

        collisions = (world.contacts.static_events + world.contacts.robot_events
                      - contacts_before).reshape(A, N)
        energy = (world.drive_state.energy - energy_before).reshape(A, N)
        reward = step_rewards(self.config.reward_weights, previous_fitness, self.fitness,
                              collisions, energy, newly_found[:, None])
        obs = self._observations(estimate)
        self.time_limit |= live & (self.steps >= self.max_steps) & ~self.found
        dying = stopped & self.alive
        self.alive &= ~stopped
        self.dying = dying
        obs[~self.alive] = 0.0
        reward = np.where((self.alive | dying) & live[:, None], reward, 0.0)
        obs[held] = self._last_obs[held]
        self._last_obs = obs
        self.step_events = events
        newly_done = live & (self.found | self.time_limit | ~self.alive.any(axis=1))
        self.done |= newly_done
        for a in np.flatnonzero(newly_done).tolist():  # the figures as the episode ended
            self._final_metrics[a] = self.episode_metrics(a)
        return obs.copy(), reward, self.done.copy(), self.time_limit.copy()

    # ------------------------------------------------------------------ metrics
    def episode_metrics(self, a: int = 0) -> dict[str, Any]:
        """The episode figures of arena ``a``: search time, success, energy, collisions,
        path lengths, faults, messages (and the real robots' link statistics).

        For an ended arena, the figures as it ended (it is held until restarted).

        Args:
            a: the arena index.

        Returns:
            The dict of :func:`metrics_record`, with the real robots' ``"real_robots"``
            statistics and ``"real_time_overruns"`` (empty and 0 without real robots).
        """
        if a in self._final_metrics:
            return self._final_metrics[a]
        world = self.world
        rows = slice(int(world.arena_first[a]), int(world.arena_first[a + 1]))
        found = bool(self.found[a])
        metrics = metrics_record(
            self.scenarios[a], self.names, found=found,
            found_time=float(self.found_time[a]) if found else None,
            time=float(self.steps[a] * self.control_dt),
            finder=self.names[int(self.finder[a])] if found else None,
            energy=world.drive_state.energy[rows], static=world.contacts.static_events[rows],
            robot=world.contacts.robot_events[rows], path_length=self.path_length[a],
            dropped=self.dropped[a], faults=[e.as_dict() for e in self.faults[a].log],
            messages_sent=int(self.comms.sent[a]), messages_lost=int(self.comms.lost[a]),
            fault_plan=self.faults[a].outcome())
        if self.real is not None:
            metrics.update(self.real.metrics())
        else:
            metrics["real_robots"] = {}
            metrics["real_time_overruns"] = 0
        return metrics

    def close(self) -> None:
        """Stop the real robots' links (nothing else holds resources)."""
        if self.real is not None:
            self.real.close()


def batched_env(scenario: str | Scenario = "paper-arena", n_arenas: int = 64, *,
                config: EnvConfig | None = None, **options: Any) -> SwarmCore:
    """``n_arenas`` arenas of ``scenario`` as one core, its options ``config`` with the
    ``options`` (the fields of :class:`~swarmsearch_env.config.EnvConfig`) replacing its own.

    The core keeps the slots of failed robots (zero observations): a ``dead_agents``
    keyword other than "keep" raises, and the config's is set to "keep".

    Args:
        scenario: a scenario name, "random" or a Scenario.
        n_arenas: A.
        config: an EnvConfig; ``**options`` replace its fields.

    Returns:
        The :class:`SwarmCore` (call ``reset`` first).
    """
    if options.get("dead_agents", "keep") != "keep":
        raise ValueError("the batched env keeps the slots of failed robots: dead_agents='keep'")
    config = EnvConfig.build(config, **{**options, "dead_agents": "keep"})
    return SwarmCore(scenario, config, n_arenas)
