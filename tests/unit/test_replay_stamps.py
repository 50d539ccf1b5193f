"""Log-time sanitising: damaged stamps dropped, clock steps absorbed, time never runs back."""

from __future__ import annotations

from replay.stamps import JUMP_NS, StampStats, sanitize

S = 10**9


def _run(raw):
    st = StampStats()
    out = list(sanitize(((t, i) for i, t in enumerate(raw)), st))
    return out, st


def test_regular_stamps_pass_unchanged():
    out, st = _run([0, S, 2 * S, 3 * S])
    assert out == [(0, 0), (S, 1), (2 * S, 2), (3 * S, 3)]
    assert (st.dropped, st.steps, st.reordered) == (0, 0, 0)


def test_single_damaged_stamp_is_dropped_and_counted():
    out, st = _run([0, S, 10**6 * S, 2 * S, 3 * S])
    assert [i for _, i in out] == [0, 1, 3, 4]
    assert st.dropped == 1


def test_forward_clock_step_confirmed_by_the_next_stamp_keeps_its_gap():
    big = 56 * 365 * 86400 * S  # an NTP sync after booting at 1970
    out, st = _run([0, S, big, big + S, big + 2 * S])
    assert [t for t, _ in out] == [0, S, big, big + S, big + 2 * S]
    assert st.steps == 1 and st.dropped == 0


def test_backward_clock_step_continues_at_the_last_time():
    out, st = _run([100 * S, 101 * S, 5 * S, 6 * S, 7 * S])
    assert [t for t, _ in out] == [100 * S, 101 * S, 101 * S, 102 * S, 103 * S]
    assert st.steps == 1


def test_small_reordering_is_clamped_not_dropped():
    out, st = _run([10 * S, 10 * S - 1000, 11 * S])
    assert [t for t, _ in out] == [10 * S, 10 * S, 11 * S]
    assert st.reordered == 1 and st.dropped == 0


def test_packets_without_time_pass_at_the_last_time():
    st = StampStats()
    out = list(sanitize([(5 * S, "a"), (None, "garbage"), (6 * S, "b")], st))
    assert out == [(5 * S, "a"), (5 * S, "garbage"), (6 * S, "b")]


def test_unconfirmed_jump_at_the_end_is_dropped():
    out, st = _run([0, S, S + 2 * JUMP_NS])
    assert [i for _, i in out] == [0, 1] and st.dropped == 1


def test_tlog_recorded_across_a_clock_step_keeps_every_packet(tmp_path):
    from replay.sources import make_source
    from replay.synth import NOMINAL, synth_packets, write_tlog

    scenario, seed, index = NOMINAL
    recs = list(synth_packets(scenario, seed, index, max_s=8.0))
    t_step = recs[0][0] + 4_000_000
    offset_us = -recs[0][0] + 1_000_000  # the first 4 s stamped near 1970
    shifted = [(t + offset_us if t < t_step else t, raw) for t, raw in recs]
    p = tmp_path / "step.tlog"
    write_tlog(p, shifted)
    src = make_source(p)
    got = list(src.samples())
    st = src.stats()
    ref = list(make_source(_write(tmp_path, recs)).samples())
    assert st.bad_packets == 0 and st.clock_steps == 1
    assert len(got) == len(ref)
    assert all(b.t_ns >= a.t_ns for a, b in zip(got, got[1:], strict=False))


def _write(tmp_path, recs):
    from replay.synth import write_tlog

    p = tmp_path / "ref.tlog"
    write_tlog(p, recs)
    return p
