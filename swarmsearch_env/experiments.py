"""Running searches: one episode with its records, and the paper's experiments.

An episode is run with any :class:`~swarmsearch_env.policies.Policy` on any
scenario; the result keeps the trajectories and velocities that the paper's
figures show, the per-episode metrics, and optionally the video frames.
:func:`run_batched_episodes` runs many seeded episodes of a hand-written policy
on the batched env at once (metrics only), several times faster.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .env import SwarmSearchEnv, parallel_env
from .scenario import Scenario


@dataclass
class EpisodeResult:
    """What one search did: metrics plus the records behind the paper's figures."""

    metrics: dict[str, Any]
    times: np.ndarray  # (T,) s
    poses: np.ndarray  # (T, N, 3) true poses, m and rad
    velocities: np.ndarray  # (T, N, 3) arena frame, m/s and rad/s
    agents: list[str]
    kinds: list[str]
    target: np.ndarray
    wall_time: float
    frames: list[np.ndarray] = field(default_factory=list)
    # (T - 1, N, 2) the trajectory the policy computed (its PSO reference point after each
    # step), when it has one
    computed: np.ndarray | None = None
    # control steps per search iteration: the computed trajectory starts a new segment (from
    # where the robot then is) every this many steps; None if unknown or continuous
    computed_steps: int | None = None

    def save_metrics(self, path: str | Path) -> None:
        """Write the metrics as JSON: floats to 9 decimals (6.8, not 6.800000000000001),
        and ``units``, the unit of every figure that has one."""
        data = {"units": METRIC_UNITS, **_rounded(self.metrics)}
        Path(path).write_text(json.dumps(data, indent=2, default=_json_default) + "\n")


# the units of the metrics of an episode (metrics.json's "units")
METRIC_UNITS = {
    "search_time": "s", "time": "s", "energy": "J per robot", "energy_total": "J",
    "path_length": "m per robot", "collisions_static": "contacts begun, per robot",
    "collisions_robot": "contacts begun, per robot",
    "collisions_total": "contacts begun (a robot-robot contact once)", "faults.time": "s",
    "messages_sent": "messages", "messages_lost": "messages", "wall_time": "s",
    "video_speed": "x real time",
}


def _rounded(value: Any) -> Any:
    """``value`` with every float rounded to 9 decimals (dicts and lists walked)."""
    if isinstance(value, float | np.floating):
        return round(float(value), 9) if np.isfinite(value) else float(value)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v) for v in value]
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


def run_episode(
    env: SwarmSearchEnv,
    policy: Any,
    seed: int,
    *,
    record_frames: bool = False,
    frame_every: int = 1,
    on_step: Callable[[SwarmSearchEnv], None] | None = None,
    progress: bool = False,
) -> EpisodeResult:
    """Run one episode of ``policy`` on ``env`` from ``reset(seed)`` to its end.

    Args:
        env: the PettingZoo env.
        policy: a :class:`~.policies.Policy` (reset with ``seed`` too).
        seed: the episode's seed.
        record_frames: keep every ``frame_every``-th rendered frame (``render_mode``
            "rgb_array").
        on_step: called with the env after every step.
        progress: a bar over the steps on stderr (it ends where the episode ends).

    Returns:
        The :class:`EpisodeResult`: metrics, times, poses, velocities, frames.
    """
    from tqdm import tqdm

    with tqdm(total=env.max_steps, desc="simulating", unit="step", disable=not progress,
              file=sys.stderr) as bar:
        def count(env: SwarmSearchEnv) -> None:
            bar.update(1)
            if on_step is not None:
                on_step(env)

        result = _run_episode(env, policy, seed, record_frames, frame_every, count)
        bar.total = bar.n  # an episode that ends early ends the bar there
        bar.refresh()
    return result


def _run_episode(env: SwarmSearchEnv, policy: Any, seed: int, record_frames: bool,
                 frame_every: int, on_step: Callable[[SwarmSearchEnv], None]) -> EpisodeResult:
    start = time.perf_counter()
    obs, infos = env.reset(seed=seed)
    policy.reset(seed)
    times = [0.0]
    poses = [env.world.poses.copy()]
    velocities = [env.world.velocities.copy()]
    frames = []
    reference = getattr(policy, "reference_positions", None)
    computed: list[np.ndarray] = []
    if record_frames:
        frames.append(env.render())
    metrics: dict[str, Any] = {}
    step = 0
    while env.agents:
        actions = policy.act({a: obs[a] for a in env.agents})  # live robots only
        obs, rewards, terminations, truncations, infos = env.step(actions)
        step += 1
        times.append(env.time)
        poses.append(env.world.poses.copy())
        velocities.append(env.world.velocities.copy())
        if reference is not None:
            computed.append(np.asarray(reference(), dtype=float).copy())
        if record_frames and (step % frame_every == 0 or not env.agents):
            frames.append(env.render())
        on_step(env)
        for info in infos.values():
            if "episode" in info:
                metrics = info["episode"]
    if not metrics:
        metrics = env.episode_metrics()
    wall = time.perf_counter() - start
    metrics = {**metrics, "seed": seed, "policy": getattr(policy, "name", type(policy).__name__),
               "wall_time": wall}
    return EpisodeResult(
        metrics=metrics,
        times=np.asarray(times),
        poses=np.asarray(poses),
        velocities=np.asarray(velocities),
        agents=list(env.possible_agents),
        kinds=[r.kind for r in env.scenario.robots],
        target=np.asarray(env.field.target, dtype=float).copy(),
        wall_time=wall,
        frames=frames,
        computed=np.asarray(computed) if computed else None,
        computed_steps=getattr(policy, "steps_per_iteration", None) if computed else None,
    )


def run_batched_episodes(
    policy: str | Callable[[Any], Any],
    seeds: Sequence[int],
    scenario: str | Scenario = "paper-arena",
    *,
    n_arenas: int = 16,
    preset: str | None = None,
    policy_params: Mapping[str, Any] | None = None,
    on_episode: Callable[[dict[str, Any]], None] | None = None,
    scenarios: Sequence[Scenario] | None = None,
    **options: Any,
) -> list[dict[str, Any]]:
    """Episode metrics of hand-written ``policy`` for each of ``seeds``, in their order, run
    ``n_arenas`` at a time on one core; an arena that ends restarts with the next seed.

    Args:
        policy: a hand-written policy's name (:data:`~.policies.POLICIES`), or a learned
            one, ``"ppo:PATH"`` or ``"ppo-shielded:PATH"`` (sampled, with each arena's own
            noise; the env gets the observation options the model was trained with), or a
            function of the core to its array policy (``reset``, ``act_array``).
        seeds: the episodes' seeds.
        scenario: the scenario (or see ``scenarios``).
        n_arenas: episodes side by side.
        preset, policy_params: as :func:`~.policies.make_policy` takes them.
        on_episode: called with each row as its episode ends.
        scenarios: one Scenario per seed (see below).
        **options: the fields of :class:`~.config.EnvConfig`, or ``config=``.

    Returns:
        One metrics row per seed, in the order of ``seeds``.

    ``preset`` and ``policy_params`` as :func:`~swarmsearch_env.policies.make_policy` takes
    them; ``options`` are the env's (:class:`~swarmsearch_env.config.EnvConfig` fields, e.g.
    ``max_time``, or ``config=``). Each row has the keys of :func:`run_episode`'s metrics
    (``wall_time``: while the episode ran, beside the others). An episode's seed seeds its
    policy and its arena's own stream (layout, fault plan, every step's noise) as
    ``run_episode(env, policy, seed)`` seeds the single env and the policy, so an episode
    is that of the single env, poses and outcomes bit for bit in whichever arena it runs
    (see :mod:`~swarmsearch_env.world`: where a robot has several contacts, velocities and
    energy may differ in the last bits); it does not depend on ``n_arenas``, nor on the
    other episodes.
    ``on_episode`` is called with each row as its episode ends. ``scenarios`` (one per seed,
    same robots, timing and comms) gives each episode its own scenario, e.g. a sweep's
    per-seed placements or fault plans; ``scenario`` is then only the core's first.
    """
    from .core import batched_env
    from .policies import make_array_policy

    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    if scenarios is not None:
        scenarios = list(scenarios)
        if len(scenarios) != len(seeds):
            raise ValueError(f"scenarios must be one per seed: {len(scenarios)} for "
                             f"{len(seeds)} seeds")
        scenario = scenarios[0]
    learned = isinstance(policy, str) and ":" in policy
    if learned:
        from .policies.sb3 import learned_array_policy, learned_env_options

        for name, value in learned_env_options(policy).items():
            options.setdefault(name, value)
    batch = batched_env(scenario, min(int(n_arenas), len(seeds)), **options)
    if callable(policy):
        driver: Any = policy(batch)
    elif learned:
        driver = learned_array_policy(policy, batch, **dict(policy_params or {}))
    else:
        driver = make_array_policy(policy, batch, preset, **dict(policy_params or {}))
    A = batch.n_arenas
    results: list[dict[str, Any] | None] = [None] * len(seeds)
    running = np.full(A, -1)  # the episode (index into seeds) each arena runs
    started = np.zeros(A)
    batch.reset(seed=0)  # every arena is restarted with its episode's seed below
    obs = np.zeros((A, batch.n_robots, batch.obs_size), np.float32)
    queue = iter(range(len(seeds)))

    def start(arenas: list[int]) -> None:
        episodes = [next(queue) for _ in arenas]
        fresh = batch.reset_arenas(arenas, seeds=[seeds[k] for k in episodes],
                                   scenarios=None if scenarios is None
                                   else [scenarios[k] for k in episodes])
        obs[arenas] = fresh[arenas]
        driver.reset([seeds[k] for k in episodes], arenas=arenas,
                     bounds=[batch.scenarios[a].arena.bounds() for a in arenas])
        running[arenas] = episodes
        started[arenas] = time.perf_counter()

    start(list(range(A)))
    pending = len(seeds) - A
    name = getattr(driver, "name", policy)
    while (running >= 0).any():
        obs, _, done, _ = batch.step(driver.act_array(obs, batch.live))
        ended = np.flatnonzero(done & (running >= 0)).tolist()
        for a in ended:
            k = int(running[a])
            row = {**batch.episode_metrics(a),
                   "seed": seeds[k], "policy": name,
                   "wall_time": time.perf_counter() - started[a]}
            results[k] = row
            running[a] = -1
            if on_episode is not None:
                on_episode(row)
        again = ended[:max(0, pending)]
        if again:
            pending -= len(again)
            start(again)
    return [r for r in results if r is not None]


def gif_frame_duration(fps: float) -> int:
    """The ms a GIF shows each frame at ``fps``: whole 10 ms (GIF's unit), at least 20 ms.

    Browsers show frames of less than 20 ms for 100 ms, so faster is not faster.
    """
    return max(20, 10 * round(100.0 / fps))


def write_video(frames: list[np.ndarray], path: str | Path, fps: int, *,
                seconds_per_frame: float | None = None, progress: bool = False) -> Path:
    """Write frames as MP4 (when an ffmpeg plugin is installed) or else as an animated GIF.

    With ``seconds_per_frame`` (of the episode, between frames) every frame states its
    playback speed, "5x real time", as the file plays it: a GIF's frames last
    :func:`gif_frame_duration` ms. ``progress`` shows a bar over the frames (a GIF's
    frames are converted to 256 colours one by one, ~50 ms each, before the file is
    written).

    Args:
        frames: (H, W, 3) uint8 frames.
        path: the file (its suffix is replaced by .gif without ffmpeg).
        fps: frames per second of playback.
        seconds_per_frame: episode seconds between frames (for the caption).
        progress: a bar on stderr.

    Returns:
        The path written.
    """
    import imageio.v3 as iio

    from .render import caption

    path = Path(path)

    def stamped(seconds_per_shown_frame: float) -> list[np.ndarray]:
        if seconds_per_frame is None:
            return frames
        speed = f"{seconds_per_frame / seconds_per_shown_frame:.3g}x real time"
        return [caption(frame, speed) for frame in frames]

    if path.suffix == ".mp4":
        try:
            iio.imwrite(path, np.stack(stamped(1.0 / fps)), fps=fps, codec="libx264")
            return path
        except Exception:  # no ffmpeg backend: fall back to GIF
            path = path.with_suffix(".gif")
    from PIL import Image
    from tqdm import tqdm

    duration = gif_frame_duration(fps)
    # the palettes Pillow's GIF writer would compute itself (the same file), one at a time
    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)).quantize(colors=256)
              for frame in tqdm(stamped(duration / 1000.0), desc=f"writing {path.name}",
                                unit="frame", disable=not progress, file=sys.stderr)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration, loop=0)
    return path


@contextlib.contextmanager
def emulated_robots(scenario: Scenario | str, robots: Sequence[str], seed: int = 0,
                    config: Any = None) -> Iterator[dict[str, str]]:
    """Serve ``robots`` of ``scenario`` from a lockstep Robotino emulator while the block runs.

    The emulator runs in this process (its HTTP servers in threads) on free loopback
    ports that the OS picks; yields robot name -> URL, for ``real_robots`` with
    ``proxy_mode="lockstep"``. The servers are shut down, their ports closed and their
    threads joined when the block ends, also by an exception or Ctrl-C.
    """
    from .backends.emulator import Emulator, EmulatorConfig

    emulator = Emulator(scenario, list(robots), base_port=0, host="127.0.0.1", lockstep=True,
                        seed=seed, config=config if config is not None else EmulatorConfig())
    emulator.start()
    try:
        yield emulator.urls
    finally:
        emulator.stop()


def run_and_report(
    scenario: str | Scenario,
    policy_name: str,
    seed: int,
    out: str | Path,
    *,
    env_options: dict[str, Any] | None = None,
    policy_options: dict[str, Any] | None = None,
    video: bool = True,
    video_fps: int = 10,
    frame_every: int = 5,
    emulate: Sequence[str] = (),
    progress: bool = False,
) -> EpisodeResult:
    """The main job: run a scenario with a policy and write metrics, plots and a video.

    ``emulate`` names robots to drive as real robots through the Robotino REST
    interface of an emulator started for them (:func:`emulated_robots`), in
    lockstep: the paper's mixed swarms of real and simulated robots in one call.
    ``out`` is made only once the env and the policy are built (a run refused by
    their checks leaves no folder behind); ``progress`` shows bars on stderr for
    the episode and the video.

    Args:
        scenario: a scenario name, file or Scenario.
        policy_name: a policy of :func:`~.policies.make_policy`.
        seed: the episode's seed.
        out: the output folder (metrics.json, plots, video).
        env_options, policy_options: the env's and the policy's options.
        video: write a video; ``video_fps`` and ``frame_every`` its rate.
        emulate: robots to run as emulated real robots.
        progress: bars on stderr.

    Returns:
        The :class:`EpisodeResult`.
    """
    from .plots import plot_trajectories, plot_velocities
    from .policies import make_policy

    out = Path(out)
    options = dict(env_options or {})
    render_mode = "rgb_array" if video else None
    with contextlib.ExitStack() as stack:
        if emulate:
            # the emulated robots live in the scenario the env resolves (robot count, layout)
            plain = {k: v for k, v in options.items()
                     if k not in ("real_robots", "proxy_mode", "proxy_options")}
            resolved = parallel_env(scenario, **plain).scenario
            real = dict(options.get("real_robots") or {})
            both = sorted(set(real) & set(emulate))
            if both:
                raise ValueError(f"{both} given both as real robots and to emulate")
            urls = stack.enter_context(emulated_robots(resolved, emulate, seed))
            options.update(real_robots={**real, **urls}, proxy_mode="lockstep")
            scenario = resolved
        env = parallel_env(scenario, render_mode=render_mode, **options)
        stack.callback(env.close)  # before the emulator stops: the robots get a zero command
        policy = make_policy(policy_name, env, **(policy_options or {}))
        result = run_episode(env, policy, seed, record_frames=video, frame_every=frame_every,
                             progress=progress)
        if emulate:
            result.metrics["emulated_robots"] = list(emulate)
        preset = (policy_options or {}).get("preset")
        if preset is not None:
            result.metrics["preset"] = preset
        out.mkdir(parents=True, exist_ok=True)
        result.save_metrics(out / "metrics.json")
        plot_trajectories(result, out / "trajectories.png", env.scenario)
        plot_velocities(result, out / "velocities.png")
        if video:
            step = env.scenario.timing.control_dt * frame_every
            gif = write_video(result.frames, out / "search.gif", video_fps,
                              seconds_per_frame=step, progress=progress)
            result.metrics["video"] = str(gif)
            result.metrics["video_speed"] = step * 1000.0 / gif_frame_duration(video_fps)
            result.save_metrics(out / "metrics.json")
    return result
