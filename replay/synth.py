"""Synthetic MAVLink logs for tests and benchmarks: the simulator's taxi world, encoded.

One vehicle of :class:`sim.world.TaxiWorld` is stepped and its state sent the way the ArduPilot
emulator does (MAVLINK.md): GLOBAL_POSITION_INT, ATTITUDE and VFR_HUD at ``telemetry_hz``;
HEARTBEAT, SYSTEM_TIME and GPS_RAW_INT at 1 Hz; the estimator's outputs as two
NAMED_VALUE_FLOAT (``ACT_CTE`` m, ``ACT_HE`` deg) at each new estimate. Packets are MAVLink 2
(pymavlink encoder via mavlink_io) stamped with log time in microseconds. Deterministic for a
scenario, seed and start time.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

from companion.scenario import CloudCover, PeriodOfDay, Scenario
from geometry import KMWH_04, Runway
from mavlink_io._mav import encode, mavlink, new_codec

# 2026-06-15 21:00:00 UTC: about 13:00 local solar time at KMWH (lon -119.3), afternoon.
DEFAULT_T0_US = 1_781_557_200_000_000

# (scenario, world seed, vehicle index): a run whose estimator errors drive it out of the 5 m
# corridor about 120 s in, and a run that stays inside it.
VIOLATING = (Scenario(PeriodOfDay.AFTERNOON, CloudCover.NONE, -1.685, math.radians(-5.98)), 0, 11)
NOMINAL = (Scenario(PeriodOfDay.AFTERNOON, CloudCover.NONE, 0.5, math.radians(1.0)), 0, 0)


def synth_packets(
    scenario: Scenario = VIOLATING[0],
    seed: int = 0,
    index: int = 0,
    telemetry_hz: float = 10.0,
    t0_us: int = DEFAULT_T0_US,
    runway: Runway = KMWH_04,
    max_s: float | None = None,
    preroll_s: float = 0.0,
    world_config=None,
) -> Iterator[tuple[int, bytes]]:
    """(t_us, packet bytes) in send order until the taxi run is done (or ``max_s``).

    ``seed``, ``index``: the world's noise comes from (seed, index), as in dataset generation.

    ``preroll_s``: seconds of telemetry at the start position, stationary, before the run.
    """
    from sim.world import TaxiWorld, WorldConfig

    cfg = world_config or WorldConfig()
    world = TaxiWorld([scenario], runway, seed, cfg, [index])
    ap = new_codec(1, 1)  # the autopilot
    est = new_codec(1, 191)  # the learned component's publisher
    every = max(1, round(1.0 / telemetry_hz / cfg.dt_s))
    per_s = max(1, round(1.0 / cfg.dt_s))
    m = mavlink

    def telemetry(t_us: int, boot_ms: int, moving: bool) -> Iterator[tuple[int, bytes]]:
        lat, lon = world.lat_lon()
        hdg = float(world.heading_rad[0])
        v = float(world.speed_mps[0]) if moving else 0.0
        vn, ve = v * math.cos(hdg), v * math.sin(hdg)
        alt_mm = int(runway.elevation_m * 1000)
        yield t_us, encode(ap, m.MAVLink_global_position_int_message(
            boot_ms, int(round(lat[0] * 1e7)), int(round(lon[0] * 1e7)), alt_mm, 0,
            int(round(vn * 100)), int(round(ve * 100)), 0, int(round(math.degrees(hdg) * 100)) % 36000,
        ))  # fmt: skip
        yaw = hdg if hdg <= math.pi else hdg - 2 * math.pi
        yield t_us, encode(ap, m.MAVLink_attitude_message(boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0))
        yield t_us, encode(ap, m.MAVLink_vfr_hud_message(
            v, v, int(round(math.degrees(hdg))) % 360, 20 if moving else 0, runway.elevation_m, 0.0,
        ))  # fmt: skip

    def slow(t_us: int, boot_ms: int) -> Iterator[tuple[int, bytes]]:
        yield t_us, encode(ap, m.MAVLink_heartbeat_message(
            m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_ARDUPILOTMEGA,
            m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_SAFETY_ARMED, 10, m.MAV_STATE_ACTIVE, 3,
        ))  # fmt: skip
        yield t_us, encode(ap, m.MAVLink_system_time_message(t_us, boot_ms))
        yield t_us, encode(ap, m.MAVLink_gps_raw_int_message(
            t_us, 3, 0, 0, 0, 80, 65535, 0, 65535, 12,
        ))  # fmt: skip

    step = 0
    pre_steps = round(preroll_s / cfg.dt_s)
    for k in range(pre_steps):
        t_us = t0_us + round(k * cfg.dt_s * 1e6)
        boot_ms = round(k * cfg.dt_s * 1000)
        if k % per_s == 0:
            yield from slow(t_us, boot_ms)
        if k % every == 0:
            yield from telemetry(t_us, boot_ms, moving=False)
    while True:
        k = pre_steps + step
        t_us = t0_us + round(k * cfg.dt_s * 1e6)
        boot_ms = round(k * cfg.dt_s * 1000)
        if k % per_s == 0:
            yield from slow(t_us, boot_ms)
        if step % every == 0:
            yield from telemetry(t_us, boot_ms, moving=True)
        if step == 0 or world.new_estimate[0]:
            cte = float(world.cte_est_m[0])
            he_deg = math.degrees(float(world.he_est_rad[0]))
            yield t_us, encode(est, m.MAVLink_named_value_float_message(boot_ms, b"ACT_CTE", cte))
            yield t_us, encode(est, m.MAVLink_named_value_float_message(boot_ms, b"ACT_HE", he_deg))
        if world.done[0] or (max_s is not None and world.t_s >= max_s):
            return
        world.step()
        step += 1


def write_tlog(path: str | Path, packets) -> int:
    """Write (t_us, packet) records as a .tlog; returns the record count."""
    from mavlink_io.tlog import TlogWriter

    w = TlogWriter(str(path))
    try:
        for t_us, raw in packets:
            w.write(raw, t_us)
    finally:
        w.close()
    return w.packets


def synth_tlog(path: str | Path, case: tuple[Scenario, int, int] = VIOLATING, **kw) -> int:
    """A synthetic taxi run ``case`` = (scenario, seed, index) written to ``path``."""
    scenario, seed, index = case
    return write_tlog(path, synth_packets(scenario, seed, index, **kw))
