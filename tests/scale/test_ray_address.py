"""--address is parsed and probed before Ray is imported: unreachable or malformed addresses fail in seconds."""

from __future__ import annotations

import socket
import time

import pytest

from ovrecon.errors import ConfigError
from ovrecon.scale.engine import check_ray_address


@pytest.mark.parametrize("address, words", [
    ("127.0.0.1:1", "--address 127.0.0.1:1: cannot connect"),
    ("ray://127.0.0.1:1", "cannot connect"),
    ("localhost:99999", "port '99999' is not a port number (1..65535)"),
    ("localhost:0", "is not a port number"),
    ("localhost:http", "is not a port number"),
    ("somewhere", "expected auto, HOST:PORT or ray://HOST:PORT"),
])
def test_bad_addresses_fail_fast(address, words):
    start = time.perf_counter()
    with pytest.raises(ConfigError) as info:
        check_ray_address(address)
    assert words in str(info.value) and time.perf_counter() - start < 30


def test_a_listening_address_and_the_named_ones_pass():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    try:
        check_ray_address(f"127.0.0.1:{server.getsockname()[1]}")
    finally:
        server.close()
    for address in (None, "auto", "local"):
        check_ray_address(address)
