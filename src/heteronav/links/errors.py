"""The links' error type and the address checks shared by the clients and emulators."""

from __future__ import annotations

import ipaddress
import socket

from heteronav.errors import HeteronavError, InputError


class LinkError(HeteronavError):
    """A link step failed after its retries (or the peer said no).

    The message is one line that starts with the step, e.g.
    ``"mission upload: no MISSION_REQUEST for item 3 after 5 retries"``.
    """


def check_host(name: str, host: str) -> str:
    """Validate a host argument: an IPv4/IPv6 literal or a resolvable name.

    Parameters
    ----------
    name : str
        The argument's name, for the error message.
    host : str

    Returns
    -------
    str
        The host, stripped.

    Raises
    ------
    InputError
        For an empty host or one that does not resolve.
    """
    if not isinstance(host, str) or not host.strip():
        raise InputError(f"{name}: expected a host name or IP address, got {host!r}")
    host = host.strip()
    try:
        ipaddress.ip_address(host)
        return host
    except ValueError:
        pass
    try:
        socket.getaddrinfo(host, None)
    except OSError:
        raise InputError(f"{name}: cannot resolve host {host!r}") from None
    return host


def check_port(name: str, port) -> int:
    """Validate a UDP port number (0 lets the OS choose, for a local bind only)."""
    try:
        p = int(port)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a port number, got {port!r}") from None
    if not 0 <= p <= 65535 or isinstance(port, bool):
        raise InputError(f"{name}: expected a port in 0-65535, got {port!r}")
    return p


def is_loopback(host: str) -> bool:
    """True for an address in 127.0.0.0/8 or ::1 (names are resolved first)."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        try:
            infos = socket.getaddrinfo(host, None)
        except OSError:
            return False
        return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)
