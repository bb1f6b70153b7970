"""Target conversion: camera pose in H -> vehicle pose in NED (SPEC section 8)."""

from __future__ import annotations

import math

import pytest

from missions.registration import Registration
from missions.target import InspectionTarget, TargetUnreachable, body_to_ned, to_vehicle_target
from pipeline.types import CameraPose, DefectEstimate


def make_defect(defect_id=3, revision=1, position=(0.0, -2.0, 3.0), pan=30.0, tilt=-20.0):
    pose = CameraPose(
        position_m=position, pan_deg=pan, tilt_deg=tilt, standoff_m=2.5, standoff_unbounded_m=2.5,
        standoff_limited_by=None, gsd_mm_per_px=0.5, aspect_indicator=1.2, frame_width_m=0.6, frame_height_m=0.3,
    )
    return DefectEstimate(
        defect_id=defect_id, revision=revision, t_s=12.0, centre_m=(1.0, -1.0, 5.0), normal=(0.0, 0.0, -1.0),
        theta_x_deg=0.0, theta_y_deg=0.0, theta_z_deg=0.0, width_m=0.4, height_m=0.2, area_m2=0.06,
        surface="wall", hull_m=(), fixation_count=9, collection_time_s=3.0, end_reason="converged", pose=pose,
    )


def close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def test_from_defect_copies_pose_and_ids():
    t = InspectionTarget.from_defect("hl2-a", make_defect())
    assert t.target_id == "hl2-a/d3" and t.headset_id == "hl2-a" and t.defect_id == 3 and t.revision == 1
    assert t.camera_position_m == (0.0, -2.0, 3.0) and t.pan_deg == 30.0 and t.tilt_deg == -20.0
    assert t.defect_centre_m == (1.0, -1.0, 5.0) and t.surface_normal == (0.0, 0.0, -1.0)
    assert t.standoff_m == 2.5
    assert InspectionTarget.from_dict(t.to_dict()) == t


def test_conversion_hand_computed_with_yaw_90():
    t = InspectionTarget.from_defect("hl2-a", make_defect())
    vt = to_vehicle_target(t, Registration(90.0, (0.0, 0.0, 0.0)))
    assert vt.heading_deg == pytest.approx(120.0)
    assert vt.gimbal_pitch_deg == -20.0 and vt.gimbal_yaw_deg == 0.0
    # H (0, -2, 3): 3 m forward (north at yaw 0 -> east at yaw 90), 2 m up.
    assert close(vt.position_ned_m, (0.0, 3.0, -2.0))
    assert close(vt.camera_position_ned_m, vt.position_ned_m)
    assert close(vt.defect_centre_ned_m, (-1.0, 5.0, -1.0))
    assert close(vt.surface_normal_ned, (0.0, -1.0, 0.0))  # facing back toward the viewer = west


def test_inspector_position_goes_to_ned_with_the_target_and_round_trips():
    t = InspectionTarget.from_defect("hl2-a", make_defect(), inspector_position_m=(0.5, -1.6, 0.0))
    assert InspectionTarget.from_dict(t.to_dict()) == t
    legacy = {k: v for k, v in t.to_dict().items() if k != "inspector_position_m"}  # a journal row from before
    assert InspectionTarget.from_dict(legacy).inspector_position_m is None
    vt = to_vehicle_target(t, Registration(90.0, (1.0, 2.0, 0.0)))
    # H (0.5, -1.6, 0): 0.5 m right (south at yaw 90), 1.6 m up; then the translation.
    assert close(vt.inspector_ned_m, (1.0 - 0.5, 2.0, -1.6))
    assert to_vehicle_target(InspectionTarget.from_defect("hl2-a", make_defect()), Registration()).inspector_ned_m is None
    with pytest.raises(TargetUnreachable, match="not finite"):
        to_vehicle_target(InspectionTarget.from_defect("hl2-a", make_defect(), (math.nan, 0.0, 0.0)), Registration())


def test_camera_offset_moves_the_vehicle_not_the_camera():
    t = InspectionTarget.from_defect("hl2-a", make_defect())
    vt = to_vehicle_target(t, Registration(90.0), camera_offset_m=(0.1, 0.0, 0.05))
    # heading 120: forward 0.1 m is (cos 120, sin 120) * 0.1 in (north, east).
    assert close(vt.camera_position_ned_m, (0.0, 3.0, -2.0))
    expected = (0.0 - 0.1 * math.cos(math.radians(120)), 3.0 - 0.1 * math.sin(math.radians(120)), -2.05)
    assert close(vt.position_ned_m, expected)
    assert close(body_to_ned((0.0, 1.0, 0.0), 90.0), (-1.0, 0.0, 0.0), 1e-12)  # right of an east-facing body is south


def test_translation_and_heading_wrap():
    t = InspectionTarget.from_defect("h", make_defect(position=(1.0, 0.0, 0.0), pan=170.0, tilt=0.0))
    vt = to_vehicle_target(t, Registration(30.0, (5.0, 6.0, -1.0)))
    assert vt.heading_deg == pytest.approx(-160.0)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert close(vt.position_ned_m, (5.0 - s, 6.0 + c, -1.0))


@pytest.mark.parametrize("tilt", [40.0, -95.0])
def test_gimbal_limit_makes_target_unreachable(tilt):
    t = InspectionTarget.from_defect("h", make_defect(tilt=tilt))
    with pytest.raises(TargetUnreachable, match="outside the gimbal's range"):
        to_vehicle_target(t, Registration(), gimbal_pitch_range_deg=(-90.0, 30.0))


def test_ceiling_tilt_90_reachable_with_px4_range():
    t = InspectionTarget.from_defect("h", make_defect(tilt=90.0))
    assert to_vehicle_target(t, Registration()).gimbal_pitch_deg == 90.0


def test_alternative_viewpoints_go_with_the_target_and_round_trip_the_journal():
    from dataclasses import replace

    d = make_defect()
    side = replace(d.pose, position_m=(1.5, -2.0, 3.5), pan_deg=-15.0, incidence_deg=30.0, viewpoint="oblique",
                   viewpoint_reason="from the right")
    chosen = replace(d.pose, viewpoint_reason="clear")
    t = InspectionTarget.from_defect("hl2-a", replace(d, pose=chosen, alternatives=(side,)))
    assert t.viewpoint == "pinhole" and t.viewpoint_reason == "clear" and len(t.alternatives) == 1
    assert InspectionTarget.from_dict(t.to_dict()) == t
    first, second = t.candidates()
    assert first == t and second.camera_position_m == (1.5, -2.0, 3.5) and second.pan_deg == -15.0
    assert second.viewpoint == "oblique" and second.incidence_deg == 30.0 and second.defect_centre_m == t.defect_centre_m
    assert second.chosen.reason == "from the right"
