"""The Jupyter server extension behind the live pool: kernel websockets without Nagle's delay.

The live pool (`jaxwater.notebook.PoolWidget`, tutorial 08) streams its frames through
jupyter-rfb: the kernel sends a frame, the page shows it and confirms, and the kernel sends
the next one once the page has confirmed (two frames in flight, jupyter-rfb's default). So
the frame rate is two frames per round trip between kernel and page.

Jupyter server relays every kernel message over a websocket that it leaves with Nagle's
algorithm on (tornado's default: "small messages may be delayed and/or combined"), and a
message held that way can wait for the peer's delayed acknowledgement, about 40 ms on Linux.
Measured on the pool at 640x360 (``benchmarks/bench_notebook.py``, 2 cores, chromium
headless): jupyter-rfb's own figures gave a round trip of 86 ms, 43 ms each way, for a
kernel that draws a frame in 6-9 ms, and the page saw 20 frames a second. With
``TCP_NODELAY`` on the socket (tornado's ``set_nodelay(True)``, which its documentation
recommends for this case) the round trip fell to 49 ms, and the page saw 31 frames a second
(both ways in one run of the benchmark; key to visible motion stayed at about 90 ms).

This extension sets ``TCP_NODELAY`` on each kernel websocket. It does so through the
server's public setting ``ServerApp.kernel_websocket_connection_class``: it swaps the default
connection class for a subclass that switches the flag on and changes nothing else. If
another connection class is configured (a gateway, another extension), the extension keeps
it and logs that the pool's frames may be slower. Installing jaxwater enables the extension
(``etc/jupyter/jupyter_server_config.d/jaxwater.json``); ``jupyter server extension list``
shows it, and ``jupyter server extension disable jaxwater.lab`` turns it off (as does
``JAXWATER_LAB_NODELAY=0`` in the server's environment, which the benchmark uses to measure
both ways in one run).

Loading it imports jaxwater (and so JAX) into the server process once, at start.
"""

from __future__ import annotations

from jupyter_server.services.kernels.connection.channels import ZMQChannelsWebsocketConnection

from ._checks import env_flag

__all__ = ["NODELAY_ENV", "NoDelayKernelConnection"]

NODELAY_ENV = "JAXWATER_LAB_NODELAY"  # off (0/false/no/off) leaves the connection class alone


class NoDelayKernelConnection(ZMQChannelsWebsocketConnection):
    """Jupyter server's kernel websocket connection, with ``TCP_NODELAY`` set on its socket
    when it connects: each message leaves at once. Nothing else changes."""

    def connect(self):
        self.websocket_handler.set_nodelay(True)
        return super().connect()


def _jupyter_server_extension_points():
    return [{"module": "jaxwater.lab"}]


def _load_jupyter_server_extension(serverapp) -> None:
    settings = serverapp.web_app.settings
    current = settings.get("kernel_websocket_connection_class")
    if not env_flag(NODELAY_ENV, True):
        serverapp.log.info(
            "jaxwater.lab: %s is off, kernel websockets left as they are", NODELAY_ENV
        )
    elif current is ZMQChannelsWebsocketConnection:
        settings["kernel_websocket_connection_class"] = NoDelayKernelConnection
        serverapp.log.info("jaxwater.lab: kernel websockets send without delay (TCP_NODELAY)")
    else:
        serverapp.log.info(
            "jaxwater.lab: kernel websocket connection class %r is configured; keeping it "
            "(the live pool's frames may reach the page more slowly)",
            current,
        )
