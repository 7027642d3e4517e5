"""`jaxwater render experiments` end to end at a tiny size: files, sizes, the index."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from jaxwater import cli

pytestmark = pytest.mark.gl


def test_render_experiments_writes_the_figures(tmp_path, capsys):
    out = tmp_path / "renders"
    rc = cli.main(
        [
            "render",
            "experiments",
            "--out",
            str(out),
            "--width",
            "160",
            "--height",
            "90",
            "--mp4-seconds",
            "0.5",
            "--fps",
            "10",
            "--no-close-up",  # (its own test below)
        ]
    )
    assert rc == 0
    names = {p.name for p in out.iterdir()}
    assert {
        "fig3_spring20.png",
        "fig4_spring40.png",
        "fig5_spring10.png",
        "all_six.png",
        "pool_spring20.mp4",
        "README.md",
    } <= names
    with Image.open(out / "all_six.png") as im:
        assert im.width > 3 * 160 and im.height > 2 * 90  # 2 x 3 tiles plus labels
    readme = (out / "README.md").read_text()
    for n in ("fig3_spring20.png", "all_six.png", "pool_spring20.mp4", "| spring 10, small |"):
        assert n in readme
    # the SSIM table: 6 rows of 6 values, 1.000 on the diagonal
    rows = [r for r in readme.splitlines() if r.startswith("| spring")]
    assert len(rows) == 6
    vals = np.array([[float(x) for x in r.strip("|").split("|")[1:]] for r in rows])
    np.testing.assert_allclose(np.diag(vals), 1.0)
    assert (vals < 1.0).sum() == 30
    assert "rendered 6 experiments" in capsys.readouterr().out
    assert "close_up_dent.png" not in names and "The dent, close up" not in readme


def test_render_close_up_writes_the_comparison(tmp_path, capsys):
    # `jaxwater render close-up`: springs 10, 20, 40, the body at rest at one place, one
    # camera; a short settle keeps it quick (the renders use 5 s)
    rc = cli.main(
        ["render", "close-up", "--out", str(tmp_path), "--width", "96", "--height", "54"]
        + ["--seconds", "1"]
    )
    assert rc == 0
    out = capsys.readouterr().out
    vals = {}
    for line in out.splitlines():
        if line.startswith("close-up SSIM spring"):
            pair, v = line.removeprefix("close-up SSIM spring ").split(": ")
            vals[pair] = float(v)
    assert set(vals) == {"10 vs 40", "20 vs 40", "10 vs 20"}
    assert all(0 < v < 1 for v in vals.values())
    with Image.open(tmp_path / "close_up_dent.png") as im:
        assert im.width > 3 * 96 and im.height > 54  # three tiles plus labels
    assert {p.name for p in tmp_path.iterdir()} == {"close_up_dent.png"}


def test_close_up_index_section_says_what_was_measured(tmp_path):
    from jaxwater import figures

    near = {
        "files": {"close_up_dent": tmp_path / "close_up_dent.png"},
        "ssim": {(10.0, 40.0): 0.5, (20.0, 40.0): 0.61, (10.0, 20.0): 0.57},
        "position": {10.0: np.array([0.01, 0.05, 0.0]), 20.0: np.zeros(3), 40.0: np.zeros(3)},
        "seconds": 5.0,
        "body": "small",
    }
    text = " ".join(figures._close_up_section(near, lambda k: "9 KiB").split())
    assert "spring 10 vs 40 0.500, 20 vs 40 0.610, 10 vs 20 0.570" in text
    assert "within 0.010 units" in text and "y = +0.05, +0.00, +0.00" in text
    assert figures._close_up_section(None, None) == ""


def test_render_close_up_bad_input(tmp_path, capsys):
    rc = cli.main(["render", "close-up", "--out", str(tmp_path), "--seconds", "-1"])
    assert rc == 2
    assert "seconds must be in (0, 60]" in capsys.readouterr().err


def test_render_cli_bad_input(tmp_path, capsys):
    rc = cli.main(["render", "experiments", "--out", str(tmp_path), "--width", "0"])
    assert rc == 2
    assert "width must be in 1..8192" in capsys.readouterr().err
    rc = cli.main(["render", "experiments", "--out", str(tmp_path), "--mp4-seconds", "-1"])
    assert rc == 2
    assert "--mp4-seconds" in capsys.readouterr().err
