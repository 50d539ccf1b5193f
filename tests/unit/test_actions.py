"""ActionDispatcher: alerts -> STATUSTEXT, action requests -> the profile's command, ACK handling
stepped from the driver loop (retry, timeout, rejection), suppression with --no-action."""

from __future__ import annotations

from companion.actions import ActionDispatcher, LinkTransport, RecordingTransport
from companion.decisions import ActionRequest, Alert, AlertKind, Requirement, Severity
from mavlink_io.commands import MavCmd, MavResult
from mavlink_io.messages import CommandAck, CommandLong, StatusText
from mavlink_io.profiles import AutopilotProfile, StopAction

S = 1_000_000_000


def _req(t: int = 0) -> ActionRequest:
    return ActionRequest(t, Requirement.CTE, "imminent")


def _dispatcher(transport, profile=AutopilotProfile.ARDUPILOT_ROVER, action=StopAction.HOLD, **kw):
    kw.setdefault("target", (1, 1))
    kw.setdefault("own_system", 1)
    return ActionDispatcher(transport, profile, action, **kw)


def test_rover_hold_request_sends_do_set_mode_4_and_records_accepted_ack():
    tr = RecordingTransport()
    d = _dispatcher(tr)
    d.request(_req(), 0)
    assert len(tr.commands) == 1
    cmd = tr.commands[0][1]
    assert cmd.command == MavCmd.DO_SET_MODE and cmd.params[:2] == (1.0, 4.0)
    assert cmd.target_system == 1 and cmd.confirmation == 0
    assert d.outcomes == [] and d.in_flight
    assert d.on_ack(CommandAck(176, 0, 1, 191), S // 10)
    (out,) = d.outcomes
    assert out.result is MavResult.ACCEPTED and out.acked and out.attempts == 1
    assert out.done_t_ns == S // 10 and not d.in_flight
    assert tr.texts[-1].text == "Action HOLD accepted"


def test_plane_manual_maps_to_custom_mode_0_and_disarm_to_command_400():
    tr = RecordingTransport()
    _dispatcher(tr, AutopilotProfile.ARDUPILOT_PLANE, StopAction.MANUAL).request(_req(), 0)
    _dispatcher(tr, AutopilotProfile.ARDUPILOT_PLANE, StopAction.DISARM).request(_req(), 0)
    manual, disarm = (c for _, c in tr.commands)
    assert manual.command == MavCmd.DO_SET_MODE and manual.params[1] == 0.0
    assert disarm.command == MavCmd.COMPONENT_ARM_DISARM and disarm.params[0] == 0.0


def test_missing_ack_is_retried_with_incremented_confirmation_then_times_out():
    tr = RecordingTransport()
    d = _dispatcher(tr, ack_timeout_ns=S, attempts=3)
    d.request(_req(), 0)
    for t in (S // 2, S, 2 * S, 3 * S):
        d.poll(t)
    assert [c.confirmation for _, c in tr.commands] == [0, 1, 2]
    (out,) = d.outcomes
    assert out.result is MavResult.TIMEOUT and out.attempts == 3 and not out.acked
    assert tr.texts[-1].severity == int(Severity.CRITICAL)
    assert "TIMEOUT" in tr.texts[-1].text


def test_denied_ack_ends_the_command_and_says_so_as_critical():
    tr = RecordingTransport()
    d = _dispatcher(tr)
    d.request(_req(), 0)
    d.on_ack(CommandAck(176, int(MavResult.DENIED), 1, 191), 10)
    assert d.outcomes[0].result is MavResult.DENIED
    assert tr.texts[-1].text == "Action HOLD failed: DENIED"


def test_ack_for_another_command_or_system_is_ignored():
    tr = RecordingTransport()
    d = _dispatcher(tr)
    d.request(_req(), 0)
    assert not d.on_ack(CommandAck(511, 0, 1, 191), 10)  # a SET_MESSAGE_INTERVAL ack
    assert not d.on_ack(CommandAck(176, 0, 7, 191), 10)  # addressed to system 7
    assert d.in_flight and d.outcomes == []


def test_in_progress_ack_waits_for_the_final_ack_without_resending():
    tr = RecordingTransport()
    d = _dispatcher(tr, ack_timeout_ns=S)
    d.request(_req(), 0)
    d.on_ack(CommandAck(176, int(MavResult.IN_PROGRESS), 1, 191), S // 2)
    d.poll(2 * S)  # past the normal timeout, within the in-progress wait
    assert len(tr.commands) == 1 and d.in_flight
    d.on_ack(CommandAck(176, 0, 1, 191), 3 * S)
    assert d.outcomes[0].acked


def test_no_action_records_the_request_as_suppressed_and_sends_nothing():
    tr = RecordingTransport()
    d = _dispatcher(tr, enabled=False)
    d.request(_req(5), 5)
    d.poll(S)
    assert tr.commands == []
    (out,) = d.outcomes
    assert out.suppressed and out.result is None and out.t_ns == 5


def test_warn_only_action_never_sends_a_command():
    tr = RecordingTransport()
    d = _dispatcher(tr, action=StopAction.WARN_ONLY)
    d.request(_req(), 0)
    assert tr.commands == [] and d.outcomes[0].suppressed


def test_request_before_the_autopilot_is_known_is_sent_once_it_is():
    tr = RecordingTransport()
    d = _dispatcher(tr, target=None)
    d.request(_req(), 0)
    d.poll(S)
    assert tr.commands == []
    d.set_target(3, 1, own_system=3)
    d.poll(2 * S)
    assert [c.target_system for _, c in tr.commands] == [3]


def test_second_request_joins_the_one_in_flight_and_none_is_resent_after_acceptance():
    tr = RecordingTransport()
    d = _dispatcher(tr)
    d.request(_req(0), 0)
    d.request(ActionRequest(1, Requirement.HE, "violated"), 1)
    assert len(tr.commands) == 1
    d.on_ack(CommandAck(176, 0, 1, 191), 2)
    d.request(_req(3), 3)
    assert len(tr.commands) == 1 and len(d.outcomes) == 1
    d.reset()  # a new taxi run re-arms the action
    d.request(_req(4), 4)
    assert len(tr.commands) == 2


def test_simulated_autopilot_callback_acks_through_the_driver_loop():
    applied = []

    def autopilot(cmd: CommandLong, t_ns: int) -> CommandAck:
        applied.append((t_ns, int(cmd.params[1])))
        return CommandAck(int(cmd.command), 0, 1, 191)

    tr = RecordingTransport(autopilot)
    d = _dispatcher(tr)
    d.request(_req(7), 7)
    assert applied == [(7, 4)] and d.in_flight  # the ACK arrives one loop step later
    tr.deliver_acks(d, 8)
    assert d.outcomes[0].acked and d.outcomes[0].done_t_ns == 8


def test_alert_goes_out_as_statustext_with_its_severity():
    tr = RecordingTransport()
    d = _dispatcher(tr)
    a = Alert(
        3,
        Severity.WARNING,
        Requirement.CTE,
        "CTE breach in 2s q99.5 +0.8m",
        AlertKind.PREDICTED_VIOLATION,
    )
    d.send_alert(a, 3)
    assert tr.texts[0].severity == 4 and tr.texts[0].text == a.text
    assert d.alerts_by_severity == {4: 1}


class _FakeLink:
    def __init__(self):
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)


def test_link_transport_chunks_long_texts_and_sends_commands():
    link = _FakeLink()
    tr = LinkTransport(link)
    tr.send_statustext(2, "x" * 120, 0)
    tr.send_statustext(6, "short", 0)
    texts = [m for m in link.sent if isinstance(m, StatusText)]
    assert [len(t.text) for t in texts] == [50, 50, 20, 5]
    assert texts[0].id != 0 and texts[0].id == texts[2].id and texts[3].id == 0
    d = _dispatcher(tr)
    d.request(_req(), 0)
    assert isinstance(link.sent[-1], CommandLong)
