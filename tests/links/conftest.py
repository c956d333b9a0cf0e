"""Link tests: every peer is on loopback (LINK_HOST), every port chosen free by the OS.

Port choice (docs/links.md): djitellopy binds its command and state ports on all interfaces, so
an emulator on the same machine cannot use the same port numbers. Rather than a network
namespace per test (root and `unshare` needed), each test process picks free ephemeral ports and
sets djitellopy's port class attributes and address to them: two pytest-xdist workers never share
a port, and nothing leaves 127.0.0.1.
"""

from __future__ import annotations

import socket

import pytest

#: The only host the link tests talk to.
LINK_HOST = "127.0.0.1"


def free_udp_port(host: str = LINK_HOST) -> int:
    """A UDP port that is free on ``host`` now (the OS picks it)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    port = s.getsockname()[1]
    s.close()
    return port


#: Every address the link tests configure, for test_loopback_only.
CONFIGURED_HOSTS: list[str] = [LINK_HOST]


@pytest.fixture(scope="session")
def lab_scene():
    from heteronav.sim.scenes import load_scene

    return load_scene("lab")
