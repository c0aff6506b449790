"""Starting the viser server, refusing a port that is taken.

viser quietly moves to the next free port when the one asked for is busy; a user who
typed ``--port`` and opens that URL would meet another program. So the port is tried
first, and the bound port checked after the start.
"""

from __future__ import annotations

from semanticflow_core.errors import InputError

from ..ports import check_port

INSTALL_HINT = "the viewer needs viser: pip install -e '.[viewers]'"


def import_viser():
    try:
        import viser
    except ImportError:
        raise InputError("viser", f"not installed ({INSTALL_HINT})") from None
    return viser


def start_server(host: str, port: int, verbose: bool = False):
    """A started ``viser.ViserServer`` on exactly ``host:port``."""
    viser = import_viser()
    check_port(host, port)
    server = viser.ViserServer(host=host, port=port, label="SemanticFlow", verbose=verbose)
    if port and server.get_port() != port:  # taken between the check and the start
        server.stop()
        raise InputError(f"{host}:{port}", "port already in use")
    return server
