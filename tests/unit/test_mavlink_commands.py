"""COMMAND_LONG retry/timeout state machine, profiles and helpers (pure, no sleeping)."""

import pytest

from mavlink_io.commands import (
    CommandError,
    CommandTransaction,
    MavCmd,
    MavResult,
    arm_disarm_command,
    set_mode_command,
)
from mavlink_io.errors import MavlinkIOError
from mavlink_io.messages import CommandAck
from mavlink_io.profiles import AutopilotProfile, StopAction, action_command, profile_info

S = 1_000_000_000


def _tx(**kw):
    return CommandTransaction(set_mode_command(1, 1, 4), timeout_ns=S, **kw)


def test_set_mode_uses_custom_mode_flag_and_mode_in_param2():
    c = set_mode_command(1, 1, 4)
    assert c.command == 176 and c.params[0] == 1.0 and c.params[1] == 4.0


def test_first_poll_sends_confirmation_zero_then_waits():
    tx = _tx()
    (msg,) = tx.poll(0)
    assert msg.confirmation == 0
    assert tx.poll(S // 2) == ()


def test_timeout_resends_with_confirmation_incremented_then_gives_up():
    tx = _tx(attempts=3)
    sent = [m.confirmation for t in range(0, 4 * S + 1, S // 2) for m in tx.poll(t)]
    assert sent == [0, 1, 2]
    assert tx.done and tx.result is MavResult.TIMEOUT
    with pytest.raises(CommandError, match="MAV_CMD_DO_SET_MODE failed: TIMEOUT after 3"):
        tx.raise_for_result()


def test_ack_for_another_command_is_not_matched():
    tx = _tx()
    tx.poll(0)
    assert not tx.on_ack(CommandAck(MavCmd.COMPONENT_ARM_DISARM, 0), 1)
    assert not tx.done
    assert tx.on_ack(CommandAck(MavCmd.DO_SET_MODE, 0), 2)
    assert tx.raise_for_result() is MavResult.ACCEPTED


def test_ack_addressed_to_another_system_is_ignored():
    tx = _tx(own_system=1)
    tx.poll(0)
    assert not tx.on_ack(CommandAck(MavCmd.DO_SET_MODE, 0, target_system=9), 1)
    assert tx.on_ack(CommandAck(MavCmd.DO_SET_MODE, 0, target_system=1), 1)


def test_in_progress_waits_longer_before_resending():
    tx = _tx(in_progress_timeout_ns=5 * S)
    tx.poll(0)
    tx.on_ack(CommandAck(MavCmd.DO_SET_MODE, MavResult.IN_PROGRESS, progress=50), S // 2)
    assert not tx.done
    assert tx.poll(2 * S) == ()  # a plain timeout would have resent by now
    assert len(tx.poll(6 * S)) == 1
    tx.on_ack(CommandAck(MavCmd.DO_SET_MODE, MavResult.ACCEPTED), 6 * S + 1)
    assert tx.done and tx.result is MavResult.ACCEPTED


def test_denied_is_final_and_raises_naming_command_and_result():
    tx = CommandTransaction(arm_disarm_command(1, 1, arm=False))
    tx.poll(0)
    tx.on_ack(CommandAck(MavCmd.COMPONENT_ARM_DISARM, MavResult.DENIED), 1)
    assert tx.poll(10 * S) == ()
    with pytest.raises(CommandError, match="COMPONENT_ARM_DISARM failed: DENIED") as exc:
        tx.raise_for_result()
    assert exc.value.result is MavResult.DENIED


def test_profile_modes_match_the_autopilots():
    assert profile_info("ardupilot-rover").mode("HOLD") == 4
    assert profile_info(AutopilotProfile.ARDUPILOT_PLANE).mode("manual") == 0
    assert profile_info("px4").mode("HOLD") == (4 << 16) | (3 << 24)


def test_action_commands_per_profile():
    hold = action_command("ardupilot-rover", StopAction.HOLD, 1, 1)
    assert (hold.command, hold.params[1]) == (176, 4.0)
    disarm = action_command("ardupilot-plane", StopAction.DISARM, 1, 1)
    assert (disarm.command, disarm.params[0]) == (400, 0.0)
    assert action_command("ardupilot-plane", StopAction.WARN_ONLY, 1, 1) is None
    with pytest.raises(MavlinkIOError, match="'hold' is not available on ardupilot-plane"):
        action_command("ardupilot-plane", StopAction.HOLD, 1, 1)
    with pytest.raises(MavlinkIOError, match="expected one of"):
        profile_info("inav")
