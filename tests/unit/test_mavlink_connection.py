"""Connection strings as users type them."""

import pytest

from mavlink_io.connection import (
    LinkKind,
    LinkSpec,
    MavlinkLink,
    free_udp_port,
    parse_connection_string,
)
from mavlink_io.errors import ConnectionStringError, MavlinkIOError


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("udp:14550", LinkSpec(LinkKind.UDP_IN, "0.0.0.0", 14550)),
        ("udpin:0.0.0.0:14550", LinkSpec(LinkKind.UDP_IN, "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14551", LinkSpec(LinkKind.UDP_IN, "127.0.0.1", 14551)),
        ("udpout:127.0.0.1:14550", LinkSpec(LinkKind.UDP_OUT, "127.0.0.1", 14550)),
        ("tcp:localhost:5760", LinkSpec(LinkKind.TCP, "localhost", 5760)),
        ("tcpin:5760", LinkSpec(LinkKind.TCP_IN, "0.0.0.0", 5760)),
        ("/dev/ttyACM0:57600", LinkSpec(LinkKind.SERIAL, device="/dev/ttyACM0", baud=57600)),
        (
            "serial:/dev/ttyUSB0:921600",
            LinkSpec(LinkKind.SERIAL, device="/dev/ttyUSB0", baud=921600),
        ),
        ("/dev/ttyS1", LinkSpec(LinkKind.SERIAL, device="/dev/ttyS1", baud=115200)),
    ],
)
def test_user_connection_strings_parse_to_link_specs(text, spec):
    assert parse_connection_string(text) == spec


def test_udp_port_shorthand_means_listen_on_all_interfaces():
    assert parse_connection_string("udp:14550") == parse_connection_string("udpin:0.0.0.0:14550")
    assert parse_connection_string("udp:14550").pymavlink_device() == "udpin:0.0.0.0:14550"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ("udp:", "port"),
        ("udp:99999", "1..65535"),
        ("udpout:14550", "HOST:PORT"),
        ("tcp:host:port", "port 'port'"),
        ("bluetooth:aa:bb", "unknown scheme"),
        ("/dev/ttyUSB0:fast", "baud 'fast'"),
    ],
)
def test_bad_connection_strings_raise_a_message_naming_the_problem(text, needle):
    with pytest.raises(ConnectionStringError, match=needle.replace(".", r"\.")) as exc:
        parse_connection_string(text)
    assert repr(text) in str(exc.value) or needle == "empty"


def test_link_source_system_can_be_learnt_after_opening():
    with MavlinkLink(
        f"udpin:127.0.0.1:{free_udp_port()}", source_system=1, source_component=191
    ) as link:
        link.set_source_system(42)
        assert link.source_system == 42
        assert link._conn.source_system == 42 and link._conn.mav.srcSystem == 42
        assert link._conn.mav.srcComponent == 191


def test_link_rejects_pymavlink_default_zero_component():
    with pytest.raises(MavlinkIOError, match="source_component=0"):
        MavlinkLink(f"udpin:127.0.0.1:{free_udp_port()}", source_system=1, source_component=0)
