"""``gaze-inspect signing-setup --url URL KEYFILE``: give the autopilot the MAVLink 2 signing key."""

from __future__ import annotations

import argparse
import sys
import time

# MAVLink 2 signing timestamps count 10 microsecond units from 2015-01-01 00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "signing-setup",
        help="send the MAVLink 2 signing key of KEYFILE to the autopilot (SETUP_SIGNING)",
        description="Wait for the autopilot's heartbeat on --url, then send it SETUP_SIGNING with the "
        "32-byte key of KEYFILE (from `gaze-inspect keygen`) and the current signing timestamp, so "
        "that it signs and checks frames with the same key as the bridge (signing_key_file of its "
        "[[drones]] entry). No reply exists in MAVLink: see that it worked by running the bridge "
        "with require_signing = true. PX4 documents that it takes the key over USB only, so use a "
        "serial:// URL for PX4 hardware. Exit 1 when no heartbeat arrives, 2 for a bad key or URL.",
    )
    p.add_argument("keyfile", metavar="KEYFILE", help="the key file (64 hex digits or 32 raw bytes)")
    p.add_argument("--url", required=True, help="MAVLink URL of the autopilot, e.g. serial:///dev/ttyACM0:57600 or udpin://0.0.0.0:14540")
    p.add_argument("--target-system", type=int, default=1, metavar="N", help="autopilot system id (default: 1)")
    p.add_argument("--target-component", type=int, default=1, metavar="N", help="autopilot component id (default: 1)")
    p.add_argument("--system-id", type=int, default=245, metavar="N", help="our system id (default: 245, as the bridge)")
    p.add_argument("--timeout-s", type=float, default=10.0, metavar="S", help="wait this long for the heartbeat (default: 10)")
    p.add_argument("--repeat", type=int, default=3, metavar="N", help="send the message this many times, 0.2 s apart (default: 3; nothing acknowledges it)")
    p.set_defaults(run=run)


def signing_timestamp(now_unix_s: float) -> int:
    """The MAVLink 2 signing timestamp of ``now_unix_s``: 10 us units since 2015-01-01 UTC."""
    return int((now_unix_s - SIGNING_EPOCH_UNIX_S) * 100_000)


def run(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from bridge.security import key_fingerprint
    from missions.adapters import load_signing_key, pymavlink_endpoint

    def fail(code: int, message: str) -> int:
        print(f"gaze-inspect signing-setup: {message}", file=sys.stderr)
        return code

    try:
        key = load_signing_key(args.keyfile)
        endpoint = pymavlink_endpoint(args.url)
    except OSError as e:
        return fail(2, f"{args.keyfile}: {e.strerror or e}")
    except ValueError as e:
        return fail(2, str(e))
    try:
        conn = mavutil.mavlink_connection(endpoint.device, baud=endpoint.baud, source_system=args.system_id, source_component=191)
    except (OSError, ValueError) as e:
        return fail(2, f"cannot open {args.url}: {e}")
    try:
        if not _wait_heartbeat(conn, args.target_system, args.target_component, args.timeout_s):
            return fail(1, f"no heartbeat from system {args.target_system} component {args.target_component} on {args.url} within {args.timeout_s:g} s")
        for i in range(max(1, args.repeat)):
            if i:
                time.sleep(0.2)
            conn.mav.setup_signing_send(args.target_system, args.target_component, key, signing_timestamp(time.time()))
    finally:
        conn.close()
    print(f"sent SETUP_SIGNING (key fingerprint {key_fingerprint(key)}) to system {args.target_system} "
          f"component {args.target_component} on {args.url}")  # fmt: skip
    return 0


def _wait_heartbeat(conn, target_system: int, target_component: int, timeout_s: float) -> bool:
    """Send our heartbeat at 1 Hz (a udpout peer learns our address from it) until the target's arrives."""
    from pymavlink.dialects.v20 import common as mavlink

    deadline = time.monotonic() + timeout_s
    next_beat = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_beat:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_beat = time.monotonic() + 1.0
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if msg is not None and msg.get_srcSystem() == target_system and msg.get_srcComponent() == target_component:
            return True
    return False
