"""Fitness fields (swarmsearch_env.fields)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsearch_env.fields import FIELDS, DistanceField, Field, LightField, make_field

TARGET = (-0.5, 0.45)


def test_distance_field_exact_values() -> None:
    f = DistanceField(TARGET)
    p = np.array([[-0.5, 0.45], [2.5, 4.45], [-0.5, -0.55], [0.5, 0.45]])
    np.testing.assert_array_equal(f.value(p), [0.0, 5.0, 1.0, 1.0])
    np.testing.assert_array_equal(f.fitness(p), f.value(p))
    assert not f.higher_is_better
    np.testing.assert_array_equal(f.target, TARGET)


def test_light_field_peaks_at_target_and_decreases_with_distance() -> None:
    f = LightField(TARGET, intensity=2.0, core_radius=0.3, ambient=0.1)
    assert f.higher_is_better
    d = np.linspace(0.0, 3.0, 61)
    p = np.column_stack([TARGET[0] + d, np.full_like(d, TARGET[1])])
    v = f.value(p)
    assert v[0] == pytest.approx(2.1)  # finite at the source: ambient + intensity
    assert np.all(np.diff(v) < 0)
    # the formula, and inverse-square far away
    np.testing.assert_allclose(v, 0.1 + 2.0 / (1.0 + (d / 0.3) ** 2))
    far = LightField(TARGET).value(np.array([[TARGET[0] + 30.0, TARGET[1]], [TARGET[0] + 60.0,
                                                                            TARGET[1]]]))
    assert far[0] / far[1] == pytest.approx(4.0, rel=1e-3)
    # isotropic
    ring = TARGET + 0.7 * np.column_stack([np.cos(np.arange(8)), np.sin(np.arange(8))])
    np.testing.assert_allclose(f.value(ring), f.value(ring[:1])[0])


@pytest.mark.parametrize("kind", ["distance", "light"])
def test_fitness_is_minimised_at_the_target(kind: str) -> None:
    f = make_field(kind, TARGET)
    rng = np.random.default_rng(0)
    p = np.vstack([TARGET, rng.uniform(-1.5, 1.5, (200, 2))])
    fit = f.fitness(p)
    assert np.argmin(fit) == 0
    assert np.all(fit[1:] > fit[0])
    if f.higher_is_better:
        np.testing.assert_array_equal(fit, -f.value(p))


def test_make_field_builds_with_params() -> None:
    f = make_field("light", [1.0, 2.0], {"intensity": 3.0, "core_radius": 0.5, "noise_std": 0.1})
    assert isinstance(f, LightField)
    assert (f.intensity, f.core_radius, f.ambient, f.noise_std) == (3.0, 0.5, 0.0, 0.1)
    assert isinstance(make_field("distance", TARGET, None), DistanceField)
    assert isinstance(make_field("distance", TARGET, {}), DistanceField)


def test_make_field_errors_name_the_bad_kind_and_list_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"'smell'.*distance, light"):
        make_field("smell", TARGET)


def test_make_field_errors_name_the_bad_param_and_list_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"'brightness'.*'light'.*intensity, core_radius, ambient"):
        make_field("light", TARGET, {"brightness": 2.0})
    with pytest.raises(ValueError, match=r"'intensity'.*'distance'.*noise_std"):
        make_field("distance", TARGET, {"intensity": 2.0})


def test_bad_values_are_rejected() -> None:
    with pytest.raises(ValueError, match="target"):
        DistanceField((1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="core_radius"):
        LightField(TARGET, core_radius=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        DistanceField(TARGET, noise_std=-1.0)


def test_measurement_noise_is_reproducible_from_the_rng() -> None:
    f = make_field("distance", TARGET, {"noise_std": 0.05})
    p = np.random.default_rng(1).uniform(-1.5, 1.5, (50, 2))
    a = f.measure(p, np.random.default_rng(7))
    b = f.measure(p, np.random.default_rng(7))
    c = f.measure(p, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a - f.value(p)) == pytest.approx(0.05, rel=0.3)
    # no rng, or no noise: the clean value
    np.testing.assert_array_equal(f.measure(p), f.value(p))
    clean = make_field("distance", TARGET)
    np.testing.assert_array_equal(clean.measure(p, np.random.default_rng(7)), f.value(p))
    # fitness with an rng goes through the noisy measurement (negated for light)
    light = make_field("light", TARGET, {"noise_std": 0.05})
    np.testing.assert_array_equal(light.fitness(p, np.random.default_rng(7)),
                                  -light.measure(p, np.random.default_rng(7)))


def test_registry_makes_a_new_field_one_class(monkeypatch: pytest.MonkeyPatch) -> None:
    class Quadratic(Field):
        higher_is_better = False

        def __init__(self, target: tuple[float, float], scale: float = 1.0,
                     noise_std: float = 0.0) -> None:
            super().__init__(target, noise_std)
            self.scale = scale

        def value(self, positions: np.ndarray) -> np.ndarray:
            return self.scale * self.distance(positions) ** 2

    monkeypatch.setitem(FIELDS, "quadratic", Quadratic)
    f = make_field("quadratic", (0.0, 0.0), {"scale": 2.0})
    np.testing.assert_allclose(f.fitness(np.array([[3.0, 4.0]])), [50.0])
    with pytest.raises(ValueError, match="scale, noise_std"):
        make_field("quadratic", (0.0, 0.0), {"bogus": 1.0})


# --- fields where trilateration fails -------------------------------------------------------


def square(center: tuple[float, float], half: float) -> np.ndarray:
    cx, cy = center
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
                     [cx - half, cy + half]])


def test_occluded_light_is_dark_behind_a_box_and_bright_in_line_of_sight() -> None:
    box = square((0.0, 0.0), 0.2)
    f = make_field("occluded-light", (0.0, 1.0),
                   {"intensity": 1.0, "core_radius": 0.3, "ambient": 0.05, "shadow": 0.0},
                   obstacles=[box])
    lit = LightField((0.0, 1.0), intensity=1.0, core_radius=0.3, ambient=0.05)
    # behind the box, and beside it at the same distance (2 m) from the source; in front
    behind, beside, before = np.array([[0.0, -1.0], [np.sqrt(3.0), 0.0], [0.0, 0.5]])
    p = np.array([behind, beside, before])
    np.testing.assert_array_equal(f.in_sight(p), [False, True, True])
    v = f.value(p)
    assert v[0] == 0.05  # in shadow: the ambient light only
    np.testing.assert_allclose(v[1:], lit.value(p[1:]))  # in sight: the plain light field
    assert v[1] == pytest.approx(0.05 + 1.0 / (1.0 + (2.0 / 0.3) ** 2))
    # a diffuse part: a fraction of the direct light reaches the shadow
    g = make_field("occluded-light", (0.0, 1.0), {"ambient": 0.05, "shadow": 0.25},
                   obstacles=[box])
    assert g.value(behind[None])[0] == pytest.approx(0.05 + 0.25 * (lit.value(behind[None])[0]
                                                                    - 0.05))
    # without obstacles it is the light field; higher is better
    free = make_field("occluded-light", (0.0, 1.0), {"ambient": 0.05}, obstacles=[])
    np.testing.assert_allclose(free.value(p), lit.value(p))
    assert f.higher_is_better and np.array_equal(f.fitness(p), -v)


def test_occluded_light_matches_pymunk_segment_queries_on_random_points() -> None:
    import pymunk

    from swarmsearch_env.scenario import random_layout

    layout = random_layout(5, n_obstacles=8, size_range=(0.15, 0.4), min_gap=0.3)
    polys = [ob.vertices() for ob in layout.obstacles]
    target = layout.field.target
    f = make_field("occluded-light", target, {}, obstacles=polys)
    space = pymunk.Space()
    for v in polys:
        space.add(pymunk.Poly(space.static_body, [tuple(x) for x in v]))
    rng = np.random.default_rng(0)
    p = rng.uniform(-1.5, 1.5, (400, 2))
    # points in general position outside the obstacles (a query from inside is not a crossing)
    p = p[[space.point_query_nearest(tuple(x), 0.0, pymunk.ShapeFilter()) is None for x in p]]
    blocked = [space.segment_query_first(tuple(x), target, 0.0, pymunk.ShapeFilter()) is not None
               for x in p]
    sight = f.in_sight(p)
    assert 0.1 < sight.mean() < 0.9  # both cases are tested
    np.testing.assert_array_equal(sight, ~np.array(blocked))


def test_occluded_light_needs_the_obstacles_and_checks_shadow() -> None:
    with pytest.raises(ValueError, match="needs the scenario's obstacles"):
        make_field("occluded-light", TARGET)
    with pytest.raises(ValueError, match="shadow"):
        make_field("occluded-light", TARGET, {"shadow": 1.5}, obstacles=[])
    with pytest.raises(ValueError, match="'obstacles'"):
        make_field("occluded-light", TARGET, {"obstacles": 1.0}, obstacles=[])  # not a param


def test_multi_source_global_maximum_at_target_local_maxima_at_decoys() -> None:
    decoys = np.array([[0.9, -0.8], [0.8, 1.0]])
    f = make_field("multi-source", TARGET, {"sources": decoys.ravel().tolist(),
                                            "strengths": [0.7, 0.4], "core_radius": 0.3})
    g = np.linspace(-1.5, 1.5, 601)  # 5 mm grid
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    v = f.value(xy)
    assert np.hypot(*(xy[np.argmax(v)] - TARGET)) < 0.01
    for d in decoys:
        near = np.hypot(*(xy - d).T)
        disc = near < 0.4
        top = xy[disc][np.argmax(v[disc])]
        assert np.hypot(*(top - d)) < 0.01  # a local maximum at the decoy...
        assert v[disc].max() > v[disc & (near > 0.35)].max()  # ...not on the disc's rim
        assert v[disc].max() < v.max()
    assert np.all(f.fitness(xy) == -v)


def test_multi_source_checks_its_params() -> None:
    with pytest.raises(ValueError, match="x, y pairs"):
        make_field("multi-source", TARGET, {"sources": [1.0, 2.0, 3.0], "strengths": [0.5]})
    with pytest.raises(ValueError, match="below the target's intensity"):
        make_field("multi-source", TARGET, {"sources": [1.0, 1.0], "strengths": [1.0]})


def test_noisy_fitness_from_the_scenario_is_applied_by_the_env_reproducibly() -> None:
    from dataclasses import replace

    from swarmsearch_env import parallel_env
    from swarmsearch_env.core import SwarmCore
    from swarmsearch_env.scenario import get_scenario

    def errors(env, seed: int) -> np.ndarray:
        env.reset(seed=seed)
        out = []
        for _ in range(40):
            truth = np.hypot(*(env.world.poses[:, :2] - env.field.target).T)
            out.append(env.fitness - truth)
            env.step({a: np.array([0.1, 0.0, 0.0]) for a in env.agents})
        return np.array(out)

    paper = get_scenario("paper-arena")
    noisy = replace(paper, field=replace(paper.field, params={"noise_std": 0.1}))
    env = parallel_env(noisy, max_time=10.0)
    a, b, c = errors(env, 3), errors(env, 3), errors(env, 4)
    np.testing.assert_array_equal(a, b)  # same seed, same noise
    assert not np.array_equal(a, c)
    assert 0.085 < a.std() < 0.115  # applied once (twice would be 0.14)
    assert abs(a.mean()) < 0.02
    # the noise-free paper arena reads the exact distance
    assert np.abs(errors(parallel_env("paper-arena", max_time=10.0), 3)).max() < 1e-12
    # the env's own fitness_noise adds to the field's: variances add up
    both = parallel_env(noisy, max_time=10.0, fitness_noise=0.1)
    assert 0.12 < errors(both, 3).std() < 0.165

    batch = SwarmCore(env.scenario, env.config, 2)
    batch.reset(seed=5)
    first = batch.fitness.copy()
    truth = np.hypot(*(batch.world.poses[:, :2].reshape(2, 8, 2) - batch.targets[:, None]).T).T
    assert 0.04 < (first - truth).std() < 0.2
    batch.reset(seed=5)
    np.testing.assert_array_equal(batch.fitness, first)
