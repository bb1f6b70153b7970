"""Scenes: ray casting against hand-computed cases, defect ground truth, the ready-made scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_fixtures.scenes import (
    Defect,
    DefectShape,
    Scene,
    ScanRegion,
    ceiling,
    demo_scene,
    placed,
    polygon_area,
    principal_extents,
    rectangle,
    table2_scenes,
    table3_shapes,
    wall,
)


def _box_scene() -> Scene:
    w = wall("wall", (0.0, 0.0, 2.0), 2.0, 1.0)
    c = ceiling("ceiling", (0.0, -1.0, 1.0), 2.0, 2.0)
    return Scene("box", (w, c), (), (), ScanRegion("wall", (-1.0, 1.0), (-0.5, 0.5)))


def test_cast_straight_ahead_hits_the_wall_with_its_outward_normal():
    hit, normal = _box_scene().cast((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    np.testing.assert_allclose(hit, [0.0, 0.0, 2.0])
    np.testing.assert_allclose(normal, [0.0, 0.0, -1.0])


def test_cast_oblique_ray_hand_computed():
    # direction (0.25, 0.1, 1) meets z = 2 at t = 2: (0.5, 0.2, 2.0), inside the 2 m x 1 m wall
    hit, _ = _box_scene().cast((0.0, 0.0, 0.0), (0.25, 0.1, 1.0))
    np.testing.assert_allclose(hit, [0.5, 0.2, 2.0])


def test_cast_takes_the_nearest_surface():
    # up and forward: the ceiling (y = -1) at t = 1 comes before the wall plane (z = 2)
    hit, normal = _box_scene().cast((0.0, 0.0, 0.0), (0.0, -1.0, 0.5))
    np.testing.assert_allclose(hit, [0.0, -1.0, 0.5])
    np.testing.assert_allclose(normal, [0.0, 1.0, 0.0])  # points down, toward the viewer


def test_cast_misses_outside_the_extent_and_behind():
    s = _box_scene()
    assert s.cast((0.0, 0.0, 0.0), (0.6, 0.0, 1.0)) is None  # x = 1.2 at z = 2: beyond the 1 m half width
    assert s.cast((0.0, 0.0, 0.0), (0.0, 0.0, -1.0)) is None
    assert s.cast((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)) is None  # parallel to the wall


def test_cast_many_matches_cast():
    s = demo_scene()
    rng = np.random.default_rng(1)
    d = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-0.8, 1.2, 200), np.ones(200)])
    o = np.zeros((200, 3))
    hits, normals, idx = s.cast_many(o, d)
    for i in range(200):
        one = s.cast(o[i], d[i])
        if one is None:
            assert idx[i] == -1 and np.isnan(hits[i]).all()
        else:
            np.testing.assert_allclose(hits[i], one[0])
            np.testing.assert_allclose(normals[i], one[1])


def test_defect_ground_truth_on_a_wall():
    w = wall("wall", (0.0, 0.0, 2.0), 4.0, 2.0)
    d = Defect.on_surface(w, DefectShape("r", "small", rectangle(0.4, 0.2)), (0.5, -0.25), 30.0)
    assert d.area_m2 == pytest.approx(0.08)
    assert d.hull_area_m2 == pytest.approx(0.08)
    assert (d.width_m, d.height_m) == (pytest.approx(0.4), pytest.approx(0.2))
    assert d.axis_deg == pytest.approx(30.0)
    np.testing.assert_allclose(d.centre_m, [0.5, -0.25, 2.0], atol=1e-12)
    np.testing.assert_allclose(d.outline_m[:, 2], 2.0)  # lies in the wall plane
    np.testing.assert_allclose(d.normal, [0.0, 0.0, -1.0])
    with pytest.raises(ValueError):
        Defect.on_surface(w, DefectShape("r", "small", rectangle(0.4, 0.2)), (1.9, 0.0))


def test_principal_extents_of_a_t_shape_report_the_longer_side_as_width():
    t = np.array([(-1, 1), (1, 1), (1, 0.6), (0.2, 0.6), (0.2, -0.9), (-0.2, -0.9), (-0.2, 0.6), (-1, 0.6)], float)
    w, h, _ = principal_extents(t)
    assert w >= h


def test_table3_shapes_follow_the_paper():
    small, large = table3_shapes("small"), table3_shapes("large")
    assert len(small) == len(large) == 16 and len(table3_shapes()) == 32
    assert len({s.name for s in small}) == 16
    for s, big in zip(small, large):
        assert 0.06 <= s.area_m2 <= 0.14, s.name  # 600-1400 cm^2
        assert s.diameter_m < 0.5, s.name  # longest side under 50 cm
        assert big.area_m2 == pytest.approx(4 * s.area_m2)
        assert polygon_area(s.outline_m) == pytest.approx(s.area_m2)
        np.testing.assert_allclose(s.outline_m.mean(axis=0), 0.0, atol=0.05)
    kinds = {s.name.split("_")[0] for s in small}
    assert {"rectangle", "ellipse", "l", "spall", "crack"} <= kinds


@pytest.mark.parametrize("surface,kind", [("wall", "wall"), ("ceiling", "ceiling")])
@pytest.mark.parametrize("distance", [1.0, 3.0, 5.5])
def test_placed_puts_the_defect_at_the_distance(surface, kind, distance):
    shape = table3_shapes("small")[0]
    s = placed(shape, surface, distance)
    (d,) = s.defects
    assert d.kind == kind
    assert np.linalg.norm(d.centre_m - s.viewpoint_m) == pytest.approx(distance)
    assert d.area_m2 == pytest.approx(shape.area_m2)
    # the defect is visible: a ray to its centre hits its own surface there
    hit, normal = s.cast(s.viewpoint_m, d.centre_m - s.viewpoint_m)
    np.testing.assert_allclose(hit, d.centre_m, atol=1e-9)
    np.testing.assert_allclose(normal, d.normal)
    # the normal faces the viewer
    assert float(normal @ (s.viewpoint_m - d.centre_m)) > 0


def test_demo_scene():
    s = demo_scene()
    w = s.surface("wall")
    assert 2 * w.half_extent_m[0] == pytest.approx(3.5) and 2 * w.half_extent_m[1] == pytest.approx(2.0)
    assert 1.5 <= w.centre_m[2] <= 2.0
    assert len(s.defects) == 3 and len(s.distractors) >= 8
    for d in s.defects:
        assert 0.2 <= d.width_m <= 0.4
        assert d.surface == "wall"


def test_table2_scenes():
    scenes = table2_scenes()
    assert [len(s.defects) for s in scenes] == [3, 2, 1]
    for s in scenes:
        assert len(s.distractors) >= 20
        for d in s.defects:
            assert 0.07 <= d.width_m <= 0.14  # about 10 cm
        for i, a in enumerate(s.defects):
            for b in s.defects[i + 1 :]:
                assert np.linalg.norm(a.centre_m - b.centre_m) > 0.5
    assert [d.centre_m.tolist() for d in table2_scenes()[0].defects] == [d.centre_m.tolist() for d in scenes[0].defects]


def test_rigid_transform_moves_everything_and_hits_accordingly():
    s = demo_scene()
    yaw, t = 37.0, np.array([1.5, -0.2, -3.0])
    m = s.transformed(yaw, t)
    c, si = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    r = np.array([[c, 0, si], [0, 1, 0], [-si, 0, c]])
    np.testing.assert_allclose(m.viewpoint_m, t)
    np.testing.assert_allclose(m.forward, r @ s.forward)
    for a, b in zip(s.defects, m.defects):
        np.testing.assert_allclose(b.centre_m, r @ a.centre_m + t)
        np.testing.assert_allclose(b.normal, r @ a.normal)
        assert b.area_m2 == pytest.approx(a.area_m2)
    rng = np.random.default_rng(3)
    d = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-0.5, 0.9, 50), np.ones(50)])
    h0, n0, i0 = s.cast_many(np.zeros((50, 3)), d)
    h1, n1, i1 = m.cast_many(np.tile(t, (50, 1)), d @ r.T)
    np.testing.assert_array_equal(i0, i1)
    ok = i0 >= 0
    np.testing.assert_allclose(h1[ok], h0[ok] @ r.T + t, atol=1e-9)
    np.testing.assert_allclose(n1[ok], n0[ok] @ r.T, atol=1e-12)


def test_demo_scene_at_a_distance_keeps_the_wall_layout():
    near, far = demo_scene(), demo_scene(5.0)
    assert demo_scene(1.5).name == near.name == "demo" and far.name == "demo_5m"
    assert far.surface("wall").centre_m[2] == pytest.approx(5.0)
    for a, b in zip(near.defects, far.defects):
        assert np.allclose(a.outline_local_m, b.outline_local_m)
        assert np.allclose(b.centre_m - a.centre_m, (0.0, 0.0, 3.5))
        assert b.hull_area_m2 == pytest.approx(a.hull_area_m2)
    assert [d.centre_m[2] for d in far.distractors] == pytest.approx([5.0] * len(far.distractors))
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="distance_m"):
            demo_scene(bad)
