"""Estimator outputs as a real link delivers them: repeated (routed twice), reordered, from an
estimator that restarted; and SYSTEM_TIME jumping. Each estimator output is one control
cycle: a repeat would count twice in the policy's debounce (a warning one cycle early)."""

from __future__ import annotations

import json

from core_synth import FakeForecaster, taxi_run

from companion.config import default_config
from companion.core import MonitorCore
from companion.decisions import Requirement
from mavlink_io._mav import mavlink, new_codec
from mavlink_io.decode import Decoder
from mavlink_io.samples import EstimatorOutput, SystemTime

_EST = new_codec(1, 1)


def _pair(tb: int, cte: float, he: float):
    out = []
    for name, v in ((b"ACT_CTE", cte), (b"ACT_HE", he)):
        buf = mavlink.MAVLink_named_value_float_message(tb, name, v).pack(_EST)
        out.extend(_EST.parse_buffer(buf) or ())
    return out


def _outputs(stream) -> tuple[list[EstimatorOutput], Decoder]:
    d = Decoder()
    got = []
    for i, msg in enumerate(stream):
        got.extend(s for s in d.decode(msg, i) if isinstance(s, EstimatorOutput))
    return got, d


def test_a_repeated_output_is_dropped_and_counted():
    """Rule: the same stamp with the same values again is one output, not two."""
    stream = [*_pair(1000, 0.5, 1.0), *_pair(1000, 0.5, 1.0), *_pair(2000, 0.6, 1.0)]
    got, d = _outputs(stream)
    assert [round(o.cte_m, 3) for o in got] == [0.5, 0.6]
    assert d.stats.estimator_duplicates == 1


def test_an_output_stamped_before_the_last_is_dropped_and_counted():
    stream = [*_pair(5000, 0.5, 1.0), *_pair(4000, 0.4, 1.0), *_pair(6000, 0.6, 1.0)]
    got, d = _outputs(stream)
    assert [round(o.cte_m, 3) for o in got] == [0.5, 0.6]
    assert d.stats.estimator_out_of_order == 1


def test_an_estimator_restart_starts_a_new_time_base():
    """Rule: stamps back by 3 s or more are a restarted clock: accepted from there on."""
    stream = [*_pair(60_000, 0.5, 1.0), *_pair(61_000, 0.5, 1.0)]
    stream += [*_pair(200, 0.7, 1.0), *_pair(1200, 0.8, 1.0)]
    got, d = _outputs(stream)
    assert [round(o.cte_m, 3) for o in got] == [0.5, 0.5, 0.7, 0.8]
    assert d.stats.estimator_restarts == 1 and d.stats.estimator_out_of_order == 0


def test_unstamped_outputs_are_never_taken_for_repeats():
    """An estimator that leaves time_boot_ms at 0 still gets every output through."""
    stream = [*_pair(0, 0.5, 1.0), *_pair(0, 0.6, 1.0), *_pair(0, 0.6, 1.0)]
    got, d = _outputs(stream)
    assert len(got) == 3 and d.stats.estimator_duplicates == 0


def test_routed_twice_the_pipeline_sees_each_output_once():
    """A whole stream with every pair delivered twice gives the same outputs as once."""
    once = [m for k in range(30) for m in _pair(1000 * (k + 1), 0.1 * k, 0.5)]
    twice = [m for k in range(30) for m in _pair(1000 * (k + 1), 0.1 * k, 0.5) * 2]
    a, _ = _outputs(once)
    b, d = _outputs(twice)
    assert [(o.cte_m, o.he_rad) for o in a] == [(o.cte_m, o.he_rad) for o in b]
    assert d.stats.estimator_duplicates == 30


def _decisions(samples) -> list[str]:
    fc = {Requirement.CTE: FakeForecaster("cte"), Requirement.HE: FakeForecaster("he")}
    core = MonitorCore(default_config(), fc, clock_ns=lambda: 0)
    out = []
    for s in samples:
        r = core.feed(s)
        if r is not None:
            d = r.to_json_dict(include_timing=False)
            out.append(json.dumps([d["decisions"], d["alerts"], d["forecasts"]], sort_keys=True))
    return out, core


def test_system_time_jumps_leave_the_decisions_of_a_run_unchanged():
    """Rule: UTC only chooses the period of day of the next taxi run: SYSTEM_TIME jumping by
    +12 h, back by a day, or to the epoch mid-run changes no decision of the run."""
    run = taxi_run()
    jumps = {10: 12 * 3600 * 10**6, 20: -24 * 3600 * 10**6, 30: None}
    jumped = []
    for s in run:
        if isinstance(s, SystemTime):
            sec = s.t_ns // 10**9
            for at in sorted(jumps, reverse=True):
                if sec >= at:
                    j = jumps[at]
                    s = SystemTime(s.t_ns, 1 if j is None else s.time_unix_usec + j)
                    break
        jumped.append(s)
    a, _ = _decisions(run)
    b, core = _decisions(jumped)
    assert a and a == b
    assert any(json.loads(x)[1] for x in a)  # the run raised alerts: the comparison bites
    # The latest SYSTEM_TIME holds for what comes next (the next run's period of day).
    last = [s for s in jumped if isinstance(s, SystemTime)][-1]
    assert core.tracker.utc_ns(last.t_ns) == last.time_unix_usec * 1000 == 1000
