"""A meshcat server that listens where it is told: 127.0.0.1 unless asked otherwise.

meshcat 0.3.2's ``ZMQWebSocketBridge(host=...)`` uses ``host`` only for the
ZeroMQ address and the URL it prints: its web server (the page and the
websocket) calls tornado's ``Application.listen(port)`` with no address, which
listens on every interface, IPv4 and IPv6, and ``meshcat-server`` has no option
to change that. This bridge listens for the browser on ``host`` only and keeps
ZeroMQ (the commands from Python) on 127.0.0.1 whatever ``host`` is.

Run as ``python -m ckf_pin.viz.server --host 127.0.0.1``; it prints
``zmq_url=...`` and ``web_url=...`` lines as ``meshcat-server`` does (or one
``error=...`` line and exits 2 when it cannot listen on ``host``).
"""

from __future__ import annotations

import argparse
import errno
import sys
import tempfile
import time

import tornado.web
from meshcat.servers.zmqserver import (
    DEFAULT_FILESERVER_PORT,
    VIEWER_HTML,
    VIEWER_ROOT,
    StaticFileHandlerNoCache,
    WebSocketHandler,
    ZMQWebSocketBridge,
)

DEFAULT_HOST = "127.0.0.1"
ZMQ_HOST = "127.0.0.1"
START_TIMEOUT_S = 60.0


class HostUnavailableError(RuntimeError):
    """The web server cannot listen on the requested host (not a free-port problem)."""


class _BoundApplication(tornado.web.Application):
    """A tornado application whose ``listen`` binds one address, not every interface."""

    def __init__(self, handlers, address: str) -> None:
        super().__init__(handlers)
        self._address = address

    def listen(self, port: int, address: str | None = None, **kwargs):
        try:
            return super().listen(port, address=self._address if address is None else address, **kwargs)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise  # meshcat's port search tries the next port
            raise HostUnavailableError(f"cannot listen on {self._address}:{port}: {exc.strerror}") from exc


class BoundBridge(ZMQWebSocketBridge):
    """meshcat's ZeroMQ-to-websocket bridge with its web server bound to ``host``.

    Parameters
    ----------
    host : str
        Address the browser connects to (default 127.0.0.1; ``0.0.0.0`` for
        every IPv4 interface).
    port : int, optional
        Web port; default the first free one from 7000.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int | None = None) -> None:
        self.web_host = host
        super().__init__(zmq_url=None, host=ZMQ_HOST, port=port)  # the parent binds ZeroMQ on its host
        self.host = host
        if host in ("0.0.0.0", "::"):  # every interface: another machine opens it by this machine's name
            import socket

            shown = socket.gethostname()
        else:
            shown = f"[{host}]" if ":" in host else host
        self.web_url = f"http://{shown}:{self.fileserver_port}/static/"

    def make_app(self) -> tornado.web.Application:
        """meshcat's routes (viewer files, websocket) in an application bound to ``self.web_host``."""
        return _BoundApplication([
            (r"/static/(.*)", StaticFileHandlerNoCache, {"path": VIEWER_ROOT, "default_filename": VIEWER_HTML}),
            (r"/", WebSocketHandler, {"bridge": self}),
        ], self.web_host)


def start_server(host: str = DEFAULT_HOST):
    """Start the server as a subprocess in its own session.

    Parameters
    ----------
    host : str

    Returns
    -------
    proc : subprocess.Popen
    zmq_url : str
    web_url : str

    Raises
    ------
    HostUnavailableError
        When the server cannot listen on ``host``.
    RuntimeError
        When it exits or says nothing for a minute.
    """
    import subprocess

    errors = tempfile.TemporaryFile(mode="w+")
    # -P: the current directory is not put on sys.path (a source checkout would shadow the installed package)
    proc = subprocess.Popen([sys.executable, "-P", "-u", "-m", "ckf_pin.viz.server", "--host", host],
                            stdout=subprocess.PIPE, stderr=errors, text=True, start_new_session=True)
    found: dict[str, str] = {}
    assert proc.stdout is not None  # stdout=PIPE
    deadline = time.monotonic() + START_TIMEOUT_S
    while "web_url" not in found and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        key, _, value = line.strip().partition("=")
        if key in ("zmq_url", "web_url", "error"):
            found[key] = value
        if "error" in found:
            break
    if "web_url" not in found or "zmq_url" not in found:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        errors.seek(0)
        if "error" in found:
            raise HostUnavailableError(found["error"])
        raise RuntimeError(f"the meshcat server did not start (exit code {proc.returncode}): "
                           f"{errors.read()[-2000:]}")
    proc.stdout.close()
    return proc, found["zmq_url"], found["web_url"]


def main(argv: list[str] | None = None) -> int:
    """Serve the meshcat viewer on ``--host`` until killed."""
    parser = argparse.ArgumentParser(description="meshcat server listening on one address (default 127.0.0.1)")
    parser.add_argument("--host", default=DEFAULT_HOST)
    parser.add_argument("--port", type=int, default=None, help=f"web port (default: first free from "
                                                                f"{DEFAULT_FILESERVER_PORT})")
    args = parser.parse_args(argv)
    try:
        bridge = BoundBridge(host=args.host, port=args.port)
    except HostUnavailableError as exc:
        print(f"error={exc}", flush=True)
        return 2
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    sys.stdout = sys.stderr  # the parent stops reading stdout once it has the URLs
    bridge.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
