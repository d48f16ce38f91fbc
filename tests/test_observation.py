"""The observation layout table: slices, size, bounds, unpacking and docs all derive from it."""

import dataclasses
import importlib

import numpy as np
import pytest

from swarmsearch_env import observation_layout, parallel_env
from swarmsearch_env.observation import (
    OBSERVATION_FIELDS,
    observation_bounds,
    observation_size,
    observation_table,
)
from swarmsearch_env.policies.base import ObservationBatch


def legacy_layout(k: int, beams: int) -> dict[str, slice]:
    """The layout as it was written by hand before the table (the reference)."""
    layout = {
        "position": slice(0, 2), "heading": slice(2, 4), "velocity": slice(4, 7),
        "ir": slice(7, 16), "bumper": slice(16, 17), "fitness": slice(17, 18),
        "self_best": slice(18, 20), "self_best_value": slice(20, 21),
        "swarm_best": slice(21, 23), "swarm_best_value": slice(23, 24),
        "neighbours": slice(24, 24 + 5 * k), "time_remaining": slice(24 + 5 * k, 25 + 5 * k),
    }
    if beams:
        layout["laser"] = slice(25 + 5 * k, 25 + 5 * k + beams)
    return layout


def legacy_bounds(env) -> tuple[np.ndarray, np.ndarray]:
    """The observation space bounds as the env built them by hand before the table."""
    xmin, xmax, ymin, ymax = env.scenario.arena.bounds()
    span = max(xmax - xmin, ymax - ymin)
    low = np.full(env.obs_size, -np.inf, dtype=np.float32)
    high = np.full(env.obs_size, np.inf, dtype=np.float32)
    L = env.layout
    low[L["heading"]], high[L["heading"]] = -1.0, 1.0
    low[L["ir"]], high[L["ir"]] = 0.0, env.ir_spec.max_range
    low[L["bumper"]], high[L["bumper"]] = 0.0, 1.0
    low[L["time_remaining"]], high[L["time_remaining"]] = 0.0, 1.0
    if env.laser_spec is not None:
        low[L["laser"]], high[L["laser"]] = 0.0, env.laser_spec.max_range
    nb = np.arange(L["neighbours"].start, L["neighbours"].stop)
    low[nb[4::5]], high[nb[4::5]] = 0.0, 1.0
    rel = nb[(np.arange(nb.size) % 5) < 2]
    low[rel], high[rel] = -2 * span, 2 * span
    return low, high


@pytest.mark.parametrize("k, beams", [(0, 0), (1, 0), (4, 0), (7, 0), (4, 682), (0, 3)])
def test_the_layout_and_size_are_the_hand_written_ones(k: int, beams: int) -> None:
    assert observation_layout(k, beams) == legacy_layout(k, beams)
    assert observation_size(k, beams) == 25 + 5 * k + beams


@pytest.mark.parametrize("options", [{}, {"k_neighbours": 2}, {"k_neighbours": 0},
                                     {"laser": True}], ids=["default", "k2", "k0", "laser"])
def test_the_space_bounds_are_the_hand_written_ones(options) -> None:
    env = parallel_env("paper-arena", **options)
    space = env.observation_space("robot_1")
    low, high = legacy_bounds(env)
    np.testing.assert_array_equal(space.low, low)
    np.testing.assert_array_equal(space.high, high)
    assert space.shape == (env.obs_size,) and env.layout == observation_layout(
        env.k_neighbours, 0 if env.laser_spec is None else env.laser_spec.n_beams)


def test_the_env_docstring_shows_the_table() -> None:
    doc = importlib.import_module("swarmsearch_env.env").__doc__
    assert observation_table() in doc, "update the env docstring's table: observation_table()"


def test_every_field_has_bounds_for_its_unit_and_a_description() -> None:
    for f in OBSERVATION_FIELDS:
        for bound in (f.low, f.high):
            assert not isinstance(bound, tuple) or len(bound) == f.size, f.name
        assert f.description and f.repeat in (None, "k", "B", "M")
    low, high = observation_bounds(4, 5, ir_range=0.3, laser_range=4.0, span=3.0)
    assert np.all(low <= high)


def test_observation_batch_fields_are_table_fields() -> None:
    names = {f.name for f in OBSERVATION_FIELDS}
    unpacked = {f.name for f in dataclasses.fields(ObservationBatch)} - {"agents", "index"}
    assert unpacked <= names


def test_the_array_and_dict_routes_unpack_alike() -> None:
    env = parallel_env("paper-arena", localisation_noise=0.01)
    obs, _ = env.reset(seed=0)
    agents = env.possible_agents[2:5]
    a = ObservationBatch.from_dict({x: obs[x] for x in agents}, env.layout, env.agent_index)
    array = np.stack([obs[x] for x in agents]).astype(float)
    b = ObservationBatch.from_array(array, env.layout, np.array([2, 3, 4]), agents)
    for f in dataclasses.fields(ObservationBatch):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))
    np.testing.assert_allclose(a.position, [env.world.poses[i, :2] for i in (2, 3, 4)],
                               atol=0.05)
