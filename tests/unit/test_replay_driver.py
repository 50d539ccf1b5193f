"""The replay driver: deterministic, corruption-tolerant, same decisions on the intact parts."""

from __future__ import annotations

import json

import pytest

from companion.config import default_config
from companion.decisions import Requirement
from companion.testing_forecaster import trend_forecasters
from replay.driver import replay_file
from replay.mcap_out import tlog_packets, write_raw_mcap
from replay.report import TIMING_KEYS, summarize
from replay.run import run_replay
from replay.synth import VIOLATING, synth_packets, write_tlog

PAYLOAD_BYTE = 8 + 10 + 1


@pytest.fixture(scope="module")
def records():
    scenario, seed, index = VIOLATING
    return list(synth_packets(scenario, seed, index, max_s=45.0))


@pytest.fixture(scope="module")
def log(tmp_path_factory, records):
    p = tmp_path_factory.mktemp("drv") / "run.tlog"
    write_tlog(p, records)
    return p


@pytest.fixture()
def setup():
    cfg = default_config()
    fc = {Requirement(k): v for k, v in trend_forecasters().items()}
    return cfg, fc


def _decisions(run):
    return [c.to_json_dict(include_timing=False) for c in run.cycles]


def test_replay_runs_forecasts_on_log_time(log, setup):
    cfg, fc = setup
    run = replay_file(log, cfg, fc)
    assert run.cycles, "no control cycle"
    assert any(c.forecasts for c in run.cycles)
    assert all(run.first_t_ns <= c.t_ns <= run.last_t_ns for c in run.cycles)
    assert run.log_duration_s == pytest.approx(45.0, abs=0.2)


def test_replay_twice_gives_identical_output(tmp_path, log, setup):
    cfg, fc = setup
    outs = []
    for k in range(2):
        d = tmp_path / f"r{k}"
        s = run_replay([str(log)], cfg, fc, report=str(d), progress=False)
        for key in TIMING_KEYS:
            s.pop(key)
        saved = json.loads((d / "summary.json").read_text())
        for key in TIMING_KEYS:
            saved.pop(key)
        assert saved == json.loads(json.dumps(s))
        outs.append((s, (d / "monitor.mcap").read_bytes(), (d / "config.yaml").read_text()))
    assert outs[0] == outs[1]


def test_corrupted_log_gives_the_decisions_of_its_intact_parts(tmp_path, records, setup):
    cfg, fc = setup
    bad = set(range(100, len(records), 97))
    blobs = [t.to_bytes(8, "big") + raw for t, raw in records]
    for i in bad:
        b = bytearray(blobs[i])
        b[PAYLOAD_BYTE] ^= 0xA5
        blobs[i] = bytes(b)
    corrupt = tmp_path / "corrupt.tlog"
    corrupt.write_bytes(b"".join(blobs))
    intact = tmp_path / "intact.tlog"
    write_tlog(intact, [r for i, r in enumerate(records) if i not in bad])
    run_c = replay_file(corrupt, cfg, fc)
    run_i = replay_file(intact, cfg, fc)
    assert run_c.stats.bad_packets == len(bad)
    assert summarize(run_c, cfg, fc)["bad_packets"] == len(bad)
    assert _decisions(run_c) == _decisions(run_i)
    assert any(c.forecasts for c in run_c.cycles)


def test_truncated_log_gives_the_decisions_of_its_prefix(tmp_path, records, setup):
    cfg, fc = setup
    keep = int(len(records) * 0.7)
    blobs = [t.to_bytes(8, "big") + raw for t, raw in records]
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(b"".join(blobs[:keep]) + blobs[keep][:20])
    prefix = tmp_path / "prefix.tlog"
    write_tlog(prefix, records[:keep])
    run_c = replay_file(cut, cfg, fc)
    assert run_c.stats.truncated == 1
    assert _decisions(run_c) == _decisions(replay_file(prefix, cfg, fc))


def test_mcap_and_tlog_of_one_session_give_identical_decisions(tmp_path, log, setup):
    cfg, fc = setup
    mc = tmp_path / "run.mcap"
    write_raw_mcap(mc, ((t, b) for t, b, _ in tlog_packets(log)))
    assert _decisions(replay_file(mc, cfg, fc)) == _decisions(replay_file(log, cfg, fc))


def test_speed_feeds_each_sample_at_its_log_time_over_the_speed(tmp_path, records, setup):
    """Rule: with ``speed`` X a sample is fed (log time - first) / X after the start, never
    earlier, and the replay waits no longer than that: on a clock that moves only by the
    driver's sleeps, the replay ends exactly at log duration / X. (How close a real machine
    gets is a benchmark's business: ``python -m bench.replay --speed X``.)"""
    from replay.driver import drive, make_core
    from replay.sources import make_source

    cfg, fc = setup
    short = tmp_path / "short.tlog"
    write_tlog(short, [r for r in records if r[0] - records[0][0] <= 4_000_000])
    now = [100.0]
    fed: list[tuple[float, int]] = []
    drive(
        make_core(cfg, fc),
        make_source(short).samples(),
        on_sample=lambda s: fed.append((now[0], s.t_ns)),
        speed=10.0,
        clock=lambda: now[0],
        sleep=lambda dt: now.__setitem__(0, now[0] + dt),
    )
    t0 = fed[0][1]
    for wall, t in fed:
        assert wall - 100.0 >= (t - t0) / 1e9 / 10.0 - 1e-9
    span = (fed[-1][1] - t0) / 1e9
    assert span > 3.5 and now[0] - 100.0 == pytest.approx(span / 10.0, abs=1e-9)


def test_quantile_override_reaches_the_core(tmp_path, log, setup):
    import dataclasses

    cfg, fc = setup
    low = dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, quantile=0.5))
    run = replay_file(log, low, fc)
    qs = {f.q for c in run.cycles for f in c.forecasts}
    assert qs == {0.5}
    s = summarize(run, low, fc)
    assert s["quantile"] == 0.5 and s["config"]["policy"]["quantile"] == 0.5


def test_progress_bar_reports_bytes_read_on_request(log, setup, capsys):
    cfg, fc = setup
    replay_file(log, cfg, fc, progress=True)
    err = capsys.readouterr().err
    assert log.name in err and "B" in err
    replay_file(log, cfg, fc, progress=False)
    assert capsys.readouterr().err == ""


def test_summary_reports_event_level_alarm_metrics_consistent_with_scoring(log, setup):
    cfg, fc = setup
    run = replay_file(log, cfg, fc)
    s = summarize(run, cfg, fc)
    for r, d in s["requirements"].items():
        ev = d["events"]
        assert ev["warnings"] == d["warnings"]  # the same warning events
        # replay/scoring's fp: no violation sample in [start, end + h]; intervals can only
        # overlap more, so never more false warnings than fp
        assert ev["false_warnings"] <= d["fp"]
        assert ev["horizon_s"] == d["horizon_s"], r
    assert s["timeline"]["duration_s"] <= run.log_duration_s + 1e-9
    assert any(d["events"]["warnings"] for d in s["requirements"].values())
