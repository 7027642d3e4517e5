"""Benchmark: the live pool of tutorial 08 as the page sees it.

Owned by the tutorials work. Starts JupyterLab and Debian's chromium (headless) as the
browser test does, runs notebook 08 at smoke size, and measures at the page, from the
frames the ``<img>`` decodes: frames per second while the pool runs, and the time from a key
press to the first frame in which the player has visibly moved. Several rounds; medians.
Figures, not pass/fail; needs Debian's chromium. The probe that reads each decoded frame in
the page costs the page some time too, so these are a slight underestimate.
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


def measure(rounds: int = 3) -> dict:
    """Run notebook 08 in Lab and measure the pool ``rounds`` times; returns the figures."""
    from playwright.sync_api import sync_playwright

    fps, lat, kernel = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with _lab.jupyter_lab(tmp, [NOTEBOOK]) as (url, token), sync_playwright() as pw:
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
                    kernel.append(el.get_attribute("data-page-fps"))
                    lat.extend(_lab.key_latencies(page, presses=8))
    lat = np.array(lat)
    return {
        "fps": fps,
        "latency_ms": lat,
        "status_fps": kernel,
    }


def main(rounds: int = 3) -> None:
    r = measure(rounds)
    lat = r["latency_ms"]
    seen = lat[np.isfinite(lat)]
    print("| measure (640x360, chromium headless, at the page) | value |")
    print("|---|---|")
    print(f"| frames per second, each round | {', '.join(f'{v:.1f}' for v in r['fps'])} |")
    print(f"| frames per second, median | {np.median(r['fps']):.1f} |")
    print(f"| status line's page fps, each round | {', '.join(map(str, r['status_fps']))} |")
    if len(seen):
        print(
            f"| key to visible motion, median (ms) | {np.median(seen):.0f} "
            f"(p10 {np.percentile(seen, 10):.0f}, p90 {np.percentile(seen, 90):.0f}, "
            f"{len(seen)}/{len(lat)} presses seen) |"
        )
    else:
        print(f"| key to visible motion | none of {len(lat)} presses seen |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
