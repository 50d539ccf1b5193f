"""What the monitor's decisions do: Alert -> STATUSTEXT, ActionRequest -> the configured action.

One dispatcher for every driver, so live running, replay and simulation share the action
semantics (DESIGN.md "one pipeline, three drivers"); only the :class:`ActionTransport` differs:

- live: :class:`LinkTransport` sends STATUSTEXT and COMMAND_LONG on a ``MavlinkLink``;
- replay / in-process simulation: :class:`RecordingTransport` keeps what would have been sent
  and, for simulation, hands each command to a callback that applies it to the world and answers
  like an autopilot (the COMMAND_ACK goes back through :meth:`ActionDispatcher.on_ack`).

The command runs as a ``mavlink_io.commands.CommandTransaction`` stepped from the driver's loop
(:meth:`ActionDispatcher.poll`), never blocking it: the monitor keeps forecasting while the
autopilot answers, retries and timeouts happen on the driver's clock (int ns).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from companion.decisions import ActionRequest, Alert, AlertKind, CycleResult, Requirement, Severity
from mavlink_io.commands import CommandTransaction, MavResult
from mavlink_io.messages import CommandAck, CommandLong
from mavlink_io.profiles import AutopilotProfile, StopAction, action_command


def for_pilot(alert: Alert) -> bool:
    """Whether an alert goes out as STATUSTEXT (every ground station shows it) or only to the
    cycle log and console. The pilot needs what calls for attention or closes it: predicted
    breaches and their escalation and clear, action outcomes, and the monitor's own health
    (it cannot monitor, and when it can again). A taxi run starting or ending is the pilot's
    own doing: log only."""
    return alert.kind is not AlertKind.EPISODE


class ActionTransport(Protocol):
    """Where the dispatcher's messages go. ``severity`` is MAV_SEVERITY (0..7)."""

    def send_statustext(self, severity: int, text: str, t_ns: int) -> None: ...

    def send_command(self, command: CommandLong, t_ns: int) -> None: ...


@dataclass(frozen=True, slots=True)
class ActionOutcome:
    """One requested action and how it ended.

    ``result`` is None while the command is in flight, ``MavResult.TIMEOUT`` when no ACK came
    after every retry; ``suppressed`` is True when actions are disabled (``--no-action``) or the
    profile is warn-only, in which case nothing was sent. Times in driver ns.
    """

    t_ns: int
    requirement: Requirement
    action: StopAction
    command: int | None
    result: MavResult | None
    attempts: int
    done_t_ns: int | None
    suppressed: bool
    reason: str

    @property
    def acked(self) -> bool:
        return self.result is MavResult.ACCEPTED


@dataclass(frozen=True, slots=True)
class SentText:
    """A STATUSTEXT as the recording transport kept it (driver ns, MAV_SEVERITY, text)."""

    t_ns: int
    severity: int
    text: str


class RecordingTransport:
    """Keeps everything instead of sending it (replay, in-process simulation, tests).

    ``on_command(command, t_ns) -> CommandAck | None``, when given, plays the autopilot: it
    applies the command to a simulated vehicle and returns the ACK (None: no answer, so the
    dispatcher's retry/timeout logic is exercised). ACKs are delivered by
    :meth:`deliver_acks` so they arrive one loop step later, as on a link.
    """

    def __init__(self, on_command: Callable[[CommandLong, int], CommandAck | None] | None = None):
        self.texts: list[SentText] = []
        self.commands: list[tuple[int, CommandLong]] = []
        self._on_command = on_command
        self._pending_acks: list[CommandAck] = []

    def send_statustext(self, severity: int, text: str, t_ns: int) -> None:
        self.texts.append(SentText(t_ns, int(severity), text))

    def send_command(self, command: CommandLong, t_ns: int) -> None:
        self.commands.append((t_ns, command))
        if self._on_command is not None:
            ack = self._on_command(command, t_ns)
            if ack is not None:
                self._pending_acks.append(ack)

    def deliver_acks(self, dispatcher: ActionDispatcher, t_ns: int) -> None:
        acks, self._pending_acks = self._pending_acks, []
        for ack in acks:
            dispatcher.on_ack(ack, t_ns)


class LinkTransport:
    """Sends on a ``mavlink_io.connection.MavlinkLink``: STATUSTEXT chunked beyond 50 bytes."""

    def __init__(self, link) -> None:
        from mavlink_io.statustext import StatusTextSender

        self.link = link
        self._texts = StatusTextSender()
        self.texts_sent = 0
        self.commands_sent = 0

    def send_statustext(self, severity: int, text: str, t_ns: int) -> None:
        for pkt in self._texts.packets(text, Severity(int(severity))):
            self.link.send(pkt)
        self.texts_sent += 1

    def send_command(self, command: CommandLong, t_ns: int) -> None:
        self.link.send(command)
        self.commands_sent += 1


class ActionDispatcher:
    """Turns each cycle's alerts and action requests into messages; tracks command outcomes.

    - ``profile``/``action``: the configured action per autopilot profile (``config.action``).
    - ``enabled``: False for ``--no-action`` (alerts still go out; requests are recorded as
      suppressed).
    - ``target``: (system, component) of the autopilot; None until learnt, in which case a
      request waits (recorded, sent once :meth:`set_target` is called).
    - ``ack_timeout_ns``/``attempts``: per-attempt wait and sends in all before TIMEOUT.

    One command is in flight at a time; a request while one is in flight joins it. A request
    after the action was ACCEPTED in the same taxi run is not re-sent (the vehicle is already
    in the commanded mode); a new taxi run (a cycle whose ``episode`` is active with a new
    index) re-arms it, as does :meth:`reset`.
    """

    def __init__(
        self,
        transport: ActionTransport,
        profile: AutopilotProfile,
        action: StopAction,
        enabled: bool = True,
        target: tuple[int, int] | None = None,
        ack_timeout_ns: int = 1_000_000_000,
        attempts: int = 3,
        own_system: int = 0,
    ) -> None:
        self.transport = transport
        self.profile = profile
        self.action = action
        self.enabled = enabled and action is not StopAction.WARN_ONLY
        self.target = target
        self.ack_timeout_ns = ack_timeout_ns
        self.attempts = attempts
        self.own_system = own_system
        self.outcomes: list[ActionOutcome] = []
        self.alerts_sent = 0
        self.alerts_by_severity: dict[int, int] = {}
        self._tx: CommandTransaction | None = None
        self._tx_request: ActionRequest | None = None
        self._waiting: ActionRequest | None = None
        self._accepted = False
        self._run_index: int | None = None  # taxi run the action is armed for

    # -- driver interface -------------------------------------------------------------------------
    def set_target(self, system_id: int, component_id: int, own_system: int | None = None) -> None:
        self.target = (system_id, component_id)
        if own_system is not None:
            self.own_system = own_system

    def reset(self) -> None:
        """A new taxi run: a later request acts again."""
        self._accepted = False

    def handle(self, result: CycleResult, now_ns: int) -> None:
        """Send the cycle's alerts a pilot needs (:func:`for_pilot`), start its action
        requests; a new taxi run re-arms the action."""
        ep = result.episode
        if ep.active and ep.index != self._run_index:
            self._run_index = ep.index
            self._accepted = False
        for alert in result.alerts:
            if for_pilot(alert):
                self.send_alert(alert, now_ns)
        for req in result.actions:
            self.request(req, now_ns)

    def send_alert(self, alert: Alert, now_ns: int) -> None:
        self.transport.send_statustext(int(alert.severity), alert.text, now_ns)
        self.alerts_sent += 1
        sev = int(alert.severity)
        self.alerts_by_severity[sev] = self.alerts_by_severity.get(sev, 0) + 1

    def request(self, req: ActionRequest, now_ns: int) -> None:
        if not self.enabled:
            self.outcomes.append(
                ActionOutcome(
                    req.t_ns, req.requirement, self.action, None, None, 0, None, True, req.reason
                )
            )
            return
        if self._tx is not None or self._accepted:
            return  # in flight, or already done this run: joining it is the safe choice
        if self.target is None:
            self._waiting = req
            return
        self._start(req, now_ns)

    def on_ack(self, ack: CommandAck, now_ns: int) -> bool:
        """Feed every COMMAND_ACK received; True when it answered our command."""
        tx = self._tx
        if tx is None or not tx.on_ack(ack, now_ns):
            return False
        if tx.done:
            self._finish(now_ns)
        return True

    def poll(self, now_ns: int) -> None:
        """Step the command state machine: first send, retries, timeout."""
        if self._waiting is not None and self.target is not None and self._tx is None:
            req, self._waiting = self._waiting, None
            self._start(req, now_ns)
        tx = self._tx
        if tx is None:
            return
        for cmd in tx.poll(now_ns):
            self.transport.send_command(cmd, now_ns)
        if tx.done:
            self._finish(now_ns)

    @property
    def in_flight(self) -> bool:
        return self._tx is not None

    # -- internals --------------------------------------------------------------------------------
    def _start(self, req: ActionRequest, now_ns: int) -> None:
        cmd = action_command(self.profile, self.action, *self.target)
        if cmd is None:
            return
        self._tx = CommandTransaction(
            cmd, self.ack_timeout_ns, self.attempts, own_system=self.own_system
        )
        self._tx_request = req
        self.poll(now_ns)

    def _finish(self, now_ns: int) -> None:
        tx, req = self._tx, self._tx_request
        self._tx, self._tx_request = None, None
        result = tx.result if tx.result is not None else MavResult.TIMEOUT
        self.outcomes.append(
            ActionOutcome(
                req.t_ns,
                req.requirement,
                self.action,
                int(tx.command.command),
                result,
                tx.attempts,
                now_ns,
                False,
                req.reason,
            )
        )
        name = self.action.value.upper()
        if result is MavResult.ACCEPTED:
            self._accepted = True
            self.transport.send_statustext(int(Severity.INFO), f"Action {name} accepted", now_ns)
        else:
            self.transport.send_statustext(
                int(Severity.CRITICAL), f"Action {name} failed: {result.name}", now_ns
            )
