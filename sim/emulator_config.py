"""Configuration and results of the autopilot emulator (sim/emulator.py), kept apart so the
emulator module stays about its loop. Pure data; ``config_from_args`` maps the CLI namespace of
sim/emulator_args.py onto ``EmulatorConfig`` (reading the signing key file, if one is named)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from companion.scenario import Scenario
from mavlink_io.decode import EstimatorMapping
from mavlink_io.profiles import AutopilotProfile
from sim.ads.scenarios import AdsScenario


@dataclass(frozen=True)
class FaultConfig:
    """Fault injection. Intervals are (start_s, end_s) of simulated time."""

    gps_dropouts: tuple[tuple[float, float], ...] = ()
    estimator_silences: tuple[tuple[float, float], ...] = ()
    packet_loss: float = 0.0  # probability each sent packet is dropped
    garbage_hz: float = 0.0  # bursts of random bytes / truncated packets per simulated s
    estimator_nan: float = 0.0  # probability an estimator output is NaN
    # The link is dead (nothing sent, nothing received: a cable pulled, a radio out of range).
    link_losses: tuple[tuple[float, float], ...] = ()
    # The autopilot reboots at these simulated times: silent for ``reboot_s``, then
    # time_boot_ms and sequence numbers restart and the stream rates are back to the defaults
    # (or off, ``streams_after_reboot=False``, until somebody asks again).
    reboots: tuple[float, ...] = ()
    reboot_s: float = 2.0
    streams_after_reboot: bool = True


@dataclass(frozen=True)
class EmulatorConfig:
    profile: AutopilotProfile = AutopilotProfile.ARDUPILOT_PLANE
    seed: int = 0
    speedup: float = 1.0
    scenario: Scenario | None = None  # None: drawn from ``seed``
    duration_s: float | None = None  # None: until the run ends (taxi done or stopped)
    linger_s: float = 3.0  # simulated seconds of telemetry after the run ended
    pilot_reaction_s: float = 1.0
    message_interval_supported: bool = True
    # Plane refuses an unforced disarm while it thinks it is flying; None: never refuse.
    refuse_disarm_above_mps: float | None = None
    # The autopilot's yaw as ArduPilot SITL's EKF reads it (sim/emulator_telemetry.py
    # MEASURED_YAW_ERROR, per profile); False: the true heading.
    yaw_error: bool = True
    system_id: int = 1
    component_id: int = 1
    mapping: EstimatorMapping = field(default_factory=EstimatorMapping)
    faults: FaultConfig = field(default_factory=FaultConfig)
    # 32-byte MAVLink 2 signing key: sign everything sent, accept only correctly signed packets
    # (ArduPilot with signing enabled). None: no signing, unsigned packets accepted.
    signing_key: bytes | None = field(default=None, repr=False)
    # The lane-keeping ADS instead of the taxiing aircraft (sim/ads/emulation.py): the car on
    # the built-in circuit in this weather; ``mapping`` then names a steering estimator.
    ads: AdsScenario | None = None


@dataclass(frozen=True)
class ReceivedText:
    t_s: float  # simulated time of arrival
    severity: int
    text: str
    src_system: int
    src_component: int


@dataclass(frozen=True)
class EmulatorSummary:
    seed: int
    profile: str
    start_cte_m: float
    start_he_deg: float
    sim_time_s: float
    first_cte_violation_s: float | None
    first_he_violation_s: float | None
    max_abs_cte_m: float
    max_abs_he_deg: float
    left_runway: bool
    mode: str
    armed: bool
    stopped_s: float | None
    pilot_took_over_s: float | None
    mode_changes: tuple[tuple[float, str], ...]
    commands: tuple[tuple[float, int, int], ...]  # (t_s, command, result)
    statustexts: tuple[ReceivedText, ...]
    packets_sent: int
    packets_dropped: int
    packets_received: int
    garbage_bursts: int
    signing: bool  # --signing-key given: only correctly signed packets were accepted
    rejected_unsigned: int  # dropped: no signature (MAVLink 2 unsigned, or MAVLink 1)
    rejected_bad_signature: int  # dropped: signed, but wrong key or a replayed/old timestamp
    departures: int = 0  # ADS: times the car left the track (and was reset)
    first_departure_s: float | None = None

    def to_json(self) -> str:
        return json.dumps(asdict(self))


def _refuse_disarm(args) -> float | None:
    v = getattr(args, "refuse_disarm_above", None)
    if v is not None:
        return v
    from sim.stops import REFUSES_DISARM_ABOVE_MPS

    return REFUSES_DISARM_ABOVE_MPS.get(args.profile)


def config_from_args(args) -> EmulatorConfig:
    """The namespace of sim/emulator_args.py (plus ``seed``) -> EmulatorConfig."""
    faults = FaultConfig(
        gps_dropouts=tuple(args.gps_dropout),
        estimator_silences=tuple(args.estimator_silence),
        packet_loss=args.packet_loss,
        garbage_hz=args.garbage,
        estimator_nan=args.estimator_nan,
        link_losses=tuple(getattr(args, "link_loss", ())),
        reboots=tuple(getattr(args, "reboot_at", ())),
    )
    from sim.episode import make_scenario

    seed = int(getattr(args, "seed", 0) or 0)
    key_file = getattr(args, "signing_key", None)
    key = None
    if key_file:
        from mavlink_io.signing import load_signing_key

        key = load_signing_key(key_file)  # SigningKeyError: one line, exit status 2
    # The same scenario `companion sim --seed S` simulates offline (with its overrides).
    scenario = make_scenario(
        seed,
        getattr(args, "period", None),
        getattr(args, "cloud", None),
        getattr(args, "start_cte", None),
        getattr(args, "start_he", None),
    )
    from sim.ads.emulation import ads_from_args

    ads, mapping = ads_from_args(args)
    return EmulatorConfig(
        mapping=mapping,
        ads=ads,
        profile=AutopilotProfile(args.profile),
        seed=seed,
        scenario=scenario,
        speedup=args.speedup,
        duration_s=args.duration,
        pilot_reaction_s=args.pilot_reaction,
        message_interval_supported=not args.no_message_interval,
        refuse_disarm_above_mps=_refuse_disarm(args),
        faults=faults,
        signing_key=key,
    )
