"""Tutorial notebooks: every one executes top to bottom in a real ipykernel (nbclient) at the
smoke size, with the static pyvista backend; any cell error fails. Also: notebooks are
committed without outputs, each has an exercise and is listed in tutorials/README.md.

The executed copies and every image they display are written to the test's tmp dir (``executed/``) so a person can look at them.
"""

from __future__ import annotations

import base64
import json
import sys
import time
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = ROOT / "tutorials"
NOTEBOOKS = sorted(TUTORIALS.glob("[0-9][0-9]_*.ipynb"))
# Per-cell limit: a smoke-size cell that needs longer than this is a bug in the notebook.
CELL_TIMEOUT_S = 240
# Whole-notebook limits at the smoke size (seconds), loose enough for a busy machine.
SMOKE_BUDGET_S = {"09_waves_that_travel": 120}  # about 25 s on a quiet 2-core machine


def _ids(paths):
    return [p.stem for p in paths]


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 2, f"expected numbered notebooks in {TUTORIALS}"
    numbers = [p.name[:2] for p in NOTEBOOKS]
    assert len(set(numbers)) == len(numbers), f"two notebooks share a number: {numbers}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    dirty = [
        i
        for i, c in enumerate(nb.cells)
        if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count") is not None)
    ]
    assert not dirty, (
        f"{path.name}: cells {dirty} have outputs or execution counts; clear them "
        "(JupyterLab: Edit > Clear Outputs of All Cells) before committing"
    )
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_teaches(path):
    """Each notebook opens with a numbered title, has prose, code and an exercise."""
    nb = nbformat.read(path, as_version=4)
    first = nb.cells[0]
    assert first.cell_type == "markdown" and first.source.startswith(f"# {path.name[:2]} ")
    md = [c for c in nb.cells if c.cell_type == "markdown"]
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert len(md) >= 3 and len(code) >= 3
    assert any("## Exercise" in c.source for c in md), f"{path.name} has no '## Exercise'"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_says_whose_rule_is_whose(path):
    """The first cell carries the legend: what is the paper's, what the Unity project's and
    what jaxwater's own."""
    first = nbformat.read(path, as_version=4).cells[0].source
    assert "**Where things come from.**" in first, path.name
    legend = first[first.index("**Where things come from.**") :]
    for who in ("**Paper**", "**Unity project**", "**jaxwater**"):
        assert who in legend, f"{path.name}: the legend names no {who}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_exercises_leave_the_answer_folded(path):
    """A cell that holds an exercise's answer is folded (JupyterLab's source_hidden), under a
    "Check your answer" heading, so the exercise stays open."""
    cells = nbformat.read(path, as_version=4).cells
    for i, c in enumerate(cells):
        head = c.source.strip().splitlines()[0].lower() if c.source.strip() else ""
        if c.cell_type == "markdown" and "check your answer" in head:
            nxt = cells[i + 1]
            assert nxt.cell_type == "code", path.name
            assert nxt.metadata.get("jupyter", {}).get("source_hidden") is True, path.name


def test_readme_lists_every_notebook():
    text = (TUTORIALS / "README.md").read_text()
    missing = [p.name for p in NOTEBOOKS if p.name not in text]
    assert not missing, f"tutorials/README.md does not list {missing}"


def _save_images(nb, out: Path, stem: str) -> list[Path]:
    saved = []
    for ci, cell in enumerate(nb.cells):
        for oi, o in enumerate(cell.get("outputs", [])):
            data = o.get("data", {})
            if "image/png" in data:
                p = out / f"{stem}_cell{ci:02d}_{oi}.png"
                p.write_bytes(base64.b64decode(data["image/png"]))
                saved.append(p)
    return saved


# Notebooks that compare a result stored in the repository with a fresh run (05: the
# inversion study's paper rows; 06: the shipped looks' JSON; 10: the shipped atlas): run again
# under other processors' rounding by make test (the `stored` marker).
STORED = {"05_six_experiments", "06_fitting_a_look", "10_atlas"}
_EXECUTE = [
    pytest.param(p, id=p.stem, marks=[pytest.mark.stored] if p.stem in STORED else [])
    for p in NOTEBOOKS
]


@pytest.mark.parametrize("path", _EXECUTE)
def test_notebook_executes(path, tmp_path, monkeypatch):
    """Run every cell in a fresh python3 kernel; a cell error raises CellExecutionError."""
    from nbclient import NotebookClient

    monkeypatch.setenv("JAXWATER_SMOKE", "1")
    # Notebooks that keep compiled programs on disk (06) keep them here, not in ~/.cache.
    monkeypatch.setenv("JAXWATER_CACHE", str(tmp_path / "jax-cache"))
    monkeypatch.setenv("JAXWATER_PYVISTA_BACKEND", "static")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend
    monkeypatch.delenv("DISPLAY", raising=False)  # headless, like CI: EGL only
    before = {p.name for p in TUTORIALS.iterdir()}
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        allow_errors=False,
        resources={"metadata": {"path": str(TUTORIALS)}},  # cwd like `make lab`
    )
    t0 = time.perf_counter()
    client.execute()
    elapsed = time.perf_counter() - t0
    out = tmp_path / "executed"
    out.mkdir()
    nbformat.write(nb, out / path.name)
    images = _save_images(nb, out, path.stem)
    print(f"{path.name}: {elapsed:.1f} s, {len(images)} images in {out}", file=sys.stderr)
    budget = SMOKE_BUDGET_S.get(path.stem)
    assert budget is None or elapsed < budget, f"{path.name} took {elapsed:.0f} s (> {budget})"
    # The tutorials teach with pictures: every notebook shows at least one plot.
    assert images, f"{path.name} displayed no image"
    errors = [
        o
        for c in nb.cells
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
        or (o.get("output_type") == "stream" and "Traceback (most recent call last)" in o["text"])
    ]
    assert not errors, json.dumps(errors)[:2000]
    # A notebook writes its files into a temporary folder, never into tutorials/.
    after = {p.name for p in TUTORIALS.iterdir()}
    assert after <= before | {".ipynb_checkpoints"}, f"{path.name} wrote {sorted(after - before)}"


def test_the_stored_notebooks_exist():
    assert STORED <= {p.stem for p in NOTEBOOKS}
