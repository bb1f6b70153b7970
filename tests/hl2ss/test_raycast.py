"""Ray casting on spatial-mapping surfaces: hand-computed hits, normals, bad triangles, invariance."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.hl2ss.raycast import SurfaceSet, build_surface

TRI = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
UP = np.tile([0.0, 0.0, 1.0], (3, 1))


def one(vertices=TRI, triangles=((0, 1, 2),), normals=UP, sid=b"s" * 16) -> SurfaceSet:
    s = build_surface(sid, 1, vertices, np.asarray(triangles), normals)
    return SurfaceSet({sid: s})


def test_hit_hand_computed():
    h = one().cast((0.2, 0.3, 2.0), (0.0, 0.0, -4.0))  # direction need not be unit
    assert h.distance_m == pytest.approx(2.0)
    np.testing.assert_allclose(h.point, (0.2, 0.3, 0.0))
    np.testing.assert_allclose(h.normal, (0.0, 0.0, 1.0))
    assert not h.back_face


def test_slanted_ray_hand_computed():
    # from (0, 0, 1) toward (0.5, 0.25, 0): t = |(0.5, 0.25, -1)| = 1.1456...
    h = one().cast((0.0, 0.0, 1.0), (0.5, 0.25, -1.0))
    assert h.distance_m == pytest.approx(np.sqrt(0.25 + 0.0625 + 1.0))
    np.testing.assert_allclose(h.point, (0.5, 0.25, 0.0), atol=1e-12)


def test_normal_follows_vertex_normals_not_winding():
    clockwise = one(triangles=((0, 2, 1),))
    np.testing.assert_allclose(clockwise.cast((0.2, 0.2, 1.0), (0, 0, -1)).normal, (0, 0, 1))
    down = one(normals=-UP)
    np.testing.assert_allclose(down.cast((0.2, 0.2, -1.0), (0, 0, 1)).normal, (0, 0, -1))


def test_back_face_from_behind():
    h = one().cast((0.2, 0.2, -1.0), (0.0, 0.0, 1.0))
    assert h.back_face and h.distance_m == pytest.approx(1.0)


def test_misses():
    s = one()
    assert s.cast((0.6, 0.6, 1.0), (0, 0, -1)) is None  # outside the triangle (u + v > 1)
    assert s.cast((0.2, 0.2, 1.0), (0, 0, 1)) is None  # pointing away
    assert s.cast((0.2, 0.2, 1.0), (1, 0, 0)) is None  # parallel
    assert s.cast((0.2, 0.2, 30.0), (0, 0, -1), max_distance_m=20.0) is None
    assert s.cast((0.2, 0.2, 1.0), (0, 0, 0)) is None
    assert s.cast((np.nan, 0.2, 1.0), (0, 0, -1)) is None
    assert SurfaceSet().cast((0, 0, 0), (0, 0, -1)) is None


def test_nearest_of_two_surfaces_and_removal():
    far = build_surface(b"f" * 16, 1, TRI + (0, 0, -2.0), [(0, 1, 2)], UP)
    near = build_surface(b"n" * 16, 1, TRI + (0, 0, -1.0), [(0, 1, 2)], UP)
    s = SurfaceSet({far.surface_id: far}).with_surfaces({near.surface_id: near})
    h = s.cast((0.1, 0.1, 0.0), (0, 0, -1))
    assert h.surface_id == b"n" * 16 and h.distance_m == pytest.approx(1.0)
    assert s.with_surfaces({}, {b"n" * 16}).cast((0.1, 0.1, 0.0), (0, 0, -1)).surface_id == b"f" * 16


def test_degenerate_triangles_dropped_and_counted():
    v = np.vstack([TRI, [[2.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]])
    tris = [(0, 1, 2), (0, 0, 1), (0, 1, 3), (0, 1, 9), (0, 1, 4)]  # good, repeated, collinear, out of range, NaN
    s = build_surface(b"d" * 16, 1, v, tris, np.tile([0, 0, 1.0], (5, 1)))
    assert s.triangle_count == 1
    assert s.dropped == {"repeated_vertex": 1, "zero_area": 1, "index_out_of_range": 1, "non_finite": 1}
    assert SurfaceSet({s.surface_id: s}).cast((0.2, 0.2, 1), (0, 0, -1)) is not None


def _grid_wall(n=40, size=4.0, z=-2.0):
    xs = np.linspace(-size / 2, size / 2, n)
    x, y = np.meshgrid(xs, xs)
    v = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    t = np.concatenate([np.stack([a, a + 1, a + n], 1), np.stack([a + 1, a + n + 1, a + n], 1)])
    return v, t, np.tile([0.0, 0.0, 1.0], (len(v), 1))


def _rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5))
def test_rigid_motion_invariance(seed, x, y):
    """Moving mesh and ray rigidly moves the hit the same way and keeps its distance."""
    v, t, n = _grid_wall()
    r, tr = _rotation(seed), np.random.default_rng(seed + 1).normal(size=3)
    o, d = np.array([0.1, -0.2, 0.0]), np.array([x, y, -2.0])
    a = SurfaceSet({b"a" * 16: build_surface(b"a" * 16, 1, v, t, n)}).cast(o, d)
    b = SurfaceSet({b"b" * 16: build_surface(b"b" * 16, 1, v @ r.T + tr, t, n @ r.T)}).cast(r @ o + tr, r @ d)
    assert a is not None and b is not None
    assert b.distance_m == pytest.approx(a.distance_m, abs=1e-9)
    np.testing.assert_allclose(b.point, r @ a.point + tr, atol=1e-9)
    np.testing.assert_allclose(b.normal, r @ a.normal, atol=1e-9)


def test_agrees_with_the_scene_cast_on_the_fake_mesh():
    """The fake headset's mesh of the demo scene, cast by the relay, gives the scene's own hits."""
    from sitl_fixtures.fake_hl2ss.mesh import scene_surfaces
    from sitl_fixtures.scenes import demo_scene

    scene = demo_scene()
    flip = np.array([1.0, -1.0, -1.0])  # H <-> hl2ss world (openxr)
    surfaces = {}
    for s in scene_surfaces(scene, cell_m=0.2):
        built = build_surface(s.surface_id, 1, s.world_vertices(), s.indices, s.normals[:, :3] @ s.pose[:3, :3])
        surfaces[s.surface_id] = built
    ss = SurfaceSet(surfaces)
    rng = np.random.default_rng(3)
    dirs_h = np.column_stack([rng.uniform(-1.2, 1.2, 300), rng.uniform(-0.6, 1.2, 300), np.ones(300)])
    origin_h = np.array([0.0, 0.0, 0.0])
    hits_h, normals_h, idx = scene.cast_many(np.tile(origin_h, (300, 1)), dirs_h)
    for k in range(300):
        h = ss.cast(origin_h * flip, dirs_h[k] * flip)
        if idx[k] < 0:
            assert h is None
            continue
        assert h is not None and not h.back_face
        np.testing.assert_allclose(h.point * flip, hits_h[k], atol=1e-6)
        np.testing.assert_allclose(h.normal * flip, normals_h[k], atol=1e-9)
