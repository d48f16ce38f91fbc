"""The ``swarmsearch`` command: list scenarios, run a search, emulate or calibrate robots, sweep,
train."""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from .logs import LOG_LEVELS, configure_logging

_ROBOT_ITEM = re.compile(r"(?:robot_)?(\d+)(?:-(?:robot_)?(\d+))?")


def robot_names(text: str) -> list[str]:
    """Robot names from a list such as ``1,3``, ``robot_1,robot_3`` or ``1-4`` (ranges
    inclusive; other names are taken as they are), in order, each once."""
    names: list[str] = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        match = _ROBOT_ITEM.fullmatch(item)
        if match is None:
            found = [item]
        else:
            first, last = int(match[1]), int(match[2] or match[1])
            if last < first:
                raise ValueError(f"robot range {item!r} runs backwards")
            found = [f"robot_{k}" for k in range(first, last + 1)]
        names.extend(name for name in found if name not in names)
    if not names:
        raise ValueError(f"no robots named in {text!r} (e.g. 1,3 or robot_1,robot_3 or 1-4)")
    return names


def _policy_names() -> tuple[list[str], tuple[str, ...]]:
    """The hand-written policies' names and the algorithms of learned ones (ppo:PATH)."""
    from .policies import POLICIES
    from .policies.sb3 import ALGORITHMS

    return list(POLICIES), ALGORITHMS


def _policy_listing() -> str:
    names, algorithms = _policy_names()
    return (f"{', '.join(names)}, or ppo:PATH for a trained model (PATH: a model.zip or a "
            f"shipped model's name; also {', '.join(a for a in algorithms if a != 'ppo')}; "
            "ppo-shielded:PATH under the avoidance layer)")


def policy_name(text: str) -> str:
    """argparse type of --policy: a registered policy, or ALGO:PATH with a PATH."""
    names, algorithms = _policy_names()
    if text.startswith("import:"):  # the user's own: import:module:factory
        module, _, factory = text[len("import:"):].partition(":")
        if module and factory:
            return text
        raise argparse.ArgumentTypeError(f"expected import:module:factory, got {text!r}")
    algo, sep, path = text.partition(":")
    algo = algo.removesuffix("-shielded")  # ppo-shielded:PATH: under the avoidance layer
    if text in names or (sep and algo in algorithms and path):
        return text
    if sep and algo in algorithms or text in algorithms:
        raise argparse.ArgumentTypeError(f"{text!r} needs the model, {algo}:PATH; policies: "
                                         f"{_policy_listing()}")
    raise argparse.ArgumentTypeError(f"unknown policy {text!r}; policies: {_policy_listing()}")


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _whole_number(text: str, minimum: int) -> int:
    """argparse type: a whole number >= ``minimum``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    return _whole_number(text, 1)


def non_negative_int(text: str) -> int:
    """argparse type: a whole number >= 0 (seeds)."""
    return _whole_number(text, 0)


def _check_out(out: str, force: bool) -> None:
    """Refuse an --out that holds files already, unless --force (they would be overwritten)."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise ValueError(f"--out {out} exists and is not empty: give another --out, or add "
                         "--force to overwrite the files of the same names in it")


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .scenario import SUITES, get_scenario, get_suite, list_scenarios

    names = list(get_suite(args.suite)) if args.suite else list_scenarios()
    for name in names:
        s = get_scenario(name)
        suites = ",".join(k for k, members in SUITES.items() if name in members) or "-"
        field = s.field.kind + ("+noise" if s.field.params.get("noise_std") else "")
        print(f"{name:20s} {suites:6s} {len(s.robots):2d} robots {len(s.obstacles):3d} obstacles "
              f" {field:15s} {s.description.splitlines()[0] if s.description else ''}")
    if not args.suite:
        print(f"{'random':20s} {'-':6s} seeded random layout (--n-robots, --layout-seed)")
    return 0


def _env_options(args: argparse.Namespace) -> dict:
    options: dict = {}
    if args.n_robots is not None:
        options["n_robots"] = args.n_robots
    if args.layout_seed is not None:
        options["layout_seed"] = args.layout_seed
    if args.max_time is not None:
        options["max_time"] = args.max_time
    if getattr(args, "real", None):
        real = {}
        for item in args.real:
            robot, _, url = item.partition("=")
            if not url:
                raise SystemExit(f"--real expects ROBOT=URL (e.g. 1=http://127.0.0.1:8081), "
                                 f"got {item!r}")
            name = robot if robot.startswith("robot_") else f"robot_{robot}"
            real[name] = url
        options["real_robots"] = real
        options["proxy_mode"] = "lockstep" if args.lockstep else "real-time"
    return options


def compile_notice(package: Path | None = None) -> str | None:
    """The notice for a first run, whose numba kernels compile before anything moves (about
    2 minutes on 2 cores; numba caches them beside the package for later runs), or None
    when the cache holds them (``package``: the package folder, default this one's)."""
    package = Path(__file__).parent if package is None else package
    cached = list((package / "__pycache__").glob("drive_kernel._substep-*.nbi"))
    cached += list((package / "policies" / "__pycache__").glob("avoidance_velocity.*.nbi"))
    if len(cached) >= 2:
        return None
    return ("swarmsearch: first run on this install: compiling the simulation's kernels "
            "(about 2 minutes, once; they are cached for later runs) ...")


def _say_if_compiling() -> None:
    notice = compile_notice()
    if notice:
        print(notice, file=sys.stderr, flush=True)


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiments import run_and_report

    configure_logging(args.log_level)
    _say_if_compiling()
    emulate = robot_names(args.emulate) if args.emulate is not None else []
    _check_out(args.out, args.force)
    if emulate and args.real and not args.lockstep:
        raise ValueError("--emulate runs lockstep: robots given with --real must then be "
                         "lockstep emulators too (add --lockstep), or leave out --emulate")
    policy_options = {}
    if args.preset is not None:
        policy_options["preset"] = args.preset
    if args.max_speed is not None:
        policy_options["max_speed"] = args.max_speed
    if args.shielded:
        if args.policy.partition(":")[0].removesuffix("-shielded") not in (
                "ppo", "a2c", "sac", "td3"):
            raise SystemExit("--shielded goes with a learned policy (--policy ppo:PATH)")
        policy_options["shielded"] = True
    env_options = _env_options(args)
    if ":" in args.policy:  # a learned model: the env observes as it was trained
        from .policies.sb3 import learned_env_options

        env_options = {**learned_env_options(args.policy), **env_options}
    result = run_and_report(args.scenario, args.policy, args.seed, args.out,
                            env_options=env_options, policy_options=policy_options,
                            video=not args.no_video, frame_every=args.frame_every,
                            emulate=emulate, progress=not args.no_progress)
    m = result.metrics
    status = f"found after {m['search_time']:.1f} s" if m["success"] else "target not found"
    print(f"{args.scenario} / {args.policy} / seed {args.seed}: {status}; "
          f"energy {m['energy_total']:.1f} J, collisions {m['collisions_total']}, "
          f"wall time {m['wall_time']:.1f} s")
    if m["failed"]:
        reasons = {e["robot"]: e.get("reason") for e in m["faults"] if e.get("reason")}
        print("failed: " + "; ".join(f"{a}" + (f" ({reasons[a]})" if a in reasons else "")
                                     for a in m["failed"]))
    print(f"wrote {args.out}/metrics.json, trajectories.png, velocities.png"
          + ("" if args.no_video else f", search.gif ({m['video_speed']:.3g}x real time)"))
    return 0


def _cmd_emulate(argv: Sequence[str]) -> int:
    from .backends.emulator import main as emulator_main

    return int(emulator_main(list(argv), prog="swarmsearch emulate") or 0)


def _calibration_outputs(out: str) -> dict[str, Path]:
    """The files of ``calibrate --out robot.yaml``: robot.yaml, its report, plot, recording."""
    path = Path(out)
    stem = path.with_suffix("") if path.suffix in (".yaml", ".yml") else path
    return {"params": path, "report": stem.with_name(stem.name + ".report.json"),
            "plot": stem.with_name(stem.name + ".heldout.png"),
            "recording": stem.with_name(stem.name + ".record.json")}


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from . import calibration as cal
    from .backends.rest import RobotinoClient
    from .robotino import make_params
    from .scenario import load_robot_params

    configure_logging(args.log_level)
    if (args.real is None) == (args.from_record is None):
        raise ValueError("give the robot to calibrate (--real URL) or a recording to fit again "
                         "(--from-record FILE)")
    if not args.out.strip():
        raise ValueError("--out is empty: give the params file to write, e.g. --out robot.yaml")
    outputs = _calibration_outputs(args.out)
    if outputs["params"].suffix not in (".yaml", ".yml"):
        raise ValueError(f"--out {args.out}: expected a .yaml file (the robot params)")
    if not outputs["params"].parent.is_dir():
        raise ValueError(f"--out {args.out}: no folder {outputs['params'].parent}")
    existing = [str(p) for p in outputs.values() if p.exists()]
    if existing and not args.force:
        raise ValueError(f"{', '.join(existing)} exist(s): give another --out, or add --force "
                         "to overwrite")
    base = load_robot_params(args.params, args.preset) if args.params else {}
    params = make_params(args.preset, base)
    if args.from_record is not None:
        recording = cal.read_recording(args.from_record)
        print(f"fitting {args.from_record} ({recording.duration:.1f} s of {recording.url})",
              file=sys.stderr)
    else:
        if args.max_speed > params.max_linear_speed or (
                args.max_turn_rate > params.max_angular_speed):
            raise ValueError(f"--max-speed and --max-turn-rate must stay within the robot's "
                             f"limits, {params.max_linear_speed:g} m/s and "
                             f"{params.max_angular_speed:g} rad/s")
        excitation = cal.Excitation.scaled(args.max_speed, args.max_turn_rate)
        if args.free_area is None:
            need = excitation.required_area(params.body_radius)
            raise ValueError("--free-area is required with --real: the clear rectangle round "
                             f"the robot, L x W m; this excitation needs {need[0]:.2f}x"
                             f"{need[1]:.2f}")
        area = cal.parse_area(args.free_area)
        cal.check_area(excitation, area, params.body_radius)
        client = RobotinoClient(args.real, timeout=args.timeout, sid="calibrate",
                                distance_units=args.distance_units)
        mode = "lockstep emulator" if args.lockstep else "real time"
        print(f"calibrating {args.real} ({mode}): {excitation.duration:.1f} s of speed steps up "
              f"to {args.max_speed:g} m/s and {args.max_turn_rate:g} rad/s in a "
              f"{area[0]:g} x {area[1]:g} m free area; stops on a bumper contact or an IR "
              f"distance below {args.stop_distance:g} m", file=sys.stderr)
        try:
            recording = cal.record(client, excitation, lockstep=args.lockstep, wait=args.wait,
                                   stop_distance=args.stop_distance)
        finally:
            client.close()
        print("fitting the drive model ...", file=sys.stderr)
    try:
        result = cal.fit(recording, args.preset, base)
    except cal.CalibrationError as exc:
        raise cal.CalibrationError(f"the fit failed: {exc}; nothing was written") from exc
    cal.write_recording(recording, outputs["recording"])
    cal.write_report(result, outputs["report"])
    cal.plot_heldout(result, outputs["plot"])
    cal.write_params(result, outputs["params"])
    print(result.summary())
    print(f"wrote {outputs['params']} (robot params), {outputs['report'].name}, "
          f"{outputs['plot'].name}, {outputs['recording'].name}")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from .study import main_study

    _say_if_compiling()
    return main_study(args)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweeps import main_sweep

    _say_if_compiling()
    return main_sweep(args)


def _cmd_train(argv: Sequence[str]) -> int:
    try:
        from .training import main as train_main
    except ModuleNotFoundError as exc:  # the rl extra is missing: training.py says which
        print(f"swarmsearch train: error: {exc}", file=sys.stderr)
        return 2
    return int(train_main(list(argv)) or 0)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="swarmsearch", description=__doc__)
    parser.add_argument("--version", action="version", version=f"swarmsearch {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    scenarios = sub.add_parser("scenarios", help="list the named scenarios and their suites")
    scenarios.add_argument("--suite", default=None,
                           help="list only the scenarios of this benchmark suite (hard, paper; "
                                "default: every scenario)")
    scenarios.set_defaults(func=_cmd_scenarios)

    run = sub.add_parser("run", help="run one search and write metrics, plots and a video")
    run.add_argument("--scenario", default="paper-mixed-8",
                     help="a named scenario (swarmsearch scenarios), 'random' or a .yaml file "
                          "(default: %(default)s)")
    run.add_argument("--policy", default="mechanical-pso", type=policy_name,
                     help=f"{_policy_listing()} (default: %(default)s)")
    run.add_argument("--seed", type=non_negative_int, default=0,
                     help="seed of the episode: noise, faults, random policies "
                          "(default: %(default)s)")
    run.add_argument("--out", default="runs/demo",
                     help="folder for metrics.json, the plots and search.gif; refused if it "
                          "holds files, unless --force (default: %(default)s)")
    run.add_argument("--force", action="store_true",
                     help="write into a non-empty --out, overwriting its files of the same "
                          "names (default: off)")
    run.add_argument("--n-robots", type=positive_int, default=None,
                     help="number of robots, placed at seeded random poses (default: the "
                          "scenario's robots)")
    run.add_argument("--layout-seed", type=non_negative_int, default=None,
                     help="seed of --scenario random's layout and of --n-robots' placement "
                          "(default: 0)")
    run.add_argument("--max-time", type=positive_float, default=None,
                     help="episode length, s (default: the scenario's, 300 s for the shipped)")
    run.add_argument("--max-speed", type=positive_float, default=None,
                     help="policy speed cap, m/s (default: the policy's)")
    run.add_argument("--shielded", action="store_true",
                     help="a learned policy under mechanical PSO's avoidance layer "
                          "(default: off)")
    run.add_argument("--real", action="append", default=[], metavar="ROBOT=URL",
                     help="drive this robot through a real (or emulated) Robotino's REST API; "
                          "repeat for more robots (default: none)")
    run.add_argument("--lockstep", action="store_true",
                     help="with --real: step lockstep emulators instead of pacing to the clock "
                          "(default: off)")
    run.add_argument("--emulate", default=None, metavar="ROBOTS",
                     help="drive these robots (e.g. 1,3 or robot_1,robot_3 or 1-4) as real "
                          "robots through emulated Robotinos that this command starts on free "
                          "loopback ports and stops at the end (lockstep, seeded by --seed; "
                          "default: none)")
    run.add_argument("--preset", default=None,
                     help="policy preset, passed on to make_policy (e.g. paper; default: none)")
    run.add_argument("--no-video", action="store_true",
                     help="do not render nor write search.gif (default: write it)")
    run.add_argument("--log-level", choices=LOG_LEVELS, default="WARNING",
                     help="log what the real robots' proxies do (retries, stale replies, "
                          "rejected poses, failures) at this level and above to stderr "
                          "(default: %(default)s)")
    run.add_argument("--frame-every", type=positive_int, default=5,
                     help="video frame every N control steps (default: %(default)s)")
    run.add_argument("--no-progress", action="store_true",
                     help="no progress bars on stderr (default: show them)")
    run.set_defaults(func=_cmd_run)

    calibrate = sub.add_parser(
        "calibrate", help="identify a robot's drive from its REST interface",
        description="Drive one Robotino (or emulated one) through a short, safe excitation of "
                    "speed steps along x, y and in rotation (about 40 s), record its odometry "
                    "and fit the drive model's parameters: write them as robot params "
                    "overrides (--out, for a scenario's robot params or swarmsearch emulate "
                    "--params), with a report, a plot of the held-out responses and the "
                    "recording beside it.")
    calibrate.add_argument("--real", default=None, metavar="URL",
                           help="the robot's REST interface, e.g. http://192.168.0.1 (default: "
                                "none; give it or --from-record)")
    calibrate.add_argument("--out", required=True,
                           help="the params file to write (.yaml); the report, plot and "
                                "recording go beside it (robot.report.json, robot.heldout.png, "
                                "robot.record.json)")
    calibrate.add_argument("--free-area", default=None, metavar="LxW",
                           help="the clear rectangle around the robot, centred on it: L m along "
                                "its heading by W m across, or L for a square; refused if the "
                                "excitation needs more (it says how much; required with --real)")
    calibrate.add_argument("--wait", type=float, default=10.0, metavar="S",
                           help="s to keep asking a robot that does not answer yet, e.g. an "
                                "emulator started just before (default: %(default)s)")
    calibrate.add_argument("--lockstep", action="store_true",
                           help="the robot is a lockstep emulator: step it once per command "
                                "(fast) instead of pacing to the clock (default: off)")
    calibrate.add_argument("--max-speed", type=positive_float, default=0.3,
                           help="largest speed step, m/s; the steps are 1/3, 2/3 and 3/3 of it "
                                "(default: %(default)s)")
    calibrate.add_argument("--max-turn-rate", type=positive_float, default=1.8,
                           help="largest rotation step, rad/s (default: %(default)s)")
    calibrate.add_argument("--stop-distance", type=positive_float, default=0.12,
                           help="stop when an IR sensor reads closer than this, m "
                                "(default: %(default)s)")
    calibrate.add_argument("--preset", default="robotino2",
                           help="robot preset the fit starts from and keeps for what it cannot "
                                "identify (default: %(default)s)")
    calibrate.add_argument("--params", default=None, metavar="FILE",
                           help="robot params overrides on top of the preset, as a scenario "
                                "robot's params (default: none)")
    calibrate.add_argument("--timeout", type=positive_float, default=0.25,
                           help="s to wait for each reply (default: %(default)s)")
    calibrate.add_argument("--distance-units", choices=("metres", "volts"), default="metres",
                           help="what the robot's IR distances are in (default: %(default)s)")
    calibrate.add_argument("--from-record", default=None, metavar="FILE",
                           help="fit a recording written by an earlier calibration again, "
                                "without a robot (default: none)")
    calibrate.add_argument("--force", action="store_true",
                           help="overwrite the files of an earlier calibration (default: off)")
    calibrate.add_argument("--log-level", choices=LOG_LEVELS, default="WARNING",
                           help="log level of the package's loggers (default: %(default)s)")
    calibrate.set_defaults(func=_cmd_calibrate)

    sweep = sub.add_parser("sweep", help="run a fault-tolerance sweep from a YAML spec")
    sweep.add_argument("spec", help="the sweep spec, a YAML file (see examples/sweeps/)")
    sweep.add_argument("--out", default=None,
                       help="results file, JSON lines, resumed if it exists (default: the "
                            "spec's out, else the spec's path with .jsonl)")
    sweep.add_argument("--backend", choices=["local", "ray"], default="local",
                       help="local processes or Ray tasks (default: %(default)s)")
    sweep.add_argument("--address", default=None,
                       help="Ray cluster to run on, HEAD_IP:PORT as 'ray start --head' "
                            "printed; this swarmsearch_env is shipped to its workers (default: "
                            "a running or new local Ray)")
    sweep.add_argument("--workers", type=positive_int, default=None,
                       help="worker processes; 1 runs in this process (default: all cores, "
                            "or the Ray cluster's CPUs)")
    sweep.add_argument("--arenas", type=positive_int, default=8,
                       help="episodes of a cell run side by side in one simulation core per "
                            "job (hand-written and learned policies; several times faster "
                            "per worker, the same rows; 1: one env per episode; default: "
                            "%(default)s)")
    sweep.add_argument("--report", default=None,
                       help="folder for the report plot and table (default: no report)")
    sweep.set_defaults(func=_cmd_sweep)

    from .study import STUDIES

    study = sub.add_parser("study", help="run a shipped study (sweeps and their report), "
                                         "resumable")
    study.add_argument("name", choices=sorted(STUDIES), help="the study")
    study.add_argument("--out", default=None,
                       help="folder of the results and reports, resumed if it exists "
                            "(default: runs/study-NAME)")
    study.add_argument("--parts", nargs="+", default=None,
                       help="run only these parts (default: all)")
    study.add_argument("--seeds", type=positive_int, default=None,
                       help="seeds a cell, 0..N-1 (default: the study's, 30)")
    study.add_argument("--max-time", type=float, default=None,
                       help="s, every episode's limit (default: the study's)")
    study.add_argument("--workers", type=positive_int, default=None,
                       help="worker processes (default: all cores, or the Ray cluster's)")
    study.add_argument("--arenas", type=positive_int, default=10,
                       help="episodes side by side per job (default: %(default)s)")
    study.add_argument("--backend", choices=["local", "ray"], default="local",
                       help="local processes or Ray tasks (default: %(default)s)")
    study.add_argument("--address", default=None, help="Ray cluster HEAD_IP:PORT")
    study.set_defaults(func=_cmd_study)

    sub.add_parser("emulate", help="serve emulated Robotinos over their REST API",
                   add_help=False)
    sub.add_parser("train", help="train a learned policy with stable-baselines3 (the rl extra)",
                   add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "emulate":
        return _cmd_emulate(argv[1:])
    if argv and argv[0] == "train":
        return _cmd_train(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"swarmsearch: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a calibration that could not finish (CalibrationError)
        from .calibration import CalibrationError

        if not isinstance(exc, CalibrationError):
            raise
        print(f"swarmsearch {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except ModuleNotFoundError as exc:  # an optional dependency (an extra) is missing
        from .extras import missing_extra

        print(f"swarmsearch: error: {missing_extra(f'swarmsearch {args.command}', exc)}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # emulators and robot connections are closed by now
        again = ("; run the same command again to resume: the rows written are kept"
                 if args.command in ("sweep", "study") else "")
        print(f"swarmsearch: interrupted{again}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

