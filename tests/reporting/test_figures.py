"""The report's figures: geometry with hand-computed answers (the camera footprint on the surface,
the hull's extent along the image axes), invariance under a rigid yaw, and what each figure must
show (labels clear of the curves, thresholds in view, every legend entry drawn, the keep-out at
its radius, collection windows, time). The rendered figures were also checked by eye."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from bridge.reporting import load_session
from bridge.reporting.figures import (
    attention_timeline,
    defect_figure,
    flight_figure,
    footprint_h,
    image_extent_m,
)
from pipeline.frames import rot_y

from .helpers import hand_defect

HFOV, VFOV = 70.0, 43.3


def _square(side_m: float, angle_deg: float, centre=(0.0, 0.0, 2.0)) -> np.ndarray:
    """A square of ``side_m`` in the plane z = centre z, turned by ``angle_deg``."""
    a = math.radians(angle_deg)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side_m / 2
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    xy = corners @ rot.T
    return np.column_stack([xy[:, 0] + centre[0], xy[:, 1] + centre[1], np.full(4, centre[2])])


def test_footprint_head_on_is_the_field_at_the_standoff():
    d = hand_defect(_square(0.3, 0.0))
    foot = footprint_h(d, HFOV, VFOV)
    # 1.5 m away: half-widths 1.5 tan(35 deg) = 1.0503 m and 1.5 tan(21.65 deg) = 0.5955 m
    assert foot[:, 2] == pytest.approx([2.0] * 4)
    assert sorted(set(np.round(np.abs(foot[:, 0]), 4))) == [pytest.approx(1.0503, abs=1e-4)]
    assert sorted(set(np.round(np.abs(foot[:, 1]), 4))) == [pytest.approx(0.5955, abs=1e-4)]


def test_oblique_footprint_lies_on_the_surface_and_is_wider_on_the_far_side():
    # camera 1.5 m from the centre, 30 deg to the left of the normal, turned to face it
    cam = (-1.5 * math.sin(math.radians(30)), 0.0, 2.0 - 1.5 * math.cos(math.radians(30)))
    d = hand_defect(_square(0.3, 0.0), camera_h=cam, pan_deg=30.0)
    foot = footprint_h(d, HFOV, VFOV)
    assert foot[:, 2] == pytest.approx([2.0] * 4)  # on the plane z = 2
    left = foot[foot[:, 0] < 0]
    right = foot[foot[:, 0] > 0]
    # the side farther from the camera (right) spans more height than the near side
    assert np.ptp(right[:, 1]) > np.ptp(left[:, 1])


def test_footprint_turns_with_the_scene():
    cam = (-0.5, -0.2, 0.7)
    d = hand_defect(_square(0.3, 10.0), camera_h=cam, pan_deg=-20.0, tilt_deg=5.0)
    yaw = 40.0
    r = rot_y(yaw)
    turned = hand_defect((_square(0.3, 10.0) @ r.T), centre_h=tuple(r @ [0.0, 0.0, 2.0]),
                         normal_h=tuple(r @ [0.0, 0.0, -1.0]), camera_h=tuple(r @ np.array(cam)), pan_deg=-20.0 + yaw,
                         tilt_deg=5.0)  # fmt: skip
    assert footprint_h(turned, HFOV, VFOV) == pytest.approx(footprint_h(d, HFOV, VFOV) @ r.T, abs=1e-9)


def test_hull_extent_along_the_image_axes():
    # a 0.3 m square turned 45 deg: its extent along the (unturned) image axes is its diagonal,
    # 0.3 sqrt(2) = 0.4243 m, where SPEC 8's W = max(w |cos 45|, h |sin 45|) = 0.2121 m
    d = hand_defect(_square(0.3, 45.0), theta_z_deg=45.0, frame_m=(0.2121, 0.2121))
    assert image_extent_m(d) == pytest.approx((0.3 * math.sqrt(2),) * 2)
    assert image_extent_m(hand_defect(_square(0.3, 0.0))) == pytest.approx((0.3, 0.3))


@pytest.fixture(scope="module")
def session(recorded_session):
    return load_session(recorded_session["path"])


def _drawn(fig) -> None:
    FigureCanvasAgg(fig).draw()


def _legend_entries_all_drawn(fig) -> None:
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            if isinstance(handle, Line2D):
                assert len(handle.get_xdata()) > 0, label  # a legend entry with nothing on the plot


def test_attention_figure(session):
    fig = attention_timeline(session)
    _drawn(fig)
    renderer = fig.canvas.get_renderer()
    axes = fig.axes[:3]
    for ax in axes:
        right = ax.get_window_extent(renderer).x1
        labels = [t for t in ax.texts if t.get_text().startswith(("focusing", "inspecting"))]
        assert labels
        for text in labels:  # beside the axes, not on the curve, and not cut off by the figure
            box = text.get_window_extent(renderer)
            assert box.x0 >= right and box.x1 <= fig.bbox.x1
        values = [line.get_ydata() for line in ax.get_lines() if len(line.get_xdata()) > 2]
        thresholds = [line.get_ydata()[0] for line in ax.get_lines() if len(line.get_xdata()) == 2]
        lo, hi = ax.get_ylim()
        assert all(lo < y < hi for y in thresholds) and max(np.nanmax(v) for v in values) < hi
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any(x.startswith("scanning") for x in legend) and any("collection" in x for x in legend)
    assert "visual angle" in axes[2].get_title(loc="left") or session.thresholds.msl_unit == "m"
    # one collection window a defect estimate, ending at its time
    assert session.collections
    assert {c.defect_id for c in session.collections} == {d.defect_id for d in session.defects}
    by_id = {d.defect_id: d for d in session.defects}
    for c in session.collections:
        assert c.t_start_s < c.t_end_s and c.t_end_s == pytest.approx(by_id[c.defect_id].t_s)


def test_defect_figure_shows_footprint_inspector_and_keepout(session):
    session.envelope = {"inspector_keepout_m": 2.0, "inspector_keepout_above_eyes_m": 1.0}
    try:
        d = session.defects[0]
        fig = defect_figure(session, d)
        _drawn(fig)
    finally:
        session.envelope = None
    _legend_entries_all_drawn(fig)
    titles = [ax.get_title() for ax in fig.axes]
    assert "(c) from above" in titles and "(d) from the side" in titles
    top = fig.axes[titles.index("(c) from above")]
    labels = top.get_legend_handles_labels()[1]
    assert {"camera footprint on the surface", "inspector (eyes)", "line of sight"} <= set(labels)
    circles = [p for p in top.patches if isinstance(p, Circle)]
    assert [c.radius for c in circles] == [2.0]
    # no 3D panel any more
    assert all(ax.name == "rectilinear" for ax in fig.axes)


def test_flight_figure_shows_inspector_keepout_envelope_and_time(session):
    envelope = {"inspector_keepout_m": 1.5, "inspector_keepout_above_eyes_m": 1.0, "min_height_m": 0.5,
                "max_height_m": 30.0, "box_north_m": [-50.0, 50.0], "box_east_m": [-50.0, 50.0]}  # fmt: skip
    eye = (0.5, 0.25, -1.6)
    saved = [(d.inspector_ned_m) for d in session.defects]
    session.envelope = envelope
    for d in session.defects:
        d.inspector_ned_m = eye
    try:
        fig = flight_figure(session)
        _drawn(fig)
    finally:
        session.envelope = None
        for d, e in zip(session.defects, saved):
            d.inspector_ned_m = e
    top = fig.axes[0]
    circles = [p for p in top.patches if isinstance(p, Circle)]
    assert len(circles) == 1 and circles[0].radius == 1.5 and circles[0].center == pytest.approx((eye[1], eye[0]))
    assert any("time since the first telemetry" in ax.get_ylabel() for ax in fig.axes)  # the colour bar
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("keep-out" in x for x in legend) and any("envelope" in x for x in legend)
    assert any(t.get_text().startswith("geofence") for t in top.texts)
