"""Cost of one 10 Hz control step of the world, against the bare pymunk step (the floor).

For N robots in the paper arena (more robots: a larger arena of the same density),
prints microseconds per control step for: bare pymunk (the same bodies, the same
substeps, no drive), physics + motor model (compiled kernel and numpy
reference), and physics + motor model + 9 IR sensors per robot (the compiled
cast the env uses). The last rows are the batched world of the learning env:
A paper arenas of 8 robots in one pymunk Space, all robots in one step. Run:

    python benchmarks/physics.py [--steps 400]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from swarmsearch_env.scenario import Arena, RobotSpec, Scenario, get_scenario
from swarmsearch_env.sensors import ArenaGeometry, IRSensors, IRSpec, StaticGeometry
from swarmsearch_env.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from reference import ReferenceWorld  # noqa: E402  (the numpy drive: the tests' reference)


def scenario_for(n: int) -> Scenario:
    """The paper arena's obstacles; for many robots an arena scaled to keep the density."""
    base = get_scenario("paper-arena")
    scale = max(1.0, math.sqrt(n / 8.0))
    if scale == 1.0:
        return base if n == 8 else base.with_robots(n, seed=0, min_target_distance=0.5)
    arena = Arena(3.0 * scale, 3.0 * scale)
    side = int(math.ceil(math.sqrt(n)))
    spacing = arena.width / (side + 1)
    robots = tuple(
        RobotSpec(f"robot_{k + 1}", (-arena.width / 2 + spacing * (1 + k % side),
                                     -arena.height / 2 + spacing * (1 + k // side), 0.0))
        for k in range(n)
    )
    return Scenario(name=f"grid-{n}", arena=arena, robots=robots)


def time_per_step(fn, steps: int) -> float:
    for _ in range(20):
        fn()
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - start) / steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    print(f"{'N':>4} {'pymunk':>9} {'+motor':>9} {'+motor np':>10} {'+motor+IR':>10} "
          f"{'us/robot':>9} {'x floor':>8}")
    per_robot = {}
    for n in (4, 8, 32, 128):
        scenario = scenario_for(n)
        rng = np.random.default_rng(0)
        commands = rng.uniform(-0.3, 0.3, size=(n, 3))

        world = World(scenario)
        bare = time_per_step(lambda w=world: [w.space.step(w.dt) for _ in range(w.substeps)],
                             args.steps)
        world = World(scenario)
        motor = time_per_step(lambda w=world, c=commands: w.step(c), args.steps)
        world_np = ReferenceWorld(scenario)
        motor_np = time_per_step(lambda w=world_np, c=commands: w.step(c), args.steps)

        everything = time_per_step(full_step([scenario], commands), args.steps)
        per_robot[n] = everything / n
        print(f"{n:4d} {bare:9.1f} {motor:9.1f} {motor_np:10.1f} {everything:10.1f} "
              f"{everything / n:9.2f} {everything / bare:8.1f}")
    print(f"cost per robot at N=128 / at N=8: {per_robot[128] / per_robot[8]:.2f}")
    print(f"{'arenas x 8':>10} {'+motor+IR':>10} {'us/robot':>9}")
    for arenas in (1, 8, 64):
        rng = np.random.default_rng(0)
        commands = rng.uniform(-0.3, 0.3, size=(8 * arenas, 3))
        us = time_per_step(full_step([get_scenario("paper-arena")] * arenas, commands),
                           max(args.steps // arenas, 20))
        print(f"{arenas:10d} {us:10.1f} {us / (8 * arenas):9.2f}")


def full_step(scenarios: list[Scenario], commands: np.ndarray):
    """One control step of physics, motors and every robot's 9 IR sensors."""
    world = World(scenarios)
    geometry = ArenaGeometry.from_geometries([
        StaticGeometry.from_polygons([o.vertices() for o in s.obstacles], s.arena.bounds())
        for s in scenarios])
    ir = IRSensors(IRSpec(), world.n_robots, mount_radius=world.body_radius)

    def step() -> None:
        world.step(commands)
        ir.read_arenas(world.poses, world.arena_first, geometry, world.body_radius)

    return step


if __name__ == "__main__":
    main()
