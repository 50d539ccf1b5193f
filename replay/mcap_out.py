"""Foxglove-ready MCAP output of a replay (``monitor.mcap``) and raw-packet MCAP recording.

``write_monitor_mcap`` topics (all JSON messages with JSON-schema, log_time = log time in ns):

- ``/vehicle/position``     foxglove.LocationFix (Map panel), one per recorded position.
- ``/monitor/log``          foxglove.Log (Log panel): every alert of the core; level from the
                            MAV_SEVERITY (MAVLINK.md): 0 -> 5 FATAL, 1-3 -> 4 ERROR,
                            4-5 -> 3 WARNING, 6 -> 2 INFO, 7 -> 1 DEBUG.
- ``/monitor/<r>/metric``   companion.Metric: the core's fused metric of requirement r
                            (``y``, ``actual``, ``estimated``, ``threshold``) and policy state.
- ``/monitor/<r>/forecast`` companion.Forecast: quantiles keyed ``q0_995`` etc., each an array
                            over the horizon (plot ``.quantiles.q0_995[0]``), ``tail_max``.
- ``/truth/metric``         companion.TruthMetric: ground-truth cte, he and their metrics.

``write_raw_mcap`` records MAVLink packets on a channel with message encoding ``mavlink`` (the
lossless layout ``replay.mcap_source`` reads), optionally with JSON-decoded copies.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

from mcap.writer import CompressionType, Writer

from companion.decisions import CycleResult
from replay.truth import Truth

PROFILE = ""
RAW_ENCODING = "mavlink"

# MAV_SEVERITY -> foxglove.Log level (MAVLINK.md).
_FOXGLOVE_LEVEL = {0: 5, 1: 4, 2: 4, 3: 4, 4: 3, 5: 3, 6: 2, 7: 1}

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer"}},
}
_NUM = {"type": ["number", "null"]}

LOCATION_FIX_SCHEMA = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters"},
        "position_covariance": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 9,
            "maxItems": 9,
        },
        "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]},
    },
}
LOG_SCHEMA = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}
METRIC_SCHEMA = {
    "title": "companion.Metric",
    "description": "Safety metric y = |actual| - threshold (>= 0 violation), requirement units",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "requirement": {"type": "string"},
        "units": {"type": "string"},
        "actual": _NUM,
        "estimated": _NUM,
        "threshold": {"type": "number"},
        "y": _NUM,
        "state": {"type": "string"},
    },
}
FORECAST_SCHEMA = {
    "title": "companion.Forecast",
    "description": "Quantile forecast of the safety metric over the horizon (requirement units)",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "requirement": {"type": "string"},
        "dt_s": {"type": "number"},
        "q": {"type": "number"},
        "tail_max": _NUM,
        "predicted_violation": {"type": "boolean"},
        "time_to_breach_s": _NUM,
        "levels": {"type": "array", "items": {"type": "number"}},
        "quantiles": {
            "type": "object",
            "additionalProperties": {"type": "array", "items": _NUM},
        },
    },
}
TRUTH_SCHEMA = {
    "title": "companion.TruthMetric",
    "description": "Ground truth from the logged position: cte (m), he (deg) and their metrics",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "cte_m": {"type": "number"},
        "he_deg": {"type": "number"},
        "y_cte_m": {"type": "number"},
        "y_he_deg": {"type": "number"},
    },
}


def foxglove_level(mav_severity: int) -> int:
    """MAV_SEVERITY (0 EMERGENCY .. 7 DEBUG) -> foxglove.Log level (1 DEBUG .. 5 FATAL)."""
    return _FOXGLOVE_LEVEL.get(int(mav_severity), 0)


def quantile_key(level: float) -> str:
    """0.995 -> 'q0_995' (a plot-path-friendly key)."""
    return "q" + f"{level:g}".replace(".", "_")


def _ts(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _dump(obj: dict) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


class _Topics:
    def __init__(self, writer: Writer) -> None:
        self.w = writer
        self.ids: dict[str, int] = {}

    def add(self, topic: str, schema: dict) -> None:
        sid = self.w.register_schema(
            name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
        )
        self.ids[topic] = self.w.register_channel(
            topic=topic, message_encoding="json", schema_id=sid
        )

    def put(self, topic: str, t_ns: int, obj: dict) -> None:
        self.w.add_message(self.ids[topic], log_time=t_ns, data=_dump(obj), publish_time=t_ns)


def write_monitor_mcap(
    path: str | Path,
    cycles: Iterable[CycleResult],
    truth: Truth,
    thresholds: dict[str, float],
) -> None:
    """Write the replay's Foxglove file. ``thresholds``: {'cte': m, 'he': deg}."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile=PROFILE, library="companion-replay")
        tp = _Topics(w)
        tp.add("/vehicle/position", LOCATION_FIX_SCHEMA)
        tp.add("/monitor/log", LOG_SCHEMA)
        tp.add("/truth/metric", TRUTH_SCHEMA)
        for r in ("cte", "he"):
            tp.add(f"/monitor/{r}/metric", METRIC_SCHEMA)
            tp.add(f"/monitor/{r}/forecast", FORECAST_SCHEMA)
        # Messages are written in log-time order: truth and cycles are merged.
        events: list[tuple[int, int, object]] = [(int(t), 0, i) for i, t in enumerate(truth.t_ns)]
        cyc = list(cycles)
        events += [(c.t_ns, 1, k) for k, c in enumerate(cyc)]
        events.sort(key=lambda e: (e[0], e[1], e[2]))
        y_cte = truth.y("cte", thresholds["cte"])
        y_he = truth.y("he", thresholds["he"])
        for t_ns, kind, i in events:
            if kind == 0:
                _put_truth(tp, truth, y_cte, y_he, i, t_ns)
            else:
                _put_cycle(tp, cyc[i])
        w.finish()


def _put_truth(tp: _Topics, truth: Truth, y_cte, y_he, i: int, t_ns: int) -> None:
    tp.put(
        "/vehicle/position",
        t_ns,
        {
            "timestamp": _ts(t_ns),
            "frame_id": "wgs84",
            "latitude": float(truth.lat_deg[i]),
            "longitude": float(truth.lon_deg[i]),
            "altitude": float(truth.alt_m[i]),
            "position_covariance": [0.0] * 9,
            "position_covariance_type": 0,
        },
    )
    tp.put(
        "/truth/metric",
        t_ns,
        {
            "timestamp": _ts(t_ns),
            "cte_m": float(truth.cte_m[i]),
            "he_deg": float(truth.he_deg[i]),
            "y_cte_m": float(y_cte[i]),
            "y_he_deg": float(y_he[i]),
        },
    )


def _put_cycle(tp: _Topics, c: CycleResult) -> None:
    for a in c.alerts:
        tp.put(
            "/monitor/log",
            a.t_ns,
            {
                "timestamp": _ts(a.t_ns),
                "level": foxglove_level(int(a.severity)),
                "message": a.text,
                "name": "companion"
                if a.requirement is None
                else f"companion.{a.requirement.value}",
                "file": a.kind.value,
                "line": 0,
            },
        )
    states = {d.requirement.value: d.state.value for d in c.decisions}
    for m in c.metrics:
        r = m.requirement.value
        tp.put(
            f"/monitor/{r}/metric",
            c.t_ns,
            {
                "timestamp": _ts(c.t_ns),
                "requirement": r,
                "units": m.requirement.units,
                "actual": _num(m.actual),
                "estimated": _num(m.estimated),
                "threshold": float(m.threshold),
                "y": _num(m.y),
                "state": states.get(r, ""),
            },
        )
    for fc in c.forecasts:
        r = fc.requirement.value
        q = fc.quantiles
        tp.put(
            f"/monitor/{r}/forecast",
            c.t_ns,
            {
                "timestamp": _ts(c.t_ns),
                "requirement": r,
                "dt_s": float(fc.dt_s),
                "q": float(fc.q),
                "tail_max": _num(fc.tail_max),
                "predicted_violation": bool(fc.predicted_violation),
                "time_to_breach_s": fc.time_to_breach_s,
                "levels": [float(x) for x in fc.levels],
                "quantiles": {
                    quantile_key(lv): [_num(v) for v in q[:, j]] for j, lv in enumerate(fc.levels)
                },
            },
        )


def write_raw_mcap(
    path: str | Path,
    packets: Iterable[tuple[int, bytes]],
    json_messages: Iterable[tuple[int, object]] | None = None,
    chunk_size: int = 1024 * 1024,
) -> int:
    """Record MAVLink as MCAP: ``packets`` (log_time_ns, raw packet bytes) on ``/mavlink/raw``
    (message encoding ``mavlink``); ``json_messages`` (log_time_ns, pymavlink message) as JSON
    on ``/mavlink/<NAME>`` with schema ``mavlink.<NAME>``. Returns the message count."""
    n = 0
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile=PROFILE, library="companion-replay")
        raw_id = w.register_channel(
            topic="/mavlink/raw", message_encoding=RAW_ENCODING, schema_id=0
        )
        for t_ns, data in packets:
            w.add_message(raw_id, log_time=int(t_ns), data=bytes(data), publish_time=int(t_ns))
            n += 1
        if json_messages is not None:
            chans: dict[str, int] = {}
            for t_ns, msg in json_messages:
                name = msg.get_type()
                if name not in chans:
                    sid = w.register_schema(
                        name=f"mavlink.{name}",
                        encoding="jsonschema",
                        data=json.dumps({"title": f"mavlink.{name}", "type": "object"}).encode(),
                    )
                    chans[name] = w.register_channel(
                        topic=f"/mavlink/{name}", message_encoding="json", schema_id=sid
                    )
                d = msg.to_dict()
                d["sysid"], d["compid"] = msg.get_srcSystem(), msg.get_srcComponent()
                w.add_message(
                    chans[name],
                    log_time=int(t_ns),
                    data=json.dumps(d).encode(),
                    publish_time=int(t_ns),
                )
                n += 1
        w.finish()
    return n


def tlog_packets(path: str | Path):
    """(log_time_ns, packet bytes, message) of every good packet of a tlog, in file order."""
    from mavlink_io._mav import BAD_DATA_ID, DIALECT, UNKNOWN_ID, mavutil

    conn = mavutil.mavlink_connection(str(path), dialect=DIALECT)
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                return
            if msg.get_msgId() in (BAD_DATA_ID, UNKNOWN_ID):
                continue
            yield round(msg._timestamp * 1e6) * 1000, bytes(msg.get_msgbuf()), msg
    finally:
        conn.close()
