"""A meshcat server subprocess that dies with its parent, plus the client window attached to it.

meshcat-python 0.3.2 cleans its server up only through ``atexit``. Jupyter kernels killed
by nbval (``shutdown_kernel(now=True)``) never run it, and the orphaned server keeps its
ports. Here the server watches its parent's pid and exits when the parent is gone,
whatever killed it; `MeshcatServer.close` ends it at once.

Both of its sockets listen on ``HOST`` (IPv4 loopback) only: meshcat binds its ZMQ socket to
the bridge's ``host`` but its tornado web/WebSocket server to every interface (``0.0.0.0``
and ``[::]``), so the server here binds that one to ``HOST`` too. Nothing is served on IPv6.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import tempfile
import time

from meshcat.visualizer import ViewerWindow

#: seconds between the server's checks that its parent is still alive
PARENT_POLL_S = 0.25
#: the only address the server listens on (ZMQ and HTTP/WebSocket)
HOST = "127.0.0.1"

_SERVER_SCRIPT = f"""
import os, sys, threading, time
parent = int(sys.argv[1])
from meshcat.servers.zmqserver import ZMQWebSocketBridge
class LoopbackBridge(ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kwargs: listen(port, address=self.host, **kwargs)
        return app
bridge = LoopbackBridge(host={HOST!r})
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
null = os.open(os.devnull, os.O_WRONLY)
os.dup2(null, 1)
os.dup2(null, 2)
def watch_parent():
    while os.getppid() == parent:
        time.sleep({PARENT_POLL_S})
    os._exit(0)
threading.Thread(target=watch_parent, daemon=True).start()
bridge.run()
"""


class MeshcatServer:
    """A running ``meshcat`` ZMQ/HTTP server (ports from 6000 / 7000 upward, on ``HOST`` only).

    ``window`` is a meshcat ``ViewerWindow`` connected to it; ``zmq_url`` and ``web_url``
    say where it listens. Start one with `MeshcatServer.start`.
    """

    def __init__(self, proc: subprocess.Popen, zmq_url: str, web_url: str):
        self.proc = proc
        self.owner_pid = os.getpid()  # a forked child must not kill its parent's server
        self.zmq_url = zmq_url
        self.web_url = web_url
        # Built by hand: ViewerWindow.__init__ would print the URL and, when attaching,
        # open a second, leaked socket.
        window = ViewerWindow.__new__(ViewerWindow)
        window.server_proc, window.zmq_url, window.web_url = proc, zmq_url, web_url
        window.connect_zmq()
        self.window = window

    @classmethod
    def start(cls, timeout_s: float = 30.0) -> MeshcatServer:
        """Launch the server and wait (at most ``timeout_s``) until it reports its URLs."""
        with tempfile.TemporaryFile() as err:
            proc = subprocess.Popen(
                [sys.executable, "-u", "-c", _SERVER_SCRIPT, str(os.getpid())],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=err,
                start_new_session=True,  # a Ctrl-C in the kernel must not take the server down
            )
            urls = {}
            deadline = time.monotonic() + timeout_s
            while len(urls) < 2:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not select.select([proc.stdout], [], [], remaining)[0]:
                    proc.kill()
                    proc.wait()
                    raise RuntimeError(
                        f"the meshcat server did not report its URLs within {timeout_s} s"
                    )
                line = proc.stdout.readline().decode("utf-8", "replace").strip()
                key, _, value = line.partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = value
                elif not line and proc.poll() is not None:
                    err.seek(0)
                    raise RuntimeError(
                        f"the meshcat server exited with code {proc.returncode} "
                        "before it started:\n" + err.read().decode("utf-8", "replace")[-2000:]
                    )
        proc.stdout.close()  # the server sent its stdout to /dev/null after the URLs
        return cls(proc, urls["zmq_url"], urls["web_url"])

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        """Close the client socket and kill the server; safe twice, a no-op in forked children."""
        if os.getpid() != self.owner_pid:
            return
        socket = getattr(self.window, "zmq_socket", None)
        if socket is not None and not socket.closed:
            socket.close(linger=0)
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
