"""The server extension jaxwater.lab: installed and enabled with jaxwater, it gives kernel
websockets TCP_NODELAY (the live pool: 31 frames/s at the page instead of 20, measured in
benchmarks/bench_notebook.py) by swapping Jupyter server's default connection class, and
keeps any other configured class."""

from __future__ import annotations

import logging
import re
import subprocess
import sys
from types import SimpleNamespace

import pytest
from jupyter_server.services.kernels.connection.channels import ZMQChannelsWebsocketConnection

from jaxwater import lab


def _serverapp(cls):
    return SimpleNamespace(
        web_app=SimpleNamespace(settings={"kernel_websocket_connection_class": cls}),
        log=logging.getLogger("test-lab"),
    )


def test_the_default_connection_class_is_swapped_for_the_no_delay_one():
    app = _serverapp(ZMQChannelsWebsocketConnection)
    lab._load_jupyter_server_extension(app)
    cls = app.web_app.settings["kernel_websocket_connection_class"]
    assert cls is lab.NoDelayKernelConnection
    assert issubclass(cls, ZMQChannelsWebsocketConnection)


def test_another_configured_connection_class_is_kept():
    class Gateway(ZMQChannelsWebsocketConnection):
        pass

    app = _serverapp(Gateway)
    lab._load_jupyter_server_extension(app)
    assert app.web_app.settings["kernel_websocket_connection_class"] is Gateway


def test_connect_sets_nodelay_before_connecting(monkeypatch):
    calls = []
    conn = lab.NoDelayKernelConnection.__new__(lab.NoDelayKernelConnection)
    handler = SimpleNamespace(set_nodelay=lambda v: calls.append(("nodelay", v)))
    # connect() only touches the handler, then the parent's connect
    object.__setattr__(conn, "_trait_values", {"websocket_handler": handler})
    monkeypatch.setattr(
        ZMQChannelsWebsocketConnection, "connect", lambda self: calls.append(("connect", None))
    )
    conn.connect()
    assert calls == [("nodelay", True), ("connect", None)]


def test_installing_jaxwater_enables_the_extension():
    # the wheel's shared data puts jupyter_server_config.d/jaxwater.json into the environment
    out = subprocess.run(
        [sys.executable, "-m", "jupyter", "server", "extension", "list"],
        capture_output=True,
        text=True,
        check=True,
    )
    text = re.sub(r"\x1b\[[0-9;]*m", "", out.stdout + out.stderr)
    assert re.search(r"jaxwater\.lab\s+enabled", text), text[-2000:]
    assert re.search(r"jaxwater\.lab\s+OK", text), text[-2000:]


def test_the_environment_switch_leaves_the_default(monkeypatch):
    monkeypatch.setenv(lab.NODELAY_ENV, "0")
    app = _serverapp(ZMQChannelsWebsocketConnection)
    lab._load_jupyter_server_extension(app)
    assert (
        app.web_app.settings["kernel_websocket_connection_class"] is ZMQChannelsWebsocketConnection
    )


def test_a_bad_environment_switch_is_refused_by_name(monkeypatch):
    monkeypatch.setenv(lab.NODELAY_ENV, "sometimes")
    with pytest.raises(ValueError, match="JAXWATER_LAB_NODELAY must be one of"):
        lab._load_jupyter_server_extension(_serverapp(ZMQChannelsWebsocketConnection))
