"""Tutorial 08 at full size (``JAXWATER_SMOKE=0``): the size a learner runs, where the smoke
size once hid a player driven out of the pool. Executes every cell in a real
ipykernel; the notebook's own asserts check that the player stays on the water.

The executed copy goes to the test's tmp dir.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "tutorials" / "08_interactive_pool.ipynb"

pytestmark = [pytest.mark.gl, pytest.mark.slow]


def test_notebook_08_executes_at_full_size(tmp_path, monkeypatch):
    from nbclient import NotebookClient

    monkeypatch.setenv("JAXWATER_SMOKE", "0")
    monkeypatch.setenv("JAXWATER_PYVISTA_BACKEND", "static")
    monkeypatch.delenv("MPLBACKEND", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = NotebookClient(
        nb,
        timeout=240,
        kernel_name="python3",
        allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},  # from a folder outside the repo
    )
    t0 = time.perf_counter()
    client.execute()
    nbformat.write(nb, tmp_path / NOTEBOOK.name)
    text = "".join(
        o.get("text", "")
        for c in nb.cells
        for o in c.get("outputs", [])
        if o.get("name") == "stdout"
    )
    print(f"{NOTEBOOK.name} at full size: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    assert "player moved from" in text and "dent under the player" in text, text[-2000:]
