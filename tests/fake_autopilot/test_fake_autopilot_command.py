"""``gaze-inspect fake-autopilot`` starts, answers a heartbeat and exits cleanly on SIGTERM."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys

from sitl_fixtures.fake_px4.client import M, MavClient


def test_fake_autopilot_command_answers_and_stops_on_sigterm():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "bridge.cli", "fake-autopilot", "--listen", f"udp://127.0.0.1:{port}", "--camera", "mavlink"],
        stderr=subprocess.PIPE,
        text=True,
    )
    client = None
    try:
        client = MavClient(f"udpout:127.0.0.1:{port}")
        hb = client.wait_message("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout_s=15)
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    finally:
        if client is not None:
            client.close()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "MAV_CMD_COMPONENT_ARM_DISARM" in err and "MAV_RESULT_ACCEPTED" in err


def test_fake_autopilot_bad_home_is_one_line_and_exit_2():
    """Issue 13: ``--home 1,2`` was a traceback."""
    for home in ("1,2", "91,0,0", "a,b,c", "0,0,nan"):
        proc = subprocess.run([sys.executable, "-m", "bridge.cli", "fake-autopilot", "--home", home],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "--home" in proc.stderr and "Traceback" not in proc.stderr
