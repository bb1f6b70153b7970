"""Keep-out-aware viewpoints (pipeline.viewpoint): hand-computed cases, the keep-out cylinder,
invariance under moving and turning the scene, and properties every chosen viewpoint has."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.camera import gsd_mm_per_px, plan_camera_pose
from pipeline.config import ViewpointConfig
from pipeline.types import CameraModel
from pipeline.viewpoint import (
    camera_axes,
    choose_viewpoint,
    clear_of_keepout,
    frame_corners,
    framing_distance_m,
    in_keepout,
    segment_enters_keepout,
)

CAMERA = CameraModel()  # 70 x 43.3 deg, 4000 px, SF 1.5, standoff 1.5-12 m, 1 mm/px
VIEW = ViewpointConfig()  # 2 m radius, 1 m above the eyes, up to 45 deg


def wall_pose(centre, yaw_deg=0.0, w=0.4, h=0.2):
    """The pinhole pose of a w x h defect on a wall seen along H's +z turned by ``yaw_deg``."""
    return plan_camera_pose(tuple(centre), 0.0, yaw_deg, 0.0, w, h, CAMERA)


def ry(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def test_framing_distance_head_on_is_the_pinhole_relation():
    """0.4 x 0.2 m seen head on: max(1.5 * 0.2 / tan 35, 1.5 * 0.1 / tan 21.65) = 0.42844 m."""
    pose = wall_pose((0.0, 0.0, 3.0))
    corners = frame_corners(pose, (0.0, 0.0, 3.0))
    assert framing_distance_m(corners, (0.0, 0.0, 3.0), 0.0, 0.0, CAMERA) == pytest.approx(0.3 / math.tan(math.radians(35)), rel=1e-9)
    assert pose.standoff_unbounded_m == pytest.approx(0.3 / math.tan(math.radians(35)), rel=1e-9)


def test_camera_axes_are_orthonormal_and_forward_is_the_view_direction():
    right, down, forward = camera_axes(30.0, -20.0)
    m = np.array([right, down, forward])
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.allclose(np.cross(down, forward), right)  # right-handed (x right, y down, z forward)
    assert forward[1] == pytest.approx(math.sin(math.radians(20)))  # tilt -20: looking down (+y)


def test_keepout_is_a_vertical_cylinder_from_the_floor_to_above_the_head():
    eye = (0.0, 0.0, 0.0)
    assert in_keepout((1.9, 0.5, 0.0), eye, VIEW)  # in front of the chest
    assert in_keepout((0.0, 5.0, 1.9), eye, VIEW)  # down at the floor: the cylinder has no bottom
    assert not in_keepout((2.1, 0.0, 0.0), eye, VIEW)
    assert not in_keepout((0.5, -1.1, 0.0), eye, VIEW)  # above its top (1 m above the eyes; y is down)
    assert segment_enters_keepout((-3.0, 0.0, 0.0), (3.0, 0.0, 0.0), eye, VIEW)
    assert not segment_enters_keepout((-3.0, -1.5, 0.0), (3.0, -1.5, 0.0), eye, VIEW)  # overhead
    # Dropping from overhead to the side: below the top it is already 2.5 m away.
    assert not segment_enters_keepout((0.0, -2.0, 0.0), (0.0, 0.0, 5.0), eye, VIEW)
    assert segment_enters_keepout((0.0, -2.0, 0.0), (0.0, 0.0, 1.0), eye, VIEW)


def test_inspector_at_the_camera_position_gets_an_oblique_viewpoint_from_the_side():
    """Wall 3 m ahead of the eyes: the 1.5 m pinhole camera is 1.5 m from them. 15 deg oblique
    (1.5 / cos 15 = 1.553 m out, 0.402 m aside, still 1.5 m from the wall's plane) is
    hypot(1.5, 0.402) = 1.553 m from the eyes, so with a 1.52 m keep-out it is the best clear view
    (45 deg would need 2.12 m, whose GSD 1.05 mm/px is beyond 1 mm/px)."""
    centre, eye = (0.0, 0.0, 3.0), (0.0, 0.0, 0.0)
    pose = wall_pose(centre)
    view = ViewpointConfig(keepout_radius_m=1.52, keepout_margin_m=0.0)
    chosen, alternatives = choose_viewpoint(pose, centre, (0.0, 0.0, -1.0), eye, CAMERA, view)
    assert chosen.viewpoint == "oblique" and chosen.incidence_deg == pytest.approx(15.0) and chosen.clear_of_keepout
    assert chosen.standoff_m == pytest.approx(1.5 / math.cos(math.radians(15)))
    aside = math.hypot(chosen.position_m[0], chosen.position_m[1])
    assert aside == pytest.approx(chosen.standoff_m * math.sin(math.radians(15)))
    assert chosen.position_m[2] == pytest.approx(1.5)  # still 1.5 m from the wall's plane
    assert chosen.gsd_mm_per_px == pytest.approx(gsd_mm_per_px(chosen.standoff_m, CAMERA) / math.cos(math.radians(15)))
    assert "inside the inspector's 1.52 m keep-out" in chosen.viewpoint_reason
    assert alternatives[0].viewpoint == "pinhole" and not alternatives[0].clear_of_keepout
    # The camera looks at the defect centre.
    _, _, forward = camera_axes(chosen.pan_deg, chosen.tilt_deg)
    to_centre = np.subtract(centre, chosen.position_m)
    assert np.allclose(forward, to_centre / np.linalg.norm(to_centre))


def test_no_clear_viewpoint_keeps_the_pinhole_pose_and_says_step_back():
    centre, eye = (0.0, 0.0, 3.0), (0.0, 0.0, 1.5)  # standing where the camera would be
    chosen, _ = choose_viewpoint(wall_pose(centre), centre, (0.0, 0.0, -1.0), eye, CAMERA, VIEW)
    assert chosen.viewpoint == "pinhole" and not chosen.clear_of_keepout and "step back" in chosen.viewpoint_reason


def test_pinhole_pose_is_kept_when_clear_by_the_margin():
    """The camera 2.0 m from the eyes is on the 2 m keep-out's boundary: not clear by the 0.25 m
    margin (head sway would block it), so not kept; 2.5 m is."""
    on_boundary, _ = choose_viewpoint(wall_pose((0.0, 0.0, 3.5)), (0.0, 0.0, 3.5), (0.0, 0.0, -1.0), (0.0, 0.0, 0.0),
                                      CAMERA, VIEW)
    assert not (on_boundary.viewpoint == "pinhole" and on_boundary.clear_of_keepout)
    centre, eye = (0.0, 0.0, 4.0), (0.0, 0.0, 0.0)
    pose = wall_pose(centre)
    chosen, alternatives = choose_viewpoint(pose, centre, (0.0, 0.0, -1.0), eye, CAMERA, VIEW)
    assert chosen.position_m == pose.position_m and chosen.viewpoint == "pinhole" and chosen.clear_of_keepout
    assert alternatives and all(a.viewpoint in ("farther", "oblique") for a in alternatives)
    gsds = [a.gsd_mm_per_px for a in alternatives if a.clear_of_keepout]
    assert gsds == sorted(gsds)


@pytest.mark.parametrize("yaw_deg", [0.0, 37.0, -120.0, 180.0])
@pytest.mark.parametrize("shift", [(0.0, 0.0, 0.0), (4.0, -1.5, -7.0)])
def test_viewpoint_moves_and_turns_with_the_scene(yaw_deg, shift):
    centre0, eye0 = np.array([0.3, 0.1, 3.0]), np.array([0.0, 0.0, 0.0])
    view = ViewpointConfig(keepout_radius_m=1.6)  # the pinhole pose (1.53 m from the eyes) is inside
    base, _ = choose_viewpoint(wall_pose(centre0), tuple(centre0), (0.0, 0.0, -1.0), tuple(eye0), CAMERA, view)
    assert base.viewpoint == "oblique" and base.clear_of_keepout
    r, t = ry(yaw_deg), np.array(shift)
    centre, eye = r @ centre0 + t, r @ eye0 + t
    normal = tuple(r @ np.array([0.0, 0.0, -1.0]))
    moved, _ = choose_viewpoint(wall_pose(centre, yaw_deg), tuple(centre), normal, tuple(eye), CAMERA, view)
    assert np.allclose(moved.position_m, r @ np.array(base.position_m) + t, atol=1e-9)
    assert moved.incidence_deg == pytest.approx(base.incidence_deg) and moved.viewpoint == base.viewpoint
    assert moved.standoff_m == pytest.approx(base.standoff_m)
    assert math.remainder(moved.pan_deg - base.pan_deg - yaw_deg, 360.0) == pytest.approx(0.0, abs=1e-9)
    assert moved.tilt_deg == pytest.approx(base.tilt_deg)


@settings(max_examples=60, deadline=None)
@given(
    w=st.floats(0.05, 1.2), h_ratio=st.floats(0.1, 1.0), theta_x=st.floats(-60.0, 60.0), yaw=st.floats(-180.0, 180.0),
    wall_m=st.floats(1.0, 6.0), eye_aside=st.floats(-2.0, 2.0), radius=st.floats(0.5, 3.0),
)
def test_every_candidate_frames_the_defect_within_the_limits(w, h_ratio, theta_x, yaw, wall_m, eye_aside, radius):
    """Whatever the scene: each candidate frames the SPEC 8 rectangle, keeps the minimum standoff
    from the surface plane, stays within the incidence limit, and a clear one is clear."""
    view = ViewpointConfig(keepout_radius_m=radius)
    r = ry(yaw)
    centre = tuple(r @ np.array([0.0, 0.0, wall_m]))
    pose = plan_camera_pose(centre, theta_x, yaw, 0.0, w, w * h_ratio, CAMERA)
    inward = np.array(camera_axes(pose.pan_deg, pose.tilt_deg)[2])  # the pinhole looks along -normal
    normal = tuple(-inward)
    eye = tuple(r @ np.array([eye_aside, 0.0, 0.0]))
    chosen, alternatives = choose_viewpoint(pose, centre, normal, eye, CAMERA, view)
    corners = frame_corners(pose, centre)
    for p in (chosen, *alternatives):
        assert framing_distance_m(corners, centre, p.pan_deg, p.tilt_deg, CAMERA) <= p.standoff_m + 1e-9
        plane_distance = float(np.dot(np.subtract(p.position_m, centre), normal))
        assert plane_distance >= CAMERA.min_standoff_m - 1e-9
        assert p.incidence_deg <= view.max_incidence_deg + 1e-9
        if p.viewpoint != "pinhole":
            assert p.gsd_mm_per_px <= CAMERA.max_gsd_mm_per_px + 1e-9
        assert p.clear_of_keepout == clear_of_keepout(p.position_m, centre, eye, view)
