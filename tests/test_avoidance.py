"""The avoidance layer: never a zero command while a free way exists; tight gaps; head-on."""

from __future__ import annotations

import numpy as np
import pytest

import swarmsearch_env
from swarmsearch_env.policies import MotionConfig, SwarmPolicy, make_policy, project_velocity
from swarmsearch_env.policies.base import ObservationBatch
from swarmsearch_env.scenario import Box, FieldSpec, RobotSpec, Scenario, Timing

RADIUS = 0.185


class GoalPolicy(SwarmPolicy):
    """Straight toward a fixed goal per robot at the speed cap, under the avoidance layer."""

    name = "goal"

    def __init__(self, env, goals, motion: MotionConfig) -> None:
        super().__init__(env, motion)
        self.goals = np.asarray(goals, dtype=float)

    def desired_velocity(self, batch: ObservationBatch) -> np.ndarray:
        to_goal = self.goals[batch.index] - batch.position
        distance = np.linalg.norm(to_goal, axis=1, keepdims=True)
        speed = np.minimum(self.motion.max_speed, 1.0 * distance)  # slows down in the last 0.5 m
        return speed * to_goal / np.maximum(distance, 1e-9)


def drive(env, policy, seconds: float, seed: int = 0, until=None) -> dict:
    """Run ``seconds``; per robot its path, its contacts and the steps with a zero command."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    zero = np.zeros(env.n_robots, dtype=int)
    for _ in range(int(round(seconds / env.control_dt))):
        if not env.agents:
            break
        actions = policy.act(obs)
        for a, act in actions.items():
            zero[env.agent_index[a]] += bool(np.all(act[:2] == 0.0))
        obs, *_ = env.step(actions)
        if until is not None and until(env):
            break
    world = env.world
    return {"path": env.path_length.copy(), "static": world.contacts.static_events.copy(),
            "robot": world.contacts.robot_events.copy(), "zero": zero,
            "poses": world.poses.copy(), "time": env.time}


def scenario(name: str, robots, obstacles=(), target=(1.2, 1.2), max_time: float = 120.0):
    return Scenario(name=name, field=FieldSpec(target=target), obstacles=tuple(obstacles),
                    robots=tuple(RobotSpec(f"robot_{i + 1}", pose) for i, pose in
                                 enumerate(robots)),
                    timing=Timing(max_time=max_time))


def corridor(width: float = 0.5, length: float = 1.2) -> tuple[Box, Box]:
    """A wall across the arena (y in +-length/2) with a corridor through it at x = 0."""
    wall = 1.5 - width / 2
    offset = width / 2 + wall / 2
    return (Box((-offset, 0.0), (wall, length)), Box((offset, 0.0), (wall, length)))


# ------------------------------------------------------------------ the projection


def reference_projection(d, directions, limits):
    """Exact projection by enumeration: d, its projections onto each line, pairwise vertices."""
    limits = np.maximum(limits, 0.0)
    keep = np.isfinite(limits)
    u, b = directions[keep], limits[keep]
    candidates = [d, np.zeros(2)]
    for m in range(len(b)):
        candidates.append(d - (u[m] @ d - b[m]) * u[m])
        for k in range(m + 1, len(b)):
            pair = np.array([u[m], u[k]])
            if abs(np.linalg.det(pair)) > 1e-12:
                candidates.append(np.linalg.solve(pair, [b[m], b[k]]))
    candidates = np.array(candidates)
    feasible = candidates[np.all(candidates @ u.T <= b + 1e-9, axis=1)]
    return feasible[np.argmin(np.linalg.norm(feasible - d, axis=1))]


def test_the_projection_is_the_nearest_safe_velocity() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        m = int(rng.integers(1, 10))
        angle = rng.uniform(-np.pi, np.pi, m)
        u = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        b = rng.uniform(-0.1, 0.6, m) * (rng.random(m) > 0.2)  # zeros and negatives too
        b[rng.random(m) < 0.1] = np.inf
        d = rng.uniform(-1.0, 1.0, 2)
        got = project_velocity(d[None], u[None], b[None])[0]
        assert np.all(u @ got <= np.maximum(b, 0.0) + 1e-9)
        np.testing.assert_allclose(got, reference_projection(d, u, b), atol=1e-9)


def test_a_safe_velocity_is_kept_exactly_and_squeezed_ones_slide() -> None:
    d = np.array([[0.3, 0.1]])
    u = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    assert np.array_equal(project_velocity(d, u, np.array([[0.5, 0.5]])), d)
    # walls at limit 0 on either side: the motion along them stays whole (no rescaling; the
    # iterated projection with a final rescaling it replaces gave 0 here)
    np.testing.assert_allclose(project_velocity(d, u, np.array([[0.0, 0.0]])), [[0.0, 0.1]])


# ------------------------------------------------------------------ starts next to obstacles


@pytest.mark.parametrize("where", ["wall", "corner"])
@pytest.mark.parametrize("heading", [0, 30, 150, 270])
def test_a_robot_starting_next_to_a_wall_moves_away(where, heading) -> None:
    """1.5 cm from a wall (or both walls of a corner); before, headings 30, 150 and 270 degrees
    froze the corner robot for good: corners inferred between its rays boxed it in."""
    x = -1.5 + RADIUS + 0.015
    y = 0.0 if where == "wall" else -1.5 + RADIUS + 0.015
    s = scenario(where, [(x, y, np.radians(heading)), (1.0, 1.0, 0.0)], target=(0.8, -1.0))
    env = swarmsearch_env.parallel_env(s)
    result = drive(env, make_policy("mechanical-pso", env), 3.0)
    assert result["path"][0] > 0.1
    assert np.hypot(*(result["poses"][0, :2] - (x, y))) > 0.05
    assert result["static"][0] == 0


# ------------------------------------------------------------------ a 0.5 m corridor


@pytest.mark.parametrize("cap", [0.04, 0.2, 0.5])
def test_one_robot_passes_a_half_metre_corridor(cap) -> None:
    s = scenario("corridor", [(0.1, -1.2, np.pi / 2)], obstacles=corridor(),
                 target=(0.0, 1.2), max_time=600.0)
    env = swarmsearch_env.parallel_env(s)
    policy = GoalPolicy(env, [(0.0, 1.2)], MotionConfig(max_speed=cap))
    seconds = 3.0 / cap + 10.0
    result = drive(env, policy, seconds, until=lambda env: env.world.poses[0, 1] > 0.9)
    assert result["poses"][0, 1] > 0.9, f"stopped at {result['poses'][0]}"
    assert result["static"][0] == 0


def test_two_robots_meeting_in_the_corridor_both_get_through() -> None:
    s = scenario("corridor-2", [(0.0, -1.1, np.pi / 2), (0.0, 1.1, -np.pi / 2)],
                 obstacles=corridor(), target=(1.2, 1.2), max_time=600.0)
    env = swarmsearch_env.parallel_env(s)
    goals = [(0.0, 1.2), (0.0, -1.2)]
    policy = GoalPolicy(env, goals, MotionConfig(max_speed=0.3))

    def through(env) -> bool:
        y = env.world.poses[:, 1]
        return bool(y[0] > 0.9 and y[1] < -0.9)

    result = drive(env, policy, 120.0, until=through)
    assert through(env), f"poses {result['poses'][:, :2].round(2).tolist()} at {env.time} s"
    assert result["robot"].sum() == 0
    # the one that yields backs out and comes back: it may graze the corridor's mouth
    assert result["static"].sum() <= 2


# ------------------------------------------------------------------ clutter


def placements_against_obstacles(rng: np.random.Generator, n_robots: int = 8) -> Scenario:
    """Boxes at random, and every robot 0.5-3 cm from a box or a wall (never overlapping)."""
    while True:
        boxes = []
        while len(boxes) < 4:
            box = Box((float(rng.uniform(-0.9, 0.9)), float(rng.uniform(-0.9, 0.9))),
                      (float(rng.uniform(0.2, 0.6)), float(rng.uniform(0.2, 0.6))))
            if all(max(abs(box.center[0] - b.center[0]) - (box.size[0] + b.size[0]) / 2,
                       abs(box.center[1] - b.center[1]) - (box.size[1] + b.size[1]) / 2) > 0.5
                   for b in boxes):
                boxes.append(box)
        rects = [(b.center[0] - b.size[0] / 2, b.center[0] + b.size[0] / 2,
                  b.center[1] - b.size[1] / 2, b.center[1] + b.size[1] / 2) for b in boxes]

        def gap_to_obstacles(p, rects=rects):
            walls = 1.5 - np.abs(p).max()
            boxes_gap = min(np.hypot(max(lo_x - p[0], 0, p[0] - hi_x),
                                     max(lo_y - p[1], 0, p[1] - hi_y))
                            for lo_x, hi_x, lo_y, hi_y in rects)
            return min(walls, boxes_gap) - RADIUS

        robots = []
        for _ in range(2000):
            p = rng.uniform(-1.5 + RADIUS, 1.5 - RADIUS, 2)
            if not 0.005 <= gap_to_obstacles(p) <= 0.03:
                continue
            if all(np.hypot(*(p - q[:2])) > 2 * RADIUS + 0.02 for q in robots):
                robots.append((float(p[0]), float(p[1]), float(rng.uniform(-np.pi, np.pi))))
            if len(robots) == n_robots:
                break
        target = rng.uniform(-1.2, 1.2, 2)
        if (len(robots) == n_robots and gap_to_obstacles(target) > 0.3
                and min(np.hypot(*(target - q[:2])) for q in robots) > 1.2):
            return scenario("against-obstacles", robots, obstacles=boxes,
                            target=tuple(target), max_time=30.0)


def placements_all_move(first: int, count: int) -> None:
    """Placements ``first .. first + count - 1`` of one seeded sequence, every start within
    3 cm of an obstacle: nobody stays put for 30 s. The episodes run side by side on the
    batched core (each one that of the single env, see ``run_batched_episodes``)."""
    from swarmsearch_env.experiments import run_batched_episodes

    rng = np.random.default_rng(7)
    placements = [placements_against_obstacles(rng) for _ in range(first + count)][first:]
    rows = run_batched_episodes("mechanical-pso", list(range(first, first + count)),
                                n_arenas=count, scenarios=placements, max_time=30.0)
    frozen, short = [], 0
    for trial, row in enumerate(rows, start=first):
        if row["time"] < 5.0:  # found within 5 s: the others had no time to go far
            short += 1
            continue
        frozen += [(trial, name, round(p, 3)) for name, p in row["path_length"].items()
                   if p < 0.05]
    assert short <= count // 4  # most episodes last long enough to show who moves
    assert not frozen


def test_robots_started_against_obstacles_all_move() -> None:
    placements_all_move(0, 12)


@pytest.mark.slow
def test_robots_started_against_obstacles_all_move_38_more() -> None:
    placements_all_move(12, 38)


@pytest.mark.parametrize("seed", [0, 3, 7, 20, 23])
def test_every_robot_of_a_crowded_random_start_leaves_it(seed: int) -> None:
    """16 robots at the sweeps' random start poses (``with_robots``), target out of reach:
    every robot is 0.1 m from its start within 10 s. Traced, these seeds each held a robot
    for good: in a slot between a box and a wall where the nearest face switched sides and
    the boundary following reversed every few steps (seed 0), yielding into a corner it
    could not back out of (3, 7), boxed in by phantom corners between a box and a
    neighbour's body (0), stopped short by the slot's own walls ahead (23)."""
    import dataclasses

    from swarmsearch_env.scenario import get_scenario

    crowded = get_scenario("paper-arena").with_robots(16, seed)
    env = swarmsearch_env.parallel_env(dataclasses.replace(crowded, target_radius=1e-6),
                                       max_time=10.0)
    policy = make_policy("mechanical-pso", env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    start = env.core.world.poses[:, :2].copy()
    farthest = np.zeros(len(start))
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        farthest = np.maximum(farthest, np.linalg.norm(env.core.world.poses[:, :2] - start,
                                                       axis=1))
    assert farthest.min() >= 0.1, np.flatnonzero(farthest < 0.1)
