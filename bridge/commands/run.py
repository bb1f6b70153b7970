"""``gaze-inspect run --config FILE.toml``: the field runtime (real Zenoh network, real PX4)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run the bridge: Zenoh gaze in, pipeline per headset, missions to PX4 over MAVLink",
        description="Run the bridge with a TOML configuration (docs/config.md): join the Zenoh "
        "network, run one pipeline per headset, publish attention, fixations, MR-drone state and "
        "defects, hand confirmed targets to each drone's mission (PX4 over udp://, tcp:// or "
        "serial:// MAVLink URLs) and answer <prefix>/status. SIGINT or SIGTERM stops cleanly: "
        "each vehicle is left holding and its journal flushed; the exit status is then 0.",
    )
    p.add_argument("--config", metavar="FILE.toml", required=True, help="bridge configuration file")
    p.add_argument("--log-format", choices=["text", "json"], default="text", help="text (key=value) or JSON lines (default: text)")
    p.add_argument("--log-level", choices=["debug", "info", "warning", "error"], default="info", help="default: info")
    p.add_argument("--auto-confirm", action="store_true", help="confirm every placed target without the operator (tests, demos)")
    p.add_argument("--record", metavar="FILE.mcap", help="record every sample under the key prefix (gaze, events, missions, telemetry, captures) to an MCAP file")
    p.set_defaults(run=run)


class JsonLineFormatter(logging.Formatter):
    """One JSON object a record: time, level, logger, message (and the exception, if any)."""

    def format(self, record: logging.LogRecord) -> str:
        doc = {
            "t_unix": round(record.created, 6),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        if record.exc_info:
            doc["exc"] = self.formatException(record.exc_info)
        return json.dumps(doc)


def configure_logging(fmt: str = "text", level: str = "info", stream=None) -> None:
    """Root logging for a command: key=value text lines or JSON lines on stderr."""
    handler = logging.StreamHandler(stream or sys.stderr)
    if fmt == "json":
        handler.setFormatter(JsonLineFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s level=%(levelname)s logger=%(name)s %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from bridge.config import ConfigError, load_config
    from bridge.runtime import BridgeRuntime
    from bridge.transport import TransportError

    configure_logging(args.log_format, args.log_level)
    log = logging.getLogger("bridge.run")
    try:
        config = load_config(args.config)
    except ConfigError as e:
        log.error("config error: %s", e)
        return 2
    if args.auto_confirm:
        config = replace(config, confirmation="auto")

    stop = threading.Event()

    def on_signal(signum, _frame):
        log.info("signal=%s received; stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    runtime = BridgeRuntime(config)
    recorder = None
    started = time.monotonic()
    try:
        if args.record:
            from bridge.recording import record_runtime

            recorder = record_runtime(runtime, args.record)
        runtime.start()
        from bridge.hl2ss.relay import start_configured_relays  # headsets with source = "hl2ss"

        relays = start_configured_relays(config, runtime.transport)
    except TransportError as e:
        log.error("zenoh error: %s", e)
        return 1
    except Exception as e:  # noqa: BLE001 -- e.g. a serial port that does not exist
        log.error("start failed: %s", e)
        return 1
    try:
        while not stop.wait(1.0):
            pass
    finally:
        for relay in relays:
            relay.stop()
        runtime.stop()
        if recorder is not None:
            recorder.close()
    log.info("exit after uptime_s=%.1f", time.monotonic() - started)
    return 0
