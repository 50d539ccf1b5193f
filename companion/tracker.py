"""Episode tracking: when a taxi run starts and ends, and its static scenario covariates.

A run starts when the fused state is valid, the aircraft is on the runway (within its length and
half-width) and its ground speed exceeds ``start_speed_mps``. It ends when the aircraft has been
slower than ``stop_speed_mps`` (or the fused state invalid) for ``stop_hold_s``, or when it leaves
the runway (beyond the edge by ``lateral_margin_m`` or the ends by ``longitudinal_margin_m``).

The covariates of a run are fixed at its start, as in the datasets: period of day from the UTC
time (SYSTEM_TIME) and the sun's elevation at the runway (NOAA's general solar position
equations: night when the sun is below ``night_sun_elevation_deg``, else morning/afternoon by
local apparent solar time), cloud cover from config (or the runtime override), start cte/he from
the first fused values. The sun is computed at the runway threshold: over a 3 km runway the
difference is far below the formula's accuracy.
"""

from __future__ import annotations

import math
from enum import Enum

from companion.config import ScenarioConfig, TrackerConfig
from companion.decisions import EpisodeInfo, FusedState
from companion.scenario import CloudCover, PeriodOfDay, Scenario
from geometry import Centerline

_NS_PER_DAY = 86_400 * 10**9


class TrackerEvent(Enum):
    NONE = "none"
    STARTED = "started"
    ENDED = "ended"


def _civil_from_days(z: int) -> tuple[int, int, int]:
    # Howard Hinnant's days -> (year, month, day), proleptic Gregorian; no datetime needed.
    z += 719468
    era = (z if z >= 0 else z - 146096) // 146097
    doe = z - era * 146097
    yoe = (doe - doe // 1460 + doe // 36524 - doe // 146096) // 365
    y = yoe + era * 400
    doy = doe - (365 * yoe + yoe // 4 - yoe // 100)
    mp = (5 * doy + 2) // 153
    d = doy - (153 * mp + 2) // 5 + 1
    m = mp + 3 if mp < 10 else mp - 9
    return y + (m <= 2), m, d


def _day_of_year(y: int, m: int, d: int) -> int:
    leap = (y % 4 == 0 and y % 100 != 0) or y % 400 == 0
    cum = (0, 31, 59, 90, 120, 151, 181, 212, 243, 273, 304, 334)
    return cum[m - 1] + d + (1 if leap and m > 2 else 0)


def solar_position(utc_ns: int, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """Sun elevation (deg, refraction ignored) and local apparent solar time (minutes after
    local solar midnight, [0, 1440)) at UTC ``utc_ns`` (ns since the Unix epoch).

    NOAA Global Monitoring Division, "General Solar Position Calculations" (fractional-year
    series); accurate to a fraction of a degree, plenty to tell night from day.
    """
    days, rem = divmod(int(utc_ns), _NS_PER_DAY)
    y, m, d = _civil_from_days(days)
    doy = _day_of_year(y, m, d)
    leap = (y % 4 == 0 and y % 100 != 0) or y % 400 == 0
    minutes = rem / 6e10
    hour = minutes / 60.0
    g = 2.0 * math.pi / (366.0 if leap else 365.0) * (doy - 1 + (hour - 12.0) / 24.0)
    eqtime = 229.18 * (
        0.000075
        + 0.001868 * math.cos(g)
        - 0.032077 * math.sin(g)
        - 0.014615 * math.cos(2 * g)
        - 0.040849 * math.sin(2 * g)
    )
    decl = (
        0.006918
        - 0.399912 * math.cos(g)
        + 0.070257 * math.sin(g)
        - 0.006758 * math.cos(2 * g)
        + 0.000907 * math.sin(2 * g)
        - 0.002697 * math.cos(3 * g)
        + 0.00148 * math.sin(3 * g)
    )
    tst = (minutes + eqtime + 4.0 * lon_deg) % 1440.0
    ha = math.radians(tst / 4.0 - 180.0)
    lat = math.radians(lat_deg)
    cos_zen = math.sin(lat) * math.sin(decl) + math.cos(lat) * math.cos(decl) * math.cos(ha)
    zen = math.acos(max(-1.0, min(1.0, cos_zen)))
    return 90.0 - math.degrees(zen), tst


def period_of_day(
    utc_ns: int, lat_deg: float, lon_deg: float, night_below_deg: float = -6.0
) -> tuple[PeriodOfDay, float]:
    """(period, sun elevation deg): NIGHT below ``night_below_deg``, else MORNING before local
    solar noon and AFTERNOON after."""
    elev, tst = solar_position(utc_ns, lat_deg, lon_deg)
    if elev < night_below_deg:
        return PeriodOfDay.NIGHT, elev
    return (PeriodOfDay.MORNING if tst < 720.0 else PeriodOfDay.AFTERNOON), elev


class EpisodeTracker:
    """Taxi-run state machine fed by the fused state at each control cycle."""

    def __init__(self, runway: Centerline, cfg: TrackerConfig, scenario: ScenarioConfig) -> None:
        self.runway = runway
        self.cfg = cfg
        self.scenario_cfg = scenario
        self.cloud: CloudCover = scenario.cloud
        self._utc_offset_ns: int | None = None  # utc_ns = t_ns + offset
        self.index = -1
        self.active = False
        self.start_t_ns: int | None = None
        self.scenario: Scenario | None = None
        self.sun_elevation_deg = math.nan
        self._slow_since: int | None = None
        self._stop_hold_ns = int(cfg.stop_hold_s * 1e9)
        self._half = runway.width_m / 2.0
        self._info: EpisodeInfo = self._make_info()

    @property
    def utc_known(self) -> bool:
        return self._utc_offset_ns is not None

    def on_system_time(self, t_ns: int, time_unix_usec: int) -> None:
        """SYSTEM_TIME: ties the driver clock to UTC (ignored while the autopilot has no UTC)."""
        if time_unix_usec > 0:
            self._utc_offset_ns = time_unix_usec * 1000 - t_ns

    def utc_ns(self, t_ns: int) -> int | None:
        return None if self._utc_offset_ns is None else t_ns + self._utc_offset_ns

    def set_cloud_cover(self, cloud: CloudCover) -> None:
        """Runtime override; applies from the next run (a run's covariates are static)."""
        self.cloud = CloudCover(cloud)

    @property
    def info(self) -> EpisodeInfo:
        return self._info

    def _make_info(self) -> EpisodeInfo:
        return EpisodeInfo(
            self.active,
            self.index,
            self.start_t_ns,
            self.scenario,
            self.sun_elevation_deg,
            self.utc_known,
        )

    def _on_runway(self, s: FusedState) -> bool:
        if self.runway.closed:  # a circuit has no ends
            return abs(s.cte_m) <= self._half
        return 0.0 <= s.along_m <= self.runway.length_m and abs(s.cte_m) <= self._half

    def _left_runway(self, s: FusedState) -> bool:
        if abs(s.cte_m) > self._half + self.cfg.lateral_margin_m:
            return True
        if self.runway.closed:
            return False
        lm = self.cfg.longitudinal_margin_m
        return s.along_m < -lm or s.along_m > self.runway.length_m + lm

    def update(self, s: FusedState) -> TrackerEvent:
        """Advance with the fused state at a cycle; returns whether a run started or ended."""
        ev = TrackerEvent.NONE
        if not self.active:
            if s.valid and s.speed_mps > self.cfg.start_speed_mps and self._on_runway(s):
                self._start(s)
                ev = TrackerEvent.STARTED
        else:
            slow = not s.valid or not s.speed_mps > self.cfg.stop_speed_mps
            if slow:
                if self._slow_since is None:
                    self._slow_since = s.t_ns
            else:
                self._slow_since = None
            stopped = (
                self._slow_since is not None and s.t_ns - self._slow_since >= self._stop_hold_ns
            )
            if stopped or (s.valid and self._left_runway(s)):
                self.active = False
                self.start_t_ns = None
                self.scenario = None
                ev = TrackerEvent.ENDED
        if ev is not TrackerEvent.NONE:
            self._info = self._make_info()
        return ev

    def _start(self, s: FusedState) -> None:
        self.active = True
        self.index += 1
        self.start_t_ns = s.t_ns
        self._slow_since = None
        utc = self.utc_ns(s.t_ns)
        if utc is not None:
            lat, lon = self.runway.reference_lat_lon
            period, self.sun_elevation_deg = period_of_day(
                utc, lat, lon, self.cfg.night_sun_elevation_deg
            )
        else:
            period, self.sun_elevation_deg = self.scenario_cfg.period_fallback, math.nan
        if self.scenario_cfg.period is not None:  # explicit override in config
            period = self.scenario_cfg.period
        self.scenario = Scenario(period, self.cloud, s.cte_m, s.he_rad)
