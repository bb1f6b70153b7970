"""The sample clock guard (pure): a headset's own stream keeps its clock; a jump ahead moves it
only when the stream continues from it."""

from __future__ import annotations

from dataclasses import dataclass

from bridge.guards import CONFIRM_SAMPLES, CONFIRM_WALL_S, SampleClockGuard

DT_S = 1 / 60


@dataclass(frozen=True)
class S:
    t_s: float
    forged: bool = False


def stream(guard: SampleClockGuard, items: list[tuple[S, float]]) -> list[S]:
    """Each (sample, arrival wall time) admitted one by one; what reached the pipeline."""
    out: list[S] = []
    for s, wall in items:
        out += guard.admit([s], wall)
    return out


def test_forged_jump_every_2_s_never_moves_the_clock():
    """Issue 13 item 1's attack: the headset streams at 60 Hz in real time; every 2 s a forged
    sample stamped 9.5 s ahead of its stream comes in between two genuine ones. Before the
    rule, each forged sample was taken and the next 9.5 s of genuine samples were all behind
    the clock. Now every genuine sample reaches the pipeline and no forged one does."""
    guard = SampleClockGuard()
    items = []
    for i in range(60 * 75):  # 75 s
        t = 100.0 + i * DT_S
        items.append((S(t), i * DT_S))
        if i % 120 == 60:
            items.append((S(t + 9.5, forged=True), i * DT_S + 0.001))
    out = stream(guard, items)
    assert [s for s in out if s.forged] == []
    assert len(out) == 60 * 75  # every genuine sample
    assert guard.dropped == len([1 for s, _ in items if s.forged])


def test_forged_burst_is_dropped_when_the_stream_goes_on():
    """A forger sends a whole run continuing its own jump, faster than the confirmation's wall
    time: the headset's next genuine sample abandons it."""
    guard = SampleClockGuard()
    out = stream(guard, [(S(10.0 + i * DT_S), i * DT_S) for i in range(10)])
    burst = [S(30.0 + i * DT_S, forged=True) for i in range(50)]
    out += guard.admit(burst, 10 * DT_S)
    out += stream(guard, [(S(10.0 + i * DT_S), i * DT_S) for i in range(10, 20)])
    assert len(out) == 20 and not any(s.forged for s in out)
    assert guard.dropped == 50 and guard.held == 0


def test_a_genuine_jump_is_confirmed_and_nothing_of_it_is_lost():
    """The headset's clock leapt 30 s (an app restart keeping a monotonic clock) within a
    second of wall time: held until ``CONFIRM_SAMPLES`` samples over ``CONFIRM_WALL_S`` continued
    it, then every held sample goes to the pipeline in order."""
    guard = SampleClockGuard()
    before = [(S(5.0 + i * DT_S), i * DT_S) for i in range(30)]
    wall0 = 30 * DT_S
    after = [(S(40.0 + i * DT_S), wall0 + i * DT_S) for i in range(60)]
    out = stream(guard, before + after)
    assert out == [s for s, _ in before + after]
    assert guard.jumps_confirmed == 1 and guard.dropped == 0
    # it was confirmed no earlier than the rule says
    first_after = stream(SampleClockGuard(), before + after[: CONFIRM_SAMPLES + 1])
    assert len(first_after) == 30  # five samples within 0.1 s of wall: still held
    assert CONFIRM_WALL_S > CONFIRM_SAMPLES * DT_S


def test_a_pause_by_the_wall_clock_is_a_continuation():
    """Suspended for 20 s of wall time, the stream resumes 20 s later: no hold."""
    guard = SampleClockGuard()
    out = stream(guard, [(S(1.0), 0.0), (S(1.0 + DT_S), DT_S), (S(21.0), 20.0), (S(21.0 + DT_S), 20.0 + DT_S)])
    assert len(out) == 4 and guard.held == 0


def test_samples_behind_or_not_finite_pass_to_the_pipeline_without_moving_the_clock():
    guard = SampleClockGuard()
    out = stream(guard, [(S(5.0), 0.0), (S(4.0), 0.01), (S(float("nan")), 0.02), (S(5.0 + DT_S), 0.03)])
    assert [s.t_s for s in out][:2] == [5.0, 4.0] and out[-1].t_s == 5.0 + DT_S and len(out) == 4


def test_within_the_allowance_a_forged_sample_costs_at_most_max_jump_s():
    """What is left (docs/security.md): a sample forged just inside the allowance is taken; the
    genuine samples it overtakes are those of at most ``max_jump_s``."""
    guard = SampleClockGuard(max_jump_s=0.25)
    items = [(S(10.0 + i * DT_S), i * DT_S) for i in range(60)]
    items.insert(30, (S(10.0 + 29 * DT_S + 0.24, forged=True), 29 * DT_S + 0.001))
    out = stream(guard, items)
    overtaken = [s for s, _ in items if not s.forged and s.t_s <= 10.0 + 29 * DT_S + 0.24 and s.t_s > 10.0 + 29 * DT_S]
    assert len(overtaken) <= 0.25 / DT_S
    # they still reach the pipeline (which rejects them as not increasing); the clock is theirs again after
    assert len(out) == 61
