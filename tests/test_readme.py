"""The README's example runs as written, and the CLI answers."""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_readme_example_runs(capsys):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README.md has no python example"
    exec(compile(blocks[0], "README.md", "exec"), {})
    out = capsys.readouterr().out
    depth = float(out.split("resting depth")[1])
    # about F / (spring (1 + offset^2)) = 0.49 for the linear rule; 0.348 with the point fixed
    assert 0.3 < depth < 0.5


def test_cli_help_and_bad_input():
    r = subprocess.run(
        [sys.executable, "-m", "jaxwater.cli", "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "solver-demo" in r.stdout
    r = subprocess.run([sys.executable, "-m", "jaxwater", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "solver-demo" in r.stdout  # python -m jaxwater works too
    r = subprocess.run(
        [sys.executable, "-m", "jaxwater.cli", "nonsense"], capture_output=True, text=True
    )
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_readme_scene_and_render_examples_run(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    monkeypatch.chdir(tmp_path)  # the render example writes frame.png
    for needle in ("S.paper_pool", "figures.example_scene"):
        (block,) = [b for b in blocks if needle in b]
        exec(compile(block, "README.md", "exec"), {})
    assert (tmp_path / "frame.png").stat().st_size > 10_000
