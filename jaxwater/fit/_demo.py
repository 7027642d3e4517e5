"""The fitting step of `make demo`: fit one shipped look, print the table, plot it.

Part of `jaxwater.fit`; listed in `jaxwater.demo.DEMO_STEPS`.
"""

from __future__ import annotations

from pathlib import Path

# The shipped look used by the demo (in `looks_folder()`), and its copy for installs without
# the fitting/ folder (the same numbers: spring 20, damping 5 under the pool's rule).
_NAME = "paper_spring20.toml"
_LOOK_DICT = {
    "name": "paper spring 20",
    "test": {"kind": "landing", "mass": 2.0, "duration": 6.0},
    "target": {"sag": 0.4764, "overshoot": 0.1064, "settling_time": 1.348},
    "free": {"spring": [5.0, 100.0], "damping": [0.5, 30.0]},
}


def demo(out: Path) -> None:
    """Fit the paper's spring-20 look; print the result table; write fit.json and fit.png."""
    from . import _cache, _looks, _result, _solve, _targets

    _cache.enable_compilation_cache()
    try:
        look = _looks.looks_folder() / _NAME
        target = _targets.load_target(look)
    except FileNotFoundError:
        look, target = None, _targets.target_from_dict(_LOOK_DICT)
    print(f"target: {target.name} ({look.name if look is not None else 'built in'})")
    print("  wanted: " + ", ".join(f"{k} {v:g}" for k, v in target.metrics.items()))
    r = _solve.fit(target)
    print(r.table())
    print(f"  fit took {r.seconds:.1f} s (compile included; cached for the next run)")
    written = _result.save_result(r, Path(out) / "fit.json")
    r.plot(Path(out) / "fit.png")
    print(f"result: {written}\nplot: {Path(out) / 'fit.png'}")
