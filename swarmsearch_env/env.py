"""SwarmSearchEnv: cooperative target search by a swarm of Festo Robotinos.

The PettingZoo view (A = 1) of the simulation core :class:`~swarmsearch_env.core.SwarmCore`:
the core steps the arena, this class speaks dicts of agents, removes agents that end, puts
each step's events in the infos, and renders. Arena ``a`` of a core reset with seed ``s`` is
this env reset with seed ``s`` when ``a`` = 0, and an arena restarted with an episode seed
``e`` plays as this env reset with ``seed=e`` (:func:`~swarmsearch_env.core.arena_stream`).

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
slots of dropped-out robots) are ignored, not validated. The core and the
VecEnv follow the same rule (the VecEnv names the slot).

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
| 25+5k+B | since_swarm_best | memory: s since the swarm best it knows improved, / 30, <= 1 |
| 26+5k+B | since_self_best | memory: s since its own best improved, / 30, <= 1 |
| 27+5k+B:31+5k+B | fitness_history | memory: its fitness 1, 2, 4, 8 s ago minus now |
| 31+5k+B:33+5k+B | displacement | memory: its position estimate now minus 5 s ago, m |
| 33+5k+B:42+5k+B | visits | memory: s spent in the 3 x 3 cells of 0.5 m round it, / 20, <= 1 |

The memory fields (``memory=True`` only, :mod:`~swarmsearch_env.memory`) follow the
laser's (B = 0 without it): what a real robot can compute from its own readings and what it
is told. The visit cells run row by row from -x -y (cell 4 its own); a cell outside the
arena reads 1; a lagged reading before the episode's start is the first one.

With ``laser=True`` every robot carries the scenario's laser scanner (``scenario.laser``, a
:class:`~swarmsearch_env.sensors.LaserSpec`; the Hokuyo URG-04LX, 682 beams over 240 degrees,
if the scenario names none) and its scan is appended to the observation: B =
``spec.n_beams`` ranges from the scanner (``mount_x`` ahead of the centre), beam k at
``angle_min + k * resolution`` in the body frame (0 forward, counter-clockwise), clipped to
[min_range, max_range], max_range where nothing is within range, with the spec's ``noise_std``
(m) drawn from the env's rng. It is cast with the IR sensors' compiled kernel (about 1 ms a
step for 8 robots x 682 beams). A real robot's scan is cast in the shared world too (its own
laser is not read). With ``randomize_layout`` the spec is the one chosen at construction, so
that the observation size does not change.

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

import warnings
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .config import EnvConfig
from .core import (
    SwarmCore,
    action_array,
    build_observations,
    metrics_record,
    step_rewards,
)
from .observation import observation_layout
from .render import ArenaSnapshot, Renderer

__all__ = ["SwarmSearchEnv", "action_array", "build_observations", "env", "metrics_record",
           "observation_layout", "parallel_env", "raw_env", "step_rewards"]

ENV_NAME = "swarmsearch_v0"
RESET_OPTIONS: tuple[str, ...] = ()  # the keys reset(options=...) understands (none yet)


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
        scenario: str | Any = "paper-arena",
        *,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        render_size: int = 480,
        real_robots: Mapping[str, str] | None = None,
        proxy_mode: str = "real-time",
        proxy_options: Mapping[str, Any] | None = None,
        **options: Any,
    ) -> None:
        """The env of ``scenario`` (a name, "random" or a Scenario).

        Args:
            config: an :class:`~.config.EnvConfig`; ``options`` (its field names, e.g.
                ``max_time=60``, ``dead_agents="keep"``) give or replace its fields.
            render_mode: None, "human" or "rgb_array"; ``render_size`` the frame's pixels.
            real_robots: robot name -> URL of robots driven through their REST interface.
            proxy_mode: "real-time" or "lockstep" (against emulators started with
                ``--lockstep``); ``proxy_options`` go to every robot's proxy.
        """
        config = EnvConfig.build(config, **options)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        if (isinstance(render_size, bool) or not isinstance(render_size, (int, np.integer))
                or not 16 <= render_size <= 4096):
            raise ValueError(f"render_size must be the frame's side, an integer of 16-4096 "
                             f"pixels (the frames are square), got {render_size!r}")
        self.core = SwarmCore(scenario, config, 1, real_robots=real_robots,
                              proxy_mode=proxy_mode, proxy_options=proxy_options)
        core = self.core
        self.config = config
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.proxy_mode = proxy_mode
        self.possible_agents = list(core.names)
        self.agent_index = {a: i for i, a in enumerate(self.possible_agents)}
        self._action_spaces = {
            a: gymnasium.spaces.Box(core.low[i].astype(np.float32),
                                    core.high[i].astype(np.float32), dtype=np.float32)
            for i, a in enumerate(self.possible_agents)}
        self._observation_spaces = {
            a: gymnasium.spaces.Box(core.obs_low, core.obs_high, dtype=np.float32)
            for a in self.possible_agents}
        n = self.n_robots
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(7 * n + 3,),
                                                dtype=np.float32)
        self._renderer: Any = None
        self.agents: list[str] = []

    # ----------------------------------------------------------------- the core's facts
    @property
    def scenario(self) -> Any:
        """The scenario of the current episode (with random layouts: this episode's)."""
        core = self.core
        return core.scenarios[0] if core.world is not None else core.scenario

    n_robots = property(lambda self: self.core.n_robots, doc="Robots in the swarm.")
    robot_params = property(lambda self: self.core.robot_params,
                            doc="Each robot's drive parameters, by name.")
    layout = property(lambda self: self.core.layout, doc="The observation's slices, by name.")
    obs_size = property(lambda self: self.core.obs_size, doc="Length of one observation.")
    control_dt = property(lambda self: self.core.control_dt, doc="Control period, s.")
    max_time = property(lambda self: self.core.max_time, doc="The time limit, s.")
    max_steps = property(lambda self: self.core.max_steps, doc="The time limit in steps.")
    ir_spec = property(lambda self: self.core.ir_spec, doc="The IR sensors' spec.")
    laser_spec = property(lambda self: self.core.laser_spec,
                          doc="The laser's spec, or None without the laser option.")
    real_indices = property(lambda self: self.core.real_indices,
                            doc="Indices of the robots driven through their REST interface.")

    @property
    def dead_agents(self) -> str:
        """What becomes of a dropped-out robot's agent: "remove" (the PettingZoo rule) or
        "keep" (a zero-observation slot); the view's own option, settable."""
        return self.config.dead_agents

    @dead_agents.setter
    def dead_agents(self, value: str) -> None:
        self.config = self.config.replace(dead_agents=value)  # checked, naming the option

    # the current episode, arena 0 of the core
    world = property(lambda self: self.core.world, doc="The pymunk world (None before reset).")
    comms = property(lambda self: self.core.comms, doc="Personal and swarm bests, messages.")
    field = property(lambda self: self.core.fields[0], doc="The fitness field.")
    faults = property(lambda self: self.core.faults[0], doc="The fault injector.")
    geometry = property(lambda self: self.core.geometry.geometries[0],
                        doc="The arena's walls and obstacles (StaticGeometry).")
    ir = property(lambda self: self.core.ir, doc="The IR sensors.")
    fitness = property(lambda self: self.core.fitness[0], doc="(N,) the last fitness readings.")
    alive = property(lambda self: self.core.alive[0], doc="(N,) robots not dropped out.")
    path_length = property(lambda self: self.core.path_length[0],
                           doc="(N,) metres each robot travelled this episode.")
    steps = property(lambda self: int(self.core.steps[0]), doc="Control steps this episode.")
    time = property(lambda self: float(self.core.steps[0] * self.core.control_dt),
                    doc="Simulated time of this episode, s.")
    found = property(lambda self: bool(self.core.found[0]), doc="The target was found.")
    found_time = property(lambda self: (float(self.core.found_time[0]) if self.found
                                        else None), doc="When the target was found, s.")
    finder = property(lambda self: (self.possible_agents[int(self.core.finder[0])]
                                    if self.found else None),
                      doc="The robot that found the target.")
    proxies = property(lambda self: {} if self.core.real is None else self.core.real.proxies,
                       doc="The real robots' proxies, by robot index.")
    _last_ir = property(lambda self: self.core.last_ir[0])

    # ----------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The observation space of one agent (the same for every agent).

        Args:
            agent: the agent's name, e.g. ``"robot_1"``.

        Returns:
            A float32 ``Box`` of shape ``(obs_size,)`` (the layout in the module docstring).
        """
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The action space of one agent, from its robot's limits.

        Args:
            agent: the agent's name, e.g. ``"robot_1"``.

        Returns:
            A float32 ``Box`` of shape ``(3,)``: ``[vx, vy, omega]`` in m/s and rad/s, or
            with ``action_type="voltage"`` the three motor voltages, V.
        """
        return self._action_spaces[agent]

    # ----------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[
        dict[str, np.ndarray], dict[str, dict]
    ]:
        """Start an episode.

        Args:
            seed: None (continue the env's stream) or an integer >= 0: the episode's
                random layout, fault plan and noise (:func:`~.core.arena_stream`).
            options: None or a dict; no keys are understood yet (a warning names them).

        Returns:
            Observations and infos, by agent.
        """
        if options is not None:
            if not isinstance(options, Mapping):
                raise ValueError(f"reset options must be a dict or None, got "
                                 f"{type(options).__name__} {options!r}")
            unknown = sorted(str(k) for k in options if k not in RESET_OPTIONS)
            if unknown:  # a warning, not an error: PettingZoo's API tests pass {"options": 1}
                warnings.warn(f"reset options {unknown} are not understood and ignored; reset "
                              f"takes {list(RESET_OPTIONS) or 'no options'} (set the env's "
                              "options when building it)", UserWarning, stacklevel=2)
        array = self.core.reset(seed)[0]
        self.agents = list(self.possible_agents)
        self.trail: list[np.ndarray] = [self.world.poses.copy()]
        events = list(self.core.step_events[0])  # faults due at t = 0 start at reset
        self.events: list[dict] = list(events)
        obs = {a: array[i] for i, a in enumerate(self.agents)}
        infos = {a: self._agent_info(a, events) for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return obs, infos

    # ----------------------------------------------------------------- step
    def live_agents(self) -> list[str]:
        """Agents whose actions count: not terminated, not dropped out (see the module doc).

        Returns:
            Their agent names, in :attr:`agents` order.
        """
        alive = self.alive
        return [a for a in self.agents if alive[self.agent_index[a]]]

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
        commands = np.zeros((1, self.n_robots, 3))
        commands[0, rows] = stacked  # robots that are not live hold still; their actions ignored
        return commands  # the core clips to the action space (documented clip)

    def step(self, actions: Mapping[str, Any]) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]
    ]:
        """Advance one control period.

        Args:
            actions: agent -> ``[vx, vy, omega]`` (or motor volts), for every live agent.

        Returns:
            Observations, rewards, terminations, truncations and infos, by agent; the infos
            carry the step's events, and ``"episode"`` (the metrics) when it ends.
        """
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        core = self.core
        obs, reward, done, time_limit = core.step(self._validate_actions(actions))
        obs, reward = obs[0], reward[0]
        events = core.step_events[0]
        self.trail.append(self.world.poses.copy())
        self.events.extend(events)
        dying = core.dying[0]
        truncated_all = bool(time_limit[0])
        found = self.found
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for a in self.agents:
            i = self.agent_index[a]
            observations[a] = obs[i]
            rewards[a] = float(reward[i])
            terminations[a] = bool(found or (dying[i] and self.dead_agents == "remove"))
            truncations[a] = truncated_all
            infos[a] = self._agent_info(a, events)
        if done[0]:
            metrics = self.episode_metrics()
            for a in infos:
                infos[a]["episode"] = metrics
                if not found and not truncated_all:
                    terminations[a] = True  # every robot failed
            self.agents = []
        else:
            self.agents = [a for a in self.agents
                           if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    # ----------------------------------------------------------------- infos, metrics
    def _agent_info(self, agent: str, events: list[dict]) -> dict[str, Any]:
        i = self.agent_index[agent]
        world = self.world
        return {
            "target": self.field.target.copy(),
            "pose": world.poses[i].copy(),
            "fitness": float(self.fitness[i]),
            "energy": float(world.drive_state.energy[i]),
            "collisions": int(world.contacts.static_events[i] + world.contacts.robot_events[i]),
            "path_length": float(self.path_length[i]),
            "failed": bool(self.faults.dropped[i]),
            "events": [e for e in events if e.get("robot") == agent],
        }

    def episode_metrics(self) -> dict[str, Any]:
        """Per-episode figures: search time, success, energy, collisions, path lengths.

        Returns:
            The dict of :meth:`~swarmsearch_env.core.SwarmCore.episode_metrics` for this
            env's arena.
        """
        return self.core.episode_metrics(0)

    def read_ir(self) -> np.ndarray:
        """(N, 9) IR distances of every robot now, faults applied (draws noise if any).

        Returns:
            (N, 9) IR distances, m.
        """
        return self.core.read_ir()[0]

    # ----------------------------------------------------------------- state, render
    def state(self) -> np.ndarray:
        """(7 N + 3,) float32: every robot's pose, velocity, alive flag; target; time.

        Returns:
            (7 N + 3,) float32: the (N, 3) poses x, y (m), phi (rad) and the (N, 3)
            arena-frame velocities vx, vy (m/s), omega (rad/s), each flattened, the (N,)
            alive flags (1.0 or 0.0), the target's x, y (m) and the time (s).
        """
        if self.core.world is None:
            raise RuntimeError("call reset() before state()")
        world = self.world
        parts = [world.poses.ravel(), world.velocities.ravel(), self.alive.astype(float),
                 self.field.target, [self.time]]
        return np.concatenate(parts).astype(np.float32)

    def render(self) -> np.ndarray | None:
        """The frame (H, W, 3) uint8 in "rgb_array" mode; shown in a window in "human".

        Returns:
            (H, W, 3) uint8 RGB frame in "rgb_array" mode; None in "human" mode (the frame
            is shown) and without a render_mode (with a warning).
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode")
            return None
        if self._renderer is None or self._renderer.scenario is not self.scenario:
            self._renderer = Renderer(self.scenario, size=self.render_size)  # a new layout
        frame = self._renderer.draw(ArenaSnapshot.of(self.core, 0, self.trail))
        if self.render_mode == "rgb_array":
            return frame
        self._renderer.show(frame, 1.0 / self.metadata["render_fps"])
        return None

    def close(self) -> None:
        self.core.close()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        if self.core.real is not None and self.core.real.proxies:
            raise TypeError("an env driving real robots cannot be pickled")
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


def _config_field(name: str) -> property:
    return property(lambda self: getattr(self.config, name),
                    doc=f"The config's ``{name}`` (:class:`~.config.EnvConfig`).")


for _name in EnvConfig.field_names():  # max_time, n_robots: the env's own, in effect
    if not hasattr(SwarmSearchEnv, _name):
        setattr(SwarmSearchEnv, _name, _config_field(_name))


def parallel_env(scenario: str | Any = "paper-arena", **options: Any) -> SwarmSearchEnv:
    """The swarm search env as a PettingZoo ParallelEnv (the usual entry point).

    Args:
        scenario: a scenario name (``swarmsearch scenarios``), "random" or a Scenario.
        **options: the fields of :class:`~.config.EnvConfig` (``max_time=60``, ...),
            ``config=``, and the rendering and real-robot arguments of
            :class:`SwarmSearchEnv`.

    Returns:
        The :class:`SwarmSearchEnv`.
    """
    return SwarmSearchEnv(scenario, **options)


class raw_env(parallel_to_aec_wrapper):  # noqa: N801 - PettingZoo's name
    """The AEC env, unwrapped (PettingZoo's ``raw_env``): the ParallelEnv turned turn-based.

    As in PettingZoo's own modules, :func:`env` is this under ``OrderEnforcingWrapper``
    and :func:`parallel_env` the ParallelEnv (:class:`SwarmSearchEnv`) that it turns.
    """

    def __init__(self, scenario: str | Any = "paper-arena", **options: Any) -> None:
        """The AEC env over ``parallel_env(scenario, **options)``.

        Args:
            scenario: a scenario name, "random" or a Scenario.
            **options: the keyword arguments of :func:`parallel_env`.
        """
        super().__init__(parallel_env(scenario, **options))


def env(scenario: str | Any = "paper-arena", **options: Any) -> OrderEnforcingWrapper:
    """The AEC version: :class:`raw_env` under PettingZoo's ``OrderEnforcingWrapper``.

    Args:
        scenario: a scenario name, "random" or a Scenario.
        **options: the keyword arguments of :func:`parallel_env`.

    Returns:
        The wrapped AEC env.
    """
    return OrderEnforcingWrapper(raw_env(scenario, **options))
