"""Starting the viser server, refusing a port that is taken.

viser quietly moves to the next free port when the one asked for is busy; a user who
typed ``--port`` and opens that URL would meet another program. So the port is tried
first, and the bound port checked after the start.
"""

from __future__ import annotations

import socket

from semanticflow_core.errors import InputError

INSTALL_HINT = "the viewer needs viser: pip install -e '.[viewers]'"


def import_viser():
    try:
        import viser
    except ImportError:
        raise InputError("viser", f"not installed ({INSTALL_HINT})") from None
    return viser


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
        # The server sets SO_REUSEADDR too, so a port in TIME_WAIT is not "in use".
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as e:
            raise InputError(f"{host}:{port}", f"port already in use ({e.strerror})") from None


def start_server(host: str, port: int, verbose: bool = False):
    """A started ``viser.ViserServer`` on exactly ``host:port``."""
    viser = import_viser()
    check_port(host, port)
    server = viser.ViserServer(host=host, port=port, label="SemanticFlow", verbose=verbose)
    if port and server.get_port() != port:  # taken between the check and the start
        server.stop()
        raise InputError(f"{host}:{port}", "port already in use")
    return server
