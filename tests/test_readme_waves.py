"""The README's wave-term example runs as written."""

from __future__ import annotations

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_readme_waves_example_runs(capsys):
    text = (ROOT / "README.md").read_text()
    (block,) = [
        b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if "wave_speed=" in b
    ]
    exec(compile(block, "README.md", "exec"), {})
    out = capsys.readouterr().out
    # below the CFL limit spacing / (sqrt(2) c) = 0.0587 s: the spring takes a little
    assert 0.05 < float(out.split("largest stable dt")[1].split()[0]) < 0.0587
    assert "height 4 units away" in out
