"""PipelineConfig.from_dict strictness and the wire payloads of each event type."""

from __future__ import annotations

import json

import pytest

from pipeline import DEFAULT, PAPER, PRESETS, AttentionEvent, FixationEvent, MrDroneEvent, PipelineConfig
from pipeline.types import AttentionMetrics, Fixation
from pipeline.wire import event_to_wire, stats_to_wire


def test_paper_preset_holds_the_papers_numbers():
    assert PAPER.fixation.diameter_deg == 2.86 and PAPER.fixation.min_samples == 8
    assert PAPER.attention.window_s == 5.0
    assert (PAPER.attention.inspecting_min_fr, PAPER.attention.inspecting_max_msl_m,
            PAPER.attention.inspecting_min_mfd_s) == (0.9, 0.15, 0.3)
    assert (PAPER.attention.focusing_min_fr, PAPER.attention.focusing_max_msl_m) == (0.5, 0.5)
    assert PAPER.camera.safety_factor == 1.5 and PAPER.sample_rate_hz == 60.0
    assert PAPER.attention.msl_unit == "m"


def test_default_compares_msl_as_visual_angle_and_presets_are_named():
    assert PipelineConfig() == DEFAULT and DEFAULT.attention.msl_unit == "deg"
    assert (DEFAULT.attention.inspecting_max_msl_deg, DEFAULT.attention.focusing_max_msl_deg) == (7.0, 18.4)
    assert DEFAULT == PAPER.__class__(attention=PAPER.attention.__class__(msl_unit="deg"))  # only the MSL form differs
    assert PRESETS == {"default": DEFAULT, "paper": PAPER, "ivt": PRESETS["ivt"]}  # ivt: tests/pipeline/test_fixations_ivt.py


def test_from_dict_preset_is_the_base_the_other_keys_override():
    assert PipelineConfig.from_dict({"preset": "paper"}) == PAPER
    cfg = PipelineConfig.from_dict({"preset": "paper", "attention": {"window_s": 4}, "collection": {"max_below_inspecting_s": 2}})
    assert cfg.attention.msl_unit == "m" and cfg.attention.window_s == 4.0  # the rest of the section from the preset
    assert cfg.collection.max_below_inspecting_s == 2.0
    with pytest.raises(ValueError, match="preset must be one of 'default', 'paper', 'ivt'"):
        PipelineConfig.from_dict({"preset": "papr"})


def test_from_dict_reads_nested_tables_and_round_trips():
    cfg = PipelineConfig.from_dict({"sample_rate_hz": 120, "fixation": {"max_gap_s": 0.2, "min_samples": 16},
                                    "attention": {"msl_unit": "deg"}, "camera": {"hfov_deg": 84}})
    assert cfg.sample_rate_hz == 120.0 and cfg.fixation.min_samples == 16 and cfg.fixation.max_gap_s == 0.2
    assert cfg.attention.msl_unit == "deg" and cfg.camera.hfov_deg == 84.0
    assert PipelineConfig.from_dict(cfg.to_dict()) == cfg
    assert PipelineConfig.from_dict({}) == DEFAULT


@pytest.mark.parametrize(
    "d, message",
    [
        ({"fixaton": {}}, r"\[pipeline\]: unknown key\(s\) fixaton; known: preset, sample_rate_hz, fixation"),
        ({"fixation": {"diametre_deg": 3}}, r"\[pipeline.fixation\]: unknown key\(s\) diametre_deg; known: diameter_deg"),
        ({"fixation": {"min_samples": 8.5}}, r"\[pipeline.fixation\]: min_samples = 8.5 is not an integer"),
        ({"attention": {"window_s": "5"}}, r"\[pipeline.attention\]: window_s = '5' is not a finite number"),
        ({"attention": {"window_s": float("nan")}}, r"window_s = nan is not a finite number"),
        ({"attention": {"msl_unit": "ft"}}, r"msl_unit = 'ft' is not one of 'm', 'deg'"),
        ({"attention": {"window_s": -1}}, "attention.window_s must be a positive"),
        ({"collection": {"max_below_inspecting_s": -0.5}}, "collection.max_below_inspecting_s must be a non-negative"),
        ({"camera": 3}, r"\[pipeline.camera\] must be a table"),
        ({"fixation": {"min_samples": True}}, "min_samples = True is not an integer"),
        ({"sample_rate_hz": "60"}, r"\[pipeline\]: sample_rate_hz = '60' is not a finite number"),
    ],
)
def test_from_dict_rejects_with_a_clear_message(d, message):
    with pytest.raises(ValueError, match=message):
        PipelineConfig.from_dict(d)


FIX = Fixation(3, (0.1, 0.2, 2.0), (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), 1.0, 1.2, 0.2 + 1 / 60, 13)


@pytest.mark.parametrize("frame, centre, normal", [
    ("unity", [0.1, -0.2, 2.0], [0.0, -0.0, -1.0]),
    ("openxr", [0.1, -0.2, -2.0], [0.0, -0.0, 1.0]),
    ("paper", [0.1, 0.2, 2.0], [0.0, 0.0, -1.0]),
])
def test_fixation_payload_in_each_frame(frame, centre, normal):
    w = event_to_wire(FixationEvent(FIX), frame)
    assert w["v"] == 1 and w["type"] == "fixation" and w["frame"] == frame and w["t"] == 1.2
    assert w["centre"] == centre and w["normal"] == normal
    assert w["sample_count"] == 13 and w["index"] == 3


def test_attention_and_mr_drone_payloads():
    m = AttentionMetrics(7.0, 0.95, 0.4, 0.1, 9, 3.0)
    w = event_to_wire(AttentionEvent("inspecting", "focusing", True, m), "unity")
    assert w == {"v": 1, "type": "attention", "t": 7.0, "frame": "unity", "level": "inspecting",
                 "previous_level": "focusing", "changed": True, "fr": 0.95, "mfd_s": 0.4, "msl_m": 0.1,
                 "msl_deg": 3.0, "fixation_count": 9}
    hidden = event_to_wire(MrDroneEvent(7.0, "hidden", None, None, None, None), "openxr")
    assert hidden["position"] is None and hidden["view_direction"] is None
    shown = event_to_wire(MrDroneEvent(7.0, "following", (0.0, -1.0, 2.0), 90.0, 0.0, None), "openxr")
    assert shown["position"] == [0.0, 1.0, -2.0]
    assert shown["pan_deg"] == 90.0  # angles keep their H meaning: from forward toward right
    assert shown["view_direction"] == pytest.approx([1.0, 0.0, 0.0])  # right, in openxr too
    json.dumps(shown, allow_nan=False)


def test_stats_payload():
    w = stats_to_wire({"samples": 3, "rejected": {"no_hit": 1}})
    assert w == {"v": 1, "type": "stats", "samples": 3, "rejected": {"no_hit": 1}}
