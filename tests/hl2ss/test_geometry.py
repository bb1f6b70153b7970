"""Frames: hl2ss's world is our "openxr" wire frame; rays through hl2ss poses; Unity rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.hl2ss.geometry import (
    pose_ray_to_world, quaternion_from_matrix, rotate, unity_look_rotation, wire_to_unity, world_to_wire,
)  # fmt: skip
from pipeline.frames import to_paper

finite = st.floats(-100, 100, allow_nan=False)
vec = st.tuples(finite, finite, finite)


def test_pose_ray_to_world_hand_computed():
    # tracker turned 90 deg to the left (rows: its right = world -z, its back = world +x), 1.6 m up, 2 m back
    pose = np.zeros((4, 4))
    pose[0, :3], pose[1, :3], pose[2, :3], pose[3, :3], pose[3, 3] = (0, 0, -1), (0, 1, 0), (1, 0, 0), (0, 1.6, 2), 1
    o, d = pose_ray_to_world((0.0, 0.0, -0.1), (0.0, 0.0, -1.0), pose)
    np.testing.assert_allclose(o, (-0.1, 1.6, 2.0))  # 0.1 m ahead of the tracker = 0.1 m along -x
    np.testing.assert_allclose(d, (-1.0, 0.0, 0.0))


def test_hl2ss_world_is_the_openxr_frame():
    """Right-handed, y up, z backward: a point 2 m ahead, 1 m up and 0.5 m right of the world
    origin (the inspector looking along -z) is (0.5, 1, -2) in hl2ss's world; in H (x right,
    y down, z forward) that is (0.5, -1, 2), which is what the openxr frame says."""
    hl2ss_point = (0.5, 1.0, -2.0)
    assert to_paper("openxr", world_to_wire("openxr", hl2ss_point)) == (0.5, -1.0, 2.0)
    assert world_to_wire("openxr", hl2ss_point) == hl2ss_point  # published with no conversion
    assert world_to_wire("unity", hl2ss_point) == (0.5, 1.0, 2.0)
    assert world_to_wire("paper", hl2ss_point) == (0.5, -1.0, 2.0)


def test_fake_mesh_is_the_scene_in_the_openxr_frame():
    """The fake serves the scene's H geometry in hl2ss's world: every vertex back in H by the
    openxr conversion lies on one of the scene's planes."""
    from sitl_fixtures.fake_hl2ss.mesh import scene_surfaces
    from sitl_fixtures.scenes import demo_scene

    scene = demo_scene()
    for s in scene_surfaces(scene, cell_m=0.25):
        h = s.world_vertices() * np.array([1, -1, -1])
        assert min(np.abs((h - p.centre_m) @ p.normal).max() for p in scene.surfaces) < 1e-5


@given(vec, st.sampled_from(["unity", "openxr", "paper"]))
def test_unity_position_does_not_depend_on_the_wire_frame(v, frame):
    """A point published in any wire frame lands at the same Unity position: hl2ss's (x, y, -z)."""
    assert wire_to_unity(frame, world_to_wire(frame, v)) == pytest.approx((v[0], v[1], -v[2]))


def test_look_rotation_hand_computed():
    assert unity_look_rotation((0, 0, 1)) == pytest.approx((0, 0, 0, 1))
    h = math.sqrt(0.5)
    assert unity_look_rotation((1, 0, 0)) == pytest.approx((0, h, 0, h))  # Quaternion.Euler(0, 90, 0)
    assert unity_look_rotation((0, 0, 0)) == (0.0, 0.0, 0.0, 1.0)


@settings(max_examples=200)
@given(vec)
def test_look_rotation_takes_z_to_forward_and_keeps_up_up(f):
    n = np.linalg.norm(f)
    if n < 1e-3:
        return
    q = unity_look_rotation(f)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(rotate(q, (0, 0, 1)), np.asarray(f) / n, atol=1e-9)
    assert rotate(q, (0, 1, 0))[1] >= -1e-9  # never upside down
    assert abs(rotate(q, (1, 0, 0))[1]) < 1e-9 or abs(f[0]) + abs(f[2]) < 1e-6 * n  # right stays level


def test_quaternion_from_matrix_all_branches():
    for axis, angle in [((1, 0, 0), 170.0), ((0, 1, 0), 175.0), ((0, 0, 1), 179.0), ((1, 1, 1), 30.0)]:
        a = np.asarray(axis, float) / np.linalg.norm(axis)
        t = math.radians(angle)
        k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        r = np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k
        q = quaternion_from_matrix(r)
        for v in np.eye(3):
            np.testing.assert_allclose(rotate(q, v), r @ v, atol=1e-12)
