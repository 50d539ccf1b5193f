"""monitor.mcap: readable by the mcap reader, Foxglove schemas, JSON that matches them."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from companion.config import default_config
from companion.decisions import Requirement
from companion.testing_forecaster import trend_forecasters
from replay.driver import replay_file
from replay.mcap_out import foxglove_level, quantile_key, write_monitor_mcap
from replay.synth import VIOLATING, synth_tlog


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcapout")
    log = d / "run.tlog"
    synth_tlog(log, VIOLATING, max_s=30.0)
    cfg = default_config()
    fc = {Requirement(k): v for k, v in trend_forecasters().items()}
    run = replay_file(log, cfg, fc)
    path = d / "monitor.mcap"
    write_monitor_mcap(path, run.cycles, run.truth, {"cte": 5.0, "he": 5.0})
    return path, run


def _read(path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        msgs = [(s, c, m) for s, c, m in reader.iter_messages(log_time_order=False)]
    return summary, msgs


def test_mav_severity_maps_to_foxglove_levels():
    got = [foxglove_level(s) for s in range(8)]
    assert got == [5, 4, 4, 4, 3, 3, 2, 1]


def test_monitor_mcap_has_foxglove_schemas_and_json_channels(out):
    path, _ = out
    summary, _ = _read(path)
    topics = {
        c.topic: (c.message_encoding, summary.schemas[c.schema_id])
        for c in summary.channels.values()
    }
    assert topics["/vehicle/position"][1].name == "foxglove.LocationFix"
    assert topics["/monitor/log"][1].name == "foxglove.Log"
    for topic in (
        "/monitor/cte/metric",
        "/monitor/cte/forecast",
        "/monitor/he/forecast",
        "/truth/metric",
    ):
        enc, schema = topics[topic]
        assert enc == "json" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"


def test_every_message_carries_its_schema_fields_in_log_time_order(out):
    path, run = out
    _, msgs = _read(path)
    times = [m.log_time for _, _, m in msgs]
    assert times == sorted(times)
    n_fix = 0
    for schema, channel, m in msgs:
        obj = json.loads(m.data)
        props = json.loads(schema.data)["properties"]
        assert set(obj) <= set(props), channel.topic
        assert obj["timestamp"]["sec"] * 10**9 + obj["timestamp"]["nsec"] == m.log_time
        if channel.topic == "/vehicle/position":
            n_fix += 1
            assert 47.0 < obj["latitude"] < 47.5 and len(obj["position_covariance"]) == 9
    assert n_fix == len(run.truth)


def test_alerts_become_foxglove_log_entries_with_mapped_levels(out):
    path, run = out
    _, msgs = _read(path)
    logs = [json.loads(m.data) for _, c, m in msgs if c.topic == "/monitor/log"]
    alerts = [a for c in run.cycles for a in c.alerts]
    assert alerts and len(logs) == len(alerts)
    assert [e["level"] for e in logs] == [foxglove_level(int(a.severity)) for a in alerts]
    assert [e["message"] for e in logs] == [a.text for a in alerts]


def test_forecast_quantiles_are_keyed_for_plotting(out):
    path, run = out
    _, msgs = _read(path)
    fcs = [json.loads(m.data) for _, c, m in msgs if c.topic == "/monitor/cte/forecast"]
    assert fcs
    first = next(f for c in run.cycles for f in c.forecasts if f.requirement is Requirement.CTE)
    # float32 -> Python float -> JSON -> float is exact (repr round-trips every double)
    assert fcs[0]["quantiles"][quantile_key(0.995)] == [float(v) for v in first.quantiles[:, -1]]
    assert quantile_key(0.995) == "q0_995"


def test_our_monitor_mcap_is_not_mistaken_for_a_mavlink_log(out):
    from replay.errors import LogFormatError
    from replay.sources import make_source

    path, _ = out
    src = make_source(path)
    with pytest.raises(LogFormatError, match="no MAVLink message"):
        list(src.samples())
