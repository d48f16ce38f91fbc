"""The figures' helpers: computed trajectories drawn per iteration, dropped-out robots found."""

import numpy as np
from PIL import Image

from swarmsearch_env.experiments import EpisodeResult
from swarmsearch_env.plots import (
    computed_segments,
    dropout_times,
    plot_trajectories,
    plot_velocities,
    robot_label,
)
from swarmsearch_env.scenario import get_scenario


def test_computed_segments_break_between_iterations_and_keep_their_starts() -> None:
    # two iterations of 3 steps: from (0, 0) towards (3, 0), then re-anchored at (1, 1)
    ref = np.array([[1, 0], [2, 0], [3, 0], [1.5, 1], [2, 1], [2.5, 1]], dtype=float)
    line = computed_segments(ref, 3)
    np.testing.assert_array_equal(line[:4], [[0, 0], [1, 0], [2, 0], [3, 0]])
    assert np.isnan(line[4]).all()  # no line from (3, 0) back to the next start
    np.testing.assert_array_equal(line[5:9], [[1, 1], [1.5, 1], [2, 1], [2.5, 1]])
    np.testing.assert_array_equal(computed_segments(ref, None), ref)


def _result(n_steps: int = 30) -> EpisodeResult:
    times = np.arange(n_steps + 1) * 0.1
    poses = np.zeros((n_steps + 1, 2, 3))
    poses[:, 0, 0] = np.linspace(-1, 1, n_steps + 1)
    poses[:, 1, 1] = np.minimum(times, 1.5) - 1  # robot_2 stops when it drops out at 1.5 s
    velocities = np.gradient(poses, 0.1, axis=0)
    metrics = {"scenario": "paper-interaction-4", "policy": "mechanical-pso", "success": False,
               "failed": ["robot_2"], "emulated_robots": ["robot_1"],
               "faults": [{"time": 1.5, "robot": "robot_2", "kind": "dropout",
                           "phase": "start"}]}
    return EpisodeResult(metrics=metrics, times=times, poses=poses, velocities=velocities,
                         agents=["robot_1", "robot_2"], kinds=["real", "sim"],
                         target=np.array([-0.5, 0.45]), wall_time=0.0,
                         computed=poses[1:, :, :2] + 0.05, computed_steps=10)


def test_figures_name_emulated_robots_and_mark_the_dropped_out_one(tmp_path) -> None:
    result = _result()
    assert robot_label(result, 0) == "robot_1 (real, emulated)"
    assert robot_label(result, 1) == "robot_2"
    assert dropout_times(result) == {1: 1.5}
    scenario = get_scenario("paper-interaction-4")
    for path in (plot_trajectories(result, tmp_path / "t.png", scenario),
                 plot_velocities(result, tmp_path / "v.png")):
        image = np.asarray(Image.open(path))
        assert image.shape[0] > 300 and image.std() > 10


def _swarm(n: int, dropped: dict[int, float], real: tuple[int, ...] = ()) -> EpisodeResult:
    times = np.arange(201) * 0.1
    rng = np.random.default_rng(0)
    poses = np.cumsum(rng.normal(0, 0.01, (201, n, 3)), axis=0)
    agents = [f"robot_{i + 1}" for i in range(n)]
    faults = [{"time": t, "robot": agents[i], "kind": "dropout", "phase": "start"}
              for i, t in dropped.items()]
    metrics = {"scenario": "big", "failed": [agents[i] for i in dropped], "faults": faults}
    return EpisodeResult(metrics=metrics, times=times, poses=poses,
                         velocities=np.gradient(poses, 0.1, axis=0), agents=agents,
                         kinds=["real" if i in real else "sim" for i in range(n)],
                         target=np.zeros(2), wall_time=0.0)


def test_the_velocity_figure_of_32_robots_stays_one_readable_page(tmp_path) -> None:
    small = Image.open(plot_velocities(_swarm(4, {}), tmp_path / "4.png")).size
    size = Image.open(plot_velocities(_swarm(32, {2: 5.0, 29: 19.0}), tmp_path / "32.png")).size
    assert size[0] <= 16 * 110 and size[1] <= 13 * 110  # was 8 x 49 inches
    # a panel per robot, about as tall as with 4 robots: 8 rows of 4 columns
    assert size[1] / 8 > 0.6 * small[1] / 4


def test_of_more_than_32_robots_the_real_and_dropped_out_ones_are_drawn() -> None:
    from swarmsearch_env.plots import velocity_robots

    assert velocity_robots(_swarm(32, {})) == list(range(32))
    chosen = velocity_robots(_swarm(40, {36: 3.0}, real=(39,)))
    assert len(chosen) == 32 and {36, 39} <= set(chosen) and chosen == sorted(chosen)
