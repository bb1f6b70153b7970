"""Hostile input does not grow the bridge's memory: tracemalloc over many rounds of the corpus
(gaze and commands) through a running bridge, and a flood of new headset ids over Zenoh that
the ``max_headsets`` cap keeps from growing threads."""

from __future__ import annotations

import threading
import time
import tracemalloc

from bridge.config import RuntimeSettings
from bridge.keys import Keys

from .conftest import corpus, generated_gaze, listed, wait_for

K = Keys()
ROUNDS = 15
GROWTH_LIMIT_B = 1 << 20  # 1 MiB over all measured rounds (the first rounds fill caches)


def test_hostile_payloads_do_not_grow_memory(bridge):
    # Payload limit raised to 16 MiB so the generated megabyte cases reach the decoder.
    # The bridge's own limits raised (16 MiB payloads, no rate limit) so the generated megabyte
    # cases reach the decoder: offered directly, they do not pass Zenoh's 1 MiB message limit.
    runtime, _ = bridge(runtime=RuntimeSettings(max_samples_per_s=1e6, burst_samples=10**6, max_payload_bytes=16 << 20),
                        headsets=listed("hostile"))  # fmt: skip
    gaze = [p for _, p in corpus("gaze")] + [p for _, p in generated_gaze()]
    commands = [p for _, p in corpus("command")]
    worker = runtime._worker("hostile", time.monotonic())

    def one_round(r: int) -> None:
        now = time.monotonic()
        for p in gaze:
            worker.offer(p, now)
        for i, p in enumerate(commands):
            runtime.handle_command("hostile", p)
            runtime.handle_command("hostile", b'{"v":1,"id":"c%d-%d","command":"pause"}' % (r, i))
        wait_for(lambda: worker.status(time.monotonic())["queue_depth"] == 0)

    tracemalloc.start(1)
    try:
        for r in range(3):  # warm-up: caches, the command-id memory fills to its cap
            one_round(r)
        time.sleep(0.2)
        before = tracemalloc.get_traced_memory()[0]
        for r in range(3, 3 + ROUNDS):
            one_round(r)
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    payloads = ROUNDS * (len(gaze) + 2 * len(commands))
    print(f"\nhostile payloads measured={payloads} traced growth={after - before} B")
    assert after - before < GROWTH_LIMIT_B
    status = worker.status(time.monotonic())
    assert status["payloads"] == (3 + ROUNDS) * len(gaze)
    assert len(runtime._replies[("headset", "hostile")]) <= runtime.config.runtime.command_ids_remembered


def test_new_headset_ids_are_capped(bridge, peers):
    """Unlisted headsets allowed (the development opt-in; off, none is admitted at all)."""
    cap = 8
    runtime, port = bridge(runtime=RuntimeSettings(max_headsets=cap, allow_unlisted_headsets=True))
    intruder = peers(connect_ports=[port])
    wait_for(lambda: len(runtime.transport.session.info.peers_zid()) >= 1)
    threads_before = threading.active_count()
    good = b'[{"v":1,"t":1.0,"origin":[0,0,0],"direction":[0,0,1],"hit":[0,0,2],"normal":[0,0,-1],"valid":true}]'
    for i in range(500):
        intruder.session.put(K.headset(f"ghost-{i}", "gaze"), good)
        intruder.session.put(K.headset(f"ghost-{i}", "command"), b'{"v":1,"id":"x","command":"abort"}')
    wait_for(lambda: runtime.status()["headsets_refused"] >= 2 * (500 - cap), timeout_s=20)
    status = runtime.status()
    print(f"\nheadset ids tried=500 admitted={len(status['headsets'])} refused={status['headsets_refused']}")
    assert len(status["headsets"]) == cap
    assert threading.active_count() <= threads_before + cap
