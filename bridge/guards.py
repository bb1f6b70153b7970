"""Guards between the wire and a headset's pipeline (pure: times are passed in).

``SampleClockGuard`` keeps forged or glitched sample times from locking a headset out of its
own pipeline. The pipeline rejects every sample whose time is not after the previous one
(SPEC section 3), and a rejected sample with a finite time still moves stream time on; so one
sample stamped ahead of the stream (``t`` = the headset's stream time + 9.5 s, read from its
public attention key) would make the genuine samples of the next 9.5 s "not increasing".

The rule: the stream clock only moves with samples that *continue* it. A sample continues the
stream when it is at most ``max_jump_s`` plus ``max_rate`` times the wall time since the last
admitted sample ahead of it (a 60 Hz stream moves 17 ms a sample; a headset that was suspended
for a minute resumes a minute later, by the wall clock too). A sample further ahead is
*provisional*: it and the samples that continue from it are held back, not given to the
pipeline, until the jump is confirmed:

- confirmed when at least ``confirm_samples`` further samples continued from it and they came
  over at least ``confirm_wall_s`` of wall time, with no sample continuing the old clock in
  between; the held samples then go to the pipeline in order (nothing of a genuine jump is lost);
- abandoned when a sample continues the old clock (the headset's own stream is still there): the
  held samples are dropped and counted (``dropped``).

A forger cannot win against a headset that is streaming: its samples continue the old clock
every few milliseconds. What is left: a forged sample within ``max_jump_s`` of the stream is
taken, and costs the genuine samples of at most ``max_jump_s`` (see docs/security.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

DEFAULT_MAX_TIME_JUMP_S = 0.25
MAX_CLOCK_RATE = 1.1  # stream seconds per wall second while a headset is silent (clock drift margin)
CONFIRM_SAMPLES = 5  # samples continuing a jump before it moves the stream clock
CONFIRM_WALL_S = 0.2  # ... arriving over at least this much wall time
MAX_HELD_SAMPLES = 4096  # a provisional run longer than this drops its oldest samples (counted)


class SampleClockGuard:
    """Per headset; ``admit`` is called with each batch in arrival order (one thread)."""

    def __init__(
        self,
        max_jump_s: float = DEFAULT_MAX_TIME_JUMP_S,
        max_rate: float = MAX_CLOCK_RATE,
        confirm_samples: int = CONFIRM_SAMPLES,
        confirm_wall_s: float = CONFIRM_WALL_S,
    ) -> None:
        self.max_jump_s = max_jump_s
        self.max_rate = max_rate
        self.confirm_samples = confirm_samples
        self.confirm_wall_s = confirm_wall_s
        self._last_t_s = -math.inf
        self._last_wall_s = 0.0
        self._held: list[Any] = []  # the provisional run: a jump and what continued from it
        self._held_first_wall_s = 0.0
        self._held_last_t_s = -math.inf
        self._held_last_wall_s = 0.0
        self.dropped = 0  # samples of abandoned jumps
        self.jumps_confirmed = 0

    @property
    def held(self) -> int:
        """Samples of a provisional jump not yet given to the pipeline."""
        return len(self._held)

    def _continues(self, t: float, last_t: float, last_wall_s: float, wall_s: float) -> bool:
        return t - last_t <= self.max_jump_s + self.max_rate * max(0.0, wall_s - last_wall_s)

    def admit(self, samples: Sequence[Any], wall_s: float) -> list[Any]:
        """The samples of one batch that may go to the pipeline now, in order.

        Samples whose time is not finite or not after the stream clock pass unchanged: the
        pipeline rejects and counts them itself, and they do not move its clock.
        """
        kept = []
        for s in samples:
            t = s.t_s
            if not (isinstance(t, (int, float)) and math.isfinite(t) and t > self._last_t_s):
                kept.append(s)
            elif self._last_t_s == -math.inf or self._continues(t, self._last_t_s, self._last_wall_s, wall_s):
                if self._held:  # the old clock goes on: the jump was not the headset's stream
                    self.dropped += len(self._held)
                    self._held = []
                self._last_t_s, self._last_wall_s = t, wall_s
                kept.append(s)
            elif self._held and t > self._held_last_t_s and self._continues(t, self._held_last_t_s, self._held_last_wall_s, wall_s):
                self._held.append(s)
                self._held_last_t_s, self._held_last_wall_s = t, wall_s
                if len(self._held) > MAX_HELD_SAMPLES:
                    del self._held[0]
                    self.dropped += 1
                if len(self._held) > self.confirm_samples and wall_s - self._held_first_wall_s >= self.confirm_wall_s:
                    kept += self._held
                    self._held = []
                    self.jumps_confirmed += 1
                    self._last_t_s, self._last_wall_s = self._held_last_t_s, wall_s
            else:  # a new jump: provisional (one already held that this does not continue is dropped)
                self.dropped += len(self._held)
                self._held = [s]
                self._held_first_wall_s = self._held_last_wall_s = wall_s
                self._held_last_t_s = t
        return kept
