"""FR, MFD, MSL over the trailing window and the Table I levels (SPEC section 5)."""

from __future__ import annotations

import math

import pytest

from pipeline.attention import AttentionTracker, OpenCandidate, classify, saccade_angle_deg
from pipeline.config import PAPER, AttentionConfig, PipelineConfig
from pipeline.types import Fixation

DT = 1 / 60


def fix(i, start, duration, centre):
    return Fixation(i, centre, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), start, start + duration - DT, duration, 10)


def hand_built():
    tr = AttentionTracker(PAPER)  # Table I in metres
    tr.add(fix(0, 1.0, 1.0, (5.0, 5.0, 5.0)))  # E: long gone at t = 10
    tr.add(fix(1, 4.0, 2.0, (0.0, 0.0, 1.0)))  # A: [4, 6], 1 s inside [5, 10]
    tr.add(fix(2, 6.5, 0.5, (0.0, 0.0, 2.0)))  # B: 1.0 m from A
    tr.add(fix(3, 8.0, 1.0, (0.3, 0.4, 2.0)))  # C: 0.5 m from B
    tr.add(fix(4, 9.5, 0.3, (0.3, 0.4, 2.12)))  # D: 0.12 m from C
    return tr


def test_metrics_on_a_hand_built_fixation_list():
    m, level = hand_built().compute(10.0, None)
    assert m.fixation_count == 4
    assert m.fixation_rate == pytest.approx((1.0 + 0.5 + 1.0 + 0.3) / 5.0)  # 0.56
    assert m.mean_fixation_duration_s == pytest.approx((2.0 + 0.5 + 1.0 + 0.3) / 4)  # 0.95
    assert m.mean_saccade_length_m == pytest.approx((1.0 + 0.5 + 0.12) / 3)  # 0.54: A-B counts, E-A not
    assert level == "scanning"  # FR >= 0.5 but MSL > 0.5 m


def test_an_open_candidate_counts_as_a_fixation_so_far():
    oc = OpenCandidate(9.85, 0.15, (0.3, 0.4, 2.17), (0.0, 0.0, 0.0))
    m, level = hand_built().compute(10.0, oc)
    assert m.fixation_count == 5
    assert m.fixation_rate == pytest.approx((2.8 + 0.15) / 5.0)
    assert m.mean_fixation_duration_s == pytest.approx((3.8 + 0.15) / 5)
    assert m.mean_saccade_length_m == pytest.approx((1.62 + 0.05) / 4)
    assert level == "focusing"


def test_window_slides_and_empties():
    tr = hand_built()
    m, _ = tr.compute(20.0, None)
    assert (m.fixation_count, m.fixation_rate, m.mean_fixation_duration_s, m.mean_saccade_length_m) == (0, 0.0, 0.0, 0.0)


def test_one_long_stare_is_inspecting_not_scanning():
    tr = AttentionTracker()
    m, level = tr.compute(5.0, OpenCandidate(0.0, 5.0 + DT, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0)))
    assert m.fixation_rate == 1.0 and m.mean_saccade_length_m == 0.0 and m.mean_fixation_duration_s > 5
    assert level == "inspecting"


def test_table_one_thresholds():
    cfg = PAPER.attention
    assert classify(cfg, 0.95, 0.35, 0.10, 0.0) == "inspecting"
    assert classify(cfg, 0.95, 0.25, 0.10, 0.0) == "focusing"  # MFD too short
    assert classify(cfg, 0.89, 0.35, 0.10, 0.0) == "focusing"
    assert classify(cfg, 0.95, 0.35, 0.16, 0.0) == "focusing"
    assert classify(cfg, 0.50, 0.10, 0.50, 0.0) == "focusing"
    assert classify(cfg, 0.49, 0.10, 0.10, 0.0) == "scanning"
    assert classify(cfg, 0.60, 0.10, 0.51, 0.0) == "scanning"


def test_angular_msl():
    assert saccade_angle_deg((0.0, 0.0, 1.0), (0.1, 0.0, 1.0), (0.0, 0.0, 0.0)) == pytest.approx(math.degrees(math.atan(0.1)))
    cfg = AttentionConfig(msl_unit="deg", inspecting_max_msl_deg=5.0)  # a threshold the hand-made case straddles
    assert classify(cfg, 0.95, 0.35, 9.0, 5.0) == "inspecting"  # metres ignored
    assert classify(cfg, 0.95, 0.35, 0.0, 6.0) == "focusing"
    tr = AttentionTracker(PipelineConfig(attention=cfg))
    tr.add(fix(0, 0.0, 2.0, (0.0, 0.0, 1.0)))
    tr.add(fix(1, 2.0, 3.0, (0.1, 0.0, 1.0)))
    m, level = tr.compute(5.0, None)
    assert m.mean_saccade_angle_deg == pytest.approx(5.7106, abs=1e-3)
    assert m.mean_saccade_length_m == pytest.approx(0.1)
    assert level == "focusing"  # 5.71 deg > 5.0 deg


def _trace(tr, t0, n, duration, step_m, gap):
    """``n`` fixations of ``duration`` 2 m ahead, ``step_m`` apart, ``gap`` s between them."""
    t = t0
    for i in range(n):
        tr.add(fix(i, t, duration, (step_m * i, 0.0, 2.0)))
        t += duration + gap
    return t


def test_once_inspecting_the_level_stays_until_the_looser_exit_limits():
    """Hysteresis: FR 0.85 holds inspecting once reached, but does not reach it from below."""
    tr = AttentionTracker(PAPER)
    t = _trace(tr, 0.0, 12, 0.45, 0.05, 0.01)  # FR ~0.98: inspecting
    assert tr.compute(t, None)[1] == "inspecting"
    t = _trace(tr, t, 14, 0.34, 0.05, 0.06)  # FR 0.85, MFD 0.34 s, MSL 0.05 m
    m, level = tr.compute(t, None)
    assert 0.8 <= m.fixation_rate < 0.9 and level == "inspecting"
    fresh = AttentionTracker(PAPER)
    t = _trace(fresh, 0.0, 16, 0.34, 0.05, 0.06)
    m, level = fresh.compute(t, None)
    assert 0.8 <= m.fixation_rate < 0.9 and level == "focusing"
    t = _trace(tr, t + 100.0, 12, 0.45, 0.05, 0.01)  # inspecting again, then saccades 0.2 m long
    assert tr.compute(t, None)[1] == "inspecting"
    t = _trace(tr, t, 14, 0.45, 0.2, 0.01)
    assert tr.compute(t, None)[1] == "focusing"  # MSL 0.2 m > 1.2 x 0.15 m


def test_restart_keeps_only_the_latest_fixation():
    """A new look: FR, MFD and MSL from the last fixation alone, the level back to scanning."""
    tr = AttentionTracker()
    t = 0.0
    for i in range(14):  # a steady trace: inspecting
        tr.add(fix(i, t, 0.35, (0.05 * (i % 2), 0.0, 2.0)))
        t += 0.35
    _, level = tr.compute(t, None)
    assert level == "inspecting"
    tr.restart()
    m, level = tr.compute(t, None)
    assert level == "scanning" and m.fixation_count == 1
    assert m.fixation_rate == pytest.approx(0.35 / 5.0) and m.mean_fixation_duration_s == pytest.approx(0.35)
    assert m.mean_saccade_length_m == 0.0
    tr.add(fix(14, t, 0.35, (0.0, 0.0, 2.0)))
    m, _ = tr.compute(t + 0.35, None)
    assert m.fixation_count == 2 and m.mean_saccade_length_m == pytest.approx(0.05)  # the saccade into it counts
