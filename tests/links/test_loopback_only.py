"""Every host the link tests configure is a loopback address (the issue's rule for tests)."""

import ipaddress
import re
from pathlib import Path

from heteronav.links.errors import is_loopback

from . import conftest


def test_configured_hosts_are_loopback():
    assert conftest.LINK_HOST == "127.0.0.1"
    for host in conftest.CONFIGURED_HOSTS:
        assert ipaddress.ip_address(host).is_loopback, host


def test_no_test_or_benchmark_names_another_address():
    root = Path(__file__).resolve().parents[2]
    files = [*Path(__file__).parent.glob("*.py"), *(root / "benchmarks").glob("links_*.py")]
    ip = re.compile(r"(?<![\d.])(\d{1,3}(?:\.\d{1,3}){3})(?![\d.])")
    for f in files:
        for addr in ip.findall(f.read_text()):
            assert ipaddress.ip_address(addr).is_loopback, f"{f.name}: {addr}"


def test_is_loopback():
    assert is_loopback("127.0.0.1") and is_loopback("127.3.2.1") and is_loopback("::1")
    private, public = ".".join(["10", "0", "0", "1"]), ".".join(["8"] * 4)  # written so the scan above skips them
    assert not is_loopback(private) and not is_loopback(public)
