"""YAML mapping <-> MonitorConfig. Every error names the dotted key, the value and the expectation.

Kept apart from companion/config.py (the typed objects) so each file has one job.
"""

from __future__ import annotations

import math
from dataclasses import fields
from enum import Enum
from pathlib import Path
from typing import Any

from companion.config import (
    DEFAULT_ACTION,
    STOP_MODELS,
    ActionConfig,
    AutopilotProfile,
    ControlConfig,
    ControlMode,
    FusionConfig,
    HealthConfig,
    MavlinkConfig,
    MonitorConfig,
    PolicyConfig,
    RequirementConfig,
    ScenarioConfig,
    StopAction,
    StoppingConfig,
    TrackerConfig,
    allowed_actions,
    quantile_level,
)
from companion.decisions import Requirement
from companion.errors import ConfigError
from companion.scenario import CloudCover, PeriodOfDay, Weather
from geometry import KMWH_04, Runway

_MISSING = object()
_COMPONENT_IDS = (191, 192, 193, 194)  # MAV_COMP_ID_ONBOARD_COMPUTER .. 4


class _Section:
    """One mapping of the YAML tree: typed getters that raise ConfigError, unknown-key check."""

    def __init__(self, data: Any, key: str) -> None:
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{key}: expected a mapping, found {data!r}")
        self.data = data
        self.key = key
        self.used: set[str] = set()

    def _k(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        self.used.add(name)
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise ConfigError(f"{self._k(name)}: missing (required)")
        return default

    def has(self, name: str) -> bool:
        return name in self.data

    def section(self, name: str) -> _Section:
        return _Section(self.raw(name, {}), self._k(name))

    def number(self, name: str, default: Any = _MISSING, lo=None, hi=None, lo_open=False):
        v = self.raw(name, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{self._k(name)}: expected a finite number, found {v!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            rel = ">" if lo_open else ">="
            raise ConfigError(f"{self._k(name)}: expected a number {rel} {lo}, found {v!r}")
        if hi is not None and v > hi:
            raise ConfigError(f"{self._k(name)}: expected a number <= {hi}, found {v!r}")
        return float(v)

    def integer(self, name: str, default: Any = _MISSING, lo=None, hi=None) -> int:
        v = self.raw(name, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{self._k(name)}: expected an integer, found {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise ConfigError(f"{self._k(name)}: expected an integer in [{lo}, {hi}], found {v!r}")
        return v

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        v = self.raw(name, default)
        if not isinstance(v, bool):
            raise ConfigError(f"{self._k(name)}: expected true or false, found {v!r}")
        return v

    def string(self, name: str, default: Any = _MISSING) -> str:
        v = self.raw(name, default)
        if not isinstance(v, str) or not v:
            raise ConfigError(f"{self._k(name)}: expected a non-empty string, found {v!r}")
        return v

    def enum(self, name: str, cls: type[Enum], default: Any = _MISSING):
        """String enums by value, integer enums (PeriodOfDay, CloudCover) by lower-case name."""
        v = self.raw(name, default)
        if isinstance(v, cls):
            return v
        choices = {m.value if isinstance(m.value, str) else m.name.lower(): m for m in cls}
        if not isinstance(v, str) or v.lower() not in choices:
            raise ConfigError(f"{self._k(name)}: expected one of {sorted(choices)}, found {v!r}")
        return choices[v.lower()]

    def finish(self) -> None:
        unknown = sorted(set(map(str, self.data)) - self.used)
        if unknown:
            raise ConfigError(
                f"{self._k(unknown[0])}: unknown key (value {self.data[unknown[0]]!r}); "
                f"expected one of {sorted(self.used)}"
            )


def _path(value: str, base: Path) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def _latlon(s: _Section, name: str) -> tuple[float, float]:
    sec = s.section(name)
    lat = sec.number("lat_deg", lo=-90.0, hi=90.0)
    lon = sec.number("lon_deg", lo=-180.0, hi=180.0)
    sec.finish()
    return lat, lon


def parse_runway(data: Any, key: str, base: Path) -> Runway:
    """Runway: ``threshold`` + ``far_end``, or ``threshold`` + ``heading_deg`` + ``length_m``."""
    if isinstance(data, str):  # a file reference, relative to the referring file
        from companion.config import _read_yaml

        path = _path(data, base)
        return parse_runway(_read_yaml(path), f"{key} ({path})", path.parent)
    s = _Section(data, key)
    name = s.string("name", "runway")
    threshold = _latlon(s, "threshold")
    width = s.number("width_m", lo=0.0, lo_open=True)
    elevation = s.number("elevation_m", 0.0, lo=-500.0, hi=9000.0)
    if s.has("far_end"):
        if s.has("heading_deg") or s.has("length_m"):
            raise ConfigError(
                f"{key}: expected far_end OR heading_deg+length_m, found both "
                f"(far_end={s.data['far_end']!r}, heading_deg={s.data.get('heading_deg')!r})"
            )
        far = _latlon(s, "far_end")
        rw = Runway.from_endpoints(name, threshold, far, width, elevation)
        if rw.length_m < 10.0:
            raise ConfigError(
                f"{key}.far_end: expected a point >= 10 m from the threshold, found {far!r} "
                f"({rw.length_m:.1f} m away)"
            )
    else:
        if not s.has("heading_deg"):
            raise ConfigError(
                f"{key}: expected far_end or heading_deg+length_m, found keys {sorted(s.data)}"
            )
        heading = s.number("heading_deg", lo=0.0, hi=360.0)
        length = s.number("length_m", lo=10.0)
        rw = Runway(
            name, threshold[0], threshold[1], math.radians(heading), length, width, elevation
        )
    s.finish()
    return rw


def _requirement(
    s: _Section, req: Requirement, base: Path, top_policy: PolicyConfig
) -> RequirementConfig:
    unit_key = "threshold_m" if req is Requirement.CTE else "threshold_deg"
    enabled = s.boolean("enabled", True)
    thr = s.number(unit_key, 5.0, lo=0.0, lo_open=True)
    model = s.string("model", f"default:{req.value}")
    builtin = MonitorConfig().requirement(req)  # the built-in per-requirement defaults
    act = s.string("action", "intervene" if builtin.intervene else "warn")
    if act not in ("intervene", "warn"):
        raise ConfigError(f"{s._k('action')}: expected 'intervene' or 'warn', found {act!r}")
    if not model.startswith("default:"):
        p = _path(model, base)
        if not p.is_file():
            raise ConfigError(
                f"{s._k('model')}: expected 'default:{req.value}' or an existing model file, "
                f"found {model!r} (no file at {p})"
            )
        model = str(p)
    # Its own policy: the keys given override the top-level policy; with no `policy` key, the
    # built-in per-requirement overrides (if any) do.
    if s.has("policy"):
        policy = _policy(s.section("policy"), top_policy)
    elif builtin.policy is not None:
        diff = {
            f.name: getattr(builtin.policy, f.name)
            for f in fields(PolicyConfig)
            if getattr(builtin.policy, f.name) != getattr(PolicyConfig(), f.name)
        }
        policy = _policy(_Section(diff, s._k("policy")), top_policy)
    else:
        policy = top_policy
    s.finish()
    return RequirementConfig(
        req, enabled, thr, model, act == "intervene", None if policy == top_policy else policy
    )


def _dataclass_from(s: _Section, cls: type, bounds: dict[str, tuple], base: Any = None) -> Any:
    """Fill a dataclass of numbers/ints/bools from a section; bounds: name -> (lo, hi, lo_open);
    missing keys from ``base`` (an instance) or the field defaults."""
    kw = {}
    for f in fields(cls):
        default = f.default if base is None else getattr(base, f.name)
        lo, hi, lo_open = bounds.get(f.name, (None, None, False))
        if isinstance(default, bool):
            kw[f.name] = s.boolean(f.name, default)
        elif isinstance(default, int):
            kw[f.name] = s.integer(f.name, default, lo, hi)
        else:
            kw[f.name] = s.number(f.name, default, lo, hi, lo_open)
    s.finish()
    return cls(**kw)


_POS = (0.0, None, True)
_CYCLES = (1, 10_000, False)


def _estimator(s: _Section) -> Any:
    from mavlink_io.decode import AngleUnit, EstimatorMapping, EstimatorTransport
    from mavlink_io.errors import MavlinkIOError

    d = EstimatorMapping()
    transport = s.enum("transport", EstimatorTransport, d.transport.value)
    kw = dict(
        transport=transport,
        cte_name=s.string("cte_name", d.cte_name),
        he_name=s.string("he_name", d.he_name),
        debug_vect_name=s.string("debug_vect_name", d.debug_vect_name),
        he_unit=s.enum("he_unit", AngleUnit, d.he_unit.value),
        source_system=None,
    )
    src = s.raw("source_system", None)
    if src is not None:
        kw["source_system"] = s.integer("source_system", None, 1, 255)
    if s.raw("steer_name", None) is not None:
        kw["steer_name"] = s.string("steer_name")
    s.finish()
    try:
        return EstimatorMapping(**kw)
    except MavlinkIOError as exc:
        raise ConfigError(f"{s.key}: {exc}") from None


def _policy(ps: _Section, base: PolicyConfig | None) -> PolicyConfig:
    """A policy section; missing keys from ``base`` (None: the built-in defaults)."""
    policy = _dataclass_from(
        ps,
        PolicyConfig,
        {
            "quantile": (0.5, 1.0, True),
            "debounce_cycles": _CYCLES,
            "hysteresis_cycles": _CYCLES,
            "cooldown_s": (0.0, None, False),
            "escalate_after_s": (0.0, None, False),
            "escalate_within_s": (0.0, None, False),
            "intervene_quantile": (0.0, 1.0, False),
            "intervene_cycles": _CYCLES,
            "intervene_within_s": (0.0, None, False),
            "intervene_margin": (0.0, None, False),
            "adapt_step": (0.0, None, False),
            "adapt_bound": (0.0, None, False),
        },
        base,
    )
    if policy.adapt_step > 0.0 and policy.adapt_bound <= 0.0:
        raise ConfigError(
            f"{ps._k('adapt_bound')}: expected a number > 0 with adapt_step "
            f"{policy.adapt_step} > 0, found {policy.adapt_bound}"
        )
    if policy.intervene_quantile > 0.0:  # 0: the stricter rule is off
        quantile_level(policy.intervene_quantile, ps._k("intervene_quantile"))
    quantile_level(policy.quantile, ps._k("quantile"))
    return policy


def _stopping(s: _Section) -> StoppingConfig:
    d = StoppingConfig()
    model = s.string("model", d.model)
    if model not in STOP_MODELS:
        raise ConfigError(f"{s._k('model')}: expected one of {list(STOP_MODELS)}, found {model!r}")
    opt = {}
    for name, lo_open in (("dead_time_s", False), ("tau_s", False), ("decel_mps2", True)):
        opt[name] = None if s.raw(name, None) is None else s.number(name, lo=0.0, lo_open=lo_open)
    if model == "brake" and opt["decel_mps2"] is None:
        raise ConfigError(
            f"{s._k('decel_mps2')}: expected a number > 0 for model brake, found null"
        )
    out = StoppingConfig(
        model,
        opt["dead_time_s"],
        opt["tau_s"],
        opt["decel_mps2"],
        s.number("latency_s", d.latency_s, lo=0.0),
        s.number("margin_s", d.margin_s, lo=0.0),
        s.boolean("learn", d.learn),
        s.number("prior_stops", d.prior_stops, lo=0.0, lo_open=True),
    )
    s.finish()
    return out


def parse_monitor(data: Any, path: Path) -> MonitorConfig:
    base = path.parent
    top = _Section(data, "")
    version = top.raw("version", 1)
    if version != 1:
        raise ConfigError(f"version: expected 1, found {version!r}")
    if top.has("track"):
        from companion._config_track import parse_track

        if top.has("runway"):
            raise ConfigError("expected 'runway' OR 'track', found both")
        runway = parse_track(top.raw("track"), "track", base)
    else:
        runway = parse_runway(top.raw("runway"), "runway", base) if top.has("runway") else KMWH_04
    top.used.update(("runway", "track"))
    policy = _policy(top.section("policy"), None)
    reqs = top.section("requirements")
    cte = _requirement(reqs.section("cte"), Requirement.CTE, base, policy)
    he = _requirement(reqs.section("he"), Requirement.HE, base, policy)
    reqs.finish()
    if not (cte.enabled or he.enabled):
        raise ConfigError("requirements: expected at least one enabled requirement, found none")

    a = top.section("action")
    profile = a.enum("profile", AutopilotProfile, AutopilotProfile.ARDUPILOT_PLANE.value)
    allowed = allowed_actions(profile)
    raw_action = a.raw("action", DEFAULT_ACTION[profile].value)
    if raw_action == "warn-only":  # documented spelling of StopAction.WARN_ONLY ("warn")
        raw_action = StopAction.WARN_ONLY.value
    a.data = {**a.data, "action": raw_action}
    action = a.enum("action", StopAction)
    if action not in allowed:
        raise ConfigError(
            f"action.action: expected one of {[x.value for x in allowed]} for profile "
            f"{profile.value}, found {action.value!r}"
        )
    a.finish()

    c = top.section("control")
    mode = c.enum("mode", ControlMode, ControlMode.ON_ESTIMATOR.value)
    rate = c.number("rate_hz", 10.0, lo=0.1, hi=100.0)
    c.finish()

    health = _dataclass_from(
        top.section("health"),
        HealthConfig,
        dict.fromkeys(
            (
                "telemetry_timeout_s",
                "estimator_timeout_s",
                "forecaster_deadline_ms",
                "glitch_window_s",
            ),
            _POS,
        ),
    )
    fusion = _dataclass_from(
        top.section("fusion"),
        FusionConfig,
        {
            **dict.fromkeys(
                (
                    "gps_sigma_m",
                    "gps_vel_sigma_mps",
                    "heading_sigma_deg",
                    "lateral_accel_sigma_mps2",
                    "yaw_accel_sigma_degps2",
                    "coast_s",
                    "max_cte_sd_m",
                ),
                _POS,
            ),
            "course_min_speed_mps": (0.0, None, False),
            "gate_sigma": (1.0, 100.0, False),
            "max_rejects": (1, 1000, False),
        },
    )
    tracker = _dataclass_from(
        top.section("tracker"),
        TrackerConfig,
        {
            "start_speed_mps": _POS,
            "stop_speed_mps": (0.0, None, False),
            "stop_hold_s": (0.0, None, False),
            "lateral_margin_m": (0.0, None, False),
            "longitudinal_margin_m": (0.0, None, False),
            "night_sun_elevation_deg": (-18.0, 0.0, False),
        },
    )
    if tracker.stop_speed_mps >= tracker.start_speed_mps:
        raise ConfigError(
            f"tracker.stop_speed_mps: expected < start_speed_mps ({tracker.start_speed_mps}), "
            f"found {tracker.stop_speed_mps}"
        )

    stopping = _stopping(top.section("stopping"))

    sc = top.section("scenario")
    cloud = sc.enum("cloud", CloudCover, "none")
    period = None if sc.raw("period", "auto") == "auto" else sc.enum("period", PeriodOfDay)
    fallback = sc.enum("period_fallback", PeriodOfDay, "afternoon")
    weather = sc.enum("weather", Weather, "clear")
    intensity = sc.number("intensity_pct", 0.0, lo=0.0, hi=100.0)
    sc.finish()

    m = top.section("mavlink")
    comp = m.integer("component_id", 191)
    if comp not in _COMPONENT_IDS:
        raise ConfigError(
            f"mavlink.component_id: expected one of {list(_COMPONENT_IDS)}, found {comp!r}"
        )
    key_raw = m.raw("signing_key", None)
    key = None
    if key_raw is not None:
        key = _path(m.string("signing_key"), base)
        if not key.is_file():
            raise ConfigError(
                f"mavlink.signing_key: expected an existing key file, found {key_raw!r}"
            )
    sysid = None
    if m.raw("autopilot_sysid", None) is not None:
        sysid = m.integer("autopilot_sysid", None, 1, 255)
    follow = m.boolean("follow_new_autopilot", False)
    if follow and sysid is not None:
        raise ConfigError(
            f"mavlink.follow_new_autopilot: true contradicts autopilot_sysid: {sysid} "
            "(a pinned autopilot is never left); expected one of the two"
        )
    est = _estimator(m.section("estimator"))
    m.finish()
    top.finish()
    return MonitorConfig(
        runway=runway,
        cte=cte,
        he=he,
        policy=policy,
        action=ActionConfig(profile, action),
        control=ControlConfig(mode, rate),
        health=health,
        fusion=fusion,
        tracker=tracker,
        scenario=ScenarioConfig(cloud, period, fallback, weather, intensity),
        mavlink=MavlinkConfig(comp, key, est, sysid, follow),
        stopping=stopping,
        source=str(path),
    )
