"""Vectorised views of the swarm search env for learning: SB3 ``VecEnv``, SuperSuit, Gymnasium.

:class:`SwarmVecEnv` runs many arenas in one process; every robot of every
arena is one slot of a stable-baselines3 ``VecEnv``, so one policy drives all
robots (parameter sharing). Slot ``j * n_robots + i`` is robot ``i`` of arena
``j``. What it does that a generic PettingZoo-to-VecEnv route does not:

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
- Seeding: ``seed(s)`` gives arena ``j`` the seed ``s + j`` at the next reset;
  later resets continue each arena's own random stream, so a run is repeatable.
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

from collections.abc import Callable, Sequence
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

from .batched import LAYOUT_RETRIES, BatchedSwarmSearch, draw_random_layout
from .config import EnvConfig, split_options
from .env import SwarmSearchEnv, action_array
from .scenario import Scenario, ScenarioError

EnvSource = SwarmSearchEnv | Callable[[], SwarmSearchEnv]


def action_limits(env: SwarmSearchEnv) -> np.ndarray:
    """Elementwise largest action bound over the env's robots, shape (3,)."""
    return np.max([env.action_space(a).high for a in env.possible_agents], axis=0)


def unit_action_space() -> gymnasium.spaces.Box:
    """The normalised action space ``[-1, 1]^3`` of the learned policies."""
    return gymnasium.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)


def scale_actions(actions: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Normalised actions (..., 3) in [-1, 1] to env commands: clip, then times the limits."""
    return np.clip(actions, -1.0, 1.0) * limits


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
                 seed: int | None = None, refresh: float = 0.1, field: str = "distance") -> None:
        """``max_time`` (if given) is written into the layouts' timing; the envs that play
        them do not need it (their time limit is their config's)."""
        if size < 1 or not 0.0 <= refresh <= 1.0:
            raise ValueError(f"need size >= 1 and 0 <= refresh <= 1, got {size}, {refresh}")
        self.n_robots = n_robots
        self.max_time = max_time
        self.field = field  # random_layout's field of the layouts
        self.refresh = refresh
        self.rng = np.random.default_rng(seed)
        self.layouts = [self._build() for _ in range(size)]

    def _build(self) -> Scenario:
        return draw_random_layout(self.rng, self.n_robots, self.max_time, self.field)

    def draw(self) -> Scenario:
        """One layout of the pool (renewed first with probability ``refresh``)."""
        k = int(self.rng.integers(len(self.layouts)))
        if self.rng.random() < self.refresh:
            self.layouts[k] = self._build()
        return self.layouts[k]


class SwarmVecEnv(VecEnv):
    """Many arenas in one process as one SB3 ``VecEnv``; each robot is a slot (see module doc).

    With a ``layout_pool``, each arena is reset on a layout drawn from it (the arenas must
    not also ``randomize_layout``).
    """

    def __init__(self, envs: Sequence[EnvSource], *, normalize_actions: bool = True,
                 layout_pool: LayoutPool | None = None) -> None:
        if not envs:
            raise ValueError("SwarmVecEnv needs at least one env")
        self.envs: list[SwarmSearchEnv] = [e if isinstance(e, SwarmSearchEnv) else e()
                                           for e in envs]
        if layout_pool is not None and any(e.randomize_layout for e in self.envs):
            raise ValueError("use a layout_pool or randomize_layout, not both")
        self.layout_pool = layout_pool
        first = self.envs[0]
        self.n_arenas = len(self.envs)
        self.n_robots = first.n_robots
        self.obs_size = first.obs_size
        for j, env in enumerate(self.envs):
            if env.n_robots != self.n_robots or env.obs_size != self.obs_size:
                raise ValueError(
                    f"every arena needs the same robots and observations: arena {j} has "
                    f"{env.n_robots} robots, obs size {env.obs_size}; arena 0 has "
                    f"{self.n_robots}, {self.obs_size}")
        self.normalize_actions = normalize_actions
        self.limits = np.max([action_limits(e) for e in self.envs], axis=0)
        if normalize_actions:
            action_space = unit_action_space()
        else:
            action_space = gymnasium.spaces.Box(-self.limits, self.limits, dtype=np.float32)
        observation_space = first.observation_space(first.possible_agents[0])
        num_envs = self.n_arenas * self.n_robots
        super().__init__(num_envs, observation_space, action_space)
        self.active = np.ones(num_envs, dtype=bool)
        self._obs = np.zeros((num_envs, self.obs_size), dtype=np.float32)
        self._actions = np.zeros((num_envs, 3), dtype=np.float32)
        self._zero_obs = np.zeros(self.obs_size, dtype=np.float32)

    # ------------------------------------------------------------ slots and arenas
    def arena_of(self, slot: int) -> int:
        """The arena that slot ``slot`` belongs to."""
        return slot // self.n_robots

    def _arena_slots(self, j: int) -> range:
        return range(j * self.n_robots, (j + 1) * self.n_robots)

    def _arenas(self, indices: VecEnvIndices) -> list[int]:
        """The arenas of some slots, each once, in order."""
        arenas: list[int] = []
        for slot in self._get_indices(indices):
            j = self.arena_of(slot)
            if j not in arenas:
                arenas.append(j)
        return arenas

    def _fill(self, j: int, obs: dict[str, np.ndarray]) -> None:
        env, first = self.envs[j], j * self.n_robots
        zero = self._zero_obs
        self._obs[first:first + self.n_robots] = [obs.get(a, zero) for a in env.possible_agents]
        self.active[first:first + self.n_robots] = env.alive

    def _reset_arena(self, j: int) -> None:
        env = self.envs[j]
        first = j * self.n_robots
        options = self._options[first] or None
        seed = self._seeds[first]
        if self.layout_pool is not None:
            env.scenario = self.layout_pool.draw()  # what the env's randomize_layout does
        for attempt in range(LAYOUT_RETRIES + 1):
            try:
                obs, infos = env.reset(seed=seed, options=options)
                break
            except ScenarioError:
                # a random layout that does not fit: the env's stream has moved on, so the
                # next reset draws another (still repeatable); a fixed scenario fails again
                if not env.randomize_layout or attempt == LAYOUT_RETRIES:
                    raise
                seed = None
        self._fill(j, obs)
        for i, agent in enumerate(env.possible_agents):
            self.reset_infos[first + i] = _clean_info(infos.get(agent, {}))

    # ------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed arena ``j`` with ``seed + j`` at the next reset (one seed per slot returned)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + self.arena_of(s) for s in range(self.num_envs)]
        return self._seeds

    def reset(self) -> VecEnvObs:
        for j in range(self.n_arenas):
            self._reset_arena(j)
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        actions = check_slot_actions(actions, self.num_envs, self.active)
        if self.normalize_actions:
            actions = scale_actions(actions, self.limits)
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for j, env in enumerate(self.envs):
            first = j * self.n_robots
            live = set(env.agents)
            commands = {a: self._actions[first + i] for i, a in enumerate(env.possible_agents)
                        if a in live}
            obs, rew, _terminated, truncated, env_infos = env.step(commands)
            self._fill(j, obs)
            rewards[first:first + self.n_robots] = [rew.get(a, 0.0) for a in env.possible_agents]
            for i, agent in enumerate(env.possible_agents):
                info = _clean_info(env_infos.get(agent, {}), copy=False)
                info["active"] = bool(env.alive[i])
                infos[first + i] = info
            if env.agents:
                continue
            # the arena's episode is over: every slot ends, then the arena auto-resets
            time_limit = bool(truncated) and all(truncated.values())
            success = bool(env.found)
            metrics = env.episode_metrics()
            dones[self._arena_slots(j)] = True
            _end_episode(infos[first:first + self.n_robots], self._obs[first:first + self.n_robots],
                         time_limit, success, metrics)
            self._reset_arena(j)
            self._seeds[first:first + self.n_robots] = [None] * self.n_robots
        return self._obs.copy(), rewards, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of each slot's arena (slots of one arena share it)."""
        return [getattr(self.envs[self.arena_of(s)], attr_name)
                for s in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the arenas of the given slots."""
        for j in self._arenas(indices):
            setattr(self.envs[j], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method once per arena; each slot gets its arena's result."""
        results = {j: getattr(self.envs[j], method_name)(*method_args, **method_kwargs)
                   for j in self._arenas(indices)}
        return [results[self.arena_of(s)] for s in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        """The arenas are PettingZoo envs, never wrapped by a Gymnasium wrapper."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per arena (not per slot)."""
        return [env.render() for env in self.envs]


class BatchedVecEnv(VecEnv):
    """Many arenas as one SB3 ``VecEnv`` on the batched env: the fast path for training.

    The same slots, masking, auto-reset and infos as :class:`SwarmVecEnv`
    (see the module docstring), but every arena is stepped in one
    :class:`~swarmsearch_env.batched.BatchedSwarmSearch`, so a step costs one
    pass of Python for all arenas. Per-step infos carry only ``"active"``;
    the slots of an arena that ends carry ``terminal_observation``,
    ``TimeLimit.truncated``, ``is_success`` and ``metrics``. ``seed(s)`` seeds
    the whole batch at the next reset (same seed and arena count: same run).
    Real robots and rendering need :class:`SwarmVecEnv`.
    """

    def __init__(self, template: SwarmSearchEnv, n_arenas: int, *,
                 normalize_actions: bool = True, layout_pool: LayoutPool | None = None) -> None:
        self.template = template
        self.layout_pool = layout_pool
        self.batch = BatchedSwarmSearch(template, n_arenas,
                                        layouts=None if layout_pool is None else layout_pool.draw)
        self.n_arenas = int(n_arenas)
        self.n_robots = template.n_robots
        self.obs_size = template.obs_size
        self.normalize_actions = normalize_actions
        self.limits = action_limits(template)
        if normalize_actions:
            action_space = unit_action_space()
        else:
            action_space = gymnasium.spaces.Box(-self.limits, self.limits, dtype=np.float32)
        observation_space = template.observation_space(template.possible_agents[0])
        super().__init__(self.n_arenas * self.n_robots, observation_space, action_space)
        self._seed: int | None = None
        self._actions = np.zeros((self.n_arenas, self.n_robots, 3))

    @property
    def active(self) -> np.ndarray:
        """(num_envs,) bool: slots whose robot has not failed."""
        return self.batch.alive.reshape(-1)

    def arena_of(self, slot: int) -> int:
        """The arena that slot ``slot`` belongs to."""
        return slot // self.n_robots

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the whole batch at the next reset (one seed per slot returned, all the same)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seed = seed
        return [seed] * self.num_envs

    def reset(self) -> VecEnvObs:
        obs = self.batch.reset(self._seed)
        self._seed = None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_options()
        return obs.reshape(self.num_envs, self.obs_size)

    def step_async(self, actions: np.ndarray) -> None:
        actions = check_slot_actions(actions, self.num_envs, self.batch.live.reshape(-1))
        actions = actions.reshape(self.n_arenas, self.n_robots, 3)
        if self.normalize_actions:
            self._actions = scale_actions(actions, self.limits)
        else:
            self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        batch, n = self.batch, self.n_robots
        obs, rewards, done, time_limit = batch.step(self._actions)
        infos: list[dict[str, Any]] = [{"active": a} for a in batch.alive.reshape(-1).tolist()]
        if done.any():
            for a in np.flatnonzero(done).tolist():
                _end_episode(infos[a * n:(a + 1) * n], obs[a], bool(time_limit[a]),
                             bool(batch.found[a]), batch.episode_metrics(a))
            fresh = batch.reset_arenas(done)
            obs[done] = fresh[done]
            for slot in np.flatnonzero(np.repeat(done, n)).tolist():
                self.reset_infos[slot] = {}
        dones = np.repeat(done, n)
        return obs.reshape(self.num_envs, self.obs_size), rewards.reshape(-1), dones, infos

    def close(self) -> None:
        self.template.close()

    def _target(self, attr_name: str) -> Any:
        return self.batch if hasattr(self.batch, attr_name) else self.template

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the batch (or of its template env); every slot gets the same."""
        value = getattr(self._target(attr_name), attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the batch (or of its template env), for every arena."""
        setattr(self._target(attr_name), attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the batch (or of its template env) once; every slot gets the result."""
        result = getattr(self._target(method_name), method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        """The arenas are never wrapped by a Gymnasium wrapper."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """The batched env does not render (use SwarmVecEnv for videos)."""
        return [None for _ in range(self.n_arenas)]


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
    batched: bool | None = None,
    config: EnvConfig | None = None,
    **env_options: Any,
) -> SwarmVecEnv | BatchedVecEnv:
    """A VecEnv of ``n_arenas`` arenas of the env, every robot a slot.

    The arenas' options are ``config`` (an :class:`~swarmsearch_env.config.EnvConfig`)
    with the ``env_options`` that are its fields replacing its own; the other
    ``env_options`` (rendering, real robots) go to
    :class:`~swarmsearch_env.env.SwarmSearchEnv`. ``dead_agents`` is "keep" unless the
    options or the config give it. With ``randomize_layout=True`` and ``layout_pool=K > 0``,
    layouts come from a :class:`LayoutPool` of K (seeded with ``seed``, with the
    ``layout_field`` option's field) instead of being built every reset. ``batched``
    (default: whenever it can) gives a
    :class:`BatchedVecEnv`, which steps all arenas at once; it needs one scenario,
    simulated robots only and ``dead_agents="keep"``. Otherwise (``batched=False``,
    a list of scenarios, real robots, rendering) it is a :class:`SwarmVecEnv` of
    one SwarmSearchEnv per arena, where arena ``j`` is first reset with ``seed + j``.
    """
    if n_arenas < 1:
        raise ValueError(f"n_arenas must be >= 1, got {n_arenas}")
    scenarios = [scenario] if isinstance(scenario, str | Scenario) else list(scenario)
    if not scenarios:
        raise ValueError("no scenario given")
    fields, plumbing = split_options(env_options)
    if config is None:
        fields = {"dead_agents": "keep", **fields}
    cfg = EnvConfig.build(config, **fields)
    pool_field = cfg.layout_field if layout_pool > 0 and cfg.randomize_layout else None
    if pool_field is not None:
        # the pool draws the layouts (and their field); the envs play what it serves
        cfg = cfg.replace(randomize_layout=False, layout_field="distance")
    first = SwarmSearchEnv(scenarios[0], config=cfg, **plumbing)
    can_batch = (len(scenarios) == 1 and cfg.dead_agents == "keep"
                 and not first.real_indices and plumbing.get("render_mode") is None)
    if batched and not can_batch:
        raise ValueError("batched=True needs one scenario, dead_agents='keep', no real robots "
                         "and no render_mode")
    use_batch = can_batch if batched is None else batched
    n_envs = 1 if use_batch else n_arenas
    envs = [first] + [SwarmSearchEnv(scenarios[j % len(scenarios)], config=cfg, **plumbing)
                      for j in range(1, n_envs)]
    pool = None
    if pool_field is not None:
        pool = LayoutPool(layout_pool, first.n_robots, seed=seed, field=pool_field)
    venv: SwarmVecEnv | BatchedVecEnv
    if use_batch:
        venv = BatchedVecEnv(envs[0], n_arenas, normalize_actions=normalize_actions,
                             layout_pool=pool)
    else:
        venv = SwarmVecEnv(envs, normalize_actions=normalize_actions, layout_pool=pool)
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
            from .policies import make_policy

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
