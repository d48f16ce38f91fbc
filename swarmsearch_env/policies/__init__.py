"""Hand-written swarm policies: mechanical PSO (the paper's), classic PSO, random and Levy walks.

    >>> import swarmsearch_env
    >>> from swarmsearch_env.policies import make_policy
    >>> env = swarmsearch_env.parallel_env("paper-arena")
    >>> policy = make_policy("mechanical-pso", env, max_speed=0.5)
    >>> obs, infos = env.reset(seed=0)
    >>> policy.reset(seed=0)
    >>> actions = policy.act(obs)

Layers (paper Sec. 4.1): search (PSO waypoints, tracked by position control)
-> speed and acceleration caps -> obstacle avoidance (higher priority) ->
omnidrive command in the body frame. Each robot acts on its own observation
only. ``POLICIES`` lists the names; ``make_config(name, **params)`` gives the
config dataclass (``MechanicalPSOConfig``, ``ClassicPSOConfig``,
``RandomWalkConfig``), ``make_policy(name, env, **params)`` the policy.

The same policies drive A arenas of a batched env at once, on arrays:

    >>> from swarmsearch_env.core import batched_env
    >>> from swarmsearch_env.policies import make_array_policy
    >>> batch = batched_env("paper-arena", 8, max_time=60.0)
    >>> policy = make_array_policy("mechanical-pso", batch)
    >>> obs = batch.reset(seed=0)
    >>> policy.reset(seed=0)  # arena a draws from default_rng(0 + a)
    >>> obs, rewards, done, time_limit = batch.step(policy.act_array(obs, batch.live))
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from .avoidance import (
    AvoidanceConfig,
    ObstacleAvoidance,
    braking_limit,
    project_velocity,
    retreat_velocity,
)
from .base import (
    ROBOTINO_DRIVER_SPEED,
    MotionConfig,
    ObservationBatch,
    Policy,
    SwarmPolicy,
    SwarmSpec,
    WaypointPolicy,
)
from .classic_pso import ClassicPSOConfig, ClassicPSOPolicy, classic_pso_update
from .mechanical_pso import (
    MechanicalPSOConfig,
    MechanicalPSOPolicy,
    force_factors_from_classic,
    mechanical_pso_forces,
    mechanical_pso_update,
)
from .random_walk import LevyWalkPolicy, RandomWalkConfig, RandomWalkPolicy


@dataclass(frozen=True)
class PolicySpec:
    """A registered policy: its class, its config dataclass and defaults differing from it."""

    policy: type[SwarmPolicy]
    config: type
    defaults: tuple[tuple[str, Any], ...] = ()


POLICIES: dict[str, PolicySpec] = {
    "mechanical-pso": PolicySpec(MechanicalPSOPolicy, MechanicalPSOConfig),
    "classic-pso": PolicySpec(ClassicPSOPolicy, ClassicPSOConfig),
    "random-walk": PolicySpec(RandomWalkPolicy, RandomWalkConfig),
    "levy-walk": PolicySpec(LevyWalkPolicy, RandomWalkConfig, (("legs", "levy"),)),
}


# The paper's own settings (Tang & Eberhard 2013, Sec. 3.2): exactly what the paper states,
# and for what it does not state, the value named here with the reason for it.
PAPER_PRESET: dict[str, Any] = {
    # stated by the paper
    "dt": 1.0,  # h = 1 s, "in PSO literature h is usually set to be one second" (Sec. 3.1)
    "integrator": "euler",  # eq. 29: Euler forward, x^{s+1} = x^s + dt xdot^s (eq. 21)
    "random_per_dimension": False,  # eq. 19: one random factor per particle, r_i I_q
    "inertia_random": 1.0,  # eq. 28: random effects in h_f1, h_f2 and h_f3 (r3 in [0, 2])
    "velocity_source": "odometry",  # eq. 28: f3 = -h_f3 xdot^s on the measured velocity
    "anchor": "robot",  # x^s is the robot's position: the robot is the particle
    "heading_mode": "hold",  # Fig. 9, mode (a): translation only, the heading held
    "fitness_sampling": "iteration",  # one fitness sample per iteration, through the centre
    "explore_radius": 0.0,  # no exploration of our own for the leader ...
    "stagnation_time": None,  # ... nor for a stagnating swarm
    "initial_speed": 0.0,  # the robots start at rest
    # not stated by the paper (see the README, "The paper's own settings")
    "omega": 0.729,  # with c1, c2: Clerc's constriction values, the PSO literature's default
    "c1": 1.494,
    "c2": 1.494,
    # m/s: the speed cap decides the search time; calibrated so that the median pure search
    # time of Sec. 4.2 (all runs; one that does not find the target counts as the longest)
    # came nearest the paper's 189 s (benchmarks/paper_experiments.py --calibrate: 20 seeds
    # each, medians 651 s at 0.045, 154 s at 0.05, 145 s at 0.055, 98 s at 0.06 m/s). With
    # the avoidance's crowded-start changes the search is bimodal (medians > 900 s up to
    # 0.055, 75 s at 0.06, where robot 4 mostly fails after the search): kept, see the README
    "max_speed": 0.05,
    "max_accel": 0.4,  # m/s^2, a Robotino driver's acceleration limit (PARAMETERS.md)
}

# policy name -> preset name -> config values (applied before the caller's own parameters)
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "mechanical-pso": {"paper": PAPER_PRESET},
}


def make_config(name: str, preset: str | None = None, **params: Any) -> Any:
    """The config dataclass of policy ``name`` with ``preset`` (if any), then ``params`` set.

    ``avoidance`` may be an :class:`AvoidanceConfig` or a dict of its fields;
    ``max_speed=None`` keeps the default. Unknown names raise ValueError.

    Args:
        name: a key of :data:`POLICIES`.
        preset: a key of :data:`PRESETS` for that policy (e.g. ``"paper"``), or None.
        **params: config fields, overriding the preset's; a value of None is skipped
            (the preset's or the default stays).

    Returns:
        The policy's config dataclass instance (e.g. a :class:`MechanicalPSOConfig`).

    Raises:
        ValueError: for an unknown policy, parameter or preset, or an ``avoidance`` dict
            that :class:`AvoidanceConfig` refuses.
    """
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known: {sorted(POLICIES)}")
    spec = POLICIES[name]
    fields = {f.name for f in dataclasses.fields(spec.config)}
    unknown = sorted(set(params) - fields)
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for {name!r}; known: {sorted(fields)}")
    values = dict(spec.defaults)
    if preset is not None:
        known = PRESETS.get(name, {})
        if preset not in known:
            listing = ", ".join(f"{p} ({n})" for n, ps in sorted(PRESETS.items()) for p in ps)
            raise ValueError(f"unknown preset {preset!r} for {name!r}; presets: {listing}")
        values.update(known[preset])
    values.update({k: v for k, v in params.items() if v is not None})
    if isinstance(values.get("avoidance"), dict):
        values["avoidance"] = AvoidanceConfig(**values["avoidance"])
    return spec.config(**values)


IMPORT_PREFIX = "import:"  # a policy of the user's own: import:module:factory


def import_factory(name: str) -> Any:
    """The factory of policy ``import:module:factory`` (a callable ``factory(env, **params)``).

    Args:
        name: ``"import:module:factory"``.

    Returns:
        The callable.

    Raises:
        ValueError: for a name without module or factory, or a factory that is not callable.
        ImportError, AttributeError: for a module or factory that does not exist.
    """
    import importlib

    target = name[len(IMPORT_PREFIX):]
    module, _, attr = target.partition(":")
    if not module or not attr:
        raise ValueError(f"expected import:module:factory, got {name!r}")
    factory = getattr(importlib.import_module(module), attr)
    if not callable(factory):
        raise ValueError(f"{target} is not callable")
    return factory


def make_policy(name: str, env: Any, preset: str | None = None, **params: Any) -> Policy:
    """Build policy ``name`` for one arena (``act`` on dicts of agents).

    Args:
        name: a key of :data:`POLICIES`, or ``"ppo:PATH"`` (a2c, sac, td3) for a
            stable-baselines3 model (a file, or a model shipped with the package);
            ``"ppo-shielded:PATH"`` puts it under the avoidance layer; or
            ``"import:module:factory"``, your own: ``factory(env, **params)`` (the module
            importable, e.g. on ``PYTHONPATH``).
        env: the PettingZoo env (or anything :meth:`~.base.SwarmSpec.of` takes).
        preset: a key of :data:`PRESETS` for that policy (e.g. ``"paper"`` for mechanical
            PSO), setting the config first.
        **params: config fields, overriding the preset's (checked, naming the option).

    Returns:
        The policy; ``reset(seed)`` then ``act(observations)``.
    """
    if name.startswith(IMPORT_PREFIX):
        if preset is not None:
            raise ValueError(f"presets are for the hand-written policies, not {name!r}")
        return import_factory(name)(env, **params)
    algo, sep, path = name.partition(":")
    shielded = algo.endswith("-shielded")
    algo = algo.removesuffix("-shielded")
    if sep and algo in ("ppo", "a2c", "sac", "td3"):
        if preset is not None:
            raise ValueError(f"presets are for the hand-written policies, not {name!r}")
        from .sb3 import load_sb3_policy

        if shielded:
            params = {**params, "shielded": True}
        return load_sb3_policy(path, env, algo=algo, **params)
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known: {sorted(POLICIES)} or "
                         "ppo:PATH (a2c, sac, td3) for a trained model")
    return POLICIES[name].policy(env, make_config(name, preset, **params))


def make_array_policy(name: str, batch: Any, preset: str | None = None,
                      **params: Any) -> SwarmPolicy:
    """Hand-written policy ``name`` for the A arenas x N robots of ``batch``, acting on arrays.

    Args:
        name: a key of :data:`POLICIES`.
        batch: a :class:`~swarmsearch_env.core.SwarmCore` (or a :class:`~.base.SwarmSpec`).
        preset, **params: as :func:`make_policy` takes them.

    Returns:
        The policy: ``reset(seed, arenas=None)`` restarts all or some arenas (arena ``a``
        seeded ``seed + a``, or one seed per restarted arena), ``act_array(obs, active)``
        maps (A, N, obs) observations to the (A, N, 3) commands ``batch.step`` takes. Arena
        ``a`` with seed ``s`` acts as ``make_policy(name, env)`` reset with ``s`` on a
        single env of that arena.
    """
    if name not in POLICIES:
        raise ValueError(f"unknown hand-written policy {name!r}; known: {sorted(POLICIES)} "
                         "(learned models act through make_policy on one env)")
    return POLICIES[name].policy(SwarmSpec.of(batch), make_config(name, preset, **params))


__all__ = [
    "IMPORT_PREFIX",
    "PAPER_PRESET",
    "POLICIES",
    "PRESETS",
    "ROBOTINO_DRIVER_SPEED",
    "AvoidanceConfig",
    "ClassicPSOConfig",
    "ClassicPSOPolicy",
    "LevyWalkPolicy",
    "MechanicalPSOConfig",
    "MechanicalPSOPolicy",
    "MotionConfig",
    "ObservationBatch",
    "ObstacleAvoidance",
    "Policy",
    "PolicySpec",
    "RandomWalkConfig",
    "RandomWalkPolicy",
    "SwarmPolicy",
    "SwarmSpec",
    "WaypointPolicy",
    "braking_limit",
    "classic_pso_update",
    "force_factors_from_classic",
    "make_array_policy",
    "make_config",
    "import_factory",
    "make_policy",
    "mechanical_pso_forces",
    "mechanical_pso_update",
    "project_velocity",
    "retreat_velocity",
]
