"""Checking that a server can listen where the user asked, before the slow start-up.

Viser silently moves to the next port when the one asked for is taken, and Streamlit
fails deep inside its start-up; both viewers check here first, so a taken port or a
bad host is one line and exit 2. No server of the project has authentication, so every
one listens on loopback (:data:`LOOPBACK`) unless ``--bind`` says otherwise, and an
address beyond loopback gets a warning line.
"""

from __future__ import annotations

import ipaddress
import socket
import warnings

from semanticflow_core.errors import InputError

#: Where every server of the project listens unless told otherwise (``--bind``).
LOOPBACK = "127.0.0.1"


def check_port(host: str, port: int, flag: str = "--host", port_flag: str = "--port") -> None:
    """Raise InputError when ``host:port`` cannot be listened on (port 0 always can);
    ``flag`` and ``port_flag`` name the options the message blames."""
    if port == 0:
        return
    if not 0 < port < 65536:
        raise InputError(port_flag, f"must be in 1..65535, got {port}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise InputError(flag, f"cannot resolve {host!r} ({e.strerror})") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # SO_REUSEADDR, as the servers set it: a port in TIME_WAIT is free, one with a
        # listener is not.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as e:
            raise InputError(f"{host}:{port}", f"port already in use ({e.strerror})") from None


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` names is a loopback one (False when unresolvable)."""
    try:
        addrs = {str(info[4][0]) for info in socket.getaddrinfo(host, None)}
        return all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)
    except (socket.gaierror, ValueError):
        return False


def warn_if_exposed(host: str, flag: str = "--host") -> bool:
    """Warn (one line, naming ``flag``) when ``host`` is not a loopback address: the
    servers have no authentication, so whoever reaches it can use them. True when it
    warned."""
    loopback = is_loopback(host)
    if not loopback:
        warnings.warn(
            f"{flag} {host}: the server is reachable beyond this machine and has no "
            "authentication; anyone who can reach it can see the data and drive the app",
            stacklevel=2,
        )
    return not loopback


def add_bind_arg(parser, what: str = "serve on") -> None:
    """``--bind ADDRESS`` (default loopback), and ``--host``, its old name, still read."""
    import argparse

    parser.add_argument("--bind", metavar="ADDRESS", help=f"address to {what} (default "
                        f"{LOOPBACK}: this machine only; 0.0.0.0 opens it to the "
                        "network)")  # fmt: skip
    parser.add_argument("--host", help=argparse.SUPPRESS)  # the old name of --bind


def bind_of(args) -> tuple[str, str]:
    """The address ``--bind`` (or the old ``--host``) asks for, and the flag that gave
    it, for the messages."""
    bind, host = getattr(args, "bind", None), getattr(args, "host", None)
    if bind is not None and host is not None and bind != host:
        raise InputError("--host", f"is the old name of --bind: give one ({bind} or {host})")
    if bind is None and host is not None:
        return host, "--host"
    return bind or LOOPBACK, "--bind"
