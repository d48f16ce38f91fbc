"""Sweeps as a researcher runs them: spec checks, resuming after a kill, crashes, Ray, report."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from PIL import Image

from swarmsearch_env.cli import main as cli_main
from swarmsearch_env.sweeps import (
    ResultsFile,
    SweepSpecError,
    load_sweep_spec,
    run_sweep,
    summarize,
    sweep_spec_from_dict,
    write_report,
)

HERE = __name__  # how spawned workers import this module's policies


class StillPolicy:
    """Every live robot holds still; ``crash_seed`` raises, ``exit_seed`` kills the process."""

    name = "still"

    def __init__(self, env: Any, delay: float = 0.0, crash_seed: int | None = None,
                 exit_seed: int | None = None) -> None:
        self.env, self.delay = env, delay
        self.crash_seed, self.exit_seed = crash_seed, exit_seed

    def reset(self, seed: int | None = None) -> None:
        if seed == self.crash_seed:
            raise RuntimeError(f"policy crashed on seed {seed}")
        if seed == self.exit_seed:
            os._exit(3)

    def act(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.delay:
            time.sleep(self.delay)
        return {a: np.zeros(3) for a in obs}


def make_still(env: Any, **params: Any) -> StillPolicy:
    return StillPolicy(env, **params)


STILL = f"import:{HERE}:make_still"


def spec_dict(**changes: Any) -> dict[str, Any]:
    d: dict[str, Any] = {
        "name": "test",
        "grid": {"scenario": "open-arena", "n_robots": [2, 3], "policy": [STILL],
                 "fault_kind": "dropout", "fault_fraction": [0.0, 0.5]},
        "seeds": 3,
        "max_time": 5.0,
        "fault_window": [0.0, 3.0],
    }
    d.update(changes)
    return d


def by_key(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out = {r["key"]: {k: v for k, v in r.items() if k != "wall_time"} for r in rows}
    assert len(out) == len(rows), "duplicate rows"
    return out


def test_a_sweep_writes_one_flat_json_row_per_episode_and_a_rerun_runs_nothing(
        tmp_path: Path) -> None:
    spec = sweep_spec_from_dict(spec_dict())
    out = tmp_path / "r.jsonl"
    summary = run_sweep(spec, out, workers=1, progress=False)
    assert summary.total == summary.ran == 12 and summary.errors == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == 12 and len({r["key"] for r in rows}) == 12
    for row in rows:
        assert all(isinstance(v, (str, int, float, bool, type(None))) for v in row.values())
        assert {"scenario", "n_robots", "policy", "fault_kind", "fault_fraction", "seed",
                "success", "search_time", "energy_total", "n_failed", "fault_events",
                "wall_time", "status"} <= set(row)
    half = [r for r in rows if r["fault_fraction"] == 0.5]
    assert all(r["n_failed"] == round(0.5 * r["n_robots"]) for r in half)
    assert all(r["n_failed"] == 0 for r in rows if r["fault_fraction"] == 0.0)
    again = run_sweep(spec, out, workers=1, progress=False)
    assert again.ran == 0 and again.done_before == 12 and len(again.rows) == 12
    assert len(out.read_text().splitlines()) == 12


def test_a_truncated_results_file_is_completed_exactly(tmp_path: Path) -> None:
    spec = sweep_spec_from_dict(spec_dict())
    full = run_sweep(spec, tmp_path / "full.jsonl", workers=1, progress=False)
    lines = (tmp_path / "full.jsonl").read_text().splitlines(keepends=True)
    cut = tmp_path / "cut.jsonl"
    cut.write_text("".join(lines[:5]) + lines[5][: len(lines[5]) // 2])  # killed mid-write
    resumed = run_sweep(spec, cut, workers=1, progress=False)
    assert resumed.done_before == 5 and resumed.ran == 7
    assert by_key(resumed.rows) == by_key(full.rows)
    assert len(cut.read_text().splitlines()) == 12


def _start_sweep(spec_path: Path, out: Path) -> subprocess.Popen:
    """``swarmsearch sweep SPEC --out OUT --workers 2`` in its own process session."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    return subprocess.Popen(
        [sys.executable, "-m", "swarmsearch_env.cli", "sweep", str(spec_path), "--out",
         str(out), "--workers", "2"], env=env, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_a_sweep_killed_half_way_resumes_to_the_full_set(tmp_path: Path) -> None:
    d = spec_dict(seeds=6)
    d["policy_params"] = {STILL: {"delay": 0.004}}
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(yaml.safe_dump(d))
    out = tmp_path / "r.jsonl"
    proc = _start_sweep(spec_path, out)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.read_text().count("\n") >= 4:
                break
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    written = out.read_text().count("\n")
    assert 4 <= written < 24, "the sweep should have been killed half-way"
    spec = load_sweep_spec(spec_path)
    resumed = run_sweep(spec, out, workers=1, progress=False)
    assert resumed.done_before == written and resumed.ran == 24 - written
    keys = [json.loads(line)["key"] for line in out.read_text().splitlines()]
    assert len(keys) == len(set(keys)) == 24
    assert set(keys) == {t["key"] for t in spec.tasks()}


def test_an_episode_that_raises_or_kills_its_worker_is_recorded_and_the_sweep_goes_on(
        tmp_path: Path) -> None:
    d = spec_dict(seeds=4)
    d["policy_params"] = {STILL: {"crash_seed": 1, "exit_seed": 2}}
    d["grid"] = {**d["grid"], "n_robots": [2], "fault_fraction": [0.0]}
    spec = sweep_spec_from_dict(d)
    summary = run_sweep(spec, tmp_path / "r.jsonl", workers=2, progress=False)
    rows = {r["seed"]: r for r in summary.rows}
    assert sorted(rows) == [0, 1, 2, 3]
    assert rows[1]["status"] == "error" and "crashed on seed 1" in rows[1]["error"]
    assert rows[2]["status"] == "error" and "process died" in rows[2]["error"]
    assert rows[0]["status"] == rows[3]["status"] == "ok"
    assert summary.errors == 2


@pytest.mark.parametrize("change, message", [
    ({"grid_typo": 1}, "grid_typo"),
    ({"grid": {"scenario": "open-arena", "n_robot": [2]}}, "n_robot"),
    ({"grid": {}}, "empty grid"),
    ({"grid": {"scenario": "open-arena", "fault_fraction": []}}, "empty"),
    ({"grid": {"scenario": "open-arena", "fault_fraction": [1.5]}}, "fault_fraction"),
    ({"grid": {"scenario": "no-such-arena"}}, "no-such-arena"),
    ({"faults": [{"kind": "dropout", "robot": "robot_7", "time": 1.0}]}, "robot_7"),
    ({"grid": {"policy": ["mechanical-psoo"]}}, "mechanical-psoo"),
    ({"grid": {"policy": ["classic-pso"]}, "policy_params": {"classic-pso": {"speed": 1}}},
     "speed"),
    ({"policy_params": {"classic-pso": {}}}, "classic-pso"),
    ({"env_options": {"n_robots": 4}}, "n_robots"),
    ({"fault_params": {"dropout": {"fracton": 0.2}}}, "fracton"),
    ({"seeds": 0}, "seeds"),
])
def test_a_bad_spec_is_a_clear_error_before_any_episode_runs(
        tmp_path: Path, change: dict[str, Any], message: str) -> None:
    d = spec_dict(**change)
    if "grid" in change and change["grid"]:
        d["grid"] = {**spec_dict()["grid"], **change["grid"]}
    with pytest.raises(SweepSpecError, match=message):
        sweep_spec_from_dict(d)
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(yaml.safe_dump(d))
    out = tmp_path / "r.jsonl"
    assert cli_main(["sweep", str(spec_path), "--out", str(out)]) == 2
    assert not out.exists()


def test_results_file_keeps_a_whole_last_row_and_rejects_a_corrupt_middle(
        tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    path.write_text('{"key": "a"}\n{"key": "b"}')  # killed between the row and its newline
    assert [r["key"] for r in ResultsFile(path).read(repair=True)] == ["a", "b"]
    assert path.read_text().endswith("}\n")
    path.write_text('{"key": "a"}\n{"key": \n{"key": "c"}\n')
    with pytest.raises(ValueError, match=":2: corrupt"):
        ResultsFile(path).read()


def test_report_plot_and_tables(tmp_path: Path) -> None:
    rows = []
    for policy in ("a", "b"):
        for frac in (0.0, 0.5):
            for seed in range(4):
                win = policy == "a" or frac == 0.0 or seed < 2
                n_out = 2 if frac and seed == 0 else int(8 * frac)  # seed 0: found first
                failed = [f"robot_{i}" for i in range(n_out)]
                rows.append({"key": f"{policy}{frac}{seed}", "scenario": "s",
                             "fault_kind": "dropout", "n_robots": 8, "policy": policy,
                             "fault_fraction": frac, "failed": json.dumps(failed),
                             "seed": seed, "status": "ok", "success": win,
                             "search_time": 10.0 + seed if win else None,
                             "n_failed": len(failed)})
    rows.append({**rows[0], "key": "err", "status": "error", "success": None})
    table = summarize(rows)
    cell = {(t["policy"], t["fault_fraction"]): t for t in table}
    assert cell[("b", 0.5)]["success_rate"] == 0.5 and cell[("b", 0.5)]["episodes"] == 4
    assert cell[("a", 0.0)]["errors"] == 1 and cell[("a", 0.0)]["success_rate"] == 1.0
    assert cell[("a", 0.0)]["success_lo95"] < 1.0 == cell[("a", 0.0)]["success_hi95"]
    # 4 of 8 robots scheduled to fail, 2 in the first seed's run
    assert cell[("b", 0.5)]["realised_fraction"] == (2 + 3 * 4) / 4 / 8
    assert cell[("b", 0.0)]["realised_fraction"] == 0.0
    paths = write_report(rows, tmp_path / "report")
    assert paths["plot"].stat().st_size > 10_000
    assert "| s | dropout | 8 | b | 0.5 | 4 | 0 | 0.5 |" in paths["markdown"].read_text()
    assert paths["csv"].read_text().splitlines()[0].startswith("scenario,fault_kind,n_robots")


def test_the_report_shows_lines_that_coincide_and_counts_the_robots_that_did_fail(
        tmp_path: Path) -> None:
    rows = []
    for policy in ("a", "b"):  # the same results: both always find the target
        for frac in (0.0, 0.5):
            for seed in range(3):
                events = [{"time": 1.0, "robot": f"robot_{i}", "kind": "sensor",
                           "phase": phase} for i in range(int(4 * frac)) for phase in
                          ("start", "end")]
                rows.append({"key": f"{policy}{frac}{seed}", "scenario": "s",
                             "fault_kind": "sensor", "n_robots": 4, "policy": policy,
                             "fault_fraction": frac, "failed": "[]",
                             "fault_events": json.dumps(events), "seed": seed, "status": "ok",
                             "success": True, "search_time": 10.0, "n_failed": 0})
    cell = {(t["policy"], t["fault_fraction"]): t for t in summarize(rows)}
    assert cell[("a", 0.5)]["realised_fraction"] == 0.5  # sensor faults: from the events
    image = np.asarray(Image.open(write_report(rows, tmp_path)["plot"]).convert("RGB"), float)

    def pixels(color: str) -> int:
        rgb = np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)], float)
        return int((np.abs(image - rgb).sum(axis=2) < 60).sum())

    first, second = pixels("#1f77b4"), pixels("#ff7f0e")  # tab10's C0 and C1
    assert first > 0.4 * second and second > 0.4 * first, (first, second)


@pytest.mark.slow
def test_ray_backend_gives_the_same_rows_as_local(tmp_path: Path) -> None:
    import ray  # the ray extra, which the README's test command installs

    d = spec_dict(seeds=2, max_time=8.0)
    d["grid"] = {**d["grid"], "policy": ["random-walk"], "n_robots": [3]}
    spec = sweep_spec_from_dict(d)
    local = run_sweep(spec, tmp_path / "local.jsonl", workers=1, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_sweep(spec, tmp_path / "ray.jsonl", backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert remote.ran == 4 and remote.errors == 0
    ours, theirs = by_key(local.rows), by_key(remote.rows)
    assert ours.keys() == theirs.keys()
    differ = {(k, f, ours[k].get(f), theirs[k].get(f)) for k in ours for f in ours[k]
              if ours[k].get(f) != theirs[k].get(f)}
    assert not differ


def test_the_command_runs_a_spec_and_writes_the_report(tmp_path: Path) -> None:
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(yaml.safe_dump(spec_dict(seeds=1)))
    out, report = tmp_path / "r.jsonl", tmp_path / "report"
    code = cli_main(["sweep", str(spec_path), "--out", str(out), "--workers", "1",
                     "--report", str(report)])
    assert code == 0
    assert len(out.read_text().splitlines()) == 4
    assert (report / "success_vs_failures.png").exists() and (report / "summary.csv").exists()


def test_without_ray_the_ray_backend_says_how_to_get_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    spec = sweep_spec_from_dict(spec_dict(seeds=1))
    with pytest.raises(RuntimeError, match=r'pip install -e "\.\[ray\]"'):
        run_sweep(spec, tmp_path / "r.jsonl", backend="ray", progress=False)
    assert not (tmp_path / "r.jsonl").exists()


def test_a_garbage_last_line_is_cut_and_said_on_stderr(tmp_path: Path, capsys) -> None:
    path = tmp_path / "r.jsonl"
    path.write_text('{"key": "a"}\n{"key": "b"}\n{"ke\x00y\n')
    assert [r["key"] for r in ResultsFile(path).read(repair=True)] == ["a", "b"]
    assert path.read_text() == '{"key": "a"}\n{"key": "b"}\n'
    assert "r.jsonl:3: dropped a last line" in capsys.readouterr().err


@pytest.mark.parametrize("row", ["null", "[1, 2]", '"text"'])
def test_a_row_that_is_not_an_object_is_refused_naming_the_line(tmp_path: Path, row) -> None:
    path = tmp_path / "r.jsonl"
    path.write_text(f'{{"key": "a"}}\n{row}\n{{"key": "c"}}\n')
    with pytest.raises(ValueError, match=r"r\.jsonl:2: a results row must be a JSON object"):
        ResultsFile(path).read(repair=True)
    path.write_text(f'{{"key": "a"}}\n{row}\n')  # last line too: valid JSON, not a kill
    with pytest.raises(ValueError, match=r"r\.jsonl:2: a results row must be a JSON object"):
        ResultsFile(path).read(repair=True)


def test_rows_carry_the_code_version_and_a_rerun_by_other_code_says_so(
        tmp_path: Path, capsys) -> None:
    import swarmsearch_env
    from swarmsearch_env.sweeps import code_version

    spec = sweep_spec_from_dict(spec_dict(seeds=1))
    out = tmp_path / "r.jsonl"
    first = run_sweep(spec, out, workers=1, progress=False)
    version = code_version()
    assert version["swarmsearch_version"] == swarmsearch_env.__version__
    here = Path(swarmsearch_env.__file__).parent
    if (here.parent / ".git").exists():  # a git checkout (a worktree's .git is a file)
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                              text=True, check=True).stdout.strip()
        assert version["git_commit"] == head
    assert all(r["swarmsearch_version"] == version["swarmsearch_version"]
               and r["git_commit"] == version["git_commit"] for r in first.rows)
    capsys.readouterr()
    run_sweep(spec, out, workers=1, progress=False)
    assert "other code" not in capsys.readouterr().err
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    rows[0]["git_commit"] = "0" * 40
    out.write_text("".join(json.dumps(r) + "\n" for r in rows[:3]))
    run_sweep(spec, out, workers=1, progress=False)
    err = capsys.readouterr().err
    assert "warning" in err and f"1 rows by swarmsearch {version['swarmsearch_version']}, " \
        f"commit {'0' * 40}" in err


def _proc_stats() -> list[tuple[int, list[str]]]:
    """(pid, the fields of /proc/pid/stat after the command name) of every process (Linux)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            found.append((int(entry.name), stat[stat.rfind(")") + 2:].split()))
    return found


def _children(pid: int) -> list[int]:
    """Pids of the live (not zombie) processes whose parent is ``pid`` (Linux /proc)."""
    return [p for p, fields in _proc_stats() if int(fields[1]) == pid and fields[0] != "Z"]


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2:].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killing_the_sweep_process_ends_its_workers(tmp_path: Path) -> None:
    d = spec_dict(seeds=20)
    d["policy_params"] = {STILL: {"delay": 0.05}}
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(yaml.safe_dump(d))
    out = tmp_path / "r.jsonl"
    proc = _start_sweep(spec_path, out)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            workers = _children(proc.pid)
            if len(workers) >= 2 and out.exists() and out.read_text().count("\n") >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None and len(workers) >= 2, "the sweep's workers never ran"
        proc.kill()  # SIGKILL of the sweep process alone, not of its process group
        proc.wait()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.05)
        survivors = [w for w in workers if _alive(w)]
        assert not survivors, f"workers {survivors} outlived the sweep"
    finally:
        for w in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(w, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def test_an_episode_of_a_scenario_file_runs_where_the_file_is_not(tmp_path: Path) -> None:
    """Ray tasks carry their scenario file's text: a cluster's other machines lack the file."""
    from swarmsearch_env.scenario import get_scenario, save_scenario
    from swarmsearch_env.sweeps import _with_scenario_files, run_task

    path = tmp_path / "mine.yaml"
    save_scenario(get_scenario("open-arena"), path)
    d = spec_dict(seeds=1)
    d["grid"] = {**d["grid"], "scenario": str(path), "n_robots": [2], "fault_fraction": [0.5]}
    (task,) = sweep_spec_from_dict(d).tasks()
    here = run_task(task)
    (shipped,) = _with_scenario_files([task])
    path.unlink()  # as on a machine without the file
    assert run_task(task)["status"] == "error"
    there = run_task(shipped)
    assert there["status"] == "ok" and there["key"] == task["key"]
    assert by_key([there]) == by_key([here])


# ------------------------------------------------------------------------------ a Ray cluster
def _free_port(host: str) -> int:
    import socket

    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _session(sid: int) -> list[int]:
    """Pids of the live processes of session ``sid`` (a Ray node started in its own)."""
    return [p for p, fields in _proc_stats() if int(fields[3]) == sid and fields[0] != "Z"]


def _kill_node(node: subprocess.Popen) -> None:
    """SIGKILL every process of a node: ``ray start``, raylet, agents and workers."""
    for pid in _session(node.pid):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    node.wait(timeout=30)


def _running_task(node: subprocess.Popen) -> bool:
    """Whether a worker of ``node`` is running episodes (Ray titles it ray::run_job)."""
    for pid in _session(node.pid):
        with contextlib.suppress(OSError):
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::run_job"):
                return True
    return False


@pytest.fixture
def ray_cluster() -> Any:
    """A head (127.0.0.2) and a worker node (127.0.0.3), separate ``ray start`` processes.

    Two loopback addresses stand for two machines. The nodes' Python has no PYTHONPATH
    and runs in a temporary folder: swarmsearch_env reaches their workers only as the
    sweep ships it. Yields (address, head, worker); every process of both is killed after.
    """
    import tempfile

    import ray  # noqa: F401  (the ray extra; its command line tool is beside python)

    ray_cli = Path(sys.executable).with_name("ray")
    if not sys.platform.startswith("linux"):
        pytest.skip("needs Linux: 127.0.0.2 and 127.0.0.3 as two machines, /proc to kill a node")
    assert ray_cli.exists(), f"the ray extra installs its command beside python: {ray_cli}"
    folder = tempfile.mkdtemp(prefix="ssray-")  # short: Ray's socket paths lie under it
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    port = _free_port("127.0.0.2")
    address = f"127.0.0.2:{port}"
    common = ["--num-cpus=1", "--disable-usage-stats", "--block"]
    nodes: list[subprocess.Popen] = []

    def start(args: list[str], log: str) -> subprocess.Popen:
        with open(Path(folder) / log, "wb") as out:
            node = subprocess.Popen([str(ray_cli), "start", *args, *common], cwd=folder,
                                    env=env, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        nodes.append(node)
        deadline = time.monotonic() + 90
        while b"Ray runtime started" not in (Path(folder) / log).read_bytes():
            assert node.poll() is None and time.monotonic() < deadline, \
                (Path(folder) / log).read_text(errors="replace")
            time.sleep(0.2)
        return node

    try:
        head = start(["--head", "--node-ip-address=127.0.0.2", f"--port={port}",
                      f"--ray-client-server-port={_free_port('127.0.0.2')}",
                      f"--dashboard-port={_free_port('127.0.0.1')}",
                      "--include-dashboard=false", f"--temp-dir={folder}"], "head.log")
        worker = start([f"--address={address}", "--node-ip-address=127.0.0.3"], "worker.log")
        yield address, head, worker
    finally:
        for node in reversed(nodes):
            _kill_node(node)
        import shutil

        shutil.rmtree(folder, ignore_errors=True)


def _shipped_code() -> dict[str, str]:
    """Where this worker imported swarmsearch_env from, and the text of its sweeps.py."""
    import ray

    import swarmsearch_env.sweeps

    return {"node": ray.get_runtime_context().get_node_id(),
            "file": swarmsearch_env.__file__,
            "sweeps": Path(swarmsearch_env.sweeps.__file__).read_text()}


@pytest.mark.slow
def test_a_sweep_on_a_cluster_ships_its_code_and_survives_a_node_lost_mid_sweep(
        ray_cluster: Any, tmp_path: Path) -> None:
    import tempfile

    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    import swarmsearch_env
    from swarmsearch_env.sweeps import ray_runtime_env

    address, head, worker = ray_cluster
    # the workers of both nodes import the driver's code from Ray's runtime-env cache
    with tempfile.TemporaryDirectory() as empty:
        ray.init(address=address, log_to_driver=False, runtime_env=ray_runtime_env(empty))
    try:
        deadline = time.monotonic() + 60
        while len([n for n in ray.nodes() if n["Alive"]]) < 2:
            assert time.monotonic() < deadline, "the worker node never joined"
            time.sleep(0.2)
        # by value: the workers cannot import this test module
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        where = ray.remote(num_cpus=1)(_shipped_code)
        reports = ray.get([where.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
            n["NodeID"], soft=False)).remote() for n in ray.nodes() if n["Alive"]])
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        ray.shutdown()
    checkout = Path(swarmsearch_env.__file__).resolve().parent
    ours = (checkout / "sweeps.py").read_text()
    assert len({r["node"] for r in reports}) == 2
    for report in reports:
        assert "runtime_resources" in report["file"] and "py_modules" in report["file"], report
        assert not Path(report["file"]).resolve().is_relative_to(checkout.parent)
        assert report["sweeps"] == ours

    # a sweep by the command, whose worker node is killed while it runs an episode
    d = spec_dict(seeds=4, max_time=20.0)
    d["grid"] = {**d["grid"], "policy": ["random-walk"], "n_robots": [3]}
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(yaml.safe_dump(d))
    spec = load_sweep_spec(spec_path)
    out = tmp_path / "cluster.jsonl"
    env = {**os.environ, "PYTHONPATH": str(checkout.parent), "RAY_USAGE_STATS_ENABLED": "0"}
    start = time.monotonic()
    driver = subprocess.Popen(
        [sys.executable, "-m", "swarmsearch_env.cli", "sweep", str(spec_path), "--out",
         str(out), "--backend", "ray", "--address", address], cwd=checkout.parent, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        while not _running_task(worker):
            assert driver.poll() is None and time.monotonic() - start < 120, \
                driver.communicate()[1].decode(errors="replace")[-3000:]
            time.sleep(0.02)
        _kill_node(worker)
        rows_at_kill = out.read_text().count("\n") if out.exists() else 0
        _, err = driver.communicate(timeout=180)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    assert driver.returncode == 0, err.decode(errors="replace")[-3000:]
    assert rows_at_kill < 8
    uninterrupted = run_sweep(spec, tmp_path / "local.jsonl", workers=1, progress=False)
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert all(r["status"] == "ok" for r in rows)
    assert by_key(rows) == by_key(uninterrupted.rows)


def test_episodes_side_by_side_give_the_rows_of_one_env_each(tmp_path: Path) -> None:
    """arenas > 1: a cell's episodes share one core, an arena that ends taking the job's next
    episode; the rows are those of one env per episode, bit for bit, whatever the workers,
    faults and per-seed placements included; a policy that is not hand-written runs alone."""
    d = spec_dict(seeds=5, layout="per_seed", max_time=20.0, fault_window=[0.0, 3.0])
    d["grid"] = {"scenario": "paper-arena", "n_robots": [4, 6], "policy": ["mechanical-pso",
                                                                          STILL],
                 "fault_kind": "dropout", "fault_fraction": [0.5]}
    spec = sweep_spec_from_dict(d)
    from swarmsearch_env.sweeps import make_jobs, run_job

    # a job: up to JOB_ROUNDS arenas' worth of a cell's episodes, whatever the workers, and
    # a cell of more than an arena set in two jobs at least (two workers busy); an
    # imported policy's episodes run one env each, a job each
    assert sorted(len(j) for j in make_jobs(spec.tasks(), 4)) == [1] * 12 + [4, 4]
    many = sweep_spec_from_dict({**d, "seeds": 100})
    assert {len(j) for j in make_jobs(many.tasks(), 4)} == {16, 4, 1}
    jobs = make_jobs(spec.tasks(), 2)
    assert sorted(len(j) for j in jobs) == [1] * 10 + [2, 2, 3, 3]
    assert all(len({t["params"]["n_robots"] for t in j}) == 1 for j in jobs)
    alone = by_key(run_sweep(spec, tmp_path / "a.jsonl", workers=1, progress=False).rows)
    # jobs of 3 episodes in 2 arenas: an arena that ends takes the job's next episode
    shared = run_sweep(spec, tmp_path / "b.jsonl", workers=2, progress=False, arenas=2)
    assert shared.errors == 0
    together = by_key(shared.rows)
    # the same jobs whatever the workers: the same rows, bit for bit
    one_worker = by_key(run_sweep(spec, tmp_path / "d.jsonl", workers=1, progress=False,
                                  arenas=2).rows)
    for key, row in one_worker.items():
        assert {k: v for k, v in row.items() if k != "wall_time"} == {
            k: v for k, v in together[key].items() if k != "wall_time"}
    assert set(together) == set(alone)
    for key, row in alone.items():
        other = together[key]
        for name, value in row.items():
            if name.startswith("energy"):  # contacts solved in another order: the last bits
                assert value == pytest.approx(other[name], rel=1e-9), (key, name)
            elif name != "wall_time":
                assert value == other[name], (key, name)
    # resumed with rows missing in the middle of a job: the job runs whole again and only
    # the missing rows are written, the rows of an uninterrupted sweep
    lines = (tmp_path / "d.jsonl").read_text().splitlines()
    mech = [k for k, line in enumerate(lines) if '"mechanical-pso"' in line]
    kept = [line for k, line in enumerate(lines) if k not in mech[1:3]]
    (tmp_path / "e.jsonl").write_text("\n".join(kept) + "\n")
    resumed = run_sweep(spec, tmp_path / "e.jsonl", workers=1, progress=False, arenas=2)
    assert resumed.ran == 2
    again = by_key(resumed.rows)
    assert len(again) == len(one_worker)
    for key, row in one_worker.items():
        assert {k: v for k, v in row.items() if k != "wall_time"} == {
            k: v for k, v in again[key].items() if k != "wall_time"}
    with pytest.raises(ValueError, match="arenas"):
        run_sweep(spec, tmp_path / "c.jsonl", workers=1, progress=False, arenas=0)
    with pytest.raises(ValueError, match="arenas"):
        run_job(jobs[0], 0)


def test_a_learned_policy_sweeps_in_its_own_observation_side_by_side(tmp_path: Path) -> None:
    import dataclasses as dc

    from swarmsearch_env.training import TrainConfig, train

    model = tmp_path / "model"
    config = TrainConfig(scenario="open-arena", n_robots=3, arenas=2, timesteps=128, n_steps=64,
                         batch_size=128, n_epochs=1, net_arch=(16,), max_time=5.0,
                         eval_every=0, checkpoint_every=0, progress=False, out=str(model),
                         memory=True, shield=True)
    train(dc.replace(config))
    policy = f"ppo-shielded:{model / 'model.zip'}"
    d = spec_dict(seeds=4)
    d["grid"] = {**d["grid"], "policy": [policy], "n_robots": [3]}
    spec = sweep_spec_from_dict(d)
    one = run_sweep(spec, tmp_path / "one.jsonl", workers=1, progress=False)
    assert one.errors == 0 and one.ran == 8  # the env observed with memory, as trained
    side = run_sweep(spec, tmp_path / "side.jsonl", workers=1, progress=False, arenas=4)
    assert side.errors == 0
    assert {r["key"] for r in side.rows} == {r["key"] for r in one.rows}
    bad = spec_dict()
    bad["grid"] = {**bad["grid"], "policy": ["ppo:/no/such/model.zip"]}
    with pytest.raises(SweepSpecError, match="no model file"):
        sweep_spec_from_dict(bad)
