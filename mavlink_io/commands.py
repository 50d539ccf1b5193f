"""COMMAND_LONG with COMMAND_ACK: a pure state machine and a thin blocking helper.

Protocol (MAVLINK.md): send, wait for a COMMAND_ACK whose ``command`` matches; on timeout
resend with ``confirmation`` incremented; after MAV_RESULT_IN_PROGRESS wait longer (the
autopilot promised a final ACK). The outcome is a ``MavResult``; ``CommandError`` names the
command and the result. Mode numbers per autopilot live in mavlink_io/profiles.py.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from enum import IntEnum

from mavlink_io.errors import MavlinkIOError
from mavlink_io.messages import CommandAck, CommandLong

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
ARM_FORCE_MAGIC = 21196.0  # param2 of COMPONENT_ARM_DISARM: override the autopilot's checks


class MavCmd(IntEnum):
    DO_SET_MODE = 176
    COMPONENT_ARM_DISARM = 400
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512


class MavResult(IntEnum):
    """MAV_RESULT, plus TIMEOUT (ours: no ACK after every retry)."""

    TIMEOUT = -1
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


def _command_name(command: int) -> str:
    try:
        return f"MAV_CMD_{MavCmd(command).name}"
    except ValueError:
        return f"MAV_CMD {command}"


class CommandError(MavlinkIOError):
    """A command ended in anything but ACCEPTED."""

    def __init__(self, command: int, result: MavResult, attempts: int) -> None:
        self.command = command
        self.result = result
        self.attempts = attempts
        super().__init__(
            f"{_command_name(command)} failed: {result.name} after {attempts} attempt(s)"
        )


def set_mode_command(target_system: int, target_component: int, custom_mode: int) -> CommandLong:
    """MAV_CMD_DO_SET_MODE: param1 = custom mode enabled, param2 = custom mode (float)."""
    return CommandLong(
        target_system,
        target_component,
        MavCmd.DO_SET_MODE,
        0,
        (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode), 0.0, 0.0, 0.0, 0.0, 0.0),
    )


def arm_disarm_command(
    target_system: int, target_component: int, arm: bool, force: bool = False
) -> CommandLong:
    """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 21196 to force."""
    return CommandLong(
        target_system,
        target_component,
        MavCmd.COMPONENT_ARM_DISARM,
        0,
        (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    )


def set_message_interval_command(
    target_system: int, target_component: int, message_id: int, interval_us: int
) -> CommandLong:
    """MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval (us; -1 disables)."""
    return CommandLong(
        target_system,
        target_component,
        MavCmd.SET_MESSAGE_INTERVAL,
        0,
        (float(message_id), float(interval_us), 0.0, 0.0, 0.0, 0.0, 0.0),
    )


class CommandTransaction:
    """One command until its final ACK or give-up. Pure: feed ``on_ack``, call ``poll``.

    ``timeout_ns``: wait per attempt; ``attempts``: sends in all (confirmation 0, 1, ...);
    ``in_progress_timeout_ns``: wait after an IN_PROGRESS ACK before resending.
    ``own_system``: our system id; ACKs addressed to another system are ignored (0 = any).
    """

    def __init__(
        self,
        command: CommandLong,
        timeout_ns: int = 1_000_000_000,
        attempts: int = 3,
        in_progress_timeout_ns: int = 5_000_000_000,
        own_system: int = 0,
    ) -> None:
        if attempts < 1:
            raise ValueError(f"attempts={attempts}: expected >= 1")
        self.command = command
        self.timeout_ns = timeout_ns
        self.max_attempts = attempts
        self.in_progress_timeout_ns = in_progress_timeout_ns
        self.own_system = own_system
        self.attempts = 0
        self.result: MavResult | None = None
        self.progress: int | None = None
        self._deadline_ns: int | None = None

    @property
    def done(self) -> bool:
        return self.result is not None and self.result is not MavResult.IN_PROGRESS

    def poll(self, now_ns: int) -> tuple[CommandLong, ...]:
        """What to send now: the first attempt, a retry after a timeout, or nothing."""
        if self.done:
            return ()
        if self._deadline_ns is not None and now_ns < self._deadline_ns:
            return ()
        if self.attempts >= self.max_attempts:
            self.result = MavResult.TIMEOUT
            return ()
        c = self.command
        msg = CommandLong(c.target_system, c.target_component, c.command, self.attempts, c.params)
        self.attempts += 1
        self._deadline_ns = now_ns + self.timeout_ns
        return (msg,)

    def on_ack(self, ack: CommandAck, now_ns: int) -> bool:
        """Feed any COMMAND_ACK; True when it was ours (and was taken into account)."""
        if self.done or ack.command != self.command.command:
            return False
        if self.own_system and ack.target_system not in (0, self.own_system):
            return False
        try:
            result = MavResult(ack.result)
        except ValueError:
            result = MavResult.FAILED
        self.result = result
        if result is MavResult.IN_PROGRESS:
            self.progress = ack.progress
            self._deadline_ns = now_ns + self.in_progress_timeout_ns
        return True

    def raise_for_result(self) -> MavResult:
        """Return ACCEPTED, or raise CommandError naming the command and the result."""
        if self.result is not MavResult.ACCEPTED:
            raise CommandError(
                self.command.command, self.result or MavResult.TIMEOUT, self.attempts
            )
        return self.result


def run_command(
    link,
    command: CommandLong,
    timeout_s: float = 1.0,
    attempts: int = 3,
    clock_ns: Callable[[], int] = time.monotonic_ns,
    on_packet: Callable[[object, int], None] | None = None,
) -> MavResult:
    """Blocking helper: send ``command`` on a MavlinkLink until it is ACCEPTED.

    Other packets received meanwhile go to ``on_packet(packet, t_ns)`` so the caller's
    decoder misses nothing. Raises CommandError for any other outcome.
    """
    tx = CommandTransaction(command, int(timeout_s * 1e9), attempts, own_system=link.source_system)
    while not tx.done:
        now = clock_ns()
        for out in tx.poll(now):
            link.send(out)
        if tx.done:
            break
        for pkt in link.recv(timeout_s=0.02):
            t = clock_ns()
            msg = pkt.message()
            if isinstance(msg, CommandAck):
                tx.on_ack(msg, t)
            if on_packet is not None:
                on_packet(pkt, t)
    return tx.raise_for_result()
