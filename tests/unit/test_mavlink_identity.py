"""Companion identity and stream requests (pure, time driven by hand)."""

import pytest

from mavlink_io.commands import MavCmd, MavResult
from mavlink_io.errors import MavlinkIOError
from mavlink_io.identity import AutopilotTracker, HeartbeatSchedule, check_component_id
from mavlink_io.messages import CommandAck, CommandLong, RequestDataStream
from mavlink_io.samples import VehicleState
from mavlink_io.streams import MSG_ATTITUDE, MSG_GLOBAL_POSITION_INT, StreamMethod, StreamRequester

S = 1_000_000_000


def test_heartbeat_is_onboard_controller_at_1hz_never_gcs():
    hb = HeartbeatSchedule()
    sent = [m for t in range(0, 5 * S, S // 10) for m in hb.poll(t)]
    assert len(sent) == 5
    assert all(m.mav_type == 18 and m.autopilot == 8 for m in sent)


def test_late_poll_sends_one_heartbeat_not_a_burst():
    hb = HeartbeatSchedule()
    hb.poll(0)
    assert len(hb.poll(10 * S)) == 1
    assert hb.poll(10 * S + 1) == ()


@pytest.mark.parametrize("comp", [190, 195, 0])
def test_component_id_outside_191_194_is_rejected(comp):
    with pytest.raises(MavlinkIOError, match="191..194"):
        check_component_id(comp)


def test_autopilot_id_learnt_from_first_heartbeat():
    tr = AutopilotTracker()
    assert tr.observe(VehicleState(5, 3, 1, 1, 3, 0, True))
    assert not tr.observe(VehicleState(9, 3, 1, 1, 3, 0, True))
    assert (tr.autopilot.system_id, tr.silent_for_ns(10)) == (3, 1)


def _req(**kw):
    return StreamRequester(1, 1, {MSG_GLOBAL_POSITION_INT: 10.0, MSG_ATTITUDE: 10.0}, **kw)


def test_streams_requested_with_set_message_interval_in_microseconds():
    r = _req()
    out = r.poll(0)
    assert all(isinstance(m, CommandLong) and m.command == MavCmd.SET_MESSAGE_INTERVAL for m in out)
    assert {(m.params[0], m.params[1]) for m in out} == {(33.0, 100000.0), (30.0, 100000.0)}


def test_no_ack_falls_back_to_request_data_stream():
    r = _req(ack_timeout_ns=S)
    r.poll(0)
    out = r.poll(S)
    assert out and all(isinstance(m, RequestDataStream) for m in out)
    assert {m.stream_id for m in out} == {6, 10}
    assert r.stats.method is StreamMethod.DATA_STREAM


def test_unsupported_ack_falls_back_at_once():
    r = _req()
    r.poll(0)
    r.on_ack(CommandAck(MavCmd.SET_MESSAGE_INTERVAL, MavResult.UNSUPPORTED), 1)
    assert all(isinstance(m, RequestDataStream) for m in r.poll(2))


def test_quiet_stream_is_requested_again():
    r = _req(min_quiet_ns=2 * S)
    r.poll(0)
    r.on_ack(CommandAck(MavCmd.SET_MESSAGE_INTERVAL, MavResult.ACCEPTED), 1)
    for t in range(0, 3 * S, S // 10):
        r.on_message(MSG_GLOBAL_POSITION_INT, t)
        r.on_message(MSG_ATTITUDE, t)
    assert r.poll(3 * S) == ()
    r.on_message(MSG_ATTITUDE, 5 * S)  # position stops at ~2.9 s
    out = r.poll(5 * S)
    assert [m.params[0] for m in out] == [33.0]
    assert r.stats.rerequests == 1 and r.stats.method is StreamMethod.MESSAGE_INTERVAL
