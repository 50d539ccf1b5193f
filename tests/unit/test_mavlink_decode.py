"""Decoder: wire units -> typed SI samples; bad input counted, never raised."""

import math

import pytest

from mavlink_io._mav import encode, mavlink, new_codec
from mavlink_io.decode import (
    AngleUnit,
    Decoder,
    EstimatorMapping,
    EstimatorTransport,
)
from mavlink_io.errors import MavlinkIOError
from mavlink_io.samples import EstimatorOutput, PositionFix, VehicleState

AP = new_codec(1, 1)


def _wire(msg, codec=AP):
    """Encode then parse, so the decoder sees what a link would deliver."""
    raw = encode(codec, msg)
    parsed = new_codec(0, 0).parse_buffer(raw)
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def _hb(
    codec=AP, mav_type=mavlink.MAV_TYPE_FIXED_WING, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
):
    return _wire(
        mavlink.MAVLink_heartbeat_message(
            mav_type, autopilot, mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1, 10, 4, 3
        ),
        codec,
    )


def _gpi(lat, lon, hdg=9000):
    return mavlink.MAVLink_global_position_int_message(
        1234, lat, lon, 360500, 500, 150, -250, 0, hdg
    )


def test_global_position_int_is_converted_to_si_units():
    d = Decoder()
    (fix,) = d.decode(_wire(_gpi(471968900, -1193326000)), 7)
    assert isinstance(fix, PositionFix)
    assert fix.t_ns == 7 and fix.time_boot_ms == 1234
    assert fix.lat_deg == pytest.approx(47.19689) and fix.lon_deg == pytest.approx(-119.3326)
    assert fix.alt_m == pytest.approx(360.5)
    assert (fix.vn_mps, fix.ve_mps) == (pytest.approx(1.5), pytest.approx(-2.5))
    assert fix.heading_rad == pytest.approx(math.pi / 2)


def test_position_without_fix_lat_lon_zero_is_ignored_and_counted():
    d = Decoder()
    assert d.decode(_wire(_gpi(0, 0)), 1) == ()
    assert d.stats.no_fix_positions == 1 and d.stats.samples == 0


def test_unknown_heading_65535_becomes_none():
    d = Decoder()
    (fix,) = d.decode(_wire(_gpi(471968900, -1193326000, hdg=65535)), 1)
    assert fix.heading_rad is None


def test_autopilot_learnt_from_first_vehicle_heartbeat_and_other_systems_counted():
    """Rule: the autopilot is the first vehicle identity to send two heartbeats within 5 s
    (one made-up heartbeat is not enough to become the target)."""
    d = Decoder()
    gcs = new_codec(255, 190)
    assert d.decode(_hb(gcs, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID), 1) == ()
    assert d.decode(_hb(), 1) == () and d.autopilot_system is None  # one is not enough
    (state,) = d.decode(_hb(), 2)
    assert isinstance(state, VehicleState)
    assert (state.system_id, state.component_id, state.custom_mode) == (1, 1, 10)
    assert state.armed is True
    other = new_codec(7, 1)
    assert d.decode(_hb(other), 3) == ()
    assert d.decode(_wire(_gpi(471968900, -1193326000), other), 4) == ()
    s = d.stats
    # the GCS is a peer (normal on a link), system 7 another vehicle
    assert s.peer_heartbeats == 1 and s.foreign_heartbeats == 1 and s.foreign_messages == 1
    assert d.autopilot_system == 1


def test_one_heartbeat_of_a_made_up_identity_among_many_is_never_learnt():
    """Rule: identities that each send a single heartbeat (a fuzzer, line noise passing the
    CRC) are never learnt, however many; the real autopilot's second heartbeat is."""
    d = Decoder()
    for i in range(200):
        d.decode(_hb(new_codec(2 + i % 250, i % 200)), i * 1_000_000)
    assert d.autopilot_system is None
    d.decode(_hb(), 300_000_000)
    assert d.autopilot_system is None
    (state,) = d.decode(_hb(), 1_300_000_000)
    assert (state.system_id, state.component_id) == (1, 1)
    assert d.decode(_hb(new_codec(0, 1)), 1_400_000_000) == ()  # system 0 is never a vehicle


def test_named_value_pair_at_same_time_boot_ms_becomes_one_estimator_output():
    d = Decoder()
    assert (
        d.decode(_wire(mavlink.MAVLink_named_value_float_message(500, b"ACT_CTE", 1.25)), 1) == ()
    )
    (out,) = d.decode(_wire(mavlink.MAVLink_named_value_float_message(500, b"ACT_HE", 2.0)), 2)
    assert isinstance(out, EstimatorOutput)
    assert out.t_ns == 2 and out.cte_m == pytest.approx(1.25)
    assert out.he_rad == pytest.approx(math.radians(2.0))  # degrees on the wire by default


def test_estimator_half_without_partner_is_counted_unpaired():
    d = Decoder()
    d.decode(_wire(mavlink.MAVLink_named_value_float_message(500, b"ACT_CTE", 1.0)), 1)
    d.decode(_wire(mavlink.MAVLink_named_value_float_message(600, b"ACT_CTE", 1.0)), 2)
    (out,) = d.decode(_wire(mavlink.MAVLink_named_value_float_message(600, b"ACT_HE", 0.0)), 3)
    assert out.t_ns == 3 and d.stats.estimator_unpaired == 1


def test_nan_estimator_value_is_kept_as_nan_and_counted():
    d = Decoder(EstimatorMapping(he_unit=AngleUnit.RAD))
    d.decode(_wire(mavlink.MAVLink_named_value_float_message(9, b"ACT_CTE", float("nan"))), 1)
    (out,) = d.decode(_wire(mavlink.MAVLink_named_value_float_message(9, b"ACT_HE", 0.1)), 2)
    assert math.isnan(out.cte_m) and out.he_rad == pytest.approx(0.1)
    assert d.stats.estimator_nan == 1


def test_debug_vect_mapping_reads_x_as_cte_and_y_as_he():
    d = Decoder(EstimatorMapping(transport=EstimatorTransport.DEBUG_VECT, debug_vect_name="TAXI"))
    msg = _wire(mavlink.MAVLink_debug_vect_message(b"TAXI", 5, -3.0, 10.0, 0.0))
    (out,) = d.decode(msg, 4)
    assert out.cte_m == pytest.approx(-3.0) and out.he_rad == pytest.approx(math.radians(10))


def test_garbage_and_corrupt_crc_bytes_are_counted_not_raised():
    d = Decoder()
    good = encode(AP, _gpi(471968900, -1193326000))
    bad = bytearray(encode(AP, _gpi(471968900, -1193326000)))
    bad[-1] ^= 0xFF  # break the checksum
    samples = d.decode_bytes(b"\x01\x02garbage" + bytes(bad) + good, 1)
    assert len(samples) == 1
    s = d.stats
    assert s.bad_data == 2 and s.crc_errors == 1


def test_packets_refused_for_their_signature_are_counted_apart_from_crc_errors():
    d = Decoder()
    d.decode(mavlink.MAVLink_bad_data(b"\xfd\x09", "Invalid signature"), 1)
    d.decode(mavlink.MAVLink_bad_data(b"\xfd\x09", "invalid MAVLink CRC in msgID 33"), 2)
    s = d.stats
    assert s.bad_data == 2 and s.bad_signatures == 1 and s.crc_errors == 1


def test_packet_split_across_reads_is_reassembled():
    d = Decoder()
    raw = encode(AP, _gpi(471968900, -1193326000))
    assert d.decode_bytes(raw[:5], 1) == ()
    assert len(d.decode_bytes(raw[5:], 2)) == 1


@pytest.mark.parametrize("name", ["", "ELEVENCHARS"])
def test_mapping_rejects_names_that_do_not_fit_the_wire_field(name):
    with pytest.raises(MavlinkIOError, match="cte_name"):
        EstimatorMapping(cte_name=name)


def test_configured_system_id_still_rejects_a_gcs_heartbeat_on_that_system():
    d = Decoder(autopilot_system=1)
    gcs_same_sysid = new_codec(1, 190)
    assert (
        d.decode(_hb(gcs_same_sysid, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID), 1) == ()
    )
    assert d.decode(_hb(new_codec(2, 1)), 2) == ()
    (state,) = d.decode(_hb(), 3)
    assert (state.system_id, state.component_id) == (1, 1)
    assert d.stats.peer_heartbeats == 1 and d.stats.foreign_heartbeats == 1


def test_random_bytes_and_truncated_packets_never_raise_and_good_packets_survive():
    import random

    rng = random.Random(1234)
    d = Decoder()
    good = encode(AP, _gpi(471968900, -1193326000))
    stream = bytearray()
    n_good = 0
    for _ in range(300):
        r = rng.random()
        if r < 0.4:
            stream += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        elif r < 0.6:
            stream += good[: rng.randrange(1, len(good))]  # truncated
        else:
            stream += good
            n_good += 1
    out = []
    for i in range(0, len(stream), 17):  # arbitrary read sizes
        out.extend(d.decode_bytes(bytes(stream[i : i + 17]), i))
    s = d.stats
    assert s.bad_data > 0
    # corrupt input may swallow a neighbour, never more than that
    assert n_good * 0.5 < len(out) <= n_good
    assert all(isinstance(o, PositionFix) and o.lat_deg == pytest.approx(47.19689) for o in out)
