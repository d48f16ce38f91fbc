"""The search GIF as a reader sees it: the figures' colours, numbers beside the robots, speed."""

from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from swarmsearch_env.env import parallel_env
from swarmsearch_env.experiments import gif_frame_duration, run_and_report, write_video
from swarmsearch_env.render import ROBOT_COLORS, caption, header_height
from swarmsearch_env.scenario import RobotSpec, get_scenario


def test_robots_have_the_colours_of_the_figures() -> None:
    tab10 = [tuple(round(255 * c) for c in color) for color in plt.cm.tab10.colors]
    assert list(ROBOT_COLORS) == tab10
    env = parallel_env("paper-arena", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    for i, (x0, y0, x1, y1) in enumerate(env._renderer.body_boxes):
        # a point of the body between its centre and its lower edge (the heading tick is white)
        x, y = int((x0 + x1) / 2), int(y0 + 0.7 * (y1 - y0))
        if env.world.poses[i, 2] < 0:  # heading downwards: sample above the centre
            y = int(y0 + 0.3 * (y1 - y0))
        assert tuple(frame[y, x]) == ROBOT_COLORS[i % 10], env.possible_agents[i]


def test_robot_numbers_sit_beside_the_bodies_inside_the_walls() -> None:
    scenario = get_scenario("open-arena")
    corners = [(-1.3, 1.3, 0.0), (1.3, 1.3, 0.0), (1.3, -1.3, 0.0), (-1.3, -1.3, 0.0),
               (0.0, 1.3, 0.0), (1.3, 0.0, 0.0)]  # against the walls and in the corners
    robots = tuple(RobotSpec(name=f"robot_{i + 1}", pose=p) for i, p in enumerate(corners))
    env = parallel_env(replace(scenario, robots=robots), render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    renderer = env._renderer
    (left, top), (right, bottom) = renderer.to_px(np.array([[-1.5, 1.5], [1.5, -1.5]]))
    for label, body in zip(renderer.label_boxes, renderer.body_boxes, strict=True):
        x0, y0, x1, y1 = label
        assert left < x0 and x1 < right and top < y0 and y1 < bottom, (label, body)
        overlap = min(x1, body[2]) > max(x0, body[0]) and min(y1, body[3]) > max(y0, body[1])
        assert not overlap, (label, body)


def test_the_gif_plays_at_the_speed_its_frames_state(tmp_path: Path) -> None:
    assert gif_frame_duration(10) == 100 and gif_frame_duration(30) == 30
    assert gif_frame_duration(200) == 20  # browsers slow shorter frames down to 100 ms
    result = run_and_report("paper-arena", "mechanical-pso", 0, tmp_path / "run",
                            env_options={"max_time": 6.0}, video_fps=4, frame_every=5)
    gif = Image.open(result.metrics["video"])
    durations = []
    for k in range(gif.n_frames):
        gif.seek(k)
        durations.append(gif.info["duration"])
    assert set(durations) == {250}  # 4 frames/s
    # each frame is 5 steps of 0.1 s: 0.5 s of the search shown for 0.25 s
    assert result.metrics["video_speed"] == 2.0
    # the frame states the speed: the strip above the arena's right end is not blank
    frame = np.asarray(Image.open(result.metrics["video"]).convert("RGB"), dtype=int)
    strip = frame[: header_height(frame.shape[1]) + 12, frame.shape[1] // 2:]
    assert (strip.sum(axis=2) < 200).sum() > 30


def test_a_video_states_its_speed_in_the_strip_above_the_arena(tmp_path: Path) -> None:
    frame = np.full((480, 480, 3), 250, np.uint8)
    out = caption(frame, "2x real time")
    changed = np.argwhere((out != frame).any(axis=2))
    assert changed.size and changed[:, 0].max() < header_height(480) + 12  # in the strip
    assert changed[:, 1].min() > 480 // 2  # at its right
    plain = write_video([frame, frame], tmp_path / "plain.gif", 10)
    stated = write_video([frame, frame], tmp_path / "stated.gif", 10, seconds_per_frame=0.5)
    assert not np.any(np.asarray(Image.open(plain).convert("RGB")) != frame)
    assert np.array_equal(np.asarray(Image.open(stated).convert("RGB")),
                          caption(frame, "5x real time"))
