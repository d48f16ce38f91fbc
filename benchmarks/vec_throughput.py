"""Rollout throughput of SwarmVecEnv against VMAS, in agent-steps per second (random actions).

    PYTHONPATH=. python benchmarks/vec_throughput.py [--arenas 64] [--robots 8] [--profile]

SwarmVecEnv (what ``make_vec_env`` gives, the view of one core stepping all arenas):
``--arenas`` paper-arena arenas of ``--robots`` robots in one process. VMAS: its
``navigation`` scenario with as many agents and envs, on CPU with one torch thread,
measured in the same run.
Actions are drawn before the clock starts, so the figures are of stepping
alone. ``--profile`` prints where the VecEnv's time goes (cProfile, by own
time).

The VMAS anchor needs the bench extra (``pip install -e ".[bench]"`` in the
checkout): without it, or if it fails, the script says so and exits with status
2, unless ``--no-anchor`` asks for swarmsearch's figures alone.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.metadata
import json
import pstats
import statistics
import sys
import time

import numpy as np


def swarm_rate(arenas: int, robots: int, steps: int, repeats: int) -> float:
    """Agent-steps per second of our VecEnv with random actions (median of repeats)."""
    from swarmsearch_env.vector import make_vec_env

    venv = make_vec_env("paper-arena", arenas, seed=0, n_robots=robots)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, venv.num_envs, 3)).astype(np.float32)
    venv.step(actions[0])  # warm-up (compiled kernels, caches)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for a in actions:
            venv.step(a)
        rates.append(steps * venv.num_envs / (time.perf_counter() - start))
    venv.close()
    return statistics.median(rates)


def check_vmas() -> str:
    """The installed VMAS version, or RuntimeError saying why the anchor cannot run."""
    try:
        import torch
        import vmas  # noqa: F401
    except ImportError as exc:
        raise RuntimeError(f"VMAS is not installed ({exc}): pip install -e \".[bench]\" in "
                           "the swarmsearch checkout, or --no-anchor for swarmsearch alone"
                           ) from exc
    torch.set_num_threads(1)
    return importlib.metadata.version("vmas")


def vmas_rate(envs: int, agents: int, steps: int, repeats: int) -> float:
    """Agent-steps per second of VMAS navigation on CPU, one thread (median of repeats)."""
    import vmas

    env = vmas.make_env("navigation", num_envs=envs, device="cpu", n_agents=agents,
                        continuous_actions=True, seed=0)
    env.reset()
    actions = [[env.get_random_action(a) for a in env.agents] for _ in range(steps)]
    for a in actions[:10]:  # warm-up
        env.step(a)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        rates.append(steps * envs * agents / (time.perf_counter() - start))
    return statistics.median(rates)


def single_env_step_ms(robots: int, steps: int) -> float:
    """Milliseconds per control step of one bare env (PettingZoo dict API), random actions."""
    from swarmsearch_env import parallel_env

    env = parallel_env("paper-arena", n_robots=robots)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    high = env.action_space(env.possible_agents[0]).high
    actions = rng.uniform(-1, 1, (steps, robots, 3)) * high
    start = time.perf_counter()
    for a in actions:
        if not env.agents:
            env.reset()
        env.step({agent: a[i] for i, agent in enumerate(env.agents)})
    return 1e3 * (time.perf_counter() - start) / steps


def profile(arenas: int, robots: int, steps: int) -> None:
    from swarmsearch_env.vector import make_vec_env

    venv = make_vec_env("paper-arena", arenas, seed=0, n_robots=robots)
    venv.reset()
    venv.step(np.zeros((venv.num_envs, 3), np.float32))
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps, venv.num_envs, 3)).astype(np.float32)
    profiler = cProfile.Profile()
    profiler.enable()
    for a in actions:
        venv.step(a)
    profiler.disable()
    pstats.Stats(profiler).sort_stats("tottime").print_stats(20)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arenas", type=int, default=64, help="default: %(default)s")
    parser.add_argument("--robots", type=int, default=8, help="default: %(default)s")
    parser.add_argument("--steps", type=int, default=50,
                        help="vec steps per repeat (ours; default: %(default)s)")
    parser.add_argument("--vmas-steps", type=int, default=200, help="default: %(default)s")
    parser.add_argument("--repeats", type=int, default=3, help="default: %(default)s")
    parser.add_argument("--no-anchor", action="store_true",
                        help="swarmsearch's figures alone, without VMAS")
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args()
    if not args.no_anchor:
        try:
            print(f"anchor: VMAS {check_vmas()} navigation")
        except RuntimeError as exc:
            print(f"vec_throughput.py: error: cannot run the anchor: {exc}", file=sys.stderr)
            return 2

    ours = swarm_rate(args.arenas, args.robots, 4 * args.steps, args.repeats)
    theirs = None
    if not args.no_anchor:
        try:
            theirs = vmas_rate(args.arenas, args.robots, args.vmas_steps, args.repeats)
        except Exception as exc:  # a VMAS whose API changed: say so, do not report half
            print(f"vec_throughput.py: error: the VMAS anchor failed: {type(exc).__name__}: "
                  f"{exc}", file=sys.stderr)
            return 2
    bare = single_env_step_ms(args.robots, 500)
    result = {
        "arenas": args.arenas, "robots": args.robots,
        "vec_env_agent_steps_per_s": round(ours),
        "vmas_navigation_agent_steps_per_s": None if theirs is None else round(theirs),
        "ratio": None if theirs is None else round(ours / theirs, 3),
        "target_ratio": 3.0,
        "bare_env_ms_per_step": round(bare, 3),
        "bare_env_agent_steps_per_s": round(args.robots * 1e3 / bare),
    }
    print(f"SwarmVecEnv {args.arenas} arenas x {args.robots} robots: {ours:10.0f} agent-steps/s")
    if theirs is not None:
        print(f"VMAS navigation {args.arenas} envs x {args.robots} agents:  {theirs:10.0f} "
              "agent-steps/s (CPU, 1 thread)")
        print(f"ratio {ours / theirs:.2f} (target 3.0)")
    print(f"one bare env: {bare:.3f} ms per step ({args.robots * 1e3 / bare:.0f} agent-steps/s)")
    print(json.dumps(result))
    if args.profile:
        profile(args.arenas, args.robots, min(args.steps, 20))
    return 0


if __name__ == "__main__":
    sys.exit(main())
