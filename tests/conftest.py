"""Shared test settings: float32 by default, an `x64` fixture for float64 checks, and
`cache_restored`, which puts JAX's persistent-cache folder back after a test."""

from __future__ import annotations

import jax
import pytest


@pytest.fixture
def x64():
    """Run the test body with JAX float64 enabled (restored afterwards)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def cache_restored():
    """Whatever a test does to JAX's persistent cache, the folder is put back afterwards."""
    from jax.experimental.compilation_cache import compilation_cache

    old = jax.config.jax_compilation_cache_dir
    yield
    compilation_cache.reset_cache()
    jax.config.update("jax_compilation_cache_dir", old)
