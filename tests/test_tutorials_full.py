"""Tutorials 05, 06 and 08 at full size (``JAXWATER_SMOKE=0``): the size a learner runs, where
the smoke size once hid a player driven out of the pool (08). Executes every cell in a real
ipykernel, from a folder outside the repository; the notebooks' own asserts check what they
teach (08: the player stays on the water), and each must print what a learner reads.

The executed copies go to the test's tmp dir.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
# notebook -> lines of its output a learner must see at full size
FULL = {
    "05_six_experiments": ("SSIM vs spring 20", "mechanisms that flip triangles at spring 10: 0"),
    "06_fitting_a_look": ("every wanted metric reached within tolerance", "target honey: reached"),
    "08_interactive_pool": ("player moved from", "dent under the player"),
}
# notebook -> what its output must not say at full size (06: a shipped look not reached)
NEVER = {"06_fitting_a_look": (" | False\n",)}

pytestmark = [pytest.mark.gl, pytest.mark.slow]


@pytest.mark.parametrize("name", sorted(FULL))
def test_notebook_executes_at_full_size(name, tmp_path, monkeypatch):
    from nbclient import NotebookClient

    notebook = ROOT / "tutorials" / f"{name}.ipynb"

    monkeypatch.setenv("JAXWATER_SMOKE", "0")
    monkeypatch.setenv("JAXWATER_PYVISTA_BACKEND", "static")
    monkeypatch.delenv("MPLBACKEND", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    nb = nbformat.read(notebook, as_version=4)
    client = NotebookClient(
        nb,
        timeout=240,
        kernel_name="python3",
        allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},  # from a folder outside the repo
    )
    t0 = time.perf_counter()
    client.execute()
    nbformat.write(nb, tmp_path / notebook.name)
    text = "".join(
        o.get("text", "")
        for c in nb.cells
        for o in c.get("outputs", [])
        if o.get("name") == "stdout"
    )
    print(f"{notebook.name} at full size: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    for line in FULL[name]:
        assert line in text, f"{name}: {line!r} not in its output: {text[-2000:]}"
    for line in NEVER.get(name, ()):
        assert line not in text, f"{name}: {line!r} in its output: {text[-2000:]}"
