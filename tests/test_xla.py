"""jaxwater's XLA CPU default (jaxwater/_xla.py): set once, never over the user's choice."""

from __future__ import annotations

import os
import subprocess
import sys

from jaxwater import _xla


def test_flag_is_added_unless_the_user_chose(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=somewhere")
    monkeypatch.delenv("JAXWATER_XLA_DEFAULTS", raising=False)
    assert _xla.apply_defaults() is True
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=somewhere " + _xla.FLAG
    # Already there (or the user's own value of it): left alone.
    mine = "--xla_cpu_enable_concurrency_optimized_scheduler=true"
    monkeypatch.setenv("XLA_FLAGS", mine)
    assert _xla.apply_defaults() is False
    assert os.environ["XLA_FLAGS"] == mine
    # Opted out.
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv("JAXWATER_XLA_DEFAULTS", "0")
    assert _xla.apply_defaults() is False
    assert os.environ["XLA_FLAGS"] == ""


def test_importing_jaxwater_sets_it_before_jax_computes():
    code = (
        "import os, jaxwater, jax.numpy as jnp; float(jnp.ones(2).sum()); "
        "print(os.environ.get('XLA_FLAGS', ''))"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.pop("JAXWATER_XLA_DEFAULTS", None)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.strip() == _xla.FLAG
