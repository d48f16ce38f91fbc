"""Many arenas of the swarm search stepped as one: arrays in, arrays out.

:class:`BatchedSwarmSearch` is the env of :mod:`swarmsearch_env.env` for A
arenas at once, the shape VMAS gives all its scenarios: every quantity has a
leading arena axis, the arenas share one pymunk Space (side by side, see
:class:`~swarmsearch_env.world.World`), one drive kernel call, one IR cast and
one pass of comms, observations and rewards per step, so the cost of Python is
paid once per step, not once per arena. It is what
:class:`~swarmsearch_env.vector.BatchedVecEnv` trains on.

It is built from a :class:`~swarmsearch_env.env.SwarmSearchEnv` used as the
template (its scenario, robots and spaces; its options are the template's
:class:`~swarmsearch_env.config.EnvConfig`) and follows its rules step for step:
the same observations (``env.build_observations``), rewards (``env.step_rewards``),
termination, dropped-robot semantics (``dead_agents="keep"``: zero observation and
reward from the step after a robot fails), the rule for actions (commands of
robots that are not live, dropped out or in an arena that has ended, are ignored,
not validated; those of live robots must be finite real numbers) and episode
metrics. What it leaves out: real robots, rendering, and per-step fault events in
infos (the fault log is in the episode metrics).

Arena ``a`` of a batch is the same arena as a single env on the same
scenario, up to rounding: its bodies sit at an offset in the shared Space, so
trajectories agree to ~1e-12 m (exactly for arena 0), not bit for bit. Runs
are repeatable: the same seed and arena count give the same trajectories.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .comms import Comms, nearest_neighbours
from .config import EnvConfig, check_seed
from .env import SwarmSearchEnv, action_array, build_observations, metrics_record, step_rewards
from .faults import FaultInjector
from .fields import DistanceField, Field, make_field
from .scenario import Scenario, ScenarioError, random_layout
from .sensors import ArenaGeometry, IRSensors, StaticGeometry
from .world import World

LayoutSource = Callable[[], Scenario]
LAYOUT_RETRIES = 10  # new random layouts drawn when one cannot be built


def draw_random_layout(rng: np.random.Generator, n_robots: int, max_time: float | None = None,
                       field: str = "distance") -> Scenario:
    """A random layout seeded from ``rng``, with the random_layout ``field``; one that cannot
    be built is skipped for the next draw (up to LAYOUT_RETRIES times), so runs stay
    repeatable.

    ``max_time`` (if given) replaces the layout's ``timing.max_time``; the envs do not need
    it, they take their time limit from their :class:`~.config.EnvConfig`.
    """
    for attempt in range(LAYOUT_RETRIES + 1):
        try:
            layout = random_layout(int(rng.integers(2**31)), n_robots=n_robots, field=field)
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


def _geometry(scenario: Scenario) -> StaticGeometry:
    polygons = [np.asarray(o.vertices()) for o in scenario.obstacles]
    return StaticGeometry.from_polygons(polygons, scenario.arena.bounds())


class BatchedSwarmSearch:
    """A arenas of one env configuration, stepped together (see the module docstring).

    ``template`` gives the scenario and options; with ``layouts`` (a callable
    returning a Scenario) every arena reset takes a new layout from it, as
    the template's ``randomize_layout`` would (which draws its own).
    """

    def __init__(self, template: SwarmSearchEnv, n_arenas: int, *,
                 layouts: LayoutSource | None = None) -> None:
        if n_arenas < 1:
            raise ValueError(f"n_arenas must be >= 1, got {n_arenas}")
        if template.real_indices:
            raise ValueError("the batched env simulates only: drive real robots through "
                             "SwarmSearchEnv (or SwarmVecEnv of SwarmSearchEnvs)")
        if template.laser_spec is not None:
            raise ValueError("the laser option is not in the batched env yet: use SwarmSearchEnv "
                             "(or SwarmVecEnv of SwarmSearchEnvs) with laser=True")
        if layouts is not None and template.config.randomize_layout:
            raise ValueError("give layouts or use randomize_layout, not both")
        self.template = template
        self.config: EnvConfig = template.config
        self.n_arenas = int(n_arenas)
        self.layouts = layouts
        self.names = list(template.possible_agents)
        self.n_robots = template.n_robots
        self.obs_size = template.obs_size
        self.layout = template.layout
        self.control_dt = template.control_dt
        self.max_time = template.max_time
        self.max_steps = template.max_steps
        self.params = [template.robot_params[a] for a in self.names]
        self.low = np.stack([template.action_space(a).low for a in self.names])
        self.high = np.stack([template.action_space(a).high for a in self.names])
        self.ir_spec = template.ir_spec
        self.voltages = self.config.action_type == "voltage"
        self.scenarios = [template.scenario] * self.n_arenas
        self._rng = np.random.default_rng()
        self._arena_rngs = [np.random.default_rng() for _ in range(self.n_arenas)]
        self.world: World | None = None

    # ------------------------------------------------------------------ reset
    def seed(self, seed: int) -> None:
        """Seed the batch: the step noise and, per arena, layouts and fault plans."""
        seed = check_seed(seed)
        if seed is None:
            raise ValueError("seed must be an integer >= 0, got None")
        self._rng = np.random.default_rng(seed)
        self._arena_rngs = [np.random.default_rng([seed, a]) for a in range(self.n_arenas)]

    def _draw_scenario(self, a: int) -> Scenario:
        if self.layouts is not None:
            return self.layouts()
        if not self.config.randomize_layout:
            return self.template.scenario
        return draw_random_layout(self._arena_rngs[a], self.n_robots,
                                  field=self.config.layout_field)

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start every arena afresh (a new pymunk Space); (A, N, obs_size) observations."""
        if check_seed(seed) is not None:
            self.seed(seed)
        A, N = self.n_arenas, self.n_robots
        self.scenarios = [self._draw_scenario(a) for a in range(A)]
        self._check_comms()
        self.world = World(self.scenarios, self.params * A,
                           full_electrical=self.config.full_electrical)
        self.ir = IRSensors(self.ir_spec, A * N, mount_radius=self.world.body_radius)
        self.geometry = ArenaGeometry.from_geometries([_geometry(s) for s in self.scenarios])
        self.comms = Comms(self.scenarios[0].comms, N, (A,))
        self.faults = [self._make_faults(a) for a in range(A)]
        self.fields: list[Field] = [self._make_field(s) for s in self.scenarios]
        self.targets = np.stack([f.target for f in self.fields])
        self.target_radius = np.array([s.target_radius for s in self.scenarios])
        self._all_distance = _all_exact_distance(self.fields)
        self.steps = np.zeros(A, dtype=np.int64)
        self.found = np.zeros(A, bool)
        self.found_time = np.full(A, np.nan)
        self.finder = np.full(A, -1)
        self.alive = np.ones((A, N), bool)
        self.drift = np.zeros((A, N, 2))
        self.path_length = np.zeros((A, N))
        self.last_ir = np.full((A, N, 9), self.ir_spec.max_range)
        self.fitness = np.zeros((A, N))
        self.done = np.zeros(A, bool)
        self.time_limit = np.zeros(A, bool)
        self._final_metrics: dict[int, dict[str, Any]] = {}
        self._fault_state()
        self._last_obs = self._start(np.ones(A, bool))
        return self._last_obs.copy()

    def arena_mask(self, arenas: Any) -> np.ndarray:
        """(A,) bool of ``arenas``: a boolean mask of length A, or integer arena indices."""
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

    def reset_arenas(self, arenas: Any, seeds: Sequence[int] | None = None) -> np.ndarray:
        """Restart some arenas in place; (A, N, obs) observations.

        ``arenas`` is a boolean mask (A,) or integer arena indices (e.g. ``[0, 2]``).
        The observations of the other arenas in the result are recomputed, not
        advanced: use only the rows of the restarted arenas. ``seeds`` (one integer per
        restarted arena, in arena order) first reseeds their own streams, from which
        their layouts and fault plans are drawn as a single env reset with that seed
        draws them (an episode's seed); the step noise stays the batch's one stream.
        """
        arenas = self.arena_mask(arenas)
        if seeds is not None:
            which = np.flatnonzero(arenas)
            seeds = [check_seed(s) for s in seeds]
            if len(seeds) != which.size or any(s is None for s in seeds):
                raise ValueError(f"seeds must be {which.size} integers >= 0, one per restarted "
                                 f"arena, got {seeds!r}")
            for a, s in zip(which, seeds, strict=True):
                self._arena_rngs[a] = np.random.default_rng(s)
        for a in np.flatnonzero(arenas):
            new = self._draw_scenario(a)
            changed = new is not self.scenarios[a]
            self.world.reset_arena(a, new if changed else None)
            if changed:
                self.scenarios[a] = new
                self._check_comms()
                self.geometry.set_arena(a, _geometry(new))
                self.fields[a] = self._make_field(new)
                self.targets[a] = self.fields[a].target
                self.target_radius[a] = new.target_radius
                self._all_distance = _all_exact_distance(self.fields)
            self.faults[a] = self._make_faults(a)
        self.steps[arenas] = 0
        self.found[arenas] = False
        self.found_time[arenas] = np.nan
        self.finder[arenas] = -1
        self.alive[arenas] = True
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
        estimate = self._estimated_positions()
        fitness = self._measure_fitness(estimate)
        self.fitness = np.where(arenas[:, None], fitness, self.fitness)
        self.comms.reset(estimate, self.fitness, self.linked, self._rng, self.link_loss,
                         arenas=arenas)
        return self._observations(estimate, arenas)

    def _check_comms(self) -> None:
        specs = {s.comms for s in self.scenarios}
        if len(specs) > 1:
            raise ValueError(f"the arenas of a batch need the same comms spec, got {specs}")

    def _make_faults(self, a: int) -> FaultInjector:
        s = self.scenarios[a]
        injector = FaultInjector(s.faults, tuple(self.names), self.max_time, self.control_dt)
        injector.reset(self._arena_rngs[a])
        return injector

    def _make_field(self, s: Scenario) -> Field:
        polygons = [np.asarray(o.vertices()) for o in s.obstacles]
        return make_field(s.field.kind, s.field.target, s.field.params, obstacles=polygons)

    def _fault_state(self) -> None:
        """Stack the arenas' fault state (arrays of zeros when no arena has faults)."""
        self.has_faults = any(f.specs for f in self.faults)
        f = self.faults
        self.dropped = np.stack([x.dropped for x in f])
        self.comm_down = np.stack([x.comm_down for x in f])
        self.link_loss = np.stack([x.link_loss for x in f])
        self.drift_velocity = np.stack([x.drift_velocity for x in f])
        scale = np.stack([x.current_scale for x in f]).reshape(-1, 3)
        self.current_scale = scale if np.any(scale != 1.0) else None
        self.ir_faults = any(x.ir_noise.any() or x.ir_stuck.any() or x.ir_dead.any() for x in f)

    @property
    def linked(self) -> np.ndarray:
        """(A, N) bool: robots whose radio works."""
        return ~self.comm_down

    # ------------------------------------------------------------------ sensing
    def _estimated_positions(self) -> np.ndarray:
        xy = self.world.poses[:, :2].reshape(self.n_arenas, self.n_robots, 2) + self.drift
        noise = self.config.localisation_noise
        if noise > 0:
            xy = xy + self._rng.normal(0.0, noise, size=xy.shape)
        return xy

    def _measure_fitness(self, estimate: np.ndarray) -> np.ndarray:
        # the fitness is measured where the robot really is; noise models the sensor
        true_xy = self.world.poses[:, :2].reshape(self.n_arenas, self.n_robots, 2)
        if self._all_distance:
            d = true_xy - self.targets[:, None, :]
            f = np.hypot(d[..., 0], d[..., 1])
        else:
            # the field's own noise (noise_std) from the batch's rng, arena after arena
            f = np.stack([field.fitness(xy, self._rng) for field, xy in zip(self.fields, true_xy,
                                                                             strict=True)])
        noise = self.config.fitness_noise
        if noise > 0:
            f = f + self._rng.normal(0.0, noise, size=f.shape)
        return f

    def read_ir(self) -> np.ndarray:
        """(A, N, 9) IR distances of every robot, faults applied."""
        world, spec = self.world, self.ir_spec
        rng = self._rng if spec.noise_std_volts > 0 else None
        ir = self.ir.read_arenas(world.poses, world.arena_first, self.geometry,
                                 world.body_radius, rng)
        ir = ir.reshape(self.n_arenas, self.n_robots, -1)
        if self.ir_faults:
            ir = np.stack([f.corrupt_ir(x, self._rng, spec.max_range, spec.min_range)
                           for f, x in zip(self.faults, ir, strict=True)])
        return ir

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
            linked = self.linked
            nb = nearest_neighbours(estimate, velocities[..., :2], linked, k,
                                    self.scenarios[0].comms.comm_range)
            neighbours = np.where(linked[..., None, None], nb, 0.0)
        return build_observations(self.layout, estimate, world.poses.reshape(A, N, 3),
                                  velocities, ir, world.bumper.reshape(A, N), self.fitness,
                                  self.comms, neighbours, self.steps * self.control_dt
                                  / self.max_time)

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

        ``commands`` (A, N, 3) as the template's action space says (clipped).
        Returns observations (A, N, obs) float32, rewards (A, N) float32, and
        per arena ``done`` (A,) (target found, time up or every robot failed)
        and ``time_limit`` (A,) (done because time ran out). An ended arena is
        held as it ended until :meth:`reset_arenas`: its robots brake to a stop,
        and it reports the same observations, zero rewards and ``done`` again.
        """
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        commands = self.clip_commands(commands)
        world, A, N = self.world, self.n_arenas, self.n_robots
        held = self.done.copy()  # ended arenas wait for reset_arenas, as they ended
        live = ~held
        if self.has_faults:
            time_next = (self.steps + 1) * self.control_dt
            for a in np.flatnonzero(live):
                self.faults[a].step(float(time_next[a]), self.last_ir[a])
            self._fault_state()
        world.drive.current_scale = self.current_scale
        stopped = self.dropped
        commands[stopped | held[:, None]] = 0.0  # a dropped robot's drive holds still
        energy_before = world.drive_state.energy.copy()
        contacts_before = world.contacts.static_events + world.contacts.robot_events
        prev_xy = world.poses[:, :2].copy()
        world.step(commands.reshape(A * N, 3), voltages=self.voltages)
        self.steps += live

        moved = world.poses[:, :2] - prev_xy
        self.path_length += np.hypot(moved[:, 0], moved[:, 1]).reshape(A, N) * live[:, None]
        self.drift += self.drift_velocity * self.control_dt
        estimate = self._estimated_positions()
        previous_fitness = self.fitness
        self.fitness = self._measure_fitness(estimate)
        self.comms.update(estimate, self.fitness, self.linked, self._rng, self.link_loss)

        true_xy = world.poses[:, :2].reshape(A, N, 2) - self.targets[:, None, :]
        reached = ((np.hypot(true_xy[..., 0], true_xy[..., 1]) <= self.target_radius[:, None])
                   & ~stopped)
        newly_found = reached.any(axis=1) & ~self.found & live
        self.found |= newly_found
        self.found_time = np.where(newly_found, self.steps * self.control_dt, self.found_time)
        self.finder = np.where(newly_found, np.argmax(reached, axis=1), self.finder)

        collisions = (world.contacts.static_events + world.contacts.robot_events
                      - contacts_before).reshape(A, N)
        energy = (world.drive_state.energy - energy_before).reshape(A, N)
        reward = step_rewards(self.config.reward_weights, previous_fitness, self.fitness,
                              collisions, energy, newly_found[:, None])
        obs = self._observations(estimate)
        self.time_limit |= live & (self.steps >= self.max_steps) & ~self.found
        dying = stopped & self.alive
        self.alive &= ~stopped
        obs[~self.alive] = 0.0
        reward = np.where((self.alive | dying) & live[:, None], reward, 0.0)
        obs[held] = self._last_obs[held]
        self._last_obs = obs
        newly_done = live & (self.found | self.time_limit | ~self.alive.any(axis=1))
        for a in np.flatnonzero(newly_done).tolist():  # the figures as the episode ended
            self._final_metrics[a] = self.episode_metrics(a)
        self.done |= newly_done
        return obs.copy(), reward.astype(np.float32), self.done.copy(), self.time_limit.copy()

    # ------------------------------------------------------------------ metrics
    def episode_metrics(self, a: int) -> dict[str, Any]:
        """The episode figures of arena ``a`` (as SwarmSearchEnv.episode_metrics).

        For an ended arena, the figures as it ended (it is held until reset).
        """
        if a in self._final_metrics:
            return self._final_metrics[a]
        world = self.world
        rows = slice(int(world.arena_first[a]), int(world.arena_first[a + 1]))
        found = bool(self.found[a])
        return metrics_record(
            self.scenarios[a], self.names, found=found,
            found_time=float(self.found_time[a]) if found else None,
            time=float(self.steps[a] * self.control_dt),
            finder=self.names[int(self.finder[a])] if found else None,
            energy=world.drive_state.energy[rows], static=world.contacts.static_events[rows],
            robot=world.contacts.robot_events[rows], path_length=self.path_length[a],
            dropped=self.dropped[a], faults=[e.as_dict() for e in self.faults[a].log],
            messages_sent=int(self.comms.sent[a]), messages_lost=int(self.comms.lost[a]))


def batched_env(scenario: str | Scenario = "paper-arena", n_arenas: int = 64, *,
                config: EnvConfig | None = None, **options: Any) -> BatchedSwarmSearch:
    """``n_arenas`` arenas of ``parallel_env(scenario, config=config, **options)`` as one
    batched env.

    ``dead_agents`` is "keep" (a failed robot's slot stays, zeroed): the config's is
    replaced, and a ``dead_agents`` keyword other than "keep" raises. The other options are
    the fields of :class:`~swarmsearch_env.config.EnvConfig`.
    """
    if options.get("dead_agents", "keep") != "keep":
        raise ValueError("the batched env keeps the slots of failed robots: dead_agents='keep'")
    config = EnvConfig.build(config, **{**options, "dead_agents": "keep"})
    return BatchedSwarmSearch(SwarmSearchEnv(scenario, config=config), n_arenas)
