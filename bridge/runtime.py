"""The bridge runtime: Zenoh gaze in, one pipeline per headset, events out, confirmed targets
to the drone's mission, operator commands, a queryable status.

Threads and ordering:

- The gaze subscriber's callback (a Zenoh thread) checks the payload size, decodes it
  (``bridge.codec``, strict, never raises), takes tokens from the headset's bucket and either
  runs a small payload's pipeline step itself (at most ``INLINE_MAX_SAMPLES`` samples and
  nothing of that headset queued: a thread hand-off per payload cost more than the pipeline)
  or queues the samples for the headset's lane, at most ``queue_payloads`` payloads deep. A headset that floods
  is cut to its rate, and when its share of the queue is full its new payloads are dropped and
  counted; the other headsets are untouched.
- A fixed pool of ``WORKER_LANES`` threads runs the pipelines. Each headset is bound to one
  lane, so its payloads run in arrival order; a lane drains everything queued at once and runs
  each headset's payloads as one batch, and publishes the events in the headset's wire frame.
  (A thread per headset cost more in thread hand-offs and GIL contention than the pipelines
  themselves; a flooding headset is cut by its token bucket before it reaches a lane.)
- Commands go through their own queue and thread, so a confirm is never stuck behind gaze.
- Each drone's ``Mission`` runs its own thread; its events come back through ``on_event``
  and are published on the drone's keys.
"""

from __future__ import annotations

import collections
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from bridge.codec import decode_gaze, encode_json
from bridge.config import BridgeConfig, DroneSettings
from bridge.guards import SampleClockGuard
from bridge.keys import Keys, validate_id
from bridge.transport import Transport
from pipeline.wire import event_to_wire

log = logging.getLogger(__name__)

PAYLOAD_VERSION = 1
MISSION_COMMANDS = ("abort", "pause", "resume", "skip", "return")
TARGET_COMMANDS = ("confirm", "reject")
COMMANDS = TARGET_COMMANDS + MISSION_COMMANDS
RATE_WINDOW_S = 5.0
MAX_COMMAND_BYTES = 4096
MAX_DEFECT_ID = 2**63 - 1  # what SQLite and JSON encoders hold
WORKER_LANES = 4  # pipeline threads shared by all headsets (the GIL makes more of no use)
INLINE_MAX_SAMPLES = 16  # a payload up to this many samples, nothing queued before it: run on the Zenoh thread
_STOP = object()


# --------------------------------------------------------------------------- functional core


class TokenBucket:
    """Samples per second with a burst allowance; time is passed in, so it is pure to test."""

    def __init__(self, rate_per_s: float, capacity: float, now_s: float):
        self.rate_per_s = rate_per_s
        self.capacity = capacity
        self.tokens = capacity
        self.updated_s = now_s

    def take(self, n: int, now_s: float) -> int:
        """How many of ``n`` samples may pass now (all or a leading part); consumes them."""
        elapsed = max(0.0, now_s - self.updated_s)
        self.tokens = min(self.capacity, self.tokens + elapsed * self.rate_per_s)
        self.updated_s = now_s
        allowed = min(n, int(self.tokens))
        self.tokens -= allowed
        return allowed

    def empty(self, now_s: float) -> bool:
        """True when not one sample may pass now (refills first, consumes nothing)."""
        return self.take(0, now_s) == 0 and self.tokens < 1


class RateMeter:
    """Events per second over the trailing ``window_s`` of wall time."""

    def __init__(self, window_s: float = RATE_WINDOW_S):
        self.window_s = window_s
        self._marks: collections.deque[tuple[float, int]] = collections.deque()
        self._total = 0

    def add(self, n: int, now_s: float) -> None:
        self._marks.append((now_s, n))
        self._total += n
        self._trim(now_s)

    def rate(self, now_s: float) -> float:
        self._trim(now_s)
        return self._total / self.window_s

    def _trim(self, now_s: float) -> None:
        while self._marks and self._marks[0][0] < now_s - self.window_s:
            self._total -= self._marks.popleft()[1]


@dataclass(frozen=True, slots=True)
class Command:
    """A checked operator command (SPEC section 10's command key)."""

    id: str
    command: str
    defect_id: int | None


def parse_command(payload: bytes) -> tuple[Command | None, str | None, str | None]:
    """``(command, None, id)`` for a good payload, ``(None, reason, id_if_any)`` otherwise."""
    if len(payload) > MAX_COMMAND_BYTES:
        return None, f"payload of {len(payload)} bytes is over {MAX_COMMAND_BYTES}", None
    try:
        doc = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as e:
        return None, f"not JSON: {e}", None
    except RecursionError:
        return None, "not JSON: nested too deeply", None
    if not isinstance(doc, dict):
        return None, "expected a JSON object", None
    cid = doc.get("id")
    cid = cid if isinstance(cid, str) and 0 < len(cid) <= 128 and _encodable(cid) else None
    version = doc.get("v")
    if type(version) is not int or version != PAYLOAD_VERSION:
        return None, f"'v' must be {PAYLOAD_VERSION}", cid
    if cid is None:
        return None, "'id' must be a non-empty string of at most 128 characters", None
    name = doc.get("command")
    if name not in COMMANDS:
        return None, f"'command' must be one of {', '.join(COMMANDS)}", cid
    defect_id = doc.get("defect_id")
    if name in TARGET_COMMANDS:
        if type(defect_id) is not int or not 0 <= defect_id <= MAX_DEFECT_ID:
            return None, f"'{name}' needs 'defect_id', a defect id >= 0", cid
    elif defect_id is not None and (type(defect_id) is not int or abs(defect_id) > MAX_DEFECT_ID):
        return None, "'defect_id' must be an integer when given", cid
    return Command(cid, name, defect_id), None, cid


def _encodable(text: str) -> bool:
    """False for strings that cannot go back out as UTF-8 JSON (lone surrogates from ``\\ud800``)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


SUPERSEDED_BY_ABORT = ("pause", "resume", "skip", "return")


def abort_first(commands: list[tuple[str | None, str | None]]) -> list[tuple[int, int | None]]:
    """The order to run commands drained from the queue together: ``(index, superseded_by)``.

    ``commands`` are ``(drone id, command name or None)`` in arrival order. Aborts run first,
    so an abort always wins over anything queued with it; a pause, resume, skip or return for the
    same drone queued before its last abort is not run (``superseded_by`` is that abort's index),
    the rest run after the aborts in arrival order.
    """
    last_abort: dict[str | None, int] = {}
    for i, (drone, name) in enumerate(commands):
        if name == "abort":
            last_abort[drone] = i
    aborts = [(i, None) for i, (_, name) in enumerate(commands) if name == "abort"]
    rest = []
    for i, (drone, name) in enumerate(commands):
        if name == "abort":
            continue
        a = last_abort.get(drone)
        rest.append((i, a if name in SUPERSEDED_BY_ABORT and a is not None and i < a else None))
    return aborts + rest


def command_reply(cid: str | None, name: Any, defect_id: Any, accepted: bool, reason: str | None, **extra: Any) -> dict:
    """The payload on ``<prefix>/headset/<id>/command/reply``."""
    reply = {
        "v": PAYLOAD_VERSION,
        "id": cid,
        "command": name if isinstance(name, str) else None,
        "defect_id": defect_id if isinstance(defect_id, int) and not isinstance(defect_id, bool) else None,
        "status": "accepted" if accepted else "refused",
        "reason": reason,
        "t_unix": time.time(),
    }
    reply.update(extra)
    return reply


def _add(counts: dict[str, int], reason: str, n: int = 1) -> None:
    counts[reason] = counts.get(reason, 0) + n


# --------------------------------------------------------------------------- drones


@dataclass
class DroneLink:
    """One configured drone: its vehicle adapter, mission and journal."""

    id: str
    settings: DroneSettings
    mission: Any
    vehicle: Any
    journal: Any


def journal_path(settings: DroneSettings) -> str:
    """The drone's journal file: ``journal``, else ``[drones.mission] journal_path`` when set,
    else one in the user's state directory (``bridge.paths``), never the working directory."""
    from bridge.paths import default_journal
    from missions.config import MissionConfig

    if settings.journal:
        return settings.journal
    if settings.mission is not None and settings.mission.journal_path != MissionConfig().journal_path:
        return settings.mission.journal_path
    return default_journal(settings.id)


def build_drone(settings: DroneSettings, on_event: Callable[[Any], None]) -> DroneLink:
    """Vehicle adapter + journal + mission for one ``[[drones]]`` entry (not started)."""
    from missions.adapters import make_vehicle
    from missions.config import MissionConfig
    from missions.envelope import SafetyEnvelope
    from missions.journal import Journal
    from missions.mission import Mission
    from missions.registration import Registration
    from missions.vehicle import VehicleConfig

    vehicle_config = VehicleConfig(
        url=settings.url,
        system_id=settings.system_id,
        component_id=settings.component_id,
        target_system=settings.target_system,
        target_component=settings.target_component,
        camera=settings.camera,
        camera_component=settings.camera_component,
        signing_key_file=settings.signing_key_file,
        require_signing=settings.require_signing,
    )
    if settings.signing_key_file is not None:
        from bridge.security import key_file_problems

        for problem in key_file_problems(settings.signing_key_file):
            log.warning("signing key drone=%s: %s", settings.id, problem)
    path = journal_path(settings)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    mission_config = replace(settings.mission or MissionConfig(), journal_path=path)
    vehicle = make_vehicle(vehicle_config, settings.adapter)
    journal = Journal(path)
    mission = Mission(
        vehicle,
        mission_config,
        settings.registration or Registration(),
        SafetyEnvelope(settings.envelope),
        journal,
        on_event,
    )
    return DroneLink(settings.id, settings, mission, vehicle, journal)


# --------------------------------------------------------------------------- per headset


@dataclass
class HeadsetCounters:
    payloads: int = 0
    samples: int = 0  # decoded samples that passed the rate limit
    rejected: dict[str, int] = field(default_factory=dict)  # codec reasons, per sample/payload
    rate_limited: int = 0  # samples over the token bucket
    rate_limited_payloads: int = 0  # payloads dropped undecoded: the bucket was empty when they came
    queue_dropped: int = 0  # samples of payloads dropped because the queue was full
    time_jumps: int = 0  # samples dropped by the clock guard (time leapt implausibly far ahead)
    events_published: int = 0


class HeadsetWorker:
    """One headset: its share of a lane's queue, its pipeline (on that lane's thread) and its
    pending targets."""

    def __init__(self, runtime: BridgeRuntime, headset_id: str, now_s: float, lane: queue.SimpleQueue):
        from pipeline import Pipeline

        cfg = runtime.config
        self.runtime = runtime
        self.id = headset_id
        self.frame = cfg.headset(headset_id).frame
        self.drone_id = cfg.drone_for(headset_id)
        link = runtime.drones.get(self.drone_id) if self.drone_id else None
        first_defect_id = link.journal.next_defect_id(headset_id) if link else 0
        self.pipeline = Pipeline(cfg.pipeline, frame=self.frame, first_defect_id=first_defect_id)
        self.counters = HeadsetCounters()
        self.first_seen_unix = time.time()
        self.last_seen_s = now_s
        self._bucket = TokenBucket(cfg.runtime.max_samples_per_s, cfg.runtime.burst_samples, now_s)
        self._rate = RateMeter()
        self._lane = lane
        self._queued = 0  # payloads on the lane, not yet run (at most queue_payloads)
        self._clock_guard = SampleClockGuard(cfg.runtime.max_time_jump_s)  # the thread running the pipeline
        self._event_keys: dict[str, str] = {}  # event type -> its key for this headset
        self._run_lock = threading.Lock()  # one pipeline step at a time, whichever thread runs it
        self.eye_m: tuple[float, float, float] | None = None  # H: the latest fixation's eye position
        self.lock = threading.Lock()  # counters/rate from the Zenoh thread, status readers, confirmations
        self._pipeline_stats: dict = {}
        self._level = "scanning"
        self.pending: dict[int, Any] = {}  # defect id -> DefectEstimate awaiting confirm/reject
        self.submitted: dict[int, dict] = {}  # defect id -> the mission's decision (wire dict)
        self.rejected_by_operator: set[int] = set()
        self.replies: collections.OrderedDict[str, dict] = collections.OrderedDict()
        log.info("headset seen id=%s frame=%s drone=%s", headset_id, self.frame, self.drone_id or "-")

    # -- Zenoh thread

    def offer(self, payload: bytes, now_s: float) -> None:
        """Decode, rate-limit and run (see ``run``'s ``inline``) or queue one gaze payload;
        never raises, never waits for a lane or a mission.

        A payload that arrives while the headset's bucket is empty is dropped before decoding,
        so a flooding headset costs the bridge little more than its rate's worth of decoding.
        """
        limits = self.runtime.config.runtime
        with self.lock:
            self.counters.payloads += 1
            self.last_seen_s = now_s
            if self._bucket.empty(now_s):
                self.counters.rate_limited_payloads += 1
                return
        decoded = decode_gaze(payload, max_payload_bytes=limits.max_payload_bytes, max_batch=limits.max_batch_samples)
        samples = decoded.samples
        with self.lock:
            for reason, n in decoded.rejected.items():
                _add(self.counters.rejected, reason, n)
            allowed = self._bucket.take(len(samples), now_s)
            if allowed < len(samples):
                self.counters.rate_limited += len(samples) - allowed
                samples = samples[:allowed]
            if not samples:
                return
            if self._queued >= limits.queue_payloads:
                self.counters.queue_dropped += len(samples)
                return
            inline = self._queued == 0 and len(samples) <= INLINE_MAX_SAMPLES
            self._queued += 1
            self.counters.samples += len(samples)
            self._rate.add(len(samples), now_s)
        if decoded.errors:
            log.debug("gaze rejected headset=%s errors=%s", self.id, "; ".join(decoded.errors))
        if inline:
            self.run([(samples, now_s)], inline=True)
        else:
            self._lane.put((self, samples, now_s))

    # -- lane thread, or the Zenoh thread for a small payload with nothing queued before it

    def run(self, payloads: list[tuple[list, float]], inline: bool = False) -> None:
        """Run queued payloads (samples, arrival time) in order, as one pipeline batch, and
        publish its events.

        ``inline``: on the Zenoh thread (a small payload, nothing of this headset queued, so
        order is kept without a thread hand-off, which costs more than the pipeline itself);
        a defect event is then handed to the lane, so a mission submit never holds up gaze.
        The payloads count as queued until their events are out, so a next payload cannot
        overtake them on the other thread.
        """
        with self._run_lock:  # Zenoh may call back from more than one thread (several links)
            self._run(payloads, inline)

    def _run(self, payloads: list[tuple[list, float]], inline: bool) -> None:
        samples: list = []
        for batch, arrived_s in payloads:
            samples += self._clock_guard.admit(batch, arrived_s)
        try:
            events = self.pipeline.push_batch(samples)
            stats = self.pipeline.stats
        except Exception:  # noqa: BLE001 -- a pipeline bug must not kill the lane
            log.exception("pipeline failed headset=%s; batch of %d samples dropped", self.id, len(samples))
            events, stats = [], self._pipeline_stats
        published = 0
        try:
            for event in events:
                try:
                    self._handle(event, inline)
                    published += 1
                except Exception:  # noqa: BLE001 -- nor a publishing or mission error
                    log.exception("event handling failed headset=%s type=%s", self.id, event.type)
        finally:
            with self.lock:
                self._pipeline_stats = stats
                self.counters.time_jumps = self._clock_guard.dropped
                self.counters.events_published += published
                self._queued -= len(payloads)

    def _handle(self, event: Any, inline: bool = False) -> None:
        key = self._event_keys.get(event.type)
        if key is None:
            key = self._event_keys[event.type] = self.runtime.keys.headset(self.id, event.type)
        self.runtime.publish(key, event_to_wire(event, self.frame))
        if event.type == "fixation":
            self.eye_m = event.fixation.origin_m
        elif event.type == "attention" and event.changed:
            self._level = event.level
            log.info("attention headset=%s level=%s previous=%s", self.id, event.level, event.previous_level)
        elif event.type == "defect":
            if inline:
                self._lane.put((self, event, None))
            else:
                self._on_defect(event)

    def _on_defect(self, event: Any) -> None:
        defect = event.defect
        did = defect.defect_id
        log.info(
            "defect headset=%s defect_id=%d revision=%d area_m2=%.4f width_m=%.3f height_m=%.3f surface=%s",
            self.id, did, defect.revision, defect.area_m2, defect.width_m, defect.height_m, defect.surface,
        )  # fmt: skip
        with self.lock:
            if did in self.rejected_by_operator:
                return
            if self.runtime.config.confirmation == "operator" and did not in self.submitted:
                self.pending[did] = defect
                log.info("target awaiting confirmation headset=%s defect_id=%d", self.id, did)
                return
        self.runtime.submit(self, defect)

    # -- status (any thread)

    def status(self, now_s: float) -> dict:
        with self.lock:
            c = self.counters
            stats = dict(self._pipeline_stats)
            return {
                "frame": self.frame,
                "drone": self.drone_id,
                "first_seen_unix": self.first_seen_unix,
                "last_seen_age_s": round(now_s - self.last_seen_s, 3),
                "sample_rate_hz": round(self._rate.rate(now_s), 2),
                "payloads": c.payloads,
                "samples": c.samples,
                "rejected": dict(c.rejected),
                "rate_limited": c.rate_limited,
                "rate_limited_payloads": c.rate_limited_payloads,
                "queue_dropped": c.queue_dropped,
                "time_jumps": c.time_jumps,
                "queue_depth": self._queued,
                "events_published": c.events_published,
                "pipeline": stats,
                "level": self._level,
                "pending_confirmation": sorted(self.pending),
                "submitted": {str(k): v for k, v in self.submitted.items()},
            }


# --------------------------------------------------------------------------- runtime


class BridgeRuntime:
    """The bridge: ``start()`` opens Zenoh and the drones, ``stop()`` leaves every drone holding."""

    def __init__(self, config: BridgeConfig, transport: Transport | None = None):
        self.config = config
        self.keys = Keys(config.prefix)
        self.transport = transport
        self.drones: dict[str, DroneLink] = {}
        self._headsets: dict[str, HeadsetWorker] = {}
        self._headsets_lock = threading.Lock()
        self._lanes: list[queue.SimpleQueue] = []  # started with the first headset
        self._lane_threads: list[threading.Thread] = []
        self._gaze_routes: dict[str, HeadsetWorker] = {}  # gaze key -> admitted headset, skips parsing
        self._commands: queue.Queue = queue.Queue(maxsize=1024)
        self._command_thread: threading.Thread | None = None
        self._started_s = time.monotonic()
        self._started = False
        self._stopping = False
        self._commands_refused = 0
        self._commands_dropped = 0
        self._ignored_keys = 0  # samples on keys with an unusable headset id
        self._headsets_refused = 0  # samples and commands of headsets over max_headsets

    # -- lifecycle

    def start(self) -> None:
        """Open the session, start each drone's mission, then listen for gaze and commands."""
        if self._started:
            return
        self._started = True
        if self.transport is None:
            self.transport = Transport.open(self.config.zenoh)
        try:
            for settings in self.config.drones:
                link = build_drone(settings, self._mission_event_handler(settings.id))
                self.drones[settings.id] = link
                link.mission.start()
                log.info("mission started drone=%s adapter=%s url=%s", settings.id, settings.adapter, settings.url)
            self._command_thread = threading.Thread(target=self._command_loop, name="bridge-commands", daemon=True)
            self._command_thread.start()
            self.transport.queryable(self.keys.status, self._on_status_query)
            self.transport.subscribe(self.keys.all_commands, self._on_command_sample)
            self.transport.subscribe(self.keys.all_gaze, self._on_gaze_sample)
        except BaseException:
            self.stop()
            raise
        log.info(
            "bridge running prefix=%s confirmation=%s drones=%s",
            self.config.prefix, self.config.confirmation, ",".join(self.drones) or "-",
        )  # fmt: skip

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop listening, drain nothing more, stop each mission holding, flush journals, close."""
        if self._stopping:
            return
        self._stopping = True
        log.info("bridge stopping")
        with self._headsets_lock:
            lanes, threads = list(self._lanes), list(self._lane_threads)
        for lane in lanes:
            lane.put(_STOP)  # after what is queued: the lanes run it first
        for thread in threads:
            thread.join(timeout_s)
        if self._command_thread is not None:
            self._commands.put(_STOP)
            self._command_thread.join(timeout_s)
        for link in self.drones.values():
            try:
                link.mission.stop(hold=True)
            except Exception:  # noqa: BLE001 -- keep stopping the others
                log.exception("mission stop failed drone=%s", link.id)
            for closing in (link.journal, link.vehicle):
                try:
                    closing.close()
                except Exception:  # noqa: BLE001
                    log.exception("close failed drone=%s", link.id)
            log.info("mission stopped drone=%s (vehicle holding, journal flushed)", link.id)
        if self.transport is not None:
            self.transport.close()
        log.info("bridge stopped")

    # -- publishing

    def publish(self, key: str, payload: dict) -> None:
        assert self.transport is not None
        self.transport.put(key, encode_json(payload))

    def _mission_event_handler(self, drone_id: str) -> Callable[[Any], None]:
        """Publish a drone's ``MissionEvent``s: captures on ``/capture``, the rest on ``/mission``."""

        def on_event(event: Any) -> None:
            wire = event.to_wire()
            self.publish(self.keys.drone(drone_id, event.key_suffix), wire)
            if event.kind != "telemetry":
                log.info("mission drone=%s kind=%s %s", drone_id, event.kind, _kv(wire.get("data", {})))

        return on_event

    # -- gaze

    def _on_gaze_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        worker = self._gaze_routes.get(key)
        if worker is None:
            info = self.keys.parse(key)
            if info is None or info.kind != "headset" or info.stream != "gaze" or not self._usable_id(info.id):
                return
        if self._stopping:
            return
        now = time.monotonic()
        try:
            if worker is None:
                worker = self._worker(info.id, now)
                if worker is None:
                    return
                self._gaze_routes[key] = worker  # bounded: admitted headsets only
            worker.offer(sample.payload.to_bytes(), now)
        except Exception:  # noqa: BLE001 -- the Zenoh callback must never raise
            log.exception("gaze handling failed key=%s", key)

    def _usable_id(self, headset_id: str | None) -> bool:
        """Keys whose id could not be published back on (spaces, control characters) are ignored."""
        try:
            validate_id(headset_id or "")
            usable = headset_id.isprintable()  # type: ignore[union-attr]
        except ValueError:
            usable = False
        if not usable:
            self._ignored_keys += 1
        return usable

    def _worker(self, headset_id: str, now_s: float) -> HeadsetWorker | None:
        """The headset's worker, started on first sight; None for a new headset over
        ``[runtime] max_headsets`` (headsets listed in ``[[headsets]]`` are always admitted), so
        samples on ever new ids cannot grow threads and memory without bound."""
        worker = self._headsets.get(headset_id)
        if worker is None:
            with self._headsets_lock:
                worker = self._headsets.get(headset_id)
                if worker is None:
                    listed = any(h.id == headset_id for h in self.config.headsets)
                    if not listed and len(self._headsets) >= self.config.runtime.max_headsets:
                        self._headsets_refused += 1
                        if self._headsets_refused == 1:
                            log.warning("headset=%s refused: max_headsets=%d reached", headset_id, self.config.runtime.max_headsets)
                        return None
                    worker = HeadsetWorker(self, headset_id, now_s, self._lane(len(self._headsets)))
                    self._headsets[headset_id] = worker
        return worker

    def _lane(self, index: int) -> queue.SimpleQueue:
        """The lane a new headset is bound to (round robin); starts the lanes on first use.
        Called with the headsets lock held."""
        if not self._lanes:
            for i in range(WORKER_LANES):
                lane: queue.SimpleQueue = queue.SimpleQueue()
                thread = threading.Thread(target=_run_lane, args=(lane,), name=f"headset-lane-{i}", daemon=True)
                self._lanes.append(lane)
                self._lane_threads.append(thread)
                thread.start()
        return self._lanes[index % len(self._lanes)]

    # -- targets

    def submit(self, worker: HeadsetWorker, defect: Any) -> dict:
        """Hand one defect of ``worker``'s headset to its drone's mission; the decision as a dict."""
        from missions.target import InspectionTarget

        link = self.drones.get(worker.drone_id) if worker.drone_id else None
        if link is None:
            decision = {"accepted": False, "reason": f"no drone configured for headset {worker.id!r}"}
        else:
            # where the inspector is now (their latest fixation), for the envelope's keep-out
            target = InspectionTarget.from_defect(worker.id, defect, worker.eye_m)
            try:
                decision = _decision_to_wire(link.mission.submit(target))
            except Exception as e:  # noqa: BLE001 -- a refused target must not stop the headset
                log.exception("submit failed headset=%s defect_id=%d", worker.id, defect.defect_id)
                decision = {"accepted": False, "reason": f"mission error: {e}"}
        decision["drone"] = worker.drone_id
        with worker.lock:
            worker.submitted[defect.defect_id] = decision
            worker.pending.pop(defect.defect_id, None)
        log.info(
            "target submitted headset=%s defect_id=%d drone=%s accepted=%s reason=%s",
            worker.id, defect.defect_id, worker.drone_id or "-", decision.get("accepted"), decision.get("reason") or "-",
        )  # fmt: skip
        return decision

    # -- commands

    def _on_command_sample(self, sample: Any) -> None:
        info = self.keys.parse(str(sample.key_expr))
        if info is None or info.kind != "headset" or info.stream != "command" or not self._usable_id(info.id):
            return
        try:
            self._commands.put_nowait((info.id, sample.payload.to_bytes()))
        except queue.Full:
            self._commands_dropped += 1
            log.warning("command queue full; command from headset=%s dropped", info.id)

    def _command_loop(self) -> None:
        """Run commands in ``abort_first`` order of everything queued at the time."""
        while True:
            batch = [self._commands.get()]
            while True:
                try:
                    batch.append(self._commands.get_nowait())
                except queue.Empty:
                    break
            stop = _STOP in batch
            items = [item for item in batch if item is not _STOP]
            parsed = [parse_command(payload) for _, payload in items]
            order = abort_first([(self.config.drone_for(h), c.command if c else None) for (h, _), (c, _, _) in zip(items, parsed)])
            for index, superseded_by in order:
                headset_id, payload = items[index]
                by = None if superseded_by is None else parsed[superseded_by][2]
                try:
                    reply = self.handle_command(headset_id, payload, superseded_by=by)
                except Exception as e:  # noqa: BLE001
                    log.exception("command failed headset=%s", headset_id)
                    reply = command_reply(None, None, None, False, f"internal error: {e}")
                try:
                    self.publish(self.keys.headset(headset_id, "command/reply"), reply)
                except Exception:  # noqa: BLE001 -- the command thread must outlive any one reply
                    log.exception("command reply failed headset=%s", headset_id)
            if stop:
                return

    def handle_command(self, headset_id: str, payload: bytes, superseded_by: str | None = None) -> dict:
        """Execute one command payload once per id; a repeated id gets the first reply again.
        ``superseded_by``: the id of an abort queued after it, which wins (not executed)."""
        command, reason, cid = parse_command(payload)
        worker = self._worker(headset_id, time.monotonic())
        if worker is None:
            self._commands_refused += 1
            return command_reply(cid, None, None, False, f"headset {headset_id!r} not admitted: max_headsets reached")
        if command is None:
            self._commands_refused += 1
            log.info("command refused headset=%s id=%s reason=%s", headset_id, cid, reason)
            return command_reply(cid, None, None, False, reason)
        with worker.lock:
            earlier = worker.replies.get(command.id)
        if earlier is not None:
            return {**earlier, "repeated": True}
        if superseded_by is not None:
            reply = command_reply(command.id, command.command, command.defect_id, False, f"superseded by abort {superseded_by!r}")
        else:
            reply = self._execute(worker, command)
        with worker.lock:
            worker.replies[command.id] = reply
            while len(worker.replies) > self.config.runtime.command_ids_remembered:
                worker.replies.popitem(last=False)
        log.info(
            "command headset=%s id=%s command=%s defect_id=%s status=%s reason=%s",
            headset_id, command.id, command.command, command.defect_id, reply["status"], reply["reason"] or "-",
        )  # fmt: skip
        return reply

    def _execute(self, worker: HeadsetWorker, c: Command) -> dict:
        if c.command in TARGET_COMMANDS:
            with worker.lock:
                defect = worker.pending.get(c.defect_id)  # type: ignore[arg-type]
                done = worker.submitted.get(c.defect_id)  # type: ignore[arg-type]
                if defect is not None and c.command == "reject":
                    del worker.pending[c.defect_id]  # type: ignore[arg-type]
                    worker.rejected_by_operator.add(c.defect_id)  # type: ignore[arg-type]
            if defect is None:
                why = "already submitted to the mission" if done is not None else "no placed target with this defect_id"
                return command_reply(c.id, c.command, c.defect_id, False, why)
            if c.command == "reject":
                return command_reply(c.id, c.command, c.defect_id, True, None)
            decision = self.submit(worker, defect)
            return command_reply(c.id, c.command, c.defect_id, bool(decision.get("accepted")), decision.get("reason"), decision=decision)
        link = self.drones.get(worker.drone_id) if worker.drone_id else None
        if link is None:
            return command_reply(c.id, c.command, c.defect_id, False, f"no drone configured for headset {worker.id!r}")
        accepted, reason = _command_result(link.mission.command(c.command))
        return command_reply(c.id, c.command, c.defect_id, accepted, reason)

    # -- status

    def status(self) -> dict:
        """What ``<prefix>/status`` answers: headsets seen, rates, rejections, missions."""
        now = time.monotonic()
        with self._headsets_lock:
            workers = dict(self._headsets)
        drones = {}
        for did, link in self.drones.items():
            try:
                drones[did] = link.mission.status()
            except Exception as e:  # noqa: BLE001
                drones[did] = {"error": str(e)}
        return {
            "v": PAYLOAD_VERSION,
            "type": "status",
            "t_unix": time.time(),
            "uptime_s": round(now - self._started_s, 3),
            "prefix": self.config.prefix,
            "confirmation": self.config.confirmation,
            "headsets": {hid: w.status(now) for hid, w in sorted(workers.items())},
            "drones": drones,
            "commands": {"refused_malformed": self._commands_refused, "dropped_queue_full": self._commands_dropped},
            "ignored_keys": self._ignored_keys,
            "headsets_refused": self._headsets_refused,
        }

    def _on_status_query(self, query: Any) -> None:
        try:
            query.reply(self.keys.status, encode_json(self.status()))
        except Exception:  # noqa: BLE001 -- the Zenoh callback must never raise
            log.exception("status query failed")

    def headset_ids(self) -> list[str]:
        with self._headsets_lock:
            return sorted(self._headsets)


def _run_lane(lane: queue.SimpleQueue) -> None:
    """A lane thread: take everything queued, run each headset's payloads in arrival order as
    one batch (headsets in the order they first appear), until ``_STOP``."""
    while True:
        items = [lane.get()]
        while True:
            try:
                items.append(lane.get_nowait())
            except queue.Empty:
                break
        stop = False
        by_headset: dict[HeadsetWorker, list[tuple[list, float]]] = {}
        for item in items:
            if item is _STOP:
                stop = True
                break
            worker, samples, arrived_s = item
            if arrived_s is None:  # a defect event from a payload run on the Zenoh thread
                _run_defect(worker, samples)
                continue
            by_headset.setdefault(worker, []).append((samples, arrived_s))
        for worker, payloads in by_headset.items():
            try:
                worker.run(payloads)
            except Exception:  # noqa: BLE001 -- one headset's failure must not stop the lane
                log.exception("lane failed headset=%s", worker.id)
        if stop:
            return


def _run_defect(worker: HeadsetWorker, event: Any) -> None:
    try:
        worker._on_defect(event)
    except Exception:  # noqa: BLE001 -- nor a mission error
        log.exception("event handling failed headset=%s type=defect", worker.id)


def _decision_to_wire(decision: Any) -> dict:
    """A mission ``TargetDecision`` as a JSON-ready dict."""
    return {"accepted": bool(decision.accepted), "reason": decision.reason or None, "target_id": decision.target_id}


def _command_result(result: Any) -> tuple[bool, str | None]:
    """What ``Mission.command`` returned, as (accepted, reason)."""
    if isinstance(result, bool):
        return result, None if result else "refused by the mission"
    if result is None:
        return True, None
    accepted = bool(getattr(result, "accepted", False))
    return accepted, getattr(result, "reason", None) or getattr(result, "detail", None) or None


def _kv(d: dict, limit: int = 6) -> str:
    """The first few scalar fields of ``d`` as ``key=value`` for a log line."""
    items = [(k, v) for k, v in d.items() if isinstance(v, (str, int, float, bool))]
    return " ".join(f"{k}={v}" for k, v in items[:limit])
