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
    out, lines = _run("memory_rss.py", tmp_path, "--quick")
    figures = _check_record(lines, "memory_rss")
    assert figures["samples"] == 120_000 and "RSS growth" in out and "target <= 10" in out


def test_idt_vs_pymovements_quick(tmp_path):
    pytest.importorskip("pymovements")
    out, lines = _run("idt_vs_pymovements.py", tmp_path, "--quick")
    figures = _check_record(lines, "idt_vs_pymovements")
    assert figures["ours_fixations"] > 0 and figures["pymovements_fixations"] > 0
    assert 0 <= figures["sample_label_agreement_pct"] <= 100 and "agreement" in out


@pytest.mark.soak
@pytest.mark.parametrize(
    ("script", "name"),
    [("latency_loopback.py", "latency_loopback"), ("setpoint_timing.py", "setpoint_timing"), ("scale.py", "scale")],
)
def test_loopback_benchmarks_quick(tmp_path, script, name):
    out, lines = _run(script, tmp_path, "--quick", timeout_s=300.0)
    figures = _check_record(lines, name)
    assert figures and "target" in out


@pytest.mark.soak
def test_run_all_quick(tmp_path):
    out, lines = _run("run_all.py", tmp_path, "--quick", timeout_s=900.0)
    assert "failed" not in out and len(lines) >= 6


def test_recording_foxglove_quick(tmp_path):
    out, lines = _run("recording_foxglove.py", tmp_path, "--quick")
    figures = _check_record(lines, "recording_foxglove")
    assert figures["both_batch4_payloads_per_cpu_s"] > 0 and "target >=" in out
