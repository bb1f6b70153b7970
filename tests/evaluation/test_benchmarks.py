"""Each benchmark script runs in its tiny mode (``--quick``) and records a results line.

The ones that start a bridge, a fake PX4 and fly a drone take longer than a smoke test should:
they are ``soak`` (run them with ``-m soak``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _run(script: str, tmp_path: Path, *args: str, timeout_s: float = 120.0) -> tuple[str, list[dict]]:
    results = tmp_path / "results.jsonl"
    env = {**os.environ, "GAZE_INSPECT_BENCH_RESULTS": str(results)}
    proc = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True, text=True, env=env,
                          timeout=timeout_s)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = [json.loads(line) for line in results.read_text().splitlines()] if results.exists() else []
    return proc.stdout, lines


def _check_record(lines: list[dict], name: str) -> dict:
    assert [r["benchmark"] for r in lines] == [name]
    rec = lines[0]
    assert rec["quick"] is True and rec["machine"]["cores"] and rec["date"]
    return rec["figures"]


def test_memory_quick(tmp_path):
    out, lines = _run("memory_rss.py", tmp_path, "--quick", timeout_s=300.0)  # two sessions, each in its own process
    assert [r["benchmark"] for r in lines] == ["memory_rss", "memory_rss"] and all(r["quick"] for r in lines)
    by_kind = {r["figures"]["session"]: r["figures"] for r in lines}
    repeat, distinct = by_kind["repeat"], by_kind["distinct"]
    assert repeat["samples"] == distinct["samples"] == 120_000 and "RSS growth" in out and "target <= 10" in out
    # the same gaze, moved 20 m at each repetition: the same estimates, none of them merged,
    # where on the one wall every repetition's look is a repeat look
    assert distinct["defect_updates"] == 0
    assert distinct["defects"] == repeat["defects"] + repeat["defect_updates"]
    assert distinct["defects"] >= distinct["repetitions"] - 1  # each whole repetition finds its defect
    assert repeat["defect_updates"] >= repeat["repetitions"] - 2


def test_idt_vs_pymovements_quick(tmp_path):
    pytest.importorskip("pymovements")
    out, lines = _run("idt_vs_pymovements.py", tmp_path, "--quick", timeout_s=300.0)  # exits 1 below its agreement bound
    f = _check_record(lines, "idt_vs_pymovements")
    bound = float(lines[0]["targets"]["onsets_matched_of_ours_pct"].removeprefix(">="))
    assert bound >= 90.0 and "x range + y range" in out and "sphere" in out
    for prefix in ("", "rec10s_"):
        assert f[prefix + "onsets_matched_of_ours_pct"] >= bound and f[prefix + "onsets_matched_of_theirs_pct"] >= bound
    # speeds are per processed sample: ours gets the valid ones only
    assert f["valid_samples"] < f["samples"]
    # 10 s recordings: each of the cuts can split a fixation in two or drop one, no more
    cuts = f["rec10s_recordings"] - 1
    assert abs(f["rec10s_ours_fixations"] - f["ours_fixations"]) <= cuts
    assert abs(f["rec10s_pymovements_fixations"] - f["pymovements_fixations"]) <= cuts
    # a looser pymovements threshold merges windows: never more fixations than at the same number
    assert f["pymovements_2x_fixations"] <= f["pymovements_fixations"]


@pytest.mark.soak
@pytest.mark.parametrize(
    ("script", "name"),
    [("latency_loopback.py", "latency_loopback"), ("setpoint_timing.py", "setpoint_timing"), ("scale.py", "scale")],
)
def test_loopback_benchmarks_quick(tmp_path, script, name):
    out, lines = _run(script, tmp_path, "--quick", timeout_s=300.0)
    figures = _check_record(lines, name)
    assert figures and "target" in out and ("met" in out or "missed" in out)
    if name == "scale":  # --quick: 1 and 10 headsets for 2 s at 60 Hz, as one session and as one session each
        for n in (1, 10):
            for prefix in (f"h{n}_", f"h{n}_separate_"):
                assert figures[prefix + "samples_put"] == n * 120
                # an attention event at least every 0.1 s of stream time (19 ticks in 2 s a
                # headset), less a few still in flight when the monitor closes
                assert figures[prefix + "attention_events"] >= n * 15


@pytest.mark.soak
def test_run_all_quick(tmp_path):
    out, lines = _run("run_all.py", tmp_path, "--quick", timeout_s=900.0)
    assert "failed" not in out and len(lines) >= 6


def test_recording_foxglove_quick(tmp_path):
    out, lines = _run("recording_foxglove.py", tmp_path, "--quick")
    figures = _check_record(lines, "recording_foxglove")
    assert figures["both_batch4_payloads_per_cpu_s"] > 0 and "target >=" in out
