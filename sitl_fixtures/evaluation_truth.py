"""The true camera pose of a scene's defect, computed without the code under test.

SPEC sections 7-8 applied to the ground truth directly: the view axis is the true inward normal,
the frame extents come from the true hull's principal axes (``Defect.width_m``, ``height_m``,
``axis_deg``, measured by ``sitl_fixtures.scenes`` from the outline's area moments) turned into
the camera's image axes, and the camera stands ``d`` out along the true normal from the true
hull's area centroid. Nothing here imports ``pipeline.camera`` or ``pipeline.defect``: a bug in
the planner or the estimator shows up as an error against this, instead of cancelling out.

The image axes are those of SPEC 7's projection: ``x`` is horizontal (the camera's right, the
view axis turned 90 deg about gravity), ``y`` completes the right-handed frame with the view
axis (image down); when the view axis is vertical (a ceiling or floor) SPEC 7 sets theta_y = 0,
so image ``x`` is H's ``x``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from pipeline.types import CameraModel
from sitl_fixtures.scenes import Defect, Surface, polygon_centroid

HORIZONTAL_MIN_TILT_DEG = 80.0  # SPEC 7.7: |theta_x| >= 80 deg is a ceiling or floor


@dataclass(frozen=True, slots=True)
class TruePose:
    """Where the camera should be for a defect, from its ground truth (frame H)."""

    position_m: tuple[float, float, float]
    pan_deg: float  # on a ceiling or floor defined modulo 180 deg
    tilt_deg: float
    standoff_m: float  # the pinhole standoff, with the camera's limits applied as configured
    frame_width_m: float  # W
    frame_height_m: float  # H
    centre_m: tuple[float, float, float]  # the true hull's area centroid


def _image_axes(view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(image x, image y) for a camera looking along unit ``view`` in H (y is gravity)."""
    horizontal = math.hypot(view[0], view[2])
    if horizontal < 1e-12:
        right = np.array([1.0, 0.0, 0.0])
    else:
        right = np.array([view[2], 0.0, -view[0]]) / horizontal
    return right, np.cross(view, right)


def true_pose(defect: Defect, surface: Surface, camera: CameraModel) -> TruePose:
    """The pose the paper's method should plan for ``defect`` (SPEC 8, pinhole standoff)."""
    n = defect.normal / np.linalg.norm(defect.normal)
    view = -n
    tilt = math.degrees(math.asin(max(-1.0, min(1.0, -view[1]))))  # positive up (toward -y)
    right, down = _image_axes(view)
    # the hull's major axis in the world, from its angle in the surface's (u, v) frame
    a = math.radians(defect.axis_deg)
    major = math.cos(a) * surface.u + math.sin(a) * surface.v
    horizontal = abs(tilt) >= HORIZONTAL_MIN_TILT_DEG
    if horizontal:
        # the drone turns so the photo's long side lies along the defect: frame w x h
        pan = math.degrees(math.atan2(-major[2], major[0]))
        frame_w, frame_h = defect.width_m, defect.height_m
    else:
        pan = math.degrees(math.atan2(view[0], view[2]))
        c, s = abs(float(major @ right)), abs(float(major @ down))
        frame_w = max(defect.width_m * c, defect.height_m * s)
        frame_h = max(defect.width_m * s, defect.height_m * c)
    aspect = camera.width_px / camera.height_px
    if frame_w >= frame_h * aspect:
        d = camera.safety_factor * frame_w / 2.0 / math.tan(math.radians(camera.hfov_deg) / 2.0)
    else:
        d = camera.safety_factor * frame_h / 2.0 / math.tan(math.radians(camera.vfov_deg) / 2.0)
    gsd_limit = camera.max_gsd_mm_per_px * camera.width_px / (2000.0 * math.tan(math.radians(camera.hfov_deg) / 2.0))
    d = max(min(d, camera.max_standoff_m, gsd_limit), camera.min_standoff_m)
    ab = defect.outline_local_m
    centre = surface.to_world(polygon_centroid(ab[ConvexHull(ab).vertices]))
    position = centre + d * n
    return TruePose(
        position_m=tuple(float(x) for x in position),  # type: ignore[arg-type]
        pan_deg=pan,
        tilt_deg=tilt,
        standoff_m=d,
        frame_width_m=frame_w,
        frame_height_m=frame_h,
        centre_m=tuple(float(x) for x in centre),  # type: ignore[arg-type]
    )
