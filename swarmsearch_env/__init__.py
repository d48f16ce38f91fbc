"""swarmsearch: cooperative search by a swarm of Festo Robotinos, guided by mechanical PSO.

The system of Tang and Eberhard (2013) as a research tool: a PettingZoo
ParallelEnv of omnidirectional Robotinos on pymunk, the mechanical PSO
reference policy with its baselines, fault injection, real-robot proxies and
learned policies.

    >>> import swarmsearch_env
    >>> env = swarmsearch_env.parallel_env(scenario="paper-arena")
    >>> env = swarmsearch_env.parallel_env("paper-arena", config=EnvConfig(max_time=60))
    >>> batch = swarmsearch_env.batched_env("paper-arena", n_arenas=64)  # arrays, many arenas
"""

from .config import EnvConfig, RewardWeights
from .core import SwarmCore, arena_stream, batched_env
from .env import SwarmSearchEnv, env, observation_layout, parallel_env, raw_env
from .robotino import ROBOTINO2, ROBOTINO3, RobotinoParams, make_params
from .scenario import Scenario, ScenarioError, get_scenario, list_scenarios, load_scenario

__version__ = "0.1.0"

__all__ = [
    "SwarmCore",
    "arena_stream",
    "EnvConfig",
    "ROBOTINO2",
    "ROBOTINO3",
    "RewardWeights",
    "RobotinoParams",
    "Scenario",
    "ScenarioError",
    "SwarmSearchEnv",
    "batched_env",
    "env",
    "get_scenario",
    "list_scenarios",
    "load_scenario",
    "make_params",
    "observation_layout",
    "parallel_env",
    "raw_env",
]


def _register() -> None:
    """Register ``pettingzoo.make("parallel", "swarmsearch/SwarmSearch-v0")`` and the
    single-robot ``gymnasium.make("swarmsearch/SingleRobotSearch-v0")``."""
    try:
        import pettingzoo
    except ImportError:  # pragma: no cover - pettingzoo is a core dependency
        return
    if not hasattr(pettingzoo, "register"):
        return
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pettingzoo.register("parallel", "swarmsearch/SwarmSearch-v0",
                            entry_point="swarmsearch_env.env:parallel_env")
        pettingzoo.register("aec", "swarmsearch/SwarmSearch-v0",
                            entry_point="swarmsearch_env.env:env")

    import gymnasium

    if "swarmsearch/SingleRobotSearch-v0" not in gymnasium.registry:
        # one robot as a Gymnasium env (needs the rl extra: stable-baselines3)
        gymnasium.register("swarmsearch/SingleRobotSearch-v0",
                           entry_point="swarmsearch_env.vector:SingleRobotEnv")


_register()
