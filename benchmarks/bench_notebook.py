"""Benchmark: the live pool of tutorial 08 as the page sees it.

Owned by the tutorials work. Starts JupyterLab and Debian's chromium (headless) as the
browser test does, runs notebook 08 at smoke size, and measures at the page, from the
frames the ``<img>`` decodes: frames per second while the pool runs, and the time from a key
press to the first frame in which the player has visibly moved. It measures two ways in one
run, alternating (A B A B): as installed, with the server extension ``jaxwater.lab`` giving
kernel websockets TCP_NODELAY, and with it switched off (``JAXWATER_LAB_NODELAY=0``), which
is Jupyter server's own socket. Figures, not pass/fail; needs Debian's chromium. The probe
that reads each decoded frame in the page costs the page some time too, so these are a slight
underestimate.

What was tried on the transport (this machine, 2 cores, each a 3-round run of this script):
jupyter-rfb already sends frames as binary websocket buffers; JPEG quality 50 instead of 70
changed nothing measurable (the encode is 2.5 ms either way); turning off ipywidgets' echo
of each frame confirmation changed nothing; 3 or 4 frames in flight instead of jupyter-rfb's 2
raised the frame rate (27.5 and 33.6 frames/s) but queued frames in the page and so raised
the key-to-motion time past 100 ms (104 and 113 ms). The round trip itself was the limit:
jupyter-rfb's stats gave 86 ms (43 ms each way) for a kernel that draws a frame in 6-9 ms,
and 49 ms with TCP_NODELAY.
Run: ``.venv/bin/python benchmarks/bench_notebook.py [rounds]``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import _lab  # noqa: E402

NOTEBOOK = ROOT / "tutorials" / "08_interactive_pool.ipynb"
MODES = {
    "as installed (jaxwater.lab: TCP_NODELAY)": {},
    "Jupyter server's own socket (JAXWATER_LAB_NODELAY=0)": {"JAXWATER_LAB_NODELAY": "0"},
}


def measure(rounds: int = 3, env_extra: dict | None = None) -> dict:
    """Run notebook 08 in Lab and measure the pool ``rounds`` times; returns the figures."""
    from playwright.sync_api import sync_playwright

    fps, lat, status = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with (
            _lab.jupyter_lab(tmp, [NOTEBOOK], env_extra=env_extra) as (url, token),
            sync_playwright() as pw,
        ):
            with _lab.chromium(pw, tmp / "profile") as ctx:
                page = ctx.new_page()
                _lab.open_notebook(page, url, token, NOTEBOOK.name)
                _lab.run_all(page)
                frame = page.locator(".renderview-wrapper img").first
                frame.scroll_into_view_if_needed()
                page.get_by_role("button", name="reset").click()
                _lab.install_probe(page)
                frame.click(position={"x": 5, "y": 5})
                page.wait_for_timeout(1500)  # warm: first frames, compiled step
                for _ in range(rounds):
                    f = _lab.page_fps(page, 3.0)
                    fps.append(f["fps"])
                    el = page.locator(".jaxwater-pool-status").first
                    status.append(float(el.get_attribute("data-page-fps")))
                    lat.extend(_lab.key_latencies(page, presses=8))
    return {"fps": fps, "latency_ms": np.array(lat), "status_fps": status}


def main(rounds: int = 3) -> None:
    from tqdm import tqdm

    results = {name: {"fps": [], "latency_ms": [], "status_fps": []} for name in MODES}
    order = [name for _ in range(2) for name in MODES]  # A B A B
    for name in tqdm(order, desc="Lab sessions", unit="session"):
        r = measure(rounds, MODES[name])
        for k in results[name]:
            results[name][k].extend(list(r[k]))
    print(
        "| 640x360, chromium headless, at the page | frames/s (median) | frames/s, each round "
        "| status line's page fps | key to visible motion, median ms (p10-p90, seen) |"
    )
    print("|---|---:|---|---|---|")
    for name, r in results.items():
        lat = np.array(r["latency_ms"], dtype=float)
        seen = lat[np.isfinite(lat)]
        motion = (
            f"{np.median(seen):.0f} ({np.percentile(seen, 10):.0f}-{np.percentile(seen, 90):.0f}, "
            f"{len(seen)}/{len(lat)})"
            if len(seen)
            else f"none of {len(lat)} presses seen"
        )
        print(
            f"| {name} | {np.median(r['fps']):.1f} | {', '.join(f'{v:.1f}' for v in r['fps'])} "
            f"| {', '.join(f'{v:.0f}' for v in r['status_fps'])} | {motion} |"
        )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
