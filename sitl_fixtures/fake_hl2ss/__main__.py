"""``python -m sitl_fixtures.fake_hl2ss``: run the fake hl2ss headset until interrupted.

Prints one JSON line with its ports, then serves; the benchmark runs it in its own process so
the relay's CPU figures are the relay's alone.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from sitl_fixtures.fake_hl2ss.server import FakeHl2ss, FakeHl2ssConfig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_fixtures.fake_hl2ss", description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--speed", type=float, default=1.0, help="x real time (default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--triangles", type=int, default=None, help="aim for about this many mesh triangles")
    ap.add_argument("--open-loop", action="store_true", help="the inspector does not watch the MR drone")
    ap.add_argument("--endless", action="store_true", help="search the whole region (do not stop once the defects are found)")
    ap.add_argument("--touch-every-s", type=float, default=0.0, help="re-mesh --touch-count surfaces this often (mesh updates)")
    ap.add_argument("--touch-count", type=int, default=4)
    ap.add_argument("--fps", type=int, default=90, choices=[30, 60, 90], help="plan the inspector's stream at this rate up front (default 90)")
    ap.add_argument("--port", action="append", default=[], metavar="NAME=PORT", help="eet/sm/vi/umq port (default: free ports)")
    args = ap.parse_args(argv)
    ports = {"eet": 0, "sm": 0, "vi": 0, "umq": 0}
    for item in args.port:
        name, _, value = item.partition("=")
        ports[name] = int(value)
    config = FakeHl2ssConfig(host=args.host, ports=ports, speed=args.speed, seed=args.seed, triangles=args.triangles,
                             feedback=not args.open_loop, stop_when_found=not args.endless)  # fmt: skip
    server = FakeHl2ss(config).prepare(args.fps).start()
    print(json.dumps({"ports": server.ports, "triangles": server.triangle_count, "surfaces": len(server.surfaces)}), flush=True)
    stop = threading.Event()
    try:
        while not stop.wait(args.touch_every_s or 1.0):
            if args.touch_every_s:
                server.touch_surfaces(args.touch_count)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
