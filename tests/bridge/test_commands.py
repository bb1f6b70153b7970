"""The bridge's commands as subprocesses: `demo` (the CI smoke test), `run` (clean exit on
SIGTERM, loud failures), `headset-sim` and `monitor` against each other."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from .conftest import free_port

CLI = [sys.executable, "-m", "bridge.cli"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def test_demo_runs_and_every_defect_is_photographed(tmp_path):
    """The README's first command, at its own speed and seed (only --out added)."""
    done = subprocess.run(
        [*CLI, "demo", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=240, env=ENV,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    out = done.stdout
    assert "demo OK: every defect was photographed" in out
    assert "defects present 3, found 3, photographed 3" in out
    for stage in ("attention INSPECTING", "DEFECT #", "accepted: queued", "TAKEOFF", "CAPTURE "):
        assert stage in out, stage
    assert (tmp_path / "session.jsonl").stat().st_size > 0
    assert (tmp_path / "journal.sqlite3").exists()


def test_run_stops_cleanly_on_sigterm(tmp_path):
    port = free_port()
    config = tmp_path / "bridge.toml"
    config.write_text(f'[zenoh]\nlisten = ["tcp/127.0.0.1:{port}"]\n')
    proc = subprocess.Popen([*CLI, "run", "--config", str(config), "--log-format", "json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)  # fmt: skip
    try:
        deadline = time.monotonic() + 20
        lines = []
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            lines.append(line)
            if "bridge running" in line:
                break
        assert any("bridge running" in line for line in lines), lines
        assert json.loads(lines[-1])["level"] == "info"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
        rest = proc.stderr.read()
        assert "bridge stopped" in rest
    finally:
        proc.kill()


def test_run_fails_loudly_on_a_dead_endpoint_and_a_bad_config(tmp_path):
    dead = tmp_path / "dead.toml"
    dead.write_text(f'[zenoh]\nconnect = ["tcp/127.0.0.1:{free_port()}"]\nconnect_timeout_s = 0.5\n')
    done = subprocess.run([*CLI, "run", "--config", str(dead)], capture_output=True, text=True, timeout=60, env=ENV)
    assert done.returncode == 1 and "cannot open the Zenoh session" in done.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[zenoh]\nmodee = 'peer'\n")
    done = subprocess.run([*CLI, "run", "--config", str(bad)], capture_output=True, text=True, timeout=60, env=ENV)
    assert done.returncode == 2 and "unknown key 'modee'" in done.stderr and str(bad) in done.stderr


def test_headset_sim_drives_a_separate_bridge_watched_by_monitor(tmp_path):
    port = free_port()
    config = tmp_path / "bridge.toml"
    config.write_text(f'[zenoh]\nlisten = ["tcp/127.0.0.1:{port}"]\n[runtime]\nmax_samples_per_s = 5000\nburst_samples = 5000\n')
    bridge = subprocess.Popen([*CLI, "run", "--config", str(config)], stderr=subprocess.PIPE, text=True, env=ENV)
    monitor = None
    try:
        while "bridge running" not in bridge.stderr.readline():
            assert bridge.poll() is None
        endpoint = f"tcp/127.0.0.1:{port}"
        monitor = subprocess.Popen([*CLI, "monitor", "--connect", endpoint], stdout=subprocess.PIPE, text=True, env=ENV)
        time.sleep(1.0)
        session = tmp_path / "session.jsonl"
        sim = subprocess.run(
            [*CLI, "headset-sim", "--connect", endpoint, "--id", "hl2-7", "--seed", "1", "--speed", "30",
             "--open-loop", "--save", str(session)],
            capture_output=True, text=True, timeout=60, env=ENV,
        )  # fmt: skip
        assert sim.returncode == 0, sim.stderr
        time.sleep(1.0)
        monitor.send_signal(signal.SIGINT)
        out, _ = monitor.communicate(timeout=20)
        assert monitor.returncode == 0
        assert "[hl2-7] attention INSPECTING" in out and "[hl2-7] DEFECT #0" in out, out[-2000:]
        assert "[hl2-7] MR drone placed" in out
        lines = session.read_text().splitlines()
        assert len(lines) > 1000 and json.loads(lines[0])["v"] == 1
    finally:
        for p in (monitor, bridge):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(20)
    assert bridge.returncode == 0
