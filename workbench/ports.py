"""Checking that a server can listen where the user asked, before the slow start-up.

Viser silently moves to the next port when the one asked for is taken, and Streamlit
fails deep inside its start-up; both viewers check here first, so a taken port or a
bad host is one line and exit 2. Neither server has authentication, so a host beyond
loopback gets a warning line.
"""

from __future__ import annotations

import ipaddress
import socket
import warnings

from semanticflow_core.errors import InputError


def check_port(host: str, port: int) -> None:
    """Raise InputError when ``host:port`` cannot be listened on (port 0 always can)."""
    if port == 0:
        return
    if not 0 < port < 65536:
        raise InputError("--port", f"must be in 1..65535, got {port}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise InputError("--host", f"cannot resolve {host!r} ({e.strerror})") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # SO_REUSEADDR, as the servers set it: a port in TIME_WAIT is free, one with a
        # listener is not.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as e:
            raise InputError(f"{host}:{port}", f"port already in use ({e.strerror})") from None


def warn_if_exposed(host: str) -> bool:
    """Warn (one line) when ``host`` is not a loopback address: the viewers have no
    authentication, so whoever reaches it can use them. True when it warned."""
    try:
        addrs = {info[4][0] for info in socket.getaddrinfo(host, None)}
        loopback = all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)
    except (socket.gaierror, ValueError):
        loopback = False
    if not loopback:
        warnings.warn(
            f"--host {host}: the server is reachable beyond this machine and has no "
            "authentication; anyone who can reach it can see the data and drive the app",
            stacklevel=2,
        )
    return not loopback
