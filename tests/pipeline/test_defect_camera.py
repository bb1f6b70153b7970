"""Defect estimate (SPEC section 7) and 5D camera pose (SPEC section 8), hand-computed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from pipeline.camera import bound_standoff, framing, gsd_mm_per_px, max_gsd_standoff_m, plan_camera_pose
from pipeline.defect import estimate_defect, hull_2d, plane_angles, plane_rotation
from pipeline.frames import rot_x, rot_y
from pipeline.types import CameraModel

FREE = CameraModel(min_standoff_m=0.0, max_standoff_m=100.0, max_gsd_mm_per_px=100.0)  # no limits bind
TAN_H = math.tan(math.radians(35.0))
TAN_V = math.tan(math.radians(43.3 / 2))


def rect(w, h, step=0.05, angle_deg=0.0):
    """Boundary points of a w x h rectangle in a local plane, rotated by angle in that plane."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    corners = [(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)]
    pts = []
    for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1]):
        n = max(1, round(math.hypot(x1 - x0, y1 - y0) / step))
        for k in range(n):
            x, y = x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n
            pts.append((c * x - s * y, s * x + c * y))
    return np.array(pts)


def on_plane(local_xy, rotation, centre):
    """Points at local (x, y, 0) through ``rotation`` to ``centre``; normal = -rotation z."""
    p3 = np.column_stack([local_xy, np.zeros(len(local_xy))]) @ np.asarray(rotation).T + centre
    normal = -(np.asarray(rotation) @ [0.0, 0.0, 1.0])
    return p3, np.tile(normal, (len(p3), 1))


def estimate(points, normals, camera=FREE):
    return estimate_defect(points, normals, camera, defect_id=0, revision=0, t_s=0.0,
                           collection_time_s=1.0, end_reason="converged")


def test_rectangle_on_a_wall_facing_the_viewer():
    pts, nrm = on_plane(rect(0.4, 0.3), np.eye(3), [0.1, -0.2, 2.0])
    d = estimate(pts, nrm)
    assert (d.theta_x_deg, d.theta_y_deg) == (0.0, 0.0) and d.surface == "wall"
    assert d.normal == pytest.approx((0.0, 0.0, -1.0))
    assert d.area_m2 == pytest.approx(0.12)
    assert (d.width_m, d.height_m, d.theta_z_deg) == pytest.approx((0.4, 0.3, 0.0), abs=1e-9)
    assert d.centre_m == pytest.approx((0.1, -0.2, 2.0))
    p = d.pose
    # Omega = 0.4 / (0.3 * 16/9) = 0.75 < 1: height-limited, d = 1.5 * 0.15 / tan(21.65 deg)
    assert p.aspect_indicator == pytest.approx(0.75)
    assert p.standoff_m == pytest.approx(1.5 * 0.15 / TAN_V)
    assert (p.pan_deg, p.tilt_deg) == (0.0, 0.0)
    assert p.position_m == pytest.approx((0.1, -0.2, 2.0 - p.standoff_m))
    assert len(d.hull_m) == 4 and all(v[2] == pytest.approx(2.0) for v in d.hull_m)


def test_wall_turned_30_degrees_about_gravity():
    r = rot_y(30.0)
    pts, nrm = on_plane(rect(0.4, 0.3), r, [1.0, 0.0, 3.0])
    d = estimate(pts, nrm)
    assert d.normal == pytest.approx((-0.5, 0.0, -math.sqrt(3) / 2))
    assert (d.theta_x_deg, d.theta_y_deg) == pytest.approx((0.0, 30.0))
    assert d.area_m2 == pytest.approx(0.12)
    p = d.pose
    assert (p.pan_deg, p.tilt_deg) == pytest.approx((30.0, 0.0))
    dist = 1.5 * 0.15 / TAN_V
    assert p.position_m == pytest.approx((1.0 - dist * 0.5, 0.0, 3.0 - dist * math.sqrt(3) / 2))


def test_wall_tilted_back_20_degrees():
    # Rx(20): the face looks 20 deg downward (its normal has +y, and y is down): the camera looks up
    pts, nrm = on_plane(rect(0.4, 0.3), rot_x(20.0), [0.0, -1.0, 3.0])
    d = estimate(pts, nrm)
    assert (d.theta_x_deg, d.theta_y_deg) == pytest.approx((20.0, 0.0))
    assert d.pose.tilt_deg == pytest.approx(20.0)  # camera pitched up 20 deg
    v = np.array(d.centre_m) - np.array(d.pose.position_m)
    assert v / np.linalg.norm(v) == pytest.approx(rot_x(20.0) @ [0, 0, 1])


@pytest.mark.parametrize("psi", [0.0, 30.0, -60.0])
def test_ceiling_tilt_up_and_pan_from_theta_z(psi):
    # A 0.6 x 0.2 defect on a ceiling 2 m above (y = -2), long axis at psi from +x toward +z.
    local = rect(0.6, 0.2, angle_deg=psi)
    pts = np.column_stack([local[:, 0], np.full(len(local), -2.0), local[:, 1]]) + [0.5, 0.0, 1.0]
    nrm = np.tile([0.0, 1.0, 0.0], (len(pts), 1))  # out of the ceiling: down, +y
    d = estimate(pts, nrm)
    assert d.surface == "ceiling" and d.theta_x_deg == 90.0 and d.theta_y_deg == 0.0
    assert d.theta_z_deg == pytest.approx(psi)
    p = d.pose
    assert p.tilt_deg == 90.0
    assert p.pan_deg == pytest.approx(-psi)  # theta_y - sgn(theta_x) theta_z
    # theta_z := 0 for framing: W = w = 0.6, H = h = 0.2, Omega = 1.69 -> width-limited
    assert (p.frame_width_m, p.frame_height_m) == pytest.approx((0.6, 0.2))
    assert p.standoff_m == pytest.approx(1.5 * 0.3 / TAN_H)
    assert p.position_m == pytest.approx((0.5, -2.0 + p.standoff_m, 1.0))  # straight below
    # the photo's long side lies along the defect: camera right = Ry(pan) x
    right = rot_y(p.pan_deg) @ [1, 0, 0]
    axis = [math.cos(math.radians(psi)), 0, math.sin(math.radians(psi))]
    assert abs(np.dot(right, axis)) == pytest.approx(1.0)


@pytest.mark.parametrize("psi", [0.0, 30.0, 75.0])
def test_floor_tilt_down_and_pan_from_theta_z(psi):
    local = rect(0.6, 0.2, angle_deg=psi)
    pts = np.column_stack([local[:, 0], np.full(len(local), 1.6), local[:, 1]]) + [0.0, 0.0, 2.0]
    nrm = np.tile([0.0, -1.0, 0.0], (len(pts), 1))  # out of the floor: up, -y
    d = estimate(pts, nrm)
    assert d.surface == "floor" and d.theta_x_deg == -90.0
    assert d.theta_z_deg == pytest.approx(-psi)  # projected y is -z on a floor
    p = d.pose
    assert p.tilt_deg == -90.0
    assert p.pan_deg == pytest.approx(-psi)  # theta_y + theta_z
    assert p.position_m == pytest.approx((0.0, 1.6 - p.standoff_m, 2.0))  # straight above
    right = rot_y(p.pan_deg) @ [1, 0, 0]
    assert abs(np.dot(right, [math.cos(math.radians(psi)), 0, math.sin(math.radians(psi))])) == pytest.approx(1.0)


def test_defect_rotated_in_its_plane():
    pts, nrm = on_plane(rect(0.6, 0.2, angle_deg=30.0), np.eye(3), [0.0, 0.0, 2.0])
    d = estimate(pts, nrm)
    assert (d.width_m, d.height_m, d.theta_z_deg) == pytest.approx((0.6, 0.2, 30.0))
    p = d.pose
    w_frame = max(0.6 * math.cos(math.radians(30)), 0.2 * 0.5)  # 0.5196
    h_frame = max(0.6 * 0.5, 0.2 * math.cos(math.radians(30)))  # 0.3
    assert (p.frame_width_m, p.frame_height_m) == pytest.approx((w_frame, h_frame))
    assert p.aspect_indicator == pytest.approx(w_frame / (h_frame * 16 / 9))  # 0.974: height-limited
    assert p.standoff_m == pytest.approx(1.5 * (h_frame / 2) / TAN_V)
    assert p.pan_deg == 0.0  # a wall: the in-plane angle does not turn the drone


def test_aspect_ratio_switch_between_width_and_height_limited():
    wide = framing(0.8, 0.2, 0.0, FREE)  # Omega = 0.8 / (0.2 * 1.778) = 2.25
    assert wide[2] == pytest.approx(2.25) and wide[3] == pytest.approx(1.5 * 0.4 / TAN_H)
    tall = framing(0.3, 0.3, 0.0, FREE)  # Omega = 0.5625
    assert tall[2] == pytest.approx(0.5625) and tall[3] == pytest.approx(1.5 * 0.15 / TAN_V)
    edge = framing(16 / 9, 1.0, 0.0, FREE)  # Omega = 1 exactly: width-limited
    assert edge[2] == pytest.approx(1.0) and edge[3] == pytest.approx(1.5 * (8 / 9) / TAN_H)


def test_ground_sampling_distance():
    cam = CameraModel()
    assert gsd_mm_per_px(2.0, cam) == pytest.approx(1000 * 2 * 2.0 * TAN_H / 4000)  # 0.700 mm/px
    assert max_gsd_standoff_m(cam) == pytest.approx(1.0 * 4000 / (2000 * TAN_H))  # 2.856 m
    assert gsd_mm_per_px(max_gsd_standoff_m(cam), cam) == pytest.approx(1.0)


def test_standoff_limits_and_which_one_bound():
    cam = CameraModel()  # min 1.5 m, max 12 m, max GSD 1 mm/px -> 2.856 m
    assert bound_standoff(2.0, cam) == (2.0, None)
    assert bound_standoff(0.5, cam) == (1.5, "min_standoff")
    assert bound_standoff(5.0, cam) == pytest.approx((max_gsd_standoff_m(cam), "max_gsd"))
    tight = CameraModel(max_standoff_m=2.5)
    assert bound_standoff(5.0, tight) == (2.5, "max_standoff")
    clash = CameraModel(min_standoff_m=3.0, max_standoff_m=12.0)  # min above the GSD bound: safety wins
    assert bound_standoff(5.0, clash) == (3.0, "min_standoff")
    # and in a planned pose the position uses the bounded distance
    pose = plan_camera_pose((0.0, 0.0, 4.0), 0.0, 0.0, 0.0, 0.4, 0.3, cam)
    assert pose.standoff_limited_by == "min_standoff" and pose.standoff_m == 1.5
    assert pose.standoff_unbounded_m == pytest.approx(1.5 * 0.15 / TAN_V)
    assert pose.position_m == pytest.approx((0.0, 0.0, 2.5))
    assert pose.gsd_mm_per_px == pytest.approx(gsd_mm_per_px(1.5, cam))


def test_collinear_and_too_few_points_have_no_area_and_no_estimate():
    line = np.array([[x, 0.0, 2.0] for x in np.linspace(-0.3, 0.3, 9)])
    nrm = np.tile([0.0, 0.0, -1.0], (9, 1))
    assert estimate(line, nrm) is None
    assert hull_2d(line[:, :2]) == (0.0, None)
    assert estimate(line[:2], nrm[:2]) is None
    assert estimate(np.zeros((0, 3)), np.zeros((0, 3))) is None
    tri = np.array([[0.0, 0.0, 2.0], [0.3, 0.0, 2.0], [0.0, 0.2, 2.0]])
    assert estimate(tri, nrm[:3]).area_m2 == pytest.approx(0.03)  # three is enough
    same = np.tile([0.1, 0.1, 2.0], (5, 1))
    assert estimate(same, nrm[:5]) is None


unit_normals = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: 1e-3 < math.sqrt(sum(x * x for x in v)))


@settings(max_examples=200, deadline=None)
@given(unit_normals)
def test_euler_identity_ry_rx_z_is_minus_n(v):
    theta_x, theta_y, n = plane_angles(v)
    assert np.linalg.norm(n) == pytest.approx(1.0)
    assert plane_rotation(theta_x, theta_y) @ [0.0, 0.0, 1.0] == pytest.approx(-np.array(n), abs=1e-9)


def test_euler_identity_at_the_poles():
    for n in ([0.0, 1.0, 0.0], [0.0, -1.0, 0.0]):
        theta_x, theta_y, _ = plane_angles(n)
        assert theta_y == 0.0 and abs(theta_x) == 90.0
        assert plane_rotation(theta_x, theta_y) @ [0, 0, 1] == pytest.approx(-np.array(n))


def _angle_diff(a, b, period):
    d = (a - b) % period
    return min(d, period - d)


@settings(max_examples=60, deadline=None)
@given(
    tilt=st.one_of(st.floats(-70, 70), st.floats(82, 89), st.floats(-89, -82), st.sampled_from([90.0, -90.0])),
    pan=st.floats(-180, 180), psi=st.floats(-90, 90), w=st.floats(0.1, 2.0), aspect=st.floats(0.1, 0.9),
    alpha=st.floats(-180, 180), shift=st.tuples(st.floats(-20, 20), st.floats(-5, 5), st.floats(-20, 20)),
)
def test_turning_the_scene_about_gravity_turns_the_pose_with_it(tilt, pan, psi, w, aspect, alpha, shift):
    assume(abs(abs(psi) - 90) > 0.5 and abs(psi) > 0.5)  # keep the axis fold away from its seam
    r = rot_y(pan) @ rot_x(tilt)
    pts, nrm = on_plane(rect(w, w * aspect, step=w / 8, angle_deg=psi), r, [0.3, -0.4, 3.0])
    before = estimate(pts, nrm)
    turn = rot_y(alpha)
    after = estimate(pts @ turn.T + shift, nrm @ turn.T)
    assert after.pose.position_m == pytest.approx(turn @ before.pose.position_m + shift, abs=1e-6)
    assert after.pose.tilt_deg == pytest.approx(before.pose.tilt_deg, abs=1e-6)
    # pan turns by alpha: modulo 360 on walls; on ceilings/floors the drone frames a line, so 180
    period = 180.0 if before.surface != "wall" else 360.0
    assert _angle_diff(after.pose.pan_deg, before.pose.pan_deg + alpha, period) < 1e-6
    assert after.area_m2 == pytest.approx(before.area_m2, rel=1e-6)
    assert after.pose.standoff_m == pytest.approx(before.pose.standoff_m, rel=1e-6)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 40), tilt=st.floats(-89, 89), pan=st.floats(-180, 180))
def test_cvx_by_monotone_chain_equals_the_qhull_area(seed, n, tilt, pan):
    from pipeline.defect import cvx_area, hull_area

    rng = np.random.default_rng(seed)
    local = rng.uniform(-0.5, 0.5, (n, 2)) * [1.0, rng.uniform(0.0, 1.0)]
    pts, nrm = on_plane(local, rot_y(pan) @ rot_x(tilt), [0.0, 0.0, 3.0])
    pts = pts + rng.normal(0.0, 1e-3, pts.shape) * [0, 0, 1]  # off-plane depth noise
    fast = cvx_area([tuple(p) for p in pts.tolist()], tuple(nrm.sum(axis=0).tolist()))
    assert fast == pytest.approx(hull_area(pts, nrm), rel=1e-9, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 60), spread_deg=st.sampled_from([0.0, 0.2, 3.0, 20.0]))
def test_incremental_cvx_tracks_the_full_recomputation(seed, n, spread_deg):
    from pipeline.defect import HullAreaTracker, cvx_area

    rng = np.random.default_rng(seed)
    base = rot_y(rng.uniform(-180, 180)) @ rot_x(rng.uniform(-60, 60))
    tracker = HullAreaTracker()
    centres, normals = [], []
    for _ in range(n):
        c = tuple((base @ [*rng.uniform(-0.3, 0.3, 2), rng.normal(0, 0.002)] + [0, 0, 2]).tolist())
        tilt = rot_x(rng.normal(0, spread_deg)) @ rot_y(rng.normal(0, spread_deg))
        nn = tuple((-(base @ tilt @ [0, 0, 1.0])).tolist())
        centres.append(c)
        normals.append(nn)
        got = tracker.add(c, nn)
        want = cvx_area(centres, tuple(np.sum(normals, axis=0).tolist()))
        # planes within 0.1 deg: areas within ~tan(angle to the points' plane) x 0.1 deg
        assert got == pytest.approx(want, rel=2e-3, abs=1e-12)


def test_hull_tracker_distance_outside_and_extent_by_hand():
    from pipeline.defect import HullAreaTracker

    tracker = HullAreaTracker()
    assert tracker.distance_outside((0.0, 0.0, 2.0)) == math.inf and tracker.extent() == 0.0
    for p in [(-0.2, -0.15, 2.0), (0.2, -0.15, 2.0), (0.2, 0.15, 2.0), (-0.2, 0.15, 2.0)]:
        tracker.add(p, (0.0, 0.0, -1.0))
    assert tracker.extent() == pytest.approx(0.4)
    assert tracker.distance_outside((0.0, 0.1, 2.0)) == 0.0
    assert tracker.distance_outside((0.3, 0.0, 2.0)) == pytest.approx(0.1)
    assert tracker.distance_outside((0.23, 0.19, 2.0)) == pytest.approx(0.05)  # off a corner: 3-4-5
