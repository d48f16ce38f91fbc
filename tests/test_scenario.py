"""Scenario data, YAML files, validation messages, registry and random layouts."""

from __future__ import annotations

import importlib.resources
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarmsearch_env.scenario import (
    Arena,
    Box,
    FaultSpec,
    FieldSpec,
    LaserSpec,
    Polygon,
    RobotSpec,
    Scenario,
    ScenarioError,
    get_scenario,
    list_scenarios,
    load_scenario,
    random_layout,
    reachable_robots,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
    validate,
)
from swarmsearch_env.world import World

NAMED = ["open-arena", "paper-arena", "paper-interaction-4", "paper-mixed-8"]


def box_distance(p: tuple[float, float], box: Box) -> float:
    """Distance from p to a box, 0 inside: computed in the box frame, not as in the module."""
    c, s = math.cos(box.angle), math.sin(box.angle)
    dx, dy = p[0] - box.center[0], p[1] - box.center[1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    ex = max(abs(u) - box.size[0] / 2, 0.0)
    ey = max(abs(v) - box.size[1] / 2, 0.0)
    return math.hypot(ex, ey)


def polygon_distance(p: tuple[float, float], vertices: tuple[tuple[float, float], ...]) -> float:
    """Distance from p to a convex polygon, 0 inside: one edge at a time, not as in the module."""
    best, signs = math.inf, set()
    for (ax, ay), (bx, by) in zip(vertices, vertices[1:] + vertices[:1], strict=True):
        ex, ey = bx - ax, by - ay
        t = min(max(((p[0] - ax) * ex + (p[1] - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        best = min(best, math.hypot(p[0] - ax - t * ex, p[1] - ay - t * ey))
        signs.add(ex * (p[1] - ay) - ey * (p[0] - ax) > 0)
    return 0.0 if len(signs) == 1 else best


def obstacle_distance(p: tuple[float, float], ob: Box | Polygon) -> float:
    return box_distance(p, ob) if isinstance(ob, Box) else polygon_distance(p, ob.vertices_xy)


def assert_free_start(s: Scenario) -> None:
    """Every robot disc inside the arena, clear of obstacles and of the others."""
    r = s.robot_radius
    xmin, xmax, ymin, ymax = s.arena.bounds()
    for robot in s.robots:
        x, y, _ = robot.pose
        assert xmin + r <= x <= xmax - r and ymin + r <= y <= ymax - r, robot
        for ob in s.obstacles:
            assert obstacle_distance((x, y), ob) >= r, (robot, ob)
    for i, a in enumerate(s.robots):
        for b in s.robots[i + 1 :]:
            assert math.dist(a.pose[:2], b.pose[:2]) >= 2 * r, (a, b)


def base_dict() -> dict:
    return {
        "name": "t",
        "obstacles": [{"box": {"center": [0.0, 0.0], "size": [0.4, 0.4]}}],
        "field": {"target": [0.8, 0.8]},
        "robots": [
            {"name": "robot_1", "pose": [-1.0, -1.0, 0.0]},
            {"name": "robot_2", "pose": [1.0, -1.0, 0.0]},
        ],
    }


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --- named scenarios ------------------------------------------------------------------------


def test_registry_lists_the_shipped_scenarios() -> None:
    names = list_scenarios()
    assert names == sorted(names)
    assert set(NAMED) <= set(names)


@pytest.mark.parametrize("name", list_scenarios())
def test_every_named_scenario_loads_and_is_valid(name: str) -> None:
    s = get_scenario(name)
    assert s.name == name
    assert s.description
    validate(s)
    assert [r.name for r in s.robots] == [f"robot_{k + 1}" for k in range(len(s.robots))]
    assert_free_start(s)


@pytest.mark.parametrize("name", NAMED)
def test_shipped_paper_set_up(name: str) -> None:
    s = get_scenario(name)
    assert all(r.kind == "sim" for r in s.robots)
    assert s.field.kind == "distance" and s.field.target == (-0.5, 0.45)
    assert s.arena.bounds() == (-1.5, 1.5, -1.5, 1.5)
    assert s.robot_radius == 0.185


def test_paper_scenarios_match_the_paper() -> None:
    arena = get_scenario("paper-arena")
    assert len(arena.obstacles) == 5 and len(arena.robots) == 8
    assert min(math.dist(r.pose[:2], (-0.5, 0.45)) for r in arena.robots) >= 1.2
    # the channel below the target between O1 and O2 is 0.6 m wide, wider than a robot
    o1, o2 = arena.obstacles[0].vertices(), arena.obstacles[1].vertices()
    assert o2[:, 0].min() - o1[:, 0].max() == pytest.approx(0.6)
    assert o1[:, 0].max() < -0.5 < o2[:, 0].min()
    assert 0.6 > 2 * arena.robot_radius

    interaction = get_scenario("paper-interaction-4")
    assert len(interaction.robots) == 4
    assert interaction.obstacles == arena.obstacles
    assert interaction.faults == (FaultSpec(kind="dropout", robot="robot_4", time=100.0),)

    mixed = get_scenario("paper-mixed-8")
    assert len(mixed.robots) == 8 and mixed.obstacles == arena.obstacles
    assert min(math.dist(r.pose[:2], (-0.5, 0.45)) for r in mixed.robots) >= 0.85

    open_arena = get_scenario("open-arena")
    assert open_arena.obstacles == () and len(open_arena.robots) == 8


def test_get_scenario_unknown_name_lists_known_names() -> None:
    with pytest.raises(ScenarioError) as info:
        get_scenario("paper-arean")
    message = str(info.value)
    assert "'paper-arean'" in message and "did you mean 'paper-arena'" in message
    for name in NAMED:
        assert name in message


def test_get_scenario_accepts_a_path(tmp_path: Path) -> None:
    s = get_scenario("paper-mixed-8")
    path = tmp_path / "mine.yml"
    save_scenario(s, path)
    assert get_scenario(str(path)) == s


# --- round trips ----------------------------------------------------------------------------


def rich_scenario() -> Scenario:
    """Uses every kind of field: polygon, rotated box, params, real robot, faults, comms."""
    return Scenario(
        name="rich",
        arena=Arena(4.0, 3.0),
        obstacles=(
            Box((0.5, 0.5), (0.4, 0.2), angle=0.3),
            Polygon(((-1.0, 0.0), (-0.6, 0.6), (-0.2, 0.0))),  # clockwise
        ),
        robots=(
            RobotSpec("a", (-1.5, -1.0, 0.1), params={"mass": 12.0}),
            RobotSpec("b", (1.5, -1.0, -0.1), preset="robotino3", kind="real", url="http://b:80"),
        ),
        field=FieldSpec(kind="light", target=(1.0, 1.0), params={"intensity": 1.0}),
        faults=(
            FaultSpec("actuator", robot="a", time=5.0, duration=2.0, params={"wheel": 1}),
            FaultSpec("sensor", duration=9.0,
                      params={"fraction": 0.5, "window": [0.0, 200.0], "mode": "stuck"}),
        ),
        description="everything",
        laser=LaserSpec(angle_min=-1.5, angle_max=1.5, resolution=0.01, max_range=4.0),
    )


@pytest.mark.parametrize("name", NAMED)
def test_dict_round_trip_named(name: str) -> None:
    s = get_scenario(name)
    assert scenario_from_dict(scenario_to_dict(s)) == s


def test_dict_round_trip_rich_and_random() -> None:
    for s in (rich_scenario(), random_layout(3)):
        validate(s)
        data = scenario_to_dict(s)
        assert yaml.safe_load(yaml.safe_dump(data)) == data  # plain, YAML-safe types only
        assert scenario_from_dict(data) == s


def test_yaml_round_trip(tmp_path: Path) -> None:
    for s in (rich_scenario(), get_scenario("paper-interaction-4"), random_layout(7)):
        path = tmp_path / f"{s.name}.yaml"
        save_scenario(s, path)
        assert load_scenario(path) == s


def test_scenarios_are_hashable_picklable_and_read_only() -> None:
    s = rich_scenario()
    assert pickle.loads(pickle.dumps(s)) == s
    assert hash(s) == hash(scenario_from_dict(scenario_to_dict(s)))
    with pytest.raises(TypeError):
        s.robots[0].params["mass"] = 1.0  # type: ignore[index]
    assert s.faults[1].params["window"] == (0.0, 200.0)


# --- error messages -------------------------------------------------------------------------


def test_typo_key_names_key_suggestion_and_file(tmp_path: Path) -> None:
    shipped = importlib.resources.files("swarmsearch_env").joinpath("scenarios/paper-arena.yaml")
    text = shipped.read_text(encoding="utf-8")
    path = write(tmp_path, "typo.yaml", text.replace("obstacles:", "obstacels:"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "typo.yaml" in message
    assert "obstacels" in message
    assert "did you mean 'obstacles'" in message


def test_nested_typo_key_names_the_path() -> None:
    data = base_dict()
    data["comms"] = {"comm_rnage": 1.0}
    with pytest.raises(ScenarioError, match=r"<dict>: comms\.comm_rnage: .*'comm_range'"):
        scenario_from_dict(data)
    data = base_dict()
    data["robots"][1]["preset"] = "robotino 2"
    with pytest.raises(ScenarioError, match=r"robots\[1\]\.preset: 'robotino 2': did you mean"):
        scenario_from_dict(data)


def test_wrong_types_name_the_field() -> None:
    data = base_dict()
    data["robots"][0]["pose"] = [0.0, 1.0]
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.pose: \[0\.0, 1\.0\]: expected a list"):
        scenario_from_dict(data)
    data = base_dict()
    data["timing"] = {"substeps": 2.5}
    with pytest.raises(ScenarioError, match=r"timing\.substeps: 2\.5: expected an integer"):
        scenario_from_dict(data)
    data = base_dict()
    data["field"]["params"] = {"decay": "1e-3"}  # YAML 1.1 reads this as a string
    with pytest.raises(ScenarioError, match=r"field\.params\.decay: '1e-3': .*1\.0e-3"):
        scenario_from_dict(data)


def test_obstacle_outside_arena_is_named() -> None:
    data = base_dict()
    data["obstacles"].append({"box": {"center": [1.4, 0.0], "size": [0.4, 0.4]}})
    with pytest.raises(ScenarioError, match=r"obstacles\[1\]: .*not entirely inside the arena"):
        scenario_from_dict(data)


def test_bad_box_size_message_format() -> None:
    data = base_dict()
    data["obstacles"][0]["box"]["size"] = [-0.2, 0.3]
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, source="paper.yaml")
    assert str(info.value) == "paper.yaml: obstacles[0].size: (-0.2, 0.3): sizes must be positive"


def test_robot_inside_obstacle_is_named() -> None:
    data = base_dict()
    data["robots"][1]["pose"] = [0.3, 0.0, 0.0]  # disc reaches into the box at the origin
    with pytest.raises(ScenarioError, match=r"robots\[1\]\.pose: .*overlaps obstacles\[0\]"):
        scenario_from_dict(data)


def test_robot_outside_arena_is_named() -> None:
    data = base_dict()
    data["robots"][0]["pose"] = [-1.4, 0.0, 0.0]
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.pose: .*not inside the arena"):
        scenario_from_dict(data)


def test_overlapping_robots_are_rejected() -> None:
    data = base_dict()
    data["robots"][1]["pose"] = [-0.7, -1.0, 0.0]  # 0.30 m apart, bodies are 0.37 m wide
    with pytest.raises(ScenarioError, match=r"robots\[1\]\.pose: .*overlaps robots\[0\]"):
        scenario_from_dict(data)
    data["robots"][1]["pose"] = [-0.63, -1.0, 0.0]  # exactly touching is allowed
    scenario_from_dict(data)


def test_duplicate_names_and_missing_robots_are_rejected() -> None:
    data = base_dict()
    data["robots"][1]["name"] = "robot_1"
    with pytest.raises(ScenarioError, match=r"robots\[1\]\.name: 'robot_1': duplicate"):
        scenario_from_dict(data)
    data["robots"] = []
    with pytest.raises(ScenarioError, match=r"robots: .*at least 1 robot"):
        scenario_from_dict(data)


def test_fault_naming_unknown_robot_is_rejected() -> None:
    data = base_dict()
    data["faults"] = [{"kind": "dropout", "robot": "robot_9", "time": 10.0}]
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.robot: 'robot_9': no such robot"):
        scenario_from_dict(data)
    data["faults"] = [{"kind": "dropuot"}]
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.kind: .*did you mean 'dropout'"):
        scenario_from_dict(data)


def test_target_checks() -> None:
    data = base_dict()
    data["field"]["target"] = [0.1, 0.1]
    with pytest.raises(ScenarioError, match=r"field\.target: .*inside obstacles\[0\]"):
        scenario_from_dict(data)
    data["field"]["target"] = [2.0, 0.0]
    with pytest.raises(ScenarioError, match=r"field\.target: .*outside the arena"):
        scenario_from_dict(data)


def test_settings_checks() -> None:
    bad = {
        "comms": {"packet_loss": 1.5},
        "timing": {"control_dt": 0.0},
        "arena": {"width": -3.0},
    }
    for key, section in bad.items():
        data = base_dict()
        data[key] = section
        field_name = next(iter(section))
        with pytest.raises(ScenarioError, match=rf"{key}\.{field_name}: "):
            scenario_from_dict(data)


def test_robot_params_are_robotino_fields() -> None:
    data = base_dict()
    data["robots"][0]["params"] = {"mass": 12.0, "wheel_angles_deg": [30, 150, 270]}
    s = scenario_from_dict(data)
    assert s.robots[0].params == {"mass": 12.0, "wheel_angles_deg": (30.0, 150.0, 270.0)}
    assert scenario_from_dict(scenario_to_dict(s)) == s
    data["robots"][0]["params"] = {"mas": 12.0}
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.params\.mas: 12\.0: .*'mass'"):
        scenario_from_dict(data)
    data["robots"][0]["params"] = {"mass": "heavy"}
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.params\.mass: 'heavy'"):
        scenario_from_dict(data)


def test_robots_take_the_identified_drive_and_a_drive_delay() -> None:
    data = base_dict()
    data["robots"][0]["preset"] = "robotino2-identified"
    data["robots"][1]["params"] = {"drive_delay": 0.1}
    s = scenario_from_dict(data)
    world = World(s)
    assert world.params[0].drive_delay == 0.15 and world.params[0].speed_kp > 20
    assert world.params[1].drive_delay == 0.1 and world.params[1].speed_kp == 0.6
    data["robots"][1]["params"] = {"drive_delay": 30.0}
    with pytest.raises(ScenarioError, match=r"robots\[1\]\.params\.drive_delay: 30\.0: .*at most"):
        scenario_from_dict(data)


def test_real_robot_needs_url() -> None:
    data = base_dict()
    data["robots"][0]["kind"] = "real"
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.url: None: kind 'real' needs"):
        scenario_from_dict(data)
    data["robots"][0]["url"] = "http://192.168.0.10"
    assert scenario_from_dict(data).robots[0].url == "http://192.168.0.10"


def test_polygons_are_checked_and_ordered() -> None:
    clockwise = Polygon(((0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0)))
    v = clockwise.vertices()
    assert v.shape == (4, 2) and v.dtype == np.float64
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - v[:, 1] * np.roll(v[:, 0], -1))
    assert area == pytest.approx(1.0)  # counter-clockwise
    data = base_dict()
    data["obstacles"] = [{"polygon": [[0.0, 0.0], [0.6, 0.0], [0.1, 0.1], [0.0, 0.6]]}]
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.vertices_xy: .*not convex"):
        scenario_from_dict(data)
    data["obstacles"] = [{"polygon": [[0.0, 0.0], [0.5, 0.5], [1.0, 1.0]]}]
    with pytest.raises(ScenarioError, match=r"zero area"):
        scenario_from_dict(data)


def test_box_vertices_are_rotated_counter_clockwise() -> None:
    v = Box((1.0, 2.0), (2.0, 1.0), angle=math.pi / 2).vertices()
    assert v.shape == (4, 2) and v.dtype == np.float64
    expected = [[1.5, 1.0], [1.5, 3.0], [0.5, 3.0], [0.5, 1.0]]
    np.testing.assert_allclose(v, expected, atol=1e-12)


def test_comm_range_infinity_spellings() -> None:
    for value in (None, "inf", ".inf", math.inf):
        data = base_dict()
        data["comms"] = {"mode": "neighbourhood", "comm_range": value}
        assert scenario_from_dict(data).comms.comm_range == math.inf
    text = "name: t\nrobots: {count: 2, seed: 0}\ncomms: {comm_range: .inf}\n"
    assert scenario_from_dict(yaml.safe_load(text)).comms.comm_range == math.inf


def test_bad_yaml_syntax_names_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, "broken.yaml", "name: x\nrobots: [\n  {name: a, pose: [0, 0, 0]\n")
    with pytest.raises(ScenarioError, match=r"broken\.yaml: invalid YAML"):
        load_scenario(path)
    path = write(tmp_path, "empty.yaml", "")
    with pytest.raises(
        ScenarioError, match=r"empty\.yaml: \(top level\): None: expected a mapping"
    ):
        load_scenario(path)


# --- random placement -----------------------------------------------------------------------


def test_random_layout_is_seeded() -> None:
    a, b, c = random_layout(11), random_layout(11), random_layout(12)
    assert a == b
    assert a.name == "random-11" and c.name == "random-12"
    assert a.obstacles != c.obstacles and a.robots != c.robots


@pytest.mark.parametrize("seed", range(5))
def test_random_layout_is_free(seed: int) -> None:
    s = random_layout(seed, n_robots=8, n_obstacles=5)
    assert len(s.robots) == 8 and len(s.obstacles) == 5
    xmin, xmax, ymin, ymax = s.arena.bounds()
    for ob in s.obstacles:
        v = ob.vertices()
        assert v[:, 0].min() >= xmin + 0.45 - 1e-9 and v[:, 0].max() <= xmax - 0.45 + 1e-9
        assert v[:, 1].min() >= ymin + 0.45 - 1e-9 and v[:, 1].max() <= ymax - 0.45 + 1e-9
        assert 0.2 <= min(ob.size) and max(ob.size) <= 0.6
        assert box_distance(s.field.target, ob) >= 0.3
    assert_free_start(s)
    assert min(math.dist(r.pose[:2], s.field.target) for r in s.robots) >= 1.0


def test_random_layout_impossible_is_a_clear_error() -> None:
    with pytest.raises(ScenarioError, match=r"random_layout\(seed=0\): n_obstacles: 40"):
        random_layout(0, n_obstacles=40)
    with pytest.raises(ScenarioError, match=r"could not fit 0 boxes .* and 60 robots"):
        random_layout(0, n_robots=60, n_obstacles=0)


def test_with_robots_places_sixteen_valid_robots() -> None:
    base = get_scenario("paper-arena")
    s = base.with_robots(16, seed=4)
    assert [r.name for r in s.robots] == [f"robot_{k + 1}" for k in range(16)]
    assert s.obstacles == base.obstacles and s.field == base.field
    validate(s)
    assert_free_start(s)
    assert min(math.dist(r.pose[:2], s.field.target) for r in s.robots) >= 1.0
    assert base.with_robots(16, seed=4) == s
    assert base.with_robots(16, seed=5) != s


def test_with_robots_keeps_faults_consistent() -> None:
    s = get_scenario("paper-interaction-4")
    assert len(s.with_robots(6, seed=0).robots) == 6
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.robot: 'robot_4'"):
        s.with_robots(3, seed=0)


def test_robots_shorthand_in_yaml(tmp_path: Path) -> None:
    text = "name: swarm\nrobots: {count: 12, seed: 3}\n"
    s = load_scenario(write(tmp_path, "swarm.yaml", text))
    assert s == Scenario(name="swarm").with_robots(12, seed=3)
    with pytest.raises(ScenarioError, match=r"robots\.cuont: .*did you mean 'count'"):
        scenario_from_dict({"name": "x", "robots": {"cuont": 3}})


# --- reachability ---------------------------------------------------------------------------


def walled_dict(name: str, gap: float) -> dict:
    """A wall across the arena at y = 0 with one gap of ``gap`` m: robots below, target above."""
    half = 1.5
    width = half - gap / 2  # each part runs from a side wall to the gap
    return {
        "name": name,
        "obstacles": [
            {"box": {"center": [-half + width / 2, 0.0], "size": [width, 0.1]}},
            {"box": {"center": [half - width / 2, 0.0], "size": [width, 0.1]}},
        ],
        "field": {"target": [0.5, 0.9]},
        "robots": [
            {"name": "robot_1", "pose": [-1.0, -1.0, 0.0]},
            {"name": "robot_2", "pose": [0.0, -1.0, 0.0]},
            {"name": "robot_3", "pose": [1.0, -1.0, 0.0]},
        ],
    }


def test_target_behind_a_gap_narrower_than_a_robot_is_rejected_naming_the_scenario() -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(walled_dict("narrow-gap", 0.3))
    message = str(info.value)
    assert "'narrow-gap'" in message and "no robot can reach the target" in message
    assert "radius 0.185 m" in message and "field.target" in message
    with pytest.raises(ScenarioError, match="'narrow-gap'.*no robot can reach"):
        scenario_from_dict(walled_dict("narrow-gap", 0.36))  # just below the 0.37 m diameter


@pytest.mark.parametrize("gap", [0.39, 0.45, 0.5])
def test_target_behind_a_gap_a_robot_fits_through_loads(gap: float) -> None:
    s = scenario_from_dict(walled_dict("wide-gap", gap))
    assert reachable_robots(s).all()


def test_reachability_uses_each_robots_own_radius() -> None:
    data = walled_dict("mixed-sizes", 0.42)  # a Robotino 2 (0.37 m) fits, a Robotino 3 not
    data["robots"][1]["preset"] = "robotino3"
    with pytest.warns(UserWarning, match=r"'mixed-sizes': robot_2 cannot reach the target"):
        s = scenario_from_dict(data)
    np.testing.assert_array_equal(reachable_robots(s), [True, False, True])


def test_a_robot_shut_in_warns_and_the_others_still_load() -> None:
    data = base_dict()
    data["obstacles"] = [  # a closed box-room around robot_1 at (-1, -1)
        {"box": {"center": [-1.0, -0.7], "size": [0.6, 0.05]}},
        {"box": {"center": [-1.0, -1.3], "size": [0.6, 0.05]}},
        {"box": {"center": [-1.3, -1.0], "size": [0.05, 0.65]}},
        {"box": {"center": [-0.7, -1.0], "size": [0.05, 0.65]}},
    ]
    with pytest.warns(UserWarning, match="robot_1 cannot reach the target"):
        s = scenario_from_dict(data)
    np.testing.assert_array_equal(reachable_robots(s), [False, True])
    data["robots"] = data["robots"][:1]
    with pytest.raises(ScenarioError, match="no robot can reach the target"):
        scenario_from_dict(data)


def test_robots_touching_obstacles_can_still_reach() -> None:
    data = base_dict()  # box of half-size 0.2 at the origin; robot discs touching it
    data["robots"] = [{"name": "robot_1", "pose": [-0.385, 0.0, 0.0]},
                      {"name": "robot_2", "pose": [0.0, -0.385, 0.0]}]
    assert reachable_robots(scenario_from_dict(data)).all()


def test_every_shipped_and_random_scenario_is_reachable() -> None:
    for name in list_scenarios():
        assert reachable_robots(get_scenario(name)).all(), name
    for seed in range(3):
        assert reachable_robots(random_layout(seed)).all()


def test_random_layout_default_is_unchanged() -> None:
    """Golden values of the layouts drawn before random_layout got a field and a reachability
    check: training runs and stored results rely on the same seed giving the same layout."""
    s = random_layout(0)
    assert s.field == FieldSpec(target=(0.123, -1.019))
    assert s.robots[0].pose == (-0.726, 1.281, 2.482) and s.robots[-1].pose == (0.116, 0.263,
                                                                                  -1.396)
    assert s.obstacles[0] == Box((0.018, -0.218), (0.245, 0.354), 0.541)
    s = random_layout(123)
    assert s.field.target == (0.156, 0.797) and s.robots[0].pose == (-0.187, -0.815, -1.16)
    assert random_layout(5, field="distance") == random_layout(5)


# --- fields in scenarios -------------------------------------------------------------------


def test_field_params_are_checked_at_load() -> None:
    data = base_dict()
    data["field"] = {"kind": "occluded-light", "target": [0.8, 0.8], "params": {"shadw": 0.1}}
    with pytest.raises(ScenarioError, match=r"<dict>: field\.params: .*'shadw'.*valid params"):
        scenario_from_dict(data)
    data["field"] = {"kind": "multi-source", "target": [0.8, 0.8],
                     "params": {"sources": [-0.8, 0.8], "strengths": [1.5]}}
    with pytest.raises(ScenarioError, match=r"field\.params: .*below the target's intensity"):
        scenario_from_dict(data)
    data["field"] = {"kind": "ocluded-light"}
    with pytest.raises(ScenarioError, match=r"field\.kind: .*did you mean 'occluded-light'"):
        scenario_from_dict(data)


def test_random_layout_fields_keep_the_layout_and_mixed_draws_every_kind() -> None:
    base = random_layout(2)
    kinds = {}
    for field in ("noisy-distance", "occluded-light", "multi-source"):
        s = random_layout(2, field=field)
        assert (s.obstacles, s.robots, s.field.target) == (base.obstacles, base.robots,
                                                            base.field.target)
        kinds[field] = s.field
        assert scenario_from_dict(scenario_to_dict(s)) == s
    assert kinds["noisy-distance"] == FieldSpec("distance", base.field.target,
                                                {"noise_std": 0.05})
    assert kinds["occluded-light"].kind == "occluded-light"
    decoys = np.reshape(kinds["multi-source"].params["sources"], (-1, 2))
    assert len(decoys) == 2 and np.all(np.hypot(*(decoys - base.field.target).T) >= 1.0)
    mixed = [random_layout(seed, field="mixed").field for seed in range(6)]
    drawn = {f.kind + ("-noisy" if f.params.get("noise_std") else "") for f in mixed}
    assert drawn == {"distance", "distance-noisy", "occluded-light", "multi-source"}
    with pytest.raises(ScenarioError, match=r"field: 'smell'.*expected one of distance"):
        random_layout(0, field="smell")


# --- hardening: bounds, loader, params and faults checked at load ----------------------------


def test_delay_steps_is_bounded_with_the_reason() -> None:
    d = base_dict()
    d["comms"] = {"delay_steps": 10**9}
    with pytest.raises(ScenarioError, match=r"<dict>: comms\.delay_steps: 1000000000: at most"):
        scenario_from_dict(d)
    d["comms"] = {"delay_steps": 10_000}
    assert scenario_from_dict(d).comms.delay_steps == 10_000


def test_headings_are_wrapped_and_absurd_ones_rejected() -> None:
    d = base_dict()
    d["robots"][0]["pose"] = [-1.0, -1.0, 3 * math.pi + 0.5]
    d["robots"][1]["pose"] = [1.0, -1.0, math.pi]
    s = scenario_from_dict(d)
    assert s.robots[0].pose[2] == pytest.approx(-math.pi + 0.5)
    assert s.robots[1].pose[2] == pytest.approx(-math.pi)
    assert all(-math.pi <= r.pose[2] < math.pi for r in get_scenario("paper-arena").robots)
    for bad in (1e300, -5000.0):
        d["robots"][0]["pose"] = [-1.0, -1.0, bad]
        with pytest.raises(ScenarioError, match=r"robots\[0\]\.pose.*heading"):
            scenario_from_dict(d)
    d["robots"][0]["pose"] = [-1.0, -1.0, ".nan"]
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.pose\[2\]"):
        scenario_from_dict(d)


def test_deeply_nested_yaml_is_a_scenario_error_naming_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, "deep.yaml", "[" * 10_000)
    with pytest.raises(ScenarioError, match=r"deep\.yaml: invalid YAML: .*nested too deeply"):
        load_scenario(path)


def test_a_key_given_twice_is_an_error_naming_the_key(tmp_path: Path) -> None:
    path = write(tmp_path, "twice.yaml", "name: t\nfield: {target: [0.8, 0.8]}\n"
                 "robots:\n  - {name: robot_1, pose: [-1.0, -1.0, 0.0], pose: [1.0, 1.0, 0.0]}\n")
    with pytest.raises(ScenarioError, match=r"twice\.yaml: invalid YAML: duplicate key 'pose'"):
        load_scenario(path)


@pytest.mark.parametrize("params, field", [({"mass": -3.0}, "mass"),
                                           ({"resistance": 0.0}, "resistance"),
                                           ({"wheel_angles_deg": [0.0, 90.0, 180.0]},
                                            "wheel_angles_deg")])
def test_bad_robot_params_fail_at_load_naming_file_and_field(tmp_path, params, field) -> None:
    d = base_dict()
    d["robots"][0]["params"] = params
    path = write(tmp_path, "params.yaml", yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match=rf"params\.yaml: robots\[0\]\.params\.{field}"):
        load_scenario(path)


@pytest.mark.parametrize("fault, text", [
    ({"kind": "actuator", "robot": "robot_1", "params": {"wheel": 7}}, "params.wheel"),
    ({"kind": "actuator", "robot": "robot_1", "params": {"factor": -1.0}}, "params.factor"),
    ({"kind": "dropout", "params": {"speed": 1.0}}, "unknown params"),
    ({"kind": "dropout", "robot": "robot_1", "duration": 5.0}, "takes no duration"),
])
def test_bad_fault_params_fail_at_load_naming_the_file(tmp_path, fault, text) -> None:
    d = base_dict()
    d["faults"] = [fault]
    path = write(tmp_path, "faults.yaml", yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match=r"faults\.yaml: faults\[0\]") as info:
        load_scenario(path)
    assert text in str(info.value)


def test_a_target_radius_spanning_the_arena_is_an_error() -> None:
    d = base_dict()
    d["target_radius"] = 1.5  # half the 3 m arena
    with pytest.raises(ScenarioError, match=r"target_radius: 1\.5: must be smaller"):
        scenario_from_dict(d)


def test_a_robot_starting_inside_the_target_radius_is_a_warning_naming_it() -> None:
    d = base_dict()
    d["robots"][1]["pose"] = [0.75, 0.7, 0.0]
    with pytest.warns(UserWarning, match=r"robot_2 \(0\.112 m\) start.*within target_radius"):
        scenario_from_dict(d)


def test_laser_section_is_read_strictly_naming_the_field() -> None:
    data = scenario_to_dict(get_scenario("paper-arena"))
    assert data["laser"] is None and get_scenario("paper-arena").laser is None
    data["laser"] = {"resolution": 0.05, "max_range": 4.0, "noise_std": 0.0}
    laser = scenario_from_dict(data).laser
    assert laser == LaserSpec(resolution=0.05, max_range=4.0, noise_std=0.0)
    assert laser.n_beams == 84  # -119.5 .. +119.9 deg in steps of 0.05 rad
    for bad, said in (({"max_rang": 4.0}, "did you mean 'max_range'"),
                      ({"max_range": 0.01}, "min_range < max_range"),
                      ({"resolution": 0.0}, "resolution"),
                      ({"resolution": 1e-5}, "at most 4096"),
                      ({"angle_min": 1.0, "angle_max": -1.0}, "angle_min < angle_max"),
                      ({"noise_std": "high"}, "laser.noise_std")):
        data["laser"] = bad
        with pytest.raises(ScenarioError, match=said):
            scenario_from_dict(data, "lab.yaml")


def test_a_bad_robot_entry_is_named_before_any_geometry_is_computed() -> None:
    import dataclasses
    import warnings

    base = get_scenario("paper-arena")
    infinite = dataclasses.replace(base.robots[1], pose=(math.inf, 0.0, 0.0))
    for robots, field in (((base.robots[0], "x"), r"robots\[1\]"),
                          ((base.robots[0], infinite), r"robots\[1\]\.pose")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no numpy warning comes before the error
            with pytest.raises(ScenarioError, match=field):
                validate(dataclasses.replace(base, robots=robots))


def test_a_shipped_scenario_is_read_once_and_a_file_each_time(tmp_path: Path) -> None:
    assert get_scenario("paper-arena") is get_scenario("paper-arena")  # frozen: shared
    path = tmp_path / "mine.yaml"
    data = scenario_to_dict(get_scenario("paper-arena"))
    path.write_text(yaml.safe_dump({**data, "name": "first"}))
    assert get_scenario(str(path)).name == "first"
    path.write_text(yaml.safe_dump({**data, "name": "second"}))
    assert get_scenario(str(path)).name == "second"
