"""Vectorised views of the swarm search env for learning: SB3 ``VecEnv``, SuperSuit, Gymnasium.

:class:`SwarmVecEnv` is the SB3 view of the simulation core
(:class:`~swarmsearch_env.core.SwarmCore`): its arenas are stepped together, in one core
step, and every robot of every arena is one slot of a stable-baselines3 ``VecEnv``, so one
policy drives all robots (parameter sharing). Slot ``j * n_robots + i`` is robot ``i`` of
arena ``j``. Build it with :func:`make_vec_env`. What it does that a generic
PettingZoo-to-VecEnv route does not:

- Dropped-out robots are masked, not a crash: from the step a robot fails its
  slot reports a zero observation and zero reward, ``info["active"] = False``,
  and ignores its action (the env's "black death"); :attr:`SwarmVecEnv.active`
  is the mask. The slot ends with its arena, so each slot counts one episode
  per arena episode in ``VecMonitor``.
- An arena whose episode ends is reset at once (auto-reset); each of its slots
  reports ``done`` with ``info["terminal_observation"]`` and
  ``info["TimeLimit.truncated"]`` (True at the time limit, so PPO bootstraps;
  False when the target is found or every robot failed), ``info["is_success"]``
  and the env's episode metrics as ``info["metrics"]`` (not ``"episode"``, which
  ``VecMonitor`` writes).
- Seeding: ``seed(s)`` gives arena ``j`` the stream ``arena_stream(s, j)`` at the next
  reset (:func:`~swarmsearch_env.core.arena_stream`, the same whatever the number of
  arenas); later resets continue each arena's own stream, so a run is repeatable.
  With ``randomize_layout``, a drawn layout that cannot be built is skipped; a
  :class:`LayoutPool` saves most of the cost of building layouts.

Actions are normalised by default: the policy acts in ``[-1, 1]^3`` and the
command is that times the robot's limits ``[vx, vy, omega]_max``.
:func:`scale_actions` is the one place of that rule (the SB3 adapter uses it).
The env's rule for actions holds for the slots too: the action of a live slot
must be finite real numbers (NaN and inf raise ``ValueError`` naming the slot,
before the clip to ``[-1, 1]`` could hide an inf), and those of inactive slots
(dropped-out robots) are ignored, not validated.

:func:`make_supersuit_vec_env` is the SuperSuit route for users who already
use it, and :class:`SingleRobotEnv` a single-robot Gymnasium env
(``"swarmsearch/SingleRobotSearch-v0"``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from .extras import missing_extra

try:
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnv,
        VecEnvIndices,
        VecEnvObs,
        VecEnvStepReturn,
    )
except ImportError as exc:
    raise missing_extra("swarmsearch_env.vector (the VecEnvs and the single-robot Gymnasium "
                        "env swarmsearch/SingleRobotSearch-v0)", exc) from exc

from .config import EnvConfig, split_options
from .core import (
    GENERATED,
    SwarmCore,
    action_array,
    action_limits,
    draw_random_layout,
    layout_family,
    resolve_scenario,
    scale_actions,
    unit_action_space,
)
from .env import SwarmSearchEnv
from .policies import make_policy
from .render import ArenaSnapshot, Renderer
from .scenario import Scenario

TRAIL_STEPS = 600  # poses of each arena kept for the frames' trails (a minute at 10 Hz)


def check_slot_actions(actions: Any, num_envs: int, active: np.ndarray) -> np.ndarray:
    """(num_envs, 3) float actions; ValueError naming the active slots with non-finite ones.

    Actions that are not real numbers raise too; inactive slots are not checked.
    """
    actions = action_array(actions, "actions")
    if actions.size != 3 * num_envs:
        raise ValueError(f"actions must have shape ({num_envs}, 3), got {actions.shape}")
    actions = actions.reshape(num_envs, 3)
    bad = np.flatnonzero(~np.all(np.isfinite(actions), axis=1) & active)
    if bad.size:
        raise ValueError(f"non-finite actions for slot(s) {bad[:8].tolist()}: "
                         f"{actions[bad[0]].tolist()} (slot {bad[0]})")
    return actions


class LayoutPool:
    """Random layouts built ahead and reused, a few renewed as they are drawn.

    Building a random layout (:func:`~swarmsearch_env.scenario.random_layout`) takes
    ~0.2 s, longer than a typical training episode; the pool builds ``size`` at the
    start, then each draw picks one at random and, with probability ``refresh``, first
    replaces it by a new one, so the layouts seen keep changing at a fraction of the cost.
    """

    def __init__(self, size: int, n_robots: int, max_time: float | None = None, *,
                 seed: int | None = None, refresh: float = 0.1, field: str = "distance",
                 family: str = "boxes") -> None:
        """``max_time`` (if given) is written into the layouts' timing; the envs that play
        them do not need it (their time limit is their config's)."""
        if size < 1 or not 0.0 <= refresh <= 1.0:
            raise ValueError(f"need size >= 1 and 0 <= refresh <= 1, got {size}, {refresh}")
        self.n_robots = n_robots
        self.max_time = max_time
        self.field = field  # random_layout's field of the layouts
        self.family = family  # their generator (config.LAYOUT_FAMILIES)
        self.refresh = refresh
        self.rng = np.random.default_rng(seed)
        self.layouts = [self._build() for _ in range(size)]

    def _build(self) -> Scenario:
        return draw_random_layout(self.rng, self.n_robots, self.max_time, self.field,
                                  self.family)

    def draw(self) -> Scenario:
        """One layout of the pool (renewed first with probability ``refresh``)."""
        k = int(self.rng.integers(len(self.layouts)))
        if self.rng.random() < self.refresh:
            self.layouts[k] = self._build()
        return self.layouts[k]


class SwarmVecEnv(VecEnv):
    """The SB3 ``VecEnv`` view of a :class:`~swarmsearch_env.core.SwarmCore`: A arenas, every
    robot a slot (see the module docstring); all arenas are stepped in one core step.

    Args:
        core: the core (its arenas, scenario and options).
        normalize_actions: the policy acts in ``[-1, 1]^3`` (see :func:`scale_actions`).
        render_mode: None or "rgb_array": :meth:`get_images` draws one frame per arena.
        render_size: pixels of a frame.
    """

    def __init__(self, core: SwarmCore, *, normalize_actions: bool = True,
                 render_mode: str | None = None, render_size: int = 480) -> None:
        if not isinstance(core, SwarmCore):
            raise ValueError(f"SwarmVecEnv steps a SwarmCore (see make_vec_env), got {core!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.core = core
        self.n_arenas = core.n_arenas
        self.n_robots = core.n_robots
        self.obs_size = core.obs_size
        self.normalize_actions = normalize_actions
        self.limits = action_limits(core)
        if normalize_actions:
            action_space = unit_action_space()
        else:
            action_space = gymnasium.spaces.Box(-self.limits, self.limits, dtype=np.float32)
        observation_space = gymnasium.spaces.Box(core.obs_low, core.obs_high, dtype=np.float32)
        self._render_mode = render_mode
        self.render_size = int(render_size)
        self._renderers: dict[int, Any] = {}
        self.layout_pool: LayoutPool | None = None  # where the layouts come from, if a pool
        self._trails: list[deque[np.ndarray]] = []
        super().__init__(self.n_arenas * self.n_robots, observation_space, action_space)
        self._seed: int | None = None
        self._actions = np.zeros((self.n_arenas, self.n_robots, 3))

    @property
    def active(self) -> np.ndarray:
        """(num_envs,) bool: slots whose robot has not failed."""
        return self.core.alive.reshape(-1)

    def arena_of(self, slot: int) -> int:
        """The arena that slot ``slot`` belongs to."""
        return slot // self.n_robots

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the core at the next reset: arena ``a`` plays ``arena_stream(seed, a)`` (one
        seed per slot returned, all the same)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seed = seed
        return [seed] * self.num_envs

    def reset(self) -> VecEnvObs:
        obs = self.core.reset(self._seed)
        self._seed = None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_options()
        self._trails = [deque([self._poses(a)], maxlen=TRAIL_STEPS)
                        for a in range(self.n_arenas)] if self._render_mode else []
        return obs.reshape(self.num_envs, self.obs_size)

    def step_async(self, actions: np.ndarray) -> None:
        actions = check_slot_actions(actions, self.num_envs, self.core.live.reshape(-1))
        actions = actions.reshape(self.n_arenas, self.n_robots, 3)
        if self.normalize_actions:
            self._actions = scale_actions(actions, self.limits)
        else:
            self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        core, n = self.core, self.n_robots
        obs, rewards, done, time_limit = core.step(self._actions)
        infos: list[dict[str, Any]] = [{"active": a} for a in core.alive.reshape(-1).tolist()]
        if done.any():
            for a in np.flatnonzero(done).tolist():
                _end_episode(infos[a * n:(a + 1) * n], obs[a], bool(time_limit[a]),
                             bool(core.found[a]), core.episode_metrics(a))
            fresh = core.reset_arenas(done)
            obs[done] = fresh[done]
            for slot in np.flatnonzero(np.repeat(done, n)).tolist():
                self.reset_infos[slot] = {}
        for a, trail in enumerate(self._trails):
            if done[a]:
                trail.clear()
            trail.append(self._poses(a))
        dones = np.repeat(done, n)
        return (obs.reshape(self.num_envs, self.obs_size), rewards.reshape(-1).astype(np.float32),
                dones, infos)

    def _poses(self, a: int) -> np.ndarray:
        first = self.core.world.arena_first
        return self.core.world.poses[first[a]:first[a + 1]].copy()

    def close(self) -> None:
        self.core.close()

    def _target(self, attr_name: str) -> Any:
        return self.core if hasattr(self.core, attr_name) else self.core.config

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the core (or of its config); every slot gets the same."""
        if attr_name == "render_mode":
            value = self._render_mode
        else:
            value = getattr(self._target(attr_name), attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the core, for every arena."""
        setattr(self.core, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the core once; every slot gets the result."""
        result = getattr(self.core, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        """The arenas are never wrapped by a Gymnasium wrapper."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per arena (``render_mode="rgb_array"``), else None per arena."""
        if self._render_mode is None or self.core.world is None:
            return [None for _ in range(self.n_arenas)]
        frames = []
        for a in range(self.n_arenas):
            scenario = self.core.scenarios[a]
            renderer = self._renderers.get(a)
            if renderer is None or renderer.scenario is not scenario:
                renderer = self._renderers[a] = Renderer(scenario, size=self.render_size)
            frames.append(renderer.draw(ArenaSnapshot.of(self.core, a, list(self._trails[a]))))
        return frames


BatchedVecEnv = SwarmVecEnv  # the name of the VecEnv on the batched env, before one core


def _end_episode(infos: list[dict[str, Any]], terminal_obs: np.ndarray, time_limit: bool,
                 success: bool, metrics: dict[str, Any]) -> None:
    """The infos of an arena's slots when its episode ends (see the module docstring)."""
    for info, obs in zip(infos, terminal_obs, strict=True):
        info["terminal_observation"] = obs.copy()
        info["TimeLimit.truncated"] = time_limit
        info["is_success"] = success
        info["metrics"] = metrics


def _clean_info(info: dict[str, Any], copy: bool = True) -> dict[str, Any]:
    """A slot's info: the env's agent info, its episode metrics renamed to ``"metrics"``."""
    if copy:
        info = dict(info)
    if "episode" in info:
        info["metrics"] = info.pop("episode")
    return info


def make_vec_env(
    scenario: str | Scenario | Sequence[str | Scenario] = "paper-arena",
    n_arenas: int = 8,
    *,
    seed: int | None = None,
    normalize_actions: bool = True,
    layout_pool: int = 0,
    config: EnvConfig | None = None,
    render_mode: str | None = None,
    render_size: int = 480,
    real_robots: Mapping[str, str] | None = None,
    proxy_mode: str = "real-time",
    proxy_options: Mapping[str, Any] | None = None,
    **env_options: Any,
) -> SwarmVecEnv:
    """A :class:`SwarmVecEnv` of ``n_arenas`` arenas, every robot a slot.

    Args:
        scenario: one scenario (name, "random" or Scenario) or several (arena ``a`` plays
            the ``a % len``-th).
        seed: the seed of the first reset (arena ``a``: ``arena_stream(seed, a)``) and of
            the layout pool.
        layout_pool: with ``randomize_layout=True`` and K > 0, layouts come from a
            :class:`LayoutPool` of K (with the ``layout_field`` option's field) instead of
            being built every reset.
        config: an :class:`~swarmsearch_env.config.EnvConfig`; ``env_options`` (its field
            names) replace its fields.
        render_mode: None or "rgb_array" (frames from ``get_images``).
        real_robots: robot name -> URL (one arena only), with ``proxy_mode`` and
            ``proxy_options`` as :class:`~swarmsearch_env.env.SwarmSearchEnv` takes them.

    Returns:
        The VecEnv, seeded with ``seed`` if given.
    """
    if isinstance(n_arenas, bool) or not isinstance(n_arenas, int) or n_arenas < 1:
        raise ValueError(f"n_arenas must be an integer >= 1, got {n_arenas!r}")
    fields, plumbing = split_options(env_options)
    if plumbing:
        raise TypeError(f"unknown option(s) {sorted(plumbing)}; the env options are "
                        f"{', '.join(EnvConfig.field_names())}")
    cfg = EnvConfig.build(config, **fields)
    layouts, pool = None, None
    if layout_pool > 0 and cfg.randomize_layout:
        # the pool draws the layouts (and their field); the core plays what it serves
        n_robots = cfg.n_robots or len(resolve_scenario(
            scenario if isinstance(scenario, str | Scenario) else scenario[0], cfg).robots)
        family = layout_family(scenario if isinstance(scenario, str) else None, cfg)
        pool = LayoutPool(layout_pool, n_robots, seed=seed, field=cfg.layout_field,
                          family=family)
        layouts = pool.draw
        cfg = cfg.replace(randomize_layout=False, layout_field="distance", layout_family="boxes")
        if isinstance(scenario, str) and scenario in GENERATED:
            scenario = "random"  # the pool serves the family's layouts
    core = SwarmCore(scenario, cfg, n_arenas, layouts=layouts, real_robots=real_robots,
                     proxy_mode=proxy_mode, proxy_options=proxy_options)
    venv = SwarmVecEnv(core, normalize_actions=normalize_actions, render_mode=render_mode,
                       render_size=render_size)
    venv.layout_pool = pool
    if seed is not None:
        venv.seed(seed)
    return venv


class FixedAgentsWrapper(BaseParallelWrapper):
    """Keeps a ParallelEnv's agent set fixed for SuperSuit: removed agents become zero slots.

    SuperSuit's own ``black_death_v3`` (3.11) ends an episode only when every agent is
    terminated *and* truncated, so an episode that ends at the time limit never ends
    there and the next step fails; this wrapper ends it when the env's episode ends.
    """

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[
        dict[str, np.ndarray], dict[str, dict]
    ]:
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.possible_agents)
        return obs, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        env = self.env
        obs, rewards, terminations, truncations, infos = env.step(
            {a: actions[a] for a in env.agents})
        over = not env.agents
        truncated = over and any(truncations.values())
        agents = list(env.possible_agents)
        zero = {a: np.zeros(env.observation_space(a).shape, np.float32) for a in agents}
        self.agents = [] if over else agents
        return ({a: obs.get(a, zero[a]) for a in agents},
                {a: float(rewards.get(a, 0.0)) for a in agents},
                {a: over and not truncated for a in agents},
                {a: truncated for a in agents},
                {a: infos.get(a, {}) for a in agents})


def make_supersuit_vec_env(
    scenario: str | Scenario = "paper-arena",
    n_arenas: int = 4,
    *,
    dead_agents: str = "keep",
    monitor: bool = True,
    **env_options: Any,
) -> VecEnv:
    """The SuperSuit route: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` for SB3.

    SuperSuit needs a fixed agent set: with ``dead_agents="keep"`` the env keeps it; with
    "remove" the env is wrapped in :class:`FixedAgentsWrapper`. ``monitor`` wraps the result
    in ``VecMonitor`` (needed: the env's ``info["episode"]`` metrics would otherwise reach
    SB3's logger). Actions are the env's own (not normalised). What SuperSuit 3.11 gets
    wrong here, and :class:`SwarmVecEnv` does not: it reports no ``TimeLimit.truncated``,
    so PPO does not bootstrap at the time limit; ``seed()`` fails (its ``ConcatVecEnv``
    has none), so create the SB3 algorithm without ``seed``.

    Args:
        scenario: the scenario of every arena.
        n_arenas: copies of the env.
        dead_agents: "keep" or "remove".
        monitor: wrap in ``VecMonitor``.
        **env_options: the env's options (:class:`~swarmsearch_env.config.EnvConfig`).

    Returns:
        SuperSuit's SB3 VecEnv (every robot a slot).
    """
    import supersuit as ss
    from stable_baselines3.common.vec_env import VecMonitor

    env: Any = SwarmSearchEnv(scenario, dead_agents=dead_agents, **env_options)
    if dead_agents == "remove":
        env = FixedAgentsWrapper(env)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(vec, n_arenas, num_cpus=0, base_class="stable_baselines3")
    return VecMonitor(venv) if monitor else venv


class SingleRobotEnv(gymnasium.Env):
    """A Gymnasium env of one robot of the swarm search ("swarmsearch/SingleRobotSearch-v0").

    The learner drives ``agent``; the other robots (``n_robots - 1`` of them) hold still,
    or follow the policy named by ``others`` (e.g. "mechanical-pso"). Terminated when the
    target is found or the robot drops out; truncated at the env's ``max_time``. Actions
    are normalised to ``[-1, 1]^3`` unless ``normalize_actions=False``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Scenario = "open-arena",
        *,
        n_robots: int | None = 1,
        agent: str = "robot_1",
        others: str | None = None,
        normalize_actions: bool = True,
        render_mode: str | None = None,
        **env_options: Any,
    ) -> None:
        self.env = SwarmSearchEnv(scenario, n_robots=n_robots, render_mode=render_mode,
                                  **env_options)
        if agent not in self.env.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.env.possible_agents}")
        self.agent = agent
        self.render_mode = render_mode
        self.normalize_actions = normalize_actions
        self.limits = self.env.action_space(agent).high.astype(np.float32)
        self.observation_space = self.env.observation_space(agent)
        if normalize_actions:
            self.action_space = unit_action_space()
        else:
            self.action_space = self.env.action_space(agent)
        self.others: Any = None
        if others is not None:
            self.others = make_policy(others, self.env)
        self._obs: dict[str, np.ndarray] = {}

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._obs, infos = self.env.reset(seed=seed, options=options)
        if self.others is not None:
            self.others.reset(seed)
        return self._obs[self.agent], _clean_info(infos[self.agent])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        env = self.env
        command = action_array(action, f"action for {self.agent!r}")
        if command.shape != (3,) or not np.all(np.isfinite(command)):
            raise ValueError(f"action for {self.agent!r} must be 3 finite numbers, got "
                             f"{command.tolist()}")
        if self.normalize_actions:
            command = scale_actions(command, self.limits)
        others = [a for a in env.agents if a != self.agent]
        if self.others is not None and others:
            actions = dict(self.others.act({a: self._obs[a] for a in others}))
        else:
            actions = {a: np.zeros(3, dtype=np.float32) for a in others}
        if self.agent in env.agents:
            actions[self.agent] = command
        self._obs, rewards, terminations, truncations, infos = env.step(actions)
        obs = self._obs.get(self.agent, np.zeros(env.obs_size, dtype=np.float32))
        truncated = bool(truncations.get(self.agent, False))
        terminated = bool(terminations.get(self.agent, False)) or (
            not env.agents and not truncated) or not bool(env.alive[env.agent_index[self.agent]])
        info = _clean_info(infos.get(self.agent, {}))
        if terminated or truncated:
            info["is_success"] = bool(env.found)
        return obs, float(rewards.get(self.agent, 0.0)), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def register_gymnasium() -> None:
    """Register ``"swarmsearch/SingleRobotSearch-v0"`` with Gymnasium (idempotent)."""
    if "swarmsearch/SingleRobotSearch-v0" not in gymnasium.registry:
        gymnasium.register("swarmsearch/SingleRobotSearch-v0",
                           entry_point="swarmsearch_env.vector:SingleRobotEnv")
