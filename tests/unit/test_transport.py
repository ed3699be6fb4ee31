"""Link specs as the SITL command line spells them."""

from __future__ import annotations

import pytest

from sitl.server.transport import LinkSpec, parse_link_spec


@pytest.mark.parametrize("text, index, expected", [
    ("udpout:127.0.0.1:14540", 0, LinkSpec("link0", "udpout", "127.0.0.1", 14540)),
    ("udpin:0.0.0.0:14550", 3, LinkSpec("link3", "udpin", "0.0.0.0", 14550)),
    ("gcs=udpout:10.0.0.2:14550", 1, LinkSpec("gcs", "udpout", "10.0.0.2", 14550)),
    ("udp:0.0.0.0:14550", 0, LinkSpec("link0", "udpin", "0.0.0.0", 14550)),
    ("pty", 2, LinkSpec("link2", "pty")),
    ("serial=pty:/tmp/ttyNIMAV", 1, LinkSpec("serial", "pty", path="/tmp/ttyNIMAV")),
    ("serial=pty", 0, LinkSpec("serial", "pty")),
])
def test_parse_link_spec(text, index, expected):
    spec = parse_link_spec(text, index)
    assert spec == expected
    assert parse_link_spec(spec.url, index).kind == expected.kind


@pytest.mark.parametrize("text", ["udpout:127.0.0.1", "udpin:host:99999", "/dev/ttyUSB0:57600",
                                  "bad name=udpout:127.0.0.1:1", "tcp:127.0.0.1:5760", "pty:"])
def test_bad_link_specs_are_refused(text):
    with pytest.raises(ValueError):
        parse_link_spec(text, 0)
