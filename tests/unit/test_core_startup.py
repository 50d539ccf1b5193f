"""Start-up of a real autopilot at rest: what the monitor makes of the positions ArduPilot sends
before its GPS has a fix. Shaped on a recorded ArduPlane SITL boot (V4.8.0-dev): for the first
3.3 s GLOBAL_POSITION_INT carries lat/lon a few hundred degE7 from 0 N 0 E (dead reckoning
from an arbitrary origin, not the "lat = lon = 0" no-fix convention) while GPS_RAW_INT says
fix_type 0; then the fix arrives (fix_type 6) and the position jumps to the runway. Fusing the
first ones made the real fix look like a 1,400 km glitch: the monitor sent "HEALTH GPS glitch
rejected" and "HEALTH fusion diverged, reset" to the ground station with the aircraft at rest.
"""

from __future__ import annotations

import math

from core_synth import FakeForecaster

from companion.config import default_config
from companion.core import MonitorCore
from companion.decisions import AlertKind, HealthIssue, Requirement
from geometry import KMWH_04
from mavlink_io.samples import Attitude, EstimatorOutput, GpsStatus, PositionFix

_NS = 1_000_000_000


def _core() -> MonitorCore:
    fc = {Requirement.CTE: FakeForecaster("cte"), Requirement.HE: FakeForecaster("he")}
    return MonitorCore(default_config(), fc, clock_ns=lambda: 0)


def _boot(fix_at_s: float = 3.3, gps_reports: bool = True, until_s: float = 12.0):
    """Samples of an autopilot at rest at the runway threshold, 10 Hz position and attitude,
    GPS_RAW_INT at 4 Hz, the estimator at 1 Hz, in time order."""
    lat0, lon0 = KMWH_04.from_runway(0.0, 0.5)
    hdg = KMWH_04.heading_rad
    out = []
    for i in range(int(until_s * 10)):
        t = i / 10
        t_ns = int(round(t * _NS))
        fixed = t >= fix_at_s
        if gps_reports and i % 2 == 0:
            out.append(GpsStatus(t_ns + 1, 6 if fixed else 0, 10 if fixed else 0, None, None))
        lat, lon = (lat0, lon0) if fixed else (2.3e-4 + 1e-7 * i, 2.0e-4 + 1e-7 * i)
        out.append(PositionFix(t_ns, lat, lon, 360.0, 0.0, 0.0, hdg, 6000 + 100 * i))
        out.append(Attitude(t_ns, 0.0, 0.0, math.remainder(hdg, 2 * math.pi), 0.0, 6000 + i))
        if i % 10 == 0:
            out.append(EstimatorOutput(t_ns, 0.5, 0.0))
    return out


def _alerts(core: MonitorCore, samples) -> list:
    alerts = []
    for s in samples:
        for r in (core.feed(s), core.poll(s.t_ns)):
            if r is not None:
                alerts.extend(r.alerts)
    return alerts


def test_positions_before_the_first_gps_fix_raise_no_glitch_divergence_or_staleness():
    core = _core()
    alerts = _alerts(core, _boot())
    health = [a.issue for a in alerts if a.kind is AlertKind.HEALTH]
    assert health == [], [a.text for a in alerts]
    fu = core.fusion
    assert fu.rejected == 0 and fu.resets == 0
    assert fu.positions_without_fix > 20  # the dead-reckoned ones were counted, not fused
    state = fu.state_at(int(11.9 * _NS))
    assert state.valid and abs(state.cte_m - 0.5) < 0.1  # on the real position


def test_a_gps_dropout_after_the_fix_is_still_stale_telemetry():
    """Rule: the start-up allowance covers only a GPS that never had a fix; losing the fix
    later is reported as before."""
    core = _core()
    samples = [
        s
        for s in _boot(fix_at_s=0.0, until_s=12.0)
        if not (isinstance(s, PositionFix) and 5.0 <= s.t_ns / _NS < 8.0)
    ]
    alerts = _alerts(core, samples)
    raised = [a.issue for a in alerts if a.kind is AlertKind.HEALTH and a.severity <= 4]
    assert HealthIssue.TELEMETRY_STALE in raised


def test_without_gps_reports_every_position_is_used_as_before():
    """Logs without GPS_RAW_INT: no fix state is known, positions are fused (and the jump from
    the dead-reckoned origin is a glitch again: the monitor cannot tell without a report)."""
    core = _core()
    _alerts(core, _boot(gps_reports=False))
    assert core.fusion.positions_without_fix == 0 and core.fusion.resets == 1
