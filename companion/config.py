"""Monitor configuration: YAML -> frozen typed objects, validated once at start-up.

A bad value raises :class:`companion.errors.ConfigError` naming the key (dotted path), the value
and what was expected; unknown keys are rejected; nothing is silently fixed. Defaults are the
paper's setup (thresholds 5 m / 5 deg, q = 0.995, dt 1 s) and the shipped models.

    cfg = load_config("configs/monitor.yaml")   # or default_config()
    text = to_yaml(cfg)                          # the effective config, written next to outputs

Units: SI inside; keys carry their unit (``_s``, ``_m``, ``_deg``, ``_hz``, ``_ms``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

from companion.decisions import Requirement
from companion.errors import ConfigError
from companion.scenario import CloudCover, PeriodOfDay, Weather
from geometry import KMWH_04, Centerline, Runway
from mavlink_io.profiles import PROFILES, AutopilotProfile, StopAction

if TYPE_CHECKING:  # pymavlink is imported only when a mapping is built
    from mavlink_io.decode import EstimatorMapping


# The autopilot profiles and their stop actions are mavlink_io's (one definition, pure module);
# re-exported here because they are configuration. ``ActionKind`` is the same Enum.
ActionKind = StopAction

DEFAULT_ACTION: dict[AutopilotProfile, StopAction] = {
    AutopilotProfile.ARDUPILOT_ROVER: StopAction.HOLD,
    AutopilotProfile.ARDUPILOT_PLANE: StopAction.MANUAL,
    AutopilotProfile.PX4: StopAction.HOLD,
}


def quantile_level(value: float, key: str, levels=None) -> float:
    """``value`` when it is one of the quantile levels the forecasters give (``levels``,
    default models.api.QUANTILES: every model trained here forecasts those); otherwise a
    ConfigError in one line naming them. A decision on another level would find no forecast
    to read: every requirement would be disabled without a word. One check for every decision
    quantile (the top-level policy, a requirement's own, ``replay --quantile``)."""
    if levels is None:
        from models.api import QUANTILES as levels
    for level in levels:
        if abs(value - level) < 1e-9:
            return level
    raise ConfigError(
        f"{key}: expected one of the models' quantile levels {list(levels)}, found {value!r}"
    )


def allowed_actions(profile: AutopilotProfile) -> tuple[StopAction, ...]:
    """The stop actions ``profile`` supports (mavlink_io.profiles.PROFILES)."""
    return PROFILES[profile].actions


class ControlMode(Enum):
    """When a control cycle (forecast + decision) runs."""

    ON_ESTIMATOR = "on-estimator"  # on each new EstimatorOutput
    FIXED_RATE = "fixed-rate"  # at ``rate_hz`` from MonitorCore.poll


@dataclass(frozen=True)
class PolicyConfig:
    """Alert policy (companion.policy). Cycles count control cycles of one requirement."""

    quantile: float = 0.995
    debounce_cycles: int = 2  # consecutive predicted cycles before the WARNING
    # False: the debounce holds back the WARNING only; a stop the intervention rule says is due
    # comes in the first predicted cycle, as with debounce_cycles 1 (companion/policy.py).
    debounce_holds_action: bool = True
    hysteresis_cycles: int = 5  # consecutive clear cycles before INFO "clear"
    cooldown_s: float = 10.0  # min time between two WARNINGs of one requirement
    escalate: bool = True
    escalate_after_s: float = 1.0  # WARNING persisting this long (s) -> CRITICAL + action
    escalate_within_s: float = 1.0  # breach predicted within this time -> CRITICAL at once
    escalate_on_violation: bool = True  # an actual violation while warned -> CRITICAL
    # The intervention's stricter rule: "persists"/"imminent" also need this quantile's max over
    # the horizon >= 0 (0: off) for intervene_cycles consecutive cycles.
    # Defaults from bench.policy_sweep over 150 scenarios (rover HOLD, shipped TFTs): the q0.95
    # forecast must breach within 2 s before the action. Out of sample: cte 0.93 prevented,
    # 0.3-2.4 false interventions/h depending on the draw (docs/CLOSED_LOOP.md).
    intervene_quantile: float = 0.95
    intervene_cycles: int = 1
    intervene_within_s: float = 2.0  # > 0: that quantile's breach within this time (s); 0: any
    intervene_margin: float = 0.0  # > 0: also |metric| >= threshold - margin (m / deg); 0: off
    # Online adaptation of the decision threshold (companion/adaptation.py: conformal quantile
    # tracking): largest change per realised step and largest offset, requirement units (m /
    # deg). adapt_step 0: off (the live coverage of the decision quantile is still measured).
    adapt_step: float = 0.0
    adapt_bound: float = 0.0


@dataclass(frozen=True)
class RequirementConfig:
    """One requirement: threshold in the requirement's units (m or deg), its model, and its own
    alert policy (``policy``: None = the top-level ``MonitorConfig.policy``)."""

    requirement: Requirement
    enabled: bool = True
    threshold: float = 5.0
    model: str = ""  # "default:cte" / "default:he" or a path to an artifact
    intervene: bool = True  # escalation sends the action (False: "action: warn", alerts only)
    policy: PolicyConfig | None = None


@dataclass(frozen=True)
class ActionConfig:
    """Which autopilot, and what an escalation asks it to do (WARN_ONLY: nothing)."""

    profile: AutopilotProfile = AutopilotProfile.ARDUPILOT_PLANE
    action: StopAction = StopAction.MANUAL

    @property
    def acts(self) -> bool:
        return self.action is not StopAction.WARN_ONLY


@dataclass(frozen=True)
class StoppingConfig:
    """How the vehicle stops after the action: the model the intervention rule compares the
    forecast's breach time with (companion/stopping.py). ``model``: ``measured`` (the profile
    and action's model measured in ArduPilot SITL), ``coast``/``brake``/``pilot`` (the numbers
    below; None = the measured ones), or ``constant`` (the old rule: the breach within
    ``policy.intervene_within_s``)."""

    model: str = "measured"
    dead_time_s: float | None = None
    tau_s: float | None = None
    decel_mps2: float | None = None
    latency_s: float = 0.1
    margin_s: float = 1.0  # extra time before the breach (companion/stopping.py, docs/SITL.md)
    learn: bool = True  # refine the model from the stops the monitor observes
    prior_stops: float = 3.0  # weight of the configured model against observed stops

    def stop_model(self, profile: AutopilotProfile, action: StopAction):
        """The companion.stopping.StopModel these settings describe (None: ``constant``)."""
        from dataclasses import replace

        from companion.stopping import StopKind, StopModel, measured_model

        if self.model == "constant":
            return None
        base = measured_model(profile.value, action.value) or StopModel()
        if self.model != "measured":
            base = replace(base, kind=StopKind(self.model))
        kw = {"latency_s": self.latency_s, "margin_s": self.margin_s}
        for key, name in (("dead_s", "dead_time_s"), ("tau_s", "tau_s")):
            if getattr(self, name) is not None:
                kw[key] = getattr(self, name)
        if self.decel_mps2 is not None:
            kw["decel_mps2"] = self.decel_mps2
        return replace(base, **kw)


STOP_MODELS = ("measured", "coast", "brake", "pilot", "constant")


@dataclass(frozen=True)
class ControlConfig:
    mode: ControlMode = ControlMode.ON_ESTIMATOR
    rate_hz: float = 10.0  # used in fixed-rate mode


@dataclass(frozen=True)
class HealthConfig:
    telemetry_timeout_s: float = 1.0  # no PositionFix for this long -> TELEMETRY_STALE
    # No EstimatorOutput for this long -> ESTIMATOR_SILENT. Above 2 periods of a 1 Hz estimator
    # (the emulator's rate) so one late or lost output does not flap the health state.
    estimator_timeout_s: float = 2.5
    forecaster_deadline_ms: float = 20.0  # one requirement's predict() over this -> DEADLINE
    glitch_window_s: float = 5.0  # GPS_GLITCH shown while a rejection is this recent


@dataclass(frozen=True)
class FusionConfig:
    gps_sigma_m: float = 0.5  # lateral position noise of one fix
    gps_vel_sigma_mps: float = 0.2  # lateral velocity noise of one fix
    heading_sigma_deg: float = 1.0  # heading noise (ATTITUDE yaw / VFR_HUD / GPI hdg)
    lateral_accel_sigma_mps2: float = 0.5  # process noise (white acceleration)
    yaw_accel_sigma_degps2: float = 5.0
    gate_sigma: float = 4.0  # Mahalanobis gate (sigmas) on the innovation
    max_rejects: int = 5  # consecutive rejections -> reset to the measurement (divergence)
    coast_s: float = 2.0  # fused state valid this long after the last accepted fix
    max_cte_sd_m: float = 3.0  # covariance above this -> FUSION_DIVERGED
    # Heading from the course over ground while faster than this (m/s; 0: yaw only): an EKF's
    # yaw can be degrees off, a wheeled vehicle's track is not (docs/SITL.md).
    course_min_speed_mps: float = 2.0


@dataclass(frozen=True)
class TrackerConfig:
    start_speed_mps: float = 1.0  # moving on the runway faster than this starts a run
    stop_speed_mps: float = 0.3
    stop_hold_s: float = 3.0  # slower than stop_speed this long ends the run
    lateral_margin_m: float = 5.0  # beyond the runway edge by this much = left the runway
    longitudinal_margin_m: float = 100.0
    night_sun_elevation_deg: float = -6.0  # sun below this -> NIGHT (civil twilight)


@dataclass(frozen=True)
class ScenarioConfig:
    cloud: CloudCover = CloudCover.NONE  # static covariate; the app may override at run time
    period: PeriodOfDay | None = None  # None: from UTC time and sun elevation
    period_fallback: PeriodOfDay = PeriodOfDay.AFTERNOON  # while UTC is unknown
    # The lane-keeping ADS's covariates (its forecaster reads them; the ACT's do not).
    weather: Weather = Weather.CLEAR
    intensity_pct: float = 0.0


@dataclass(frozen=True)
class MavlinkConfig:
    component_id: int = 191
    signing_key: Path | None = None
    estimator: EstimatorMapping | None = None  # None: mavlink_io defaults
    # The autopilot we monitor and command: None learns it from the first vehicle HEARTBEAT.
    autopilot_sysid: int | None = None
    # After the autopilot's heartbeat has been silent for the link-lost time, follow the next
    # vehicle heard (announced to the pilot). Off: the first one learnt stays the only target.
    follow_new_autopilot: bool = False

    def estimator_mapping(self) -> EstimatorMapping:
        """The configured mapping, or mavlink_io's default one."""
        if self.estimator is not None:
            return self.estimator
        from mavlink_io.decode import EstimatorMapping

        return EstimatorMapping()


@dataclass(frozen=True)
class MonitorConfig:
    runway: Centerline = KMWH_04  # a Runway, or a Track from the config's `track:` section
    # Each requirement's own decision quantile, debounce and online adaptation (docs/ALARMS.md:
    # chosen on seeds 7000-7149 with bench.policy_sweep, adaptation with bench.shifted_worlds).
    cte: RequirementConfig = RequirementConfig(
        Requirement.CTE,
        model="default:cte",
        # The action comes when the vehicle's stop needs it (the intervention gate,
        # companion/stopping.py), never held back by a debounce or a persistence wait: through
        # ArduRover SITL the two control periods they cost let a third of the drifts cross 5 m
        # (docs/SITL.md). The WARNING alone waits for a second predicted cycle: 27 % fewer
        # false warnings, every action at the same time (docs/ALARMS.md).
        policy=PolicyConfig(
            quantile=0.975,
            debounce_cycles=2,
            debounce_holds_action=False,
            escalate_after_s=0.0,
            adapt_step=0.1,
            adapt_bound=1.5,
        ),
    )
    # he warns but does not intervene by default: its forecaster's precision is too low for a
    # stop (bench/policy_sweep.py: he-driven holds were 11 of 17 false interventions).
    he: RequirementConfig = RequirementConfig(
        Requirement.HE,
        model="default:he",
        intervene=False,
        # Two predicted cycles before the WARNING: half the false warnings, 1.0 s of median
        # lead instead of 1.8 s (docs/ALARMS.md).
        policy=PolicyConfig(quantile=0.95, debounce_cycles=2, adapt_step=0.2, adapt_bound=3.0),
    )
    policy: PolicyConfig = PolicyConfig()
    action: ActionConfig = ActionConfig()
    control: ControlConfig = ControlConfig()
    health: HealthConfig = HealthConfig()
    fusion: FusionConfig = FusionConfig()
    tracker: TrackerConfig = TrackerConfig()
    scenario: ScenarioConfig = ScenarioConfig()
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    stopping: StoppingConfig = StoppingConfig()
    source: str = "<default>"  # where it was loaded from (for messages)

    def requirement(self, r: Requirement) -> RequirementConfig:
        return self.cte if r is Requirement.CTE else self.he

    def policy_for(self, r: Requirement) -> PolicyConfig:
        """Requirement ``r``'s alert policy: its own, else the top-level one."""
        own = self.requirement(r).policy
        return self.policy if own is None else own

    @property
    def enabled_requirements(self) -> tuple[Requirement, ...]:
        return tuple(r for r in Requirement if self.requirement(r).enabled)


def default_config() -> MonitorConfig:
    """The shipped defaults (KMWH 04, shipped models, paper thresholds, Plane MANUAL)."""
    return MonitorConfig()


def load_config(path: str | Path) -> MonitorConfig:
    """Read a monitor YAML file; see configs/monitor.yaml for every key."""
    from companion._config_parse import parse_monitor

    return parse_monitor(_read_yaml(Path(path)), Path(path))


def load_runway(path: str | Path) -> Runway:
    """Read a runway YAML file (configs/runway_kmwh.yaml)."""
    from companion._config_parse import parse_runway

    return parse_runway(_read_yaml(Path(path)), "runway", Path(path).parent)


def config_from_dict(data: dict[str, Any], base_dir: str | Path = ".") -> MonitorConfig:
    """Build a config from an already-parsed mapping (relative paths against ``base_dir``)."""
    from companion._config_parse import parse_monitor

    return parse_monitor(data, Path(base_dir) / "<dict>")


def to_dict(cfg: MonitorConfig) -> dict[str, Any]:
    """The effective config as plain YAML types; ``config_from_dict(to_dict(c)) == c``."""
    return _dump_monitor(cfg)


def to_yaml(cfg: MonitorConfig) -> str:
    """The effective config as YAML text (write it next to every run's outputs)."""
    import yaml

    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def _read_yaml(path: Path) -> Any:
    import yaml

    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"config file {str(path)!r}: cannot read ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {str(path)!r}: invalid YAML ({exc})") from None


def _plain(dc: Any) -> dict[str, Any]:
    return {f.name: getattr(dc, f.name) for f in fields(dc)}


def _dump_requirement(cfg: MonitorConfig, r: RequirementConfig, unit_key: str) -> dict[str, Any]:
    d = {
        "enabled": r.enabled,
        unit_key: r.threshold,
        "model": r.model,
        "action": "intervene" if r.intervene else "warn",
    }
    # Always written ({} = the top-level policy), so a reload does not apply built-in overrides.
    own = _plain(cfg.policy_for(r.requirement))
    d["policy"] = {k: v for k, v in own.items() if getattr(cfg.policy, k) != v}
    return d


def _dump_monitor(cfg: MonitorConfig) -> dict[str, Any]:
    rw = cfg.runway
    est = cfg.mavlink.estimator
    if est is None:
        from mavlink_io.decode import EstimatorMapping

        est = EstimatorMapping()
    if isinstance(rw, Runway):
        path = {
            "runway": {
                "name": rw.name,
                "threshold": {"lat_deg": rw.threshold_lat_deg, "lon_deg": rw.threshold_lon_deg},
                "heading_deg": math.degrees(rw.heading_rad),
                "length_m": rw.length_m,
                "width_m": rw.width_m,
                "elevation_m": rw.elevation_m,
            }
        }
    else:
        from companion._config_track import dump_track

        path = {"track": dump_track(rw)}
    return {
        "version": 1,
        **path,
        "requirements": {
            "cte": _dump_requirement(cfg, cfg.cte, "threshold_m"),
            "he": _dump_requirement(cfg, cfg.he, "threshold_deg"),
        },
        "policy": _plain(cfg.policy),
        "action": {"profile": cfg.action.profile.value, "action": cfg.action.action.value},
        "control": {"mode": cfg.control.mode.value, "rate_hz": cfg.control.rate_hz},
        "health": _plain(cfg.health),
        "fusion": _plain(cfg.fusion),
        "tracker": _plain(cfg.tracker),
        "stopping": _plain(cfg.stopping),
        "scenario": {
            "cloud": cfg.scenario.cloud.name.lower(),
            "period": "auto" if cfg.scenario.period is None else cfg.scenario.period.name.lower(),
            "period_fallback": cfg.scenario.period_fallback.name.lower(),
            "weather": cfg.scenario.weather.name.lower(),
            "intensity_pct": cfg.scenario.intensity_pct,
        },
        "mavlink": {
            "component_id": cfg.mavlink.component_id,
            "autopilot_sysid": cfg.mavlink.autopilot_sysid,
            "follow_new_autopilot": cfg.mavlink.follow_new_autopilot,
            "signing_key": None
            if cfg.mavlink.signing_key is None
            else str(cfg.mavlink.signing_key),
            "estimator": {
                "transport": est.transport.value,
                "cte_name": est.cte_name,
                "he_name": est.he_name,
                "debug_vect_name": est.debug_vect_name,
                "he_unit": est.he_unit.value,
                "source_system": est.source_system,
                "steer_name": est.steer_name,
            },
        },
    }
