"""SwarmSearchEnv: cooperative target search by a swarm of Festo Robotinos.

A PettingZoo ``ParallelEnv`` of the system of Tang and Eberhard (2013): each
agent is an omnidirectional Robotino simulated on pymunk through the paper's
kinematic, dynamic and DC-motor models, sensing with its 9 IR sensors, in the
3 m x 3 m arena; the robots search for a target whose position they do not
know, measuring only a fitness at their own position.

| Fact | Value |
|---|---|
| Import | ``swarmsearch_env.parallel_env(scenario="paper-arena")`` |
| Agents | ``robot_1`` ... ``robot_N`` (from the scenario) |
| Action space | ``Box(3)``: omnidrive command ``[vx, vy, omega]``, body frame, m/s and rad/s |
|  | (``action_type="voltage"``: the three motor voltages, V) |
| Observation space | ``Box(25 + 5 k)`` float32 per robot, layout below |
|  | (``laser=True``: ``Box(25 + 5 k + B)``, the B laser ranges appended) |
| State space | ``Box(7 N + 3)``: every robot's pose, velocity, alive flag; target; time |
| Control | 10 Hz (``scenario.timing.control_dt``), several physics substeps per step |
| Episode end | terminated for all when a robot centre is within ``target_radius`` (0.2 m) |
|  | of the target; truncated at ``max_time`` (300 s) |

Actions outside the robot's limits are clipped to the action space (documented
clip); NaN or infinite actions, actions that are not real numbers (strings,
complex numbers, integers too large for a float), unknown agents, wrong shapes or
a missing action for a live agent raise ``ValueError`` naming the agent, before
anything moves. A robot is live until it terminates or drops out: actions for
robots that are not live (terminated agents, and with ``dead_agents="keep"`` the
slots of dropped-out robots) are ignored, not validated. The batched env and the
VecEnvs follow the same rule (the VecEnvs name the slot).

Options are one :class:`~swarmsearch_env.config.EnvConfig` (``config=``), or its fields as
keywords (``parallel_env("paper-arena", max_time=60)``; keywords replace the config's
fields); every field is checked when the config is built (``ValueError`` naming it), e.g.
``max_time`` finite and > 0, ``ir_noise_volts``, ``localisation_noise`` and
``fitness_noise`` finite and >= 0, ``laser`` True or False; the env adds what depends on the
scenario: ``max_time`` at least one control step once rounded to whole steps, and
``layout_field`` only with random layouts. ``max_time`` None is the scenario's
``timing.max_time``; the env's time limit is ``env.max_time`` (the scenario is not patched).
``reset`` takes ``seed`` None or an integer >= 0 (else
``ValueError``), and ``options`` None or a dict (else ``ValueError``); it understands no
option keys yet (the options are the constructor's) and warns naming any it is given (a
warning, not an error: PettingZoo's API tests pass ``{"options": 1}`` and expect it taken).

Observation layout (the table :data:`~swarmsearch_env.observation.OBSERVATION_FIELDS`, of
which this is a copy that a test keeps equal; ``observation_layout(k)`` names each slice;
positions and velocities in the arena frame, metres, m/s, rad/s; fitness is minimised, for
the paper's distance field it is the distance to the target in metres):

| slice | name | meaning |
|---|---|---|
| 0:2 | position | own x, y (localisation estimate) |
| 2:4 | heading | cos phi, sin phi |
| 4:7 | velocity | vx, vy, omega (arena frame) |
| 7:16 | ir | the 9 IR distances, m, 0.04-0.30 (0.30 = nothing seen) |
| 16 | bumper | 1.0 if the bumper strip touched something this step |
| 17 | fitness | own fitness reading at the current position |
| 18:20 | self_best | own best position relative to itself |
| 20 | self_best_value | its fitness |
| 21:23 | swarm_best | swarm (or neighbourhood) best position as told, relative |
| 23 | swarm_best_value | its fitness |
| 24:24+5k | neighbours | k nearest robots in comm range: dx, dy, dvx, dvy, valid |
| 24+5k | time_remaining | fraction of max_time left, 1 -> 0 |
| 25+5k:25+5k+B | laser | with ``laser=True`` only: the B laser ranges, m, beam 0 first |

With ``laser=True`` every robot carries the scenario's laser scanner (``scenario.laser``, a
:class:`~swarmsearch_env.sensors.LaserSpec`; the Hokuyo URG-04LX, 682 beams over 240 degrees,
if the scenario names none) and its scan is appended to the observation: B =
``spec.n_beams`` ranges from the scanner (``mount_x`` ahead of the centre), beam k at
``angle_min + k * resolution`` in the body frame (0 forward, counter-clockwise), clipped to
[min_range, max_range], max_range where nothing is within range, with the spec's ``noise_std``
(m) drawn from the env's rng. It is cast with the IR sensors' compiled kernel (about 1 ms a
step for 8 robots x 682 beams). A real robot's scan is cast in the shared world too (its own
laser is not read). With ``randomize_layout`` the spec is the one chosen at construction, so
that the observation size does not change. The batched env (and so ``BatchedVecEnv``) does
not take the option yet; ``SwarmVecEnv`` of such envs does.

The fitness is the scenario's field (``scenario.field``: distance, light, occluded light,
several sources; see :mod:`swarmsearch_env.fields`) read at the robot's true position. Its
noise is drawn from the env's rng (seeded by ``reset(seed=...)``): first the field's own
``noise_std`` (a scenario param, in the field's units), then ``fitness_noise`` (an env
option, in fitness units) on top; the two are independent and add up.

``scenario="random"`` (or ``randomize_layout=True``, a new layout every reset) plays
seeded random layouts (:func:`~swarmsearch_env.scenario.random_layout`); their field is the
distance unless ``layout_field`` says otherwise (``"mixed"``: distance, noisy distance,
occluded light or decoy lights, drawn per layout).

Rewards per robot (weights in :class:`RewardWeights`): ``improvement`` x the
decrease of its own fitness, ``found`` to every robot when the target is found,
``- time`` each step, ``- collision`` per new contact begun, ``- energy`` x
joules drawn this step.

Real robots (``real_robots={"robot_1": "http://..."}`` or robots of kind
"real" in the scenario) are driven through a
:class:`~swarmsearch_env.backends.RealRobotProxy` over the Robotino REST
interface: the same omnidrive command goes to the robot, and its measured pose
moves a kinematic body in the same pymunk world, so simulated robots collide
with it and sense it; its IR readings are the minimum of its real sensors and
the simulated rays ("virtual sensing": it sees simulated robots). With a real
robot the env paces itself to the wall clock (``proxy_mode="real-time"``,
overruns counted in the metrics); against an emulator started with
``--lockstep``, ``proxy_mode="lockstep"`` advances the emulator one control
period per step instead, faster than real time. A robot that stops answering
becomes a dropped-out robot and the run goes on; a real robot whose firmware raises
``batteryLow`` gives a ``battery_low`` event (in the infos' events, with the voltage), and one
whose battery is empty (at or below 21.0 V, or silent after batteryLow: the firmware switched
it off) drops out, its reason saying "battery empty"; so does one that reports only
impossible poses (not finite, outside the arena, or farther from its last good
pose than it can have driven: see :class:`~swarmsearch_env.backends.RealRobotProxy`),
whose body keeps its last good pose meanwhile. Real robots cannot be moved
back by ``reset``: place them at the scenario's poses before each episode. In
lockstep ``reset`` puts every emulator back to its start (``POST
/emulator/reset``: clock 0, robots at their start poses, noise seeded from the
episode's seed), so that a run is reproducible from its seed and a second run
against a running emulator starts afresh; it refuses (``ValueError``) an
emulator that runs in real time, a URL that is no emulator, and an emulated
robot that does not stand where the scenario puts it.

Dropped-out robots (fault injection, a real robot that stops answering) stop
where they are and stay in the world as obstacles; their agent terminates in
the step it fails and is removed (``dead_agents="remove"``, the PettingZoo
rule), or stays as a zero-observation slot whose actions are ignored
(``dead_agents="keep"``, for vectorised training).
"""

from __future__ import annotations

import dataclasses
import numbers
import time
import warnings
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .comms import Comms, nearest_neighbours
from .config import EnvConfig, RewardWeights, check_choice, check_seed
from .faults import FaultInjector
from .fields import make_field
from .observation import layout_size, observation_bounds, observation_layout, observation_size
from .robotino import RobotinoParams, make_params
from .scenario import Scenario, get_scenario, random_layout
from .sensors import ArenaGeometry, IRSensors, IRSpec, LaserScanner, LaserSpec, StaticGeometry
from .world import World

ENV_NAME = "swarmsearch_v0"
_EMULATOR_SEED_STREAM = 0x454D55  # tells the emulators' seed stream from the env's own
# lockstep: request timeout of the proxies (s); a slow reply changes nothing there but
# wall time, while a timed-out one would change the run, so wait longer than in real time
LOCKSTEP_TIMEOUT = 2.0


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
) -> np.ndarray:
    """(..., N, obs_size) float32 observations, laid out as ``layout`` names them.

    Arrays have the robots on axis -2 (or -1 for per-robot scalars) after any
    leading arena axes; ``elapsed`` (share of max_time gone) is a scalar or one per arena;
    ``laser`` (..., N, B) the scans when the layout has a ``laser`` slice. The single env and
    the batched env both build their observations here.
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
    }
    obs = np.zeros(n + (layout_size(layout),))
    for name, where in layout.items():  # every field of the table, by name
        if values[name] is not None:
            obs[..., where] = values[name]
    return obs.astype(np.float32)


def step_rewards(w: RewardWeights, previous_fitness: np.ndarray, fitness: np.ndarray,
                 collisions: np.ndarray, energy: np.ndarray,
                 newly_found: bool | np.ndarray) -> np.ndarray:
    """Per-robot reward of one step (the terms of :class:`RewardWeights`)."""
    reward = (w.improvement * (previous_fitness - fitness)
              - w.time - w.collision * collisions - w.energy * energy)
    return reward + w.found * np.asarray(newly_found, dtype=float)


def metrics_record(
    scenario: Scenario, names: list[str], *, found: bool, found_time: float | None,
    time: float, finder: str | None, energy: np.ndarray, static: np.ndarray,
    robot: np.ndarray, path_length: np.ndarray, dropped: np.ndarray, faults: list[dict],
    messages_sent: int, messages_lost: int,
) -> dict[str, Any]:
    """Per-episode figures of one arena, as ``episode_metrics`` reports them."""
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
        "messages_sent": int(messages_sent),
        "messages_lost": int(messages_lost),
    }


RESET_OPTIONS: tuple[str, ...] = ()  # the keys reset(options=...) understands (none yet)


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def action_array(value: Any, who: str) -> np.ndarray:
    """``value`` as a float array if it holds real numbers only, else ValueError naming ``who``.

    Strings (even numeric ones), complex numbers and integers too large for a float are
    refused: numpy would turn the first into numbers and drop imaginary parts.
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


def _resolve_scenario(scenario: str | Scenario, n_robots: int | None, seed: int,
                      layout_field: str = "distance") -> Scenario:
    if isinstance(scenario, Scenario):
        s = scenario
    elif scenario == "random":
        s = random_layout(seed, n_robots=n_robots or 8, field=layout_field)
    else:
        s = get_scenario(scenario)
    if n_robots is not None and n_robots != len(s.robots):
        s = s.with_robots(n_robots, seed)
    return s


def _make_real(scenario: Scenario, real_robots: Mapping[str, str]) -> Scenario:
    """The scenario with the named robots driven through their REST interface."""
    names = [r.name for r in scenario.robots]
    unknown = sorted(set(real_robots) - set(names))
    if unknown:
        raise ValueError(f"real_robots names {unknown}, not in the scenario's robots {names}")
    robots = tuple(dataclasses.replace(r, kind="real", url=real_robots[r.name])
                   if r.name in real_robots else r for r in scenario.robots)
    return dataclasses.replace(scenario, robots=robots)


class SwarmSearchEnv(ParallelEnv):
    """The swarm search env; see the module docstring for its facts and layouts."""

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "name": ENV_NAME,
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | Scenario = "paper-arena",
        *,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        render_size: int = 480,
        real_robots: Mapping[str, str] | None = None,
        proxy_mode: str = "real-time",
        proxy_options: Mapping[str, Any] | None = None,
        **options: Any,
    ) -> None:
        """``scenario`` with ``config`` (an :class:`~.config.EnvConfig`), whose fields
        ``options`` (``max_time=60``, ``dead_agents="keep"``, ...) may give or replace;
        the other arguments are the real-robot and rendering plumbing."""
        config = EnvConfig.build(config, **options)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        check_choice("proxy_mode", proxy_mode, ("real-time", "lockstep"))
        if config.layout_field != "distance" and not (scenario == "random"
                                                      or config.randomize_layout):
            raise ValueError("layout_field is the field of random layouts: use it with "
                             "scenario='random' or randomize_layout=True")
        self.config = config
        self.layout_seed = config.layout_seed
        self.randomize_layout = config.randomize_layout
        self.layout_field = config.layout_field
        self.scenario = _resolve_scenario(scenario, config.n_robots, config.layout_seed,
                                          config.layout_field)
        if real_robots:
            self.scenario = _make_real(self.scenario, real_robots)
        self.action_type = config.action_type
        self.k_neighbours = config.k_neighbours
        self.reward_weights = config.reward_weights
        self.ir_spec = IRSpec(noise_std_volts=config.ir_noise_volts)
        self.localisation_noise = config.localisation_noise
        self.fitness_noise = config.fitness_noise
        self.full_electrical = config.full_electrical
        self.dead_agents = config.dead_agents
        self.render_mode = render_mode
        self.render_size = int(render_size)

        self.possible_agents = [r.name for r in self.scenario.robots]
        self.agent_index = {a: i for i, a in enumerate(self.possible_agents)}
        self.n_robots = len(self.possible_agents)
        self.robot_params: dict[str, RobotinoParams] = {
            r.name: make_params(r.preset, r.params) for r in self.scenario.robots
        }
        # the laser chosen now stays for every episode (randomize_layout draws layouts without)
        self.laser_spec: LaserSpec | None = None
        if config.laser:
            self.laser_spec = self.scenario.laser if self.scenario.laser else LaserSpec()
        beams = self.laser_spec.n_beams if self.laser_spec is not None else 0
        self.layout = observation_layout(self.k_neighbours, beams)
        self.obs_size = observation_size(self.k_neighbours, beams)
        self.control_dt = self.scenario.timing.control_dt
        # the time limit: the config's, else the scenario's (the scenario is not patched)
        self.max_time = (self.scenario.timing.max_time if config.max_time is None
                         else config.max_time)
        self.max_steps = int(round(self.max_time / self.control_dt))
        if self.max_steps < 1:
            raise ValueError(f"max_time must be at least one control step "
                             f"({self.control_dt:g} s) once rounded to whole steps, got "
                             f"{self.max_time!r}")
        self._action_spaces = {a: self._make_action_space(self.robot_params[a])
                               for a in self.possible_agents}
        self._observation_spaces = {a: self._make_observation_space()
                                    for a in self.possible_agents}
        n = self.n_robots
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(7 * n + 3,),
                                                dtype=np.float32)
        self._low = np.stack([self._action_spaces[a].low for a in self.possible_agents])
        self._high = np.stack([self._action_spaces[a].high for a in self.possible_agents])
        self.proxy_mode = proxy_mode
        self.proxy_options = dict(proxy_options or {})
        self.real_indices = [i for i, r in enumerate(self.scenario.robots) if r.kind == "real"]
        self.proxies: dict[int, Any] = {}
        self._rng = np.random.default_rng()
        # seeds of the lockstep emulators' noise, one per episode (apart from self._rng, so
        # that the simulated robots draw the same numbers with and without real robots)
        self._emulator_seeds = np.random.default_rng()
        self._renderer: Any = None
        self.world: World | None = None
        self.agents: list[str] = []

    # ----------------------------------------------------------------- spaces
    def _make_action_space(self, p: RobotinoParams) -> gymnasium.spaces.Box:
        if self.action_type == "voltage":
            high = np.full(3, p.battery_voltage, dtype=np.float32)
        else:
            high = np.array([p.max_linear_speed, p.max_linear_speed, p.max_angular_speed],
                            dtype=np.float32)
        return gymnasium.spaces.Box(-high, high, dtype=np.float32)

    def _make_observation_space(self) -> gymnasium.spaces.Box:
        xmin, xmax, ymin, ymax = self.scenario.arena.bounds()
        beams = self.laser_spec.n_beams if self.laser_spec is not None else 0
        laser_range = self.laser_spec.max_range if self.laser_spec is not None else np.inf
        low, high = observation_bounds(self.k_neighbours, beams, ir_range=self.ir_spec.max_range,
                                       laser_range=laser_range,
                                       span=max(xmax - xmin, ymax - ymin))
        return gymnasium.spaces.Box(low, high, dtype=np.float32)

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._action_spaces[agent]

    # ----------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[
        dict[str, np.ndarray], dict[str, dict]
    ]:
        seed = check_seed(seed)
        if options is not None:
            if not isinstance(options, Mapping):
                raise ValueError(f"reset options must be a dict or None, got "
                                 f"{type(options).__name__} {options!r}")
            unknown = sorted(str(k) for k in options if k not in RESET_OPTIONS)
            if unknown:  # a warning, not an error: PettingZoo's API tests pass {"options": 1}
                warnings.warn(f"reset options {unknown} are not understood and ignored; reset "
                              f"takes {list(RESET_OPTIONS) or 'no options'} (set the env's "
                              "options when building it)", UserWarning, stacklevel=2)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self._emulator_seeds = np.random.default_rng([seed, _EMULATOR_SEED_STREAM])
        if self.randomize_layout:
            layout_seed = int(self._rng.integers(2**31))
            self.scenario = random_layout(layout_seed, n_robots=self.n_robots,
                                          field=self.layout_field)
        s = self.scenario
        params = [self.robot_params[a] for a in self.possible_agents]
        # a fresh Space each episode: pymunk's contact caches would survive a state restore
        self.world = World(s, params, full_electrical=self.full_electrical)
        polygons = [np.asarray(o.vertices()) for o in s.obstacles]
        self.field = make_field(s.field.kind, s.field.target, s.field.params, obstacles=polygons)
        self.geometry = StaticGeometry.from_polygons(polygons, s.arena.bounds())
        self._arena_geometry = ArenaGeometry.from_geometries([self.geometry])
        self.ir = IRSensors(self.ir_spec, self.n_robots,
                            mount_radius=self.world.body_radius)
        self.laser = (None if self.laser_spec is None
                      else LaserScanner(self.laser_spec, self.n_robots))
        self.comms = Comms(s.comms, self.n_robots)
        self.faults = FaultInjector(s.faults, tuple(self.possible_agents), self.max_time,
                                    self.control_dt)
        self.faults.reset(self._rng)
        self.world.drive.current_scale = None
        self._start_proxies()

        self.steps = 0
        self.time = 0.0
        self.found = False
        self.found_time: float | None = None
        self.finder: str | None = None
        self.alive = np.ones(self.n_robots, dtype=bool)
        self.agents = list(self.possible_agents)
        self._drift = np.zeros((self.n_robots, 2))
        self._last_ir = np.full((self.n_robots, 9), self.ir_spec.max_range)
        self.path_length = np.zeros(self.n_robots)
        self._commands = np.zeros((self.n_robots, 3))
        self.trail: list[np.ndarray] = [self.world.poses.copy()]
        self.events: list[dict] = []

        estimate = self._estimated_positions()
        self.fitness = self._measure_fitness(estimate)
        self.comms.reset(estimate, self.fitness, self._linked(), self._rng, self.faults.link_loss)
        array = self._observations(estimate)
        obs = {a: array[i] for i, a in enumerate(self.agents)}
        events = [e.as_dict() for e in self.faults.log]  # faults due at t = 0 start at reset
        self.events.extend(events)
        infos = {a: self._agent_info(a, events) for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return obs, infos

    # ----------------------------------------------------------------- step
    def live_agents(self) -> list[str]:
        """Agents whose actions count: not terminated, not dropped out (see the module doc)."""
        return [a for a in self.agents if self.alive[self.agent_index[a]]]

    def _validate_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict of agent -> action, got {type(actions)}")
        unknown = [a for a in actions if a not in self.agent_index]
        if unknown:
            raise ValueError(f"actions for unknown agent(s) {unknown}; agents are "
                             f"{self.possible_agents}")
        live = self.live_agents()
        missing = [a for a in live if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}")
        rows = [self.agent_index[a] for a in live]
        try:  # the fast path: one array of real numbers of the right shape
            stacked = np.array([actions[a] for a in live])
        except (ValueError, TypeError):
            stacked = None  # ragged or not numbers: find the culprit below
        if (stacked is None or stacked.dtype.kind not in "biuf"
                or stacked.shape != (len(rows), 3)):
            checked = []
            for agent in live:
                action = action_array(actions[agent], f"action for {agent!r}")
                if action.shape != (3,):
                    raise ValueError(f"action for {agent!r} must have shape (3,), got "
                                     f"{action.shape}")
                checked.append(action)
            stacked = np.array(checked).reshape(-1, 3)
        stacked = stacked.astype(float)
        if not np.isfinite(stacked).all():
            bad = [a for a, row in zip(live, stacked, strict=True)
                   if not np.isfinite(row).all()]
            raise ValueError(f"action for {bad[0]!r} is not finite: "
                             f"{np.asarray(actions[bad[0]]).tolist()} (agents {bad})")
        commands = np.zeros((self.n_robots, 3))
        commands[rows] = stacked  # robots that are not live hold still; their actions ignored
        return np.clip(commands, self._low, self._high)  # documented clip to the action space

    def step(self, actions: Mapping[str, Any]) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]
    ]:
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        commands = self._validate_actions(actions)
        world, faults = self.world, self.faults

        events = [e.as_dict() for e in faults.step(self.time + self.control_dt, self._last_ir)]
        world.drive.current_scale = faults.current_scale if faults.any_actuator_fault else None
        stopped = faults.dropped
        commands[stopped] = 0.0  # a dropped robot's drive holds still
        energy_before = world.drive_state.energy.copy()
        static_before = world.contacts.static_events.copy()
        robot_before = world.contacts.robot_events.copy()
        prev_xy = world.poses[:, :2].copy()
        if self.proxies:
            events.extend(self._exchange_with_real_robots(commands))
        world.step(commands, voltages=self.action_type == "voltage")
        if self.proxies and self.proxy_mode == "real-time":
            self._keep_pace()
        self._commands = commands
        self.steps += 1
        self.time = self.steps * self.control_dt

        self.path_length += np.linalg.norm(world.poses[:, :2] - prev_xy, axis=1)
        self.trail.append(world.poses.copy())
        self._drift += faults.drift_velocity * self.control_dt
        estimate = self._estimated_positions()
        previous_fitness = self.fitness
        self.fitness = self._measure_fitness(estimate)
        self.comms.update(estimate, self.fitness, self._linked(), self._rng, self.faults.link_loss)

        true_distance = np.linalg.norm(world.poses[:, :2] - self.field.target, axis=1)
        reached = (true_distance <= self.scenario.target_radius) & ~stopped
        newly_found = bool(reached.any()) and not self.found
        if newly_found:
            self.found = True
            self.found_time = self.time
            self.finder = self.possible_agents[int(np.flatnonzero(reached)[0])]
            events.append({"time": self.time, "robot": self.finder, "kind": "target_found"})

        w = self.reward_weights
        collisions = ((world.contacts.static_events - static_before)
                      + (world.contacts.robot_events - robot_before))
        energy = world.drive_state.energy - energy_before
        reward = step_rewards(w, previous_fitness, self.fitness, collisions, energy, newly_found)

        obs = self._observations(estimate)
        truncated_all = self.steps >= self.max_steps and not self.found
        dying = [a for a in self.agents if stopped[self.agent_index[a]]
                 and self.alive[self.agent_index[a]]]
        for a in dying:
            self.alive[self.agent_index[a]] = False
        self.events.extend(events)

        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for a in self.agents:
            i = self.agent_index[a]
            dead = not self.alive[i]
            observations[a] = obs[i] if not dead else np.zeros(self.obs_size, np.float32)
            rewards[a] = float(reward[i]) if not (dead and a not in dying) else 0.0
            terminations[a] = bool(self.found or (a in dying and self.dead_agents == "remove"))
            truncations[a] = bool(truncated_all)
            infos[a] = self._agent_info(a, events)
        episode_over = self.found or truncated_all or not self.alive.any()
        if episode_over:
            metrics = self.episode_metrics()
            for a in infos:
                infos[a]["episode"] = metrics
                if not self.found and not truncated_all:
                    terminations[a] = True  # every robot failed
        if episode_over:
            self.agents = []
        else:
            self.agents = [a for a in self.agents
                           if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    # ----------------------------------------------------------------- real robots
    def _start_proxies(self) -> None:
        """Connect to every real robot (a fresh proxy per episode; see the module docstring)."""
        from .backends import RealRobotProxy

        self._stop_proxies()
        self.proxy_overruns = 0
        self._silent_steps = dict.fromkeys(self.real_indices, 0)
        self._battery_warned: set[int] = set()
        self._good_stats: dict[int, dict[str, int]] = {}
        lockstep = self.proxy_mode == "lockstep"
        options = {"timeout": LOCKSTEP_TIMEOUT, **self.proxy_options} if lockstep else (
            self.proxy_options)
        emulator_seed = int(self._emulator_seeds.integers(2**63)) if lockstep else None
        for i in self.real_indices:
            spec = self.scenario.robots[i]
            # a measured pose is checked against the arena and against the fastest the action
            # space lets the robot drive (vx and vy both at their limit)
            speed = self.robot_params[spec.name].max_linear_speed
            checks = {"arena_bounds": self.scenario.arena.bounds(),
                      "max_speed": float(np.hypot(speed, speed))}
            proxy = RealRobotProxy(spec.name, spec.url, spec.pose, control_dt=self.control_dt,
                                   **{**checks, **options})
            self.proxies[i] = proxy  # before anything can fail: close() stops it
            if lockstep:
                self._reset_emulated_robot(i, proxy, emulator_seed)
                proxy.poll()
                self._good_stats[i] = proxy.stats
            else:
                proxy.start()
        self._next_tick = time.monotonic() + self.control_dt

    def _reset_emulated_robot(self, i: int, proxy: Any, seed: int) -> None:
        """Lockstep: put the robot's emulator back to its start (clock 0, start poses, noise
        reseeded from the episode's seed) and check that it stands where the scenario says.

        Every robot's emulator is reset, one process possibly several times (that is the
        same as once). A robot that does not answer is left to fail as any lost robot does.
        """
        from .backends import RequestRejected, RobotinoError

        spec = self.scenario.robots[i]
        url = proxy.client.base_url
        try:
            proxy.client.emulator_reset(seed)
            truth = proxy.client.emulator_truth()
        except RequestRejected as exc:
            if exc.status == 409:
                raise ValueError(
                    f"{spec.name}: the emulator at {url} runs in real time; proxy_mode="
                    "'lockstep' (--lockstep) needs one started with --lockstep") from exc
            raise ValueError(
                f"{spec.name}: {url} is not a lockstep Robotino emulator ({exc}); "
                "proxy_mode='lockstep' (--lockstep) steps emulators only: drive a real "
                "robot in real time") from exc
        except RobotinoError:
            return  # unreachable or garbled: it shows up as a failed robot in the first steps
        pose = np.array([truth.get("x", np.nan), truth.get("y", np.nan),
                         truth.get("phi", np.nan)])
        error = pose - np.asarray(spec.pose, dtype=float)
        error[2] = (error[2] + np.pi) % (2 * np.pi) - np.pi
        if not np.all(np.abs(error) < 1e-3):
            raise ValueError(
                f"{spec.name}: the emulated robot at {url} starts at "
                f"({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}), the scenario "
                f"{self.scenario.name!r} puts {spec.name} at "
                f"({spec.pose[0]:.3f}, {spec.pose[1]:.3f}, {spec.pose[2]:.3f}): start the "
                "emulator with the same scenario and give each robot its own URL")

    def _stop_proxies(self) -> None:
        for proxy in self.proxies.values():
            proxy.stop()
        self.proxies = {}

    def _exchange_with_real_robots(self, commands: np.ndarray) -> list[dict]:
        """Send the commands, advance a lockstep emulator, move the bodies to the measured poses."""
        from .backends import RobotinoError

        events = []
        live = {i: p for i, p in self.proxies.items() if not self.faults.dropped[i]}
        for i, proxy in live.items():
            proxy.command(*commands[i])
        if self.proxy_mode == "lockstep":
            target_time = (self.steps + 1) * self.control_dt
            for proxy in live.values():
                proxy.push()
            for proxy in live.values():  # one step per emulator, however many robots it serves
                try:
                    if proxy.client.emulator_truth()["time"] < target_time - 0.5 * self.control_dt:
                        proxy.client.emulator_step(1)
                except RobotinoError:
                    pass  # a lost robot shows up as failed below
            # in lockstep the silence that fails a robot is counted in control periods
            fail_after = float(self.proxy_options.get("fail_after", 1.0))
            for i, proxy in live.items():
                if proxy.poll():
                    self._silent_steps[i] = 0
                    self._good_stats[i] = proxy.stats
                else:
                    self._silent_steps[i] += 1
        for i, proxy in live.items():
            if i not in self._battery_warned and proxy.battery_low:
                self._battery_warned.add(i)
                events.append(self._battery_event(i, proxy))
            silent = (self.proxy_mode == "lockstep"
                      and self._silent_steps[i] * self.control_dt > fail_after)
            if proxy.failed or silent:
                reason = self._failure_reason(i, proxy)
                proxy.give_up(reason)  # logged; a proxy failed already keeps its own reason
                event = self.faults.fail(i, self.time + self.control_dt, reason)
                events.append(event.as_dict())
                self.world.set_external_pose(i, self.world.poses[i])  # it stays where it was
                continue
            self.world.set_external_pose(i, proxy.reading().pose)
        return events

    def _battery_event(self, i: int, proxy: Any) -> dict[str, Any]:
        """The ``battery_low`` event of a real robot whose firmware raised batteryLow."""
        battery = proxy.battery
        event = {"time": round(self.time + self.control_dt, 6),
                 "robot": self.possible_agents[i], "kind": "battery_low", "phase": "start",
                 "voltage": None if battery is None else battery.voltage}
        if battery is not None and battery.shutdown_counter is not None:
            event["shutdown_counter"] = battery.shutdown_counter
        return event

    def _failure_reason(self, i: int, proxy: Any) -> str:
        """Why a real robot is given up: the proxy's own reason (it stopped answering, gave
        no valid reply or reported impossible poses), or (lockstep) it answers but gave no
        fresh reading for longer than ``fail_after``, and in what way."""
        url = proxy.client.base_url
        if proxy.failed:
            return f"{url} {proxy.failure}"
        before, now = self._good_stats.get(i, {}), proxy.stats
        d = {key: now[key] - before.get(key, 0) for key in now}
        lost = d["timeouts"] + d["connection_errors"]
        battery = proxy.battery_off_reason()
        if lost and battery:  # silent after batteryLow: the firmware switched it off
            return f"{url} {battery}"
        if lost and not d["replies"]:
            return f"{url} stopped answering"
        periods = self._silent_steps[i]
        if d["impossible_poses"]:
            return (f"{url} reports impossible poses: {d['impossible_poses']} rejected in "
                    f"{periods} control periods ({periods * self.control_dt:.1f} s), the last: "
                    f"{proxy.impossible_pose}")
        what = []
        if d["stale"] or d["out_of_order"]:
            what.append(f"its odometry did not advance (seq {proxy.reading().seq} again "
                        f"{d['stale'] + d['out_of_order']} times)")
        if d["malformed"]:
            what.append(f"{d['malformed']} malformed replies")
        if d["rejected"]:
            what.append(f"{d['rejected']} rejected requests")
        if lost:
            what.append(f"{lost} requests unanswered")
        return (f"{url} answers but gave no fresh reading for {periods} control periods "
                f"({periods * self.control_dt:.1f} s): " + ", ".join(what or ["no details"]))

    def _keep_pace(self) -> None:
        """Real time: sleep until the next control tick; count the steps that came late."""
        now = time.monotonic()
        if now < self._next_tick:
            time.sleep(self._next_tick - now)
            self._next_tick += self.control_dt
        else:
            self.proxy_overruns += 1
            self._next_tick = now + self.control_dt

    # ----------------------------------------------------------------- sensing
    def _estimated_positions(self) -> np.ndarray:
        """Each robot's own position estimate: truth + localisation noise + drift."""
        xy = self.world.poses[:, :2] + self._drift
        if self.localisation_noise > 0:
            xy = xy + self._rng.normal(0.0, self.localisation_noise, size=xy.shape)
        return xy

    def _measure_fitness(self, estimate: np.ndarray) -> np.ndarray:
        # the fitness is measured where the robot really is; noise models the sensor: the
        # field's own (its noise_std, from the scenario), then the env's fitness_noise
        f = self.field.fitness(self.world.poses[:, :2], self._rng)
        if self.fitness_noise > 0:
            f = f + self._rng.normal(0.0, self.fitness_noise, size=f.shape)
        return f

    def _linked(self) -> np.ndarray:
        return ~self.faults.comm_down

    def read_ir(self) -> np.ndarray:
        """IR distances (N, 9) of every robot, faults applied."""
        world = self.world
        # the batched env's compiled cast, for one arena (IRSensors.read is its reference)
        ir = self.ir.read_arenas(world.poses, world.arena_first, self._arena_geometry,
                                 world.body_radius,
                                 self._rng if self.ir_spec.noise_std_volts > 0 else None)
        if self.proxies:
            # virtual sensing: a real robot sees its real surroundings and the simulated rays
            for i, proxy in self.proxies.items():
                if not self.faults.dropped[i]:
                    ir[i] = np.minimum(ir[i], proxy.reading().ir)
        return self.faults.corrupt_ir(ir, self._rng, self.ir_spec.max_range,
                                      self.ir_spec.min_range)

    def read_laser(self) -> np.ndarray | None:
        """Laser ranges (N, B) of every robot, or None without the laser option."""
        if self.laser is None:
            return None
        world = self.world
        noisy = self.laser_spec.noise_std > 0
        return self.laser.scan_arenas(world.poses, world.arena_first, self._arena_geometry,
                                      world.body_radius, self._rng if noisy else None)

    def _observations(self, estimate: np.ndarray) -> np.ndarray:
        """(N, obs_size) float32 observations of every robot."""
        world = self.world
        ir = self.read_ir()
        self._last_ir = ir
        neighbours = None
        if self.k_neighbours:
            linked = self._linked()  # stopped robots are still seen and told of
            nb = nearest_neighbours(estimate, world.velocities[:, :2], linked,
                                    self.k_neighbours, self.scenario.comms.comm_range)
            neighbours = np.where(linked[:, None, None], nb, 0.0)
        return build_observations(self.layout, estimate, world.poses, world.velocities, ir,
                                  world.bumper, self.fitness, self.comms, neighbours,
                                  self.time / self.max_time, self.read_laser())

    # ----------------------------------------------------------------- infos, metrics
    def _agent_info(self, agent: str, events: list[dict]) -> dict[str, Any]:
        i = self.agent_index[agent]
        return {
            "target": self.field.target.copy(),
            "pose": self.world.poses[i].copy(),
            "fitness": float(self.fitness[i]),
            "energy": float(self.world.drive_state.energy[i]),
            "collisions": int(self.world.contacts.static_events[i]
                              + self.world.contacts.robot_events[i]),
            "path_length": float(self.path_length[i]),
            "failed": bool(self.faults.dropped[i]),
            "events": [e for e in events if e.get("robot") == agent],
        }

    def episode_metrics(self) -> dict[str, Any]:
        """Per-episode figures: search time, success, energy, collisions, path lengths."""
        world = self.world
        names = self.possible_agents
        metrics = metrics_record(
            self.scenario, names, found=self.found, found_time=self.found_time,
            time=self.time, finder=self.finder, energy=world.drive_state.energy,
            static=world.contacts.static_events, robot=world.contacts.robot_events,
            path_length=self.path_length, dropped=self.faults.dropped,
            faults=[e.as_dict() for e in self.faults.log],
            messages_sent=self.comms.messages_sent, messages_lost=self.comms.messages_lost)
        metrics["real_robots"] = {names[i]: {"url": self.scenario.robots[i].url,
                                             **self.proxies[i].stats} for i in self.proxies}
        metrics["real_time_overruns"] = (getattr(self, "proxy_overruns", 0)
                                         if self.proxies else 0)
        return metrics

    # ----------------------------------------------------------------- state, render
    def state(self) -> np.ndarray:
        world = self.world
        parts = [world.poses.ravel(), world.velocities.ravel(), self.alive.astype(float),
                 self.field.target, [self.time]]
        return np.concatenate(parts).astype(np.float32)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode")
            return None
        from .render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.scenario, size=self.render_size)
        frame = self._renderer.draw(self)
        if self.render_mode == "rgb_array":
            return frame
        self._renderer.show(frame, 1.0 / self.metadata["render_fps"])
        return None

    def close(self) -> None:
        self._stop_proxies()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        if self.proxies:
            raise TypeError("an env driving real robots cannot be pickled")
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


def parallel_env(scenario: str | Scenario = "paper-arena", **options: Any) -> SwarmSearchEnv:
    """The swarm search env as a PettingZoo ParallelEnv (the usual entry point)."""
    return SwarmSearchEnv(scenario, **options)


class raw_env(parallel_to_aec_wrapper):  # noqa: N801 - PettingZoo's name
    """The AEC env, unwrapped (PettingZoo's ``raw_env``): the ParallelEnv turned turn-based.

    As in PettingZoo's own modules, :func:`env` is this under ``OrderEnforcingWrapper``
    and :func:`parallel_env` the ParallelEnv (:class:`SwarmSearchEnv`) that it turns.
    """

    def __init__(self, scenario: str | Scenario = "paper-arena", **options: Any) -> None:
        super().__init__(parallel_env(scenario, **options))


def env(scenario: str | Scenario = "paper-arena", **options: Any) -> OrderEnforcingWrapper:
    """The AEC version: :class:`raw_env` under PettingZoo's ``OrderEnforcingWrapper``."""
    return OrderEnforcingWrapper(raw_env(scenario, **options))
