"""The real robots of one arena, as the simulation core drives them.

:class:`RealRobots` is the core's one door to real (or emulated) Robotinos: each step the
core gives it the commands and takes back, through the world, the measured poses (a real
robot's body is kinematic and follows them), the robots that failed and why, events
(``battery_low``), and each robot's own IR readings. Everything about the link lives here:
one :class:`~.proxy.RealRobotProxy` (a :class:`~.base.RobotBackend`) per robot, the pacing
(``"real-time"``: the run keeps to the wall clock, overruns counted; ``"lockstep"``: an
emulator started with ``--lockstep`` is advanced one control period per step, faster than
real time) and the rules that give a robot up (silent, garbled, impossible poses, empty
battery). See :class:`~swarmsearch_env.env.SwarmSearchEnv` for what a user meets.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..config import check_choice
from ..robotino import RobotinoParams
from ..scenario import Scenario
from .proxy import RealRobotProxy
from .rest import RequestRejected, RobotinoError

_EMULATOR_SEED_STREAM = 0x454D55  # tells the emulators' seed stream from the arena's own
# lockstep: request timeout of the proxies (s); a slow reply changes nothing there but
# wall time, while a timed-out one would change the run, so wait longer than in real time
LOCKSTEP_TIMEOUT = 2.0
PROXY_MODES = ("real-time", "lockstep")


class RealRobots:
    """The scenario's robots of kind "real", each behind its own proxy (see the module doc).

    Args:
        scenario: the scenario, whose real robots name their URLs.
        robot_params: every robot's parameters, by name (for the pose checks).
        control_dt: the control period, s.
        mode: "real-time" or "lockstep".
        options: keyword arguments of every :class:`~.proxy.RealRobotProxy`
            (``fail_after``, ``timeout``, ...).
    """

    def __init__(self, scenario: Scenario, robot_params: Mapping[str, RobotinoParams],
                 control_dt: float, mode: str = "real-time",
                 options: Mapping[str, Any] | None = None) -> None:
        self.mode = check_choice("proxy_mode", mode, PROXY_MODES)
        self.scenario = scenario
        self.names = [r.name for r in scenario.robots]
        self.indices = [i for i, r in enumerate(scenario.robots) if r.kind == "real"]
        self.robot_params = dict(robot_params)
        self.control_dt = float(control_dt)
        self.options = dict(options or {})
        self.proxies: dict[int, RealRobotProxy] = {}
        self.overruns = 0
        # seeds of the lockstep emulators' noise, one per episode (apart from the arena's
        # stream, so that the simulated robots draw the same numbers with and without)
        self._emulator_seeds = np.random.default_rng()
        self._steps = 0

    def seed(self, seed: int) -> None:
        """Seed the stream of the emulators' episode seeds."""
        self._emulator_seeds = np.random.default_rng([seed, _EMULATOR_SEED_STREAM])

    # ------------------------------------------------------------------ episode
    def start(self, world: Any) -> None:
        """Connect to every real robot (a fresh proxy per episode); lockstep: put every
        emulator back to its start, its noise seeded from the episode's seed."""
        self.close()
        self.overruns = 0
        self._steps = 0
        self._silent_steps = dict.fromkeys(self.indices, 0)
        self._battery_warned: set[int] = set()
        self._good_stats: dict[int, dict[str, int]] = {}
        lockstep = self.mode == "lockstep"
        options = {"timeout": LOCKSTEP_TIMEOUT, **self.options} if lockstep else self.options
        emulator_seed = int(self._emulator_seeds.integers(2**63)) if lockstep else None
        for i in self.indices:
            spec = self.scenario.robots[i]
            # a measured pose is checked against the arena and against the fastest the action
            # space lets the robot drive (vx and vy both at their limit)
            speed = self.robot_params[spec.name].max_linear_speed
            checks = {"arena_bounds": self.scenario.arena.bounds(),
                      "max_speed": float(np.hypot(speed, speed))}
            proxy = RealRobotProxy(spec.name, spec.url, spec.pose, control_dt=self.control_dt,
                                   **{**checks, **options})
            self.proxies[i] = proxy  # before anything can fail: close() stops it
            if lockstep:
                self._reset_emulated_robot(i, proxy, emulator_seed)
                proxy.poll()
                self._good_stats[i] = proxy.stats
            else:
                proxy.start()
        self._next_tick = time.monotonic() + self.control_dt

    def _reset_emulated_robot(self, i: int, proxy: RealRobotProxy, seed: int) -> None:
        """Lockstep: put the robot's emulator back to its start (clock 0, start poses, noise
        reseeded from the episode's seed) and check that it stands where the scenario says.

        Every robot's emulator is reset, one process possibly several times (that is the
        same as once). A robot that does not answer is left to fail as any lost robot does.
        """
        spec = self.scenario.robots[i]
        url = proxy.client.base_url
        try:
            proxy.client.emulator_reset(seed)
            truth = proxy.client.emulator_truth()
        except RequestRejected as exc:
            if exc.status == 409:
                raise ValueError(
                    f"{spec.name}: the emulator at {url} runs in real time; proxy_mode="
                    "'lockstep' (--lockstep) needs one started with --lockstep") from exc
            raise ValueError(
                f"{spec.name}: {url} is not a lockstep Robotino emulator ({exc}); "
                "proxy_mode='lockstep' (--lockstep) steps emulators only: drive a real "
                "robot in real time") from exc
        except RobotinoError:
            return  # unreachable or garbled: it shows up as a failed robot in the first steps
        pose = np.array([truth.get("x", np.nan), truth.get("y", np.nan),
                         truth.get("phi", np.nan)])
        error = pose - np.asarray(spec.pose, dtype=float)
        error[2] = (error[2] + np.pi) % (2 * np.pi) - np.pi
        if not np.all(np.abs(error) < 1e-3):
            raise ValueError(
                f"{spec.name}: the emulated robot at {url} starts at "
                f"({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}), the scenario "
                f"{self.scenario.name!r} puts {spec.name} at "
                f"({spec.pose[0]:.3f}, {spec.pose[1]:.3f}, {spec.pose[2]:.3f}): start the "
                "emulator with the same scenario and give each robot its own URL")

    def close(self) -> None:
        """Stop every proxy (their threads and connections)."""
        for proxy in self.proxies.values():
            proxy.stop()
        self.proxies = {}

    # ------------------------------------------------------------------ step
    def exchange(self, world: Any, faults: Any, commands: np.ndarray,
                 time_next: float) -> list[dict]:
        """Send the commands, advance lockstep emulators, move the bodies to the measured
        poses; a robot given up fails in ``faults`` (it stays where it was). The events."""
        events = []
        live = {i: p for i, p in self.proxies.items() if not faults.dropped[i]}
        for i, proxy in live.items():
            proxy.command(*commands[i])
        fail_after = float(self.options.get("fail_after", 1.0))
        if self.mode == "lockstep":
            target_time = (self._steps + 1) * self.control_dt
            for proxy in live.values():
                proxy.push()
            for proxy in live.values():  # one step per emulator, however many robots it serves
                try:
                    if proxy.client.emulator_truth()["time"] < target_time - 0.5 * self.control_dt:
                        proxy.client.emulator_step(1)
                except RobotinoError:
                    pass  # a lost robot shows up as failed below
            # in lockstep the silence that fails a robot is counted in control periods
            for i, proxy in live.items():
                if proxy.poll():
                    self._silent_steps[i] = 0
                    self._good_stats[i] = proxy.stats
                else:
                    self._silent_steps[i] += 1
        self._steps += 1
        for i, proxy in live.items():
            if i not in self._battery_warned and proxy.battery_low:
                self._battery_warned.add(i)
                events.append(self._battery_event(i, proxy, time_next))
            silent = (self.mode == "lockstep"
                      and self._silent_steps[i] * self.control_dt > fail_after)
            if proxy.failed or silent:
                reason = self._failure_reason(i, proxy)
                proxy.give_up(reason)  # logged; a proxy failed already keeps its own reason
                events.append(faults.fail(i, time_next, reason).as_dict())
                world.set_external_pose(i, world.poses[i])  # it stays where it was
                continue
            world.set_external_pose(i, proxy.reading().pose)
        return events

    def pace(self) -> None:
        """Real time: sleep until the next control tick; count the steps that came late."""
        if self.mode != "real-time" or not self.proxies:
            return
        now = time.monotonic()
        if now < self._next_tick:
            time.sleep(self._next_tick - now)
            self._next_tick += self.control_dt
        else:
            self.overruns += 1
            self._next_tick = now + self.control_dt

    def ir(self, simulated: np.ndarray, dropped: np.ndarray) -> np.ndarray:
        """(N, 9) the simulated rays, with each live real robot's the minimum of those and
        its own sensors ("virtual sensing": it sees simulated robots)."""
        ir = simulated.copy()
        for i, proxy in self.proxies.items():
            if not dropped[i]:
                ir[i] = np.minimum(ir[i], proxy.reading().ir)
        return ir

    def metrics(self) -> dict[str, Any]:
        """The episode figures of the links: each robot's URL and request statistics, and
        the real-time overruns."""
        return {"real_robots": {self.names[i]: {"url": self.scenario.robots[i].url,
                                                **self.proxies[i].stats}
                                for i in self.proxies},
                "real_time_overruns": self.overruns if self.proxies else 0}

    def _battery_event(self, i: int, proxy: RealRobotProxy, time_next: float) -> dict[str, Any]:
        """The ``battery_low`` event of a real robot whose firmware raised batteryLow."""
        battery = proxy.battery
        event = {"time": round(time_next, 6),
                 "robot": self.names[i], "kind": "battery_low", "phase": "start",
                 "voltage": None if battery is None else battery.voltage}
        if battery is not None and battery.shutdown_counter is not None:
            event["shutdown_counter"] = battery.shutdown_counter
        return event

    def _failure_reason(self, i: int, proxy: RealRobotProxy) -> str:
        """Why a real robot is given up: the proxy's own reason (it stopped answering, gave
        no valid reply or reported impossible poses), or (lockstep) it answers but gave no
        fresh reading for longer than ``fail_after``, and in what way."""
        url = proxy.client.base_url
        if proxy.failed:
            return f"{url} {proxy.failure}"
        before, now = self._good_stats.get(i, {}), proxy.stats
        d = {key: now[key] - before.get(key, 0) for key in now}
        lost = d["timeouts"] + d["connection_errors"]
        battery = proxy.battery_off_reason()
        if lost and battery:  # silent after batteryLow: the firmware switched it off
            return f"{url} {battery}"
        if lost and not d["replies"]:
            return f"{url} stopped answering"
        periods = self._silent_steps[i]
        if d["impossible_poses"]:
            return (f"{url} reports impossible poses: {d['impossible_poses']} rejected in "
                    f"{periods} control periods ({periods * self.control_dt:.1f} s), the last: "
                    f"{proxy.impossible_pose}")
        what = []
        if d["stale"] or d["out_of_order"]:
            what.append(f"its odometry did not advance (seq {proxy.reading().seq} again "
                        f"{d['stale'] + d['out_of_order']} times)")
        if d["malformed"]:
            what.append(f"{d['malformed']} malformed replies")
        if d["rejected"]:
            what.append(f"{d['rejected']} rejected requests")
        if lost:
            what.append(f"{lost} requests unanswered")
        return (f"{url} answers but gave no fresh reading for {periods} control periods "
                f"({periods * self.control_dt:.1f} s): " + ", ".join(what or ["no details"]))
