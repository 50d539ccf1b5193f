"""An independent MAVLink implementation (MAVSDK 4, C++ via ctypes) agrees with ours.

- a MAVSDK ground station reads the emulator's position and heading, and they match what
  mavlink_io decodes from the same emulator at the same moment and lie on the runway;
- a MAVSDK ground station receives the companion's STATUSTEXT (short and chunked) forwarded by
  the emulated autopilot, as ArduPilot forwards a companion's messages to a GCS.
"""

import math
import threading
import time

import pytest
from emulator_harness import Companion, emulator_process, finish

from geometry import KMWH_04
from mavlink_io.connection import free_udp_port
from mavlink_io.identity import companion_heartbeat
from mavlink_io.samples import PositionFix
from mavlink_io.statustext import Severity, StatusTextSender

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.telemetry import StatusTextType, Telemetry  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def _gcs(port: int):
    sdk = mavsdk.Mavsdk(
        mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    )
    result = sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    assert result == mavsdk.ConnectionResult.SUCCESS, result
    return sdk


def _emulator_args(p_comp: int, p_gcs: int) -> tuple[str, ...]:
    """The emulator both tests run: companion link, a MAVSDK ground-station link, 40 s real time."""
    return (
        "--conn",
        f"udpout:127.0.0.1:{p_comp}",
        "--gcs",
        f"udpout:127.0.0.1:{p_gcs}",
        "--seed",
        "3",
        "--speedup",
        "1",
        "--duration",
        "40",
    )


def test_mavsdk_reads_the_emulators_position_and_heading():
    p_comp, p_gcs = free_udp_port(), free_udp_port()
    comp = Companion(p_comp)
    sdk = _gcs(p_gcs)
    lock = threading.Lock()
    latest: dict[str, object] = {}
    try:
        with emulator_process(*_emulator_args(p_comp, p_gcs)) as proc:
            system = sdk.first_autopilot(60.0)  # a bound: the emulator's process start
            assert system is not None, "MAVSDK saw no autopilot heartbeat from the emulator"
            assert system.get_system_id() == 1
            tel = Telemetry(system)

            def on_pos(p, _):
                with lock:
                    latest["pos"] = (time.monotonic(), p.latitude_deg, p.longitude_deg)

            def on_hdg(h, _):
                with lock:
                    latest["hdg"] = (time.monotonic(), h.heading_deg)

            tel.subscribe_position(on_pos)
            tel.subscribe_heading(on_hdg)
            assert comp.pump(10, lambda: "pos" in latest and "hdg" in latest)
            comp.pump(1.0)
            with lock:
                (_, lat, lon), (_, hdg_deg) = latest["pos"], latest["hdg"]
            ours = comp.of(PositionFix)[-1]
            proc.terminate()
            finish(proc)
    finally:
        comp.close()
        sdk.destroy()
    # the same emulator, read by two implementations within ~0.1 s at 5 m/s
    metres_per_deg = 111_320.0
    d_n = (lat - ours.lat_deg) * metres_per_deg
    d_e = (lon - ours.lon_deg) * metres_per_deg * math.cos(math.radians(lat))
    assert math.hypot(d_n, d_e) < 2.0
    assert abs(
        math.remainder(math.radians(hdg_deg) - ours.heading_rad, 2 * math.pi)
    ) < math.radians(2.0)
    along, cte = KMWH_04.to_runway(lat, lon)
    assert 150 < along < 1400 and abs(cte) < 10.0
    he = float(KMWH_04.heading_error(math.radians(hdg_deg)))
    assert abs(he) < math.radians(20.0)


def test_mavsdk_ground_station_receives_the_companions_statustext():
    p_comp, p_gcs = free_udp_port(), free_udp_port()
    comp = Companion(p_comp)
    sdk = _gcs(p_gcs)
    got: list[tuple[int, str]] = []
    texts = [
        ("CTE breach in 2s q99.5 +0.8m", Severity.WARNING),
        (
            "HE breach imminent: 1.0s q99.5 +1.2deg; requesting MANUAL (pilot takes over)",
            Severity.CRITICAL,
        ),
    ]
    try:
        with emulator_process(*_emulator_args(p_comp, p_gcs)) as proc:
            system = sdk.first_autopilot(60.0)  # a bound: the emulator's process start
            assert system is not None
            tel = Telemetry(system)
            tel.subscribe_status_text(lambda s, _: got.append((s.type, s.text)))
            comp.pump(1.0)
            sender = StatusTextSender()
            for text, sev in texts:
                comp.link.send(companion_heartbeat())
                for pkt in sender.packets(text, sev):
                    comp.link.send(pkt)
                comp.pump(0.3)
            comp.pump(5.0, lambda: len(got) >= 2)
            proc.terminate()
            summary, _ = finish(proc)
    finally:
        comp.close()
        sdk.destroy()
    assert got == [(StatusTextType.WARNING, texts[0][0]), (StatusTextType.CRITICAL, texts[1][0])]
    assert [t["text"] for t in summary["statustexts"]] == [t for t, _ in texts]
