"""One validated configuration of the swarm search env, beside its :class:`~.scenario.Scenario`.

:class:`EnvConfig` holds every option that shapes the simulation, its observations and its
rewards (noise, action type, neighbours, dead agents, time limit, ...); the scenario holds
the arena, the robots and their faults. The PettingZoo env, the batched env, the VecEnvs,
training and sweeps all take one, so that an option is spelled, defaulted and checked in
one place: every field is checked when the config is built, with a ``ValueError`` naming
it (zero, negative, NaN or infinite values where they make no sense).

    >>> cfg = EnvConfig(max_time=60.0, localisation_noise=0.01)
    >>> env = swarmsearch_env.parallel_env("paper-arena", config=cfg)  # or the keywords

Real robots and rendering are not part of it: they are the PettingZoo env's own
keyword arguments (``real_robots``, ``proxy_mode``, ``proxy_options``, ``render_mode``,
``render_size``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scenario import LAYOUT_FIELDS

ACTION_TYPES = ("velocity", "voltage")
# generated layouts: "boxes" (scenario.random_layout), or the trap families (traps.trap_layout;
# "traps-heldout" is the parameter range kept out of training)
LAYOUT_FAMILIES = ("boxes", "traps", "traps-heldout")
DEAD_AGENTS = ("remove", "keep")


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """``seed`` as an int (None passes): an integer >= 0, numpy integers included."""
    if seed is None:
        return None
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        if seed >= 0:
            return int(seed)
    raise ValueError(f"{name} must be None or an integer >= 0, got {seed!r}")


def check_option(name: str, value: Any, *, positive: bool = False) -> float:
    """A finite number >= 0 (> 0 if ``positive``) as a float; ValueError naming the option."""
    bound = "> 0" if positive else ">= 0"
    x = _real(value)
    if not (math.isfinite(x) and (x > 0 if positive else x >= 0)):
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    return x


def check_finite(name: str, value: Any) -> float:
    """A finite real number (of either sign) as a float; ValueError naming it."""
    x = _real(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return x


MAX_K_NEIGHBOURS = 64  # neighbours in an observation: beyond it a typo, not a design


def check_int(name: str, value: Any, minimum: int) -> int:
    """An integer >= ``minimum`` (numpy integers too, not bools) as an int."""
    if (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
            and value >= minimum):
        return int(value)
    raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def check_bool(name: str, value: Any) -> bool:
    """True or False (numpy's too) as a bool."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be True or False, got {value!r}")


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """One of ``choices``; ValueError naming the option and the choices."""
    if isinstance(value, str) and value in choices:
        return value
    if len(choices) == 2:
        raise ValueError(f"{name} must be {choices[0]!r} or {choices[1]!r}, got {value!r}")
    raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")


def _real(value: Any) -> float:
    """``value`` as a float if it is a real number (not a bool), else NaN."""
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        try:
            return float(value)
        except OverflowError:
            pass
    return math.nan


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms; defaults make finding the target dominate."""

    improvement: float = 1.0  # per metre (fitness unit) of own fitness decrease
    found: float = 10.0  # to every robot, once, when the target is found
    time: float = 0.01  # per control step
    collision: float = 0.1  # per contact begun with a wall, obstacle or robot
    energy: float = 0.001  # per joule drawn from the battery

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, check_finite(f"reward_weights.{f.name}",
                                                          getattr(self, f.name)))


@dataclass(frozen=True)
class EnvConfig:
    """The options of the env (see the module docstring); checked when built.

    ``max_time`` None is the scenario's ``timing.max_time``; ``n_robots`` None the
    scenario's swarm. Whether ``max_time`` is at least one control step, and whether
    ``layout_field`` fits the scenario, depend on the scenario: the env checks those.
    """

    n_robots: int | None = None  # robots (None: the scenario's); a different count re-places
    layout_seed: int = 0  # seed of scenario "random" and of re-placed robots
    randomize_layout: bool = False  # a new random layout every reset
    layout_field: str = "distance"  # field of random layouts (scenario.LAYOUT_FIELDS)
    layout_family: str = "boxes"  # generator of random layouts (LAYOUT_FAMILIES)
    action_type: str = "velocity"  # "velocity": [vx, vy, omega]; "voltage": motor volts
    k_neighbours: int = 4  # nearest robots in comm range in the observation
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    max_time: float | None = None  # s, truncation (None: the scenario's)
    ir_noise_volts: float = 0.0  # std of the IR sensors' voltage noise, V
    localisation_noise: float = 0.0  # std of each position estimate, m, per step
    fitness_noise: float = 0.0  # std of the fitness reading, fitness units, on the field's
    full_electrical: bool = False  # simulate the motors' currents too (slower)
    dead_agents: str = "remove"  # dropped-out robots: "remove" (PettingZoo) or "keep" a slot
    laser: bool = False  # append the scenario's laser scan to the observation
    # append what a robot can remember (observation.MEMORY_FIELDS: time since the bests
    # improved, its fitness history, its displacement, a coarse visit map of its own)
    memory: bool = False

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        if self.n_robots is not None:
            put("n_robots", check_int("n_robots", self.n_robots, 1))
        seed = check_seed(self.layout_seed, "layout_seed")
        if seed is None:
            raise ValueError("layout_seed must be an integer >= 0, got None")
        put("layout_seed", seed)
        put("randomize_layout", check_bool("randomize_layout", self.randomize_layout))
        put("layout_field", check_choice("layout_field", self.layout_field, LAYOUT_FIELDS))
        put("layout_family", check_choice("layout_family", self.layout_family,
                                          LAYOUT_FAMILIES))
        put("action_type", check_choice("action_type", self.action_type, ACTION_TYPES))
        k = check_int("k_neighbours", self.k_neighbours, 0)
        if k > MAX_K_NEIGHBOURS:
            raise ValueError(f"k_neighbours must be at most {MAX_K_NEIGHBOURS} (5 values each "
                             f"in every robot's observation), got {k}")
        put("k_neighbours", k)
        weights = self.reward_weights
        if isinstance(weights, Mapping):  # e.g. from a YAML sweep spec
            unknown = sorted(set(weights) - {f.name for f in dataclasses.fields(RewardWeights)})
            if unknown:
                raise ValueError(f"reward_weights: unknown weight(s) {unknown}")
            put("reward_weights", RewardWeights(**weights))
        elif not isinstance(weights, RewardWeights):
            raise ValueError(f"reward_weights must be a RewardWeights, got {weights!r}")
        if self.max_time is not None:
            put("max_time", check_option("max_time", self.max_time, positive=True))
        for name in ("ir_noise_volts", "localisation_noise", "fitness_noise"):
            put(name, check_option(name, getattr(self, name)))
        put("full_electrical", check_bool("full_electrical", self.full_electrical))
        put("dead_agents", check_choice("dead_agents", self.dead_agents, DEAD_AGENTS))
        put("laser", check_bool("laser", self.laser))
        put("memory", check_bool("memory", self.memory))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The names of the options, in order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def build(cls, config: EnvConfig | None = None, **options: Any) -> EnvConfig:
        """A config from another and keywords.

        Args:
            config: the base (default: the defaults).
            **options: field names and values replacing the base's (checked again).

        Returns:
            The config; an unknown option is a TypeError (as for any unknown keyword)
            naming it, a bad value a ValueError naming the field.
        """
        unknown = sorted(set(options) - set(cls.field_names()))
        if unknown:
            raise TypeError(f"unknown env option(s) {unknown}; the options are "
                             f"{', '.join(cls.field_names())}")
        if config is None:
            return cls(**options)
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {config!r}")
        return dataclasses.replace(config, **options) if options else config

    def replace(self, **options: Any) -> EnvConfig:
        """A copy with some fields replaced (checked again).

        Args:
            **options: field names and their new values.

        Returns:
            The new EnvConfig (this one if no options are given).

        Raises:
            TypeError: for an unknown option, naming it.
            ValueError: for a bad value, naming the field.
        """
        return EnvConfig.build(self, **options)

    def as_dict(self) -> dict[str, Any]:
        """The options as keyword arguments (reward weights stay a RewardWeights).

        Returns:
            Field name -> value, for every option in :meth:`field_names` order.
        """
        return {name: getattr(self, name) for name in self.field_names()}


def split_options(options: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Keyword options split into (EnvConfig fields, the rest)."""
    names = set(EnvConfig.field_names())
    ours = {k: v for k, v in options.items() if k in names}
    return ours, {k: v for k, v in options.items() if k not in names}
