"""What docs/architecture.md says of the layers holds in the code, and the code points there.

Modules are read with `ast` (nothing is imported): the physics layer imports nothing above
it, the uses of the physics import neither the figures, the renderer nor the people-facing
layer; no docstring or comment cites a design file the repository does not have, or an
issue number.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxwater"

PHYSICS = ("_mesh", "_water", "_waves", "_collider", "bodies", "_pipeline", "scene")
USES = ("experiments", "fit", "metrics", "reference")
PICTURES = ("figures",)
DRAWING = ("render",)
PEOPLE = ("play", "notebook", "cli", "demo", "viz")
# What each layer may not import: everything above it.
ABOVE = {
    PHYSICS: USES + PICTURES + DRAWING + PEOPLE,
    USES: PICTURES + DRAWING + PEOPLE,
    PICTURES: PEOPLE,
}


# fit's picture parts: looks given as frames and fitted against renders, and the atlas maps
# with their rendered frames. They sit with the pictures (docs/architecture.md), and
# `jaxwater.fit` loads them only when one of their names is used.
FIT_PICTURES = ("fit/_frames.py", "fit/_fit_frames.py", "fit/_atlas_plot.py")


def _top(module: Path) -> str:
    """The package-level name a file belongs to (``fit`` for fit/_solve.py)."""
    rel = module.relative_to(PACKAGE)
    if rel.as_posix() in FIT_PICTURES:
        return "figures"
    return rel.parts[0].removesuffix(".py")


def _imported(path: Path, package: Path = PACKAGE) -> set[str]:
    """The package-level jaxwater names that ``path`` imports (relative or absolute)."""
    here = path.relative_to(package).parts[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(here[: len(here) - (node.level - 1)])
                parts = base + (node.module.split(".") if node.module else [])
                names = [parts] if node.module else [base + [a.name] for a in node.names]
            elif node.module and node.module.split(".")[0] == "jaxwater":
                parts = node.module.split(".")[1:]
                names = [parts] if parts else [[a.name] for a in node.names]
            else:
                continue
            out |= {p[0] for p in names if p}
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "jaxwater" and len(parts) > 1:
                    out.add(parts[1])
    return out


@pytest.mark.parametrize("layer", list(ABOVE), ids=["physics", "uses", "pictures"])
def test_no_layer_imports_one_above_it(layer):
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if _top(path) in layer:
            wrong = _imported(path) & set(ABOVE[layer])
            bad += [f"{path.relative_to(ROOT)} imports {', '.join(sorted(wrong))}"] if wrong else []
    assert not bad, bad


def test_fit_loads_no_picture_part_until_one_is_used():
    """The rest of fit/ imports the picture parts only inside functions that draw."""
    for path in sorted((PACKAGE / "fit").glob("*.py")):
        if path.relative_to(PACKAGE).as_posix() in FIT_PICTURES or path.name == "__init__.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:  # module level only
            if isinstance(node, ast.ImportFrom) and node.module:
                assert node.module.lstrip(".") not in ("_frames", "_fit_frames", "_atlas_plot"), (
                    path
                )


def test_no_module_runs_the_numpy_oracle():
    """`reference` is the tests' oracle only: no module of the package imports it, so none
    can run it as its physics (the one physics is the JAX one)."""
    users = [
        str(p.relative_to(ROOT))
        for p in sorted(PACKAGE.rglob("*.py"))
        if p.name != "reference.py" and "reference" in _imported(p)
    ]
    assert not users, users


def test_the_checker_sees_relative_and_absolute_imports(tmp_path):
    pkg = tmp_path / "jaxwater"
    (pkg / "fit").mkdir(parents=True)
    f = pkg / "fit" / "_x.py"
    f.write_text(
        "from .. import render\nfrom ..scene import step\nfrom . import _solve\n"
        "import jaxwater.play._app\nfrom jaxwater import figures\nimport numpy\n"
    )
    assert _imported(f, pkg) == {"render", "scene", "fit", "play", "figures"}


CITES = re.compile(r"DESIGN\.md|\b[Ii]ssues? #?\d+")


def test_no_code_cites_a_missing_design_file_or_an_issue_number():
    files = [
        *PACKAGE.rglob("*.py"),
        *(ROOT / "tests").glob("*.py"),
        *(ROOT / "benchmarks").glob("*.py"),
    ]
    bad = []
    for path in files:
        if path.resolve() == Path(__file__).resolve():
            continue
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if CITES.search(line):
                bad.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not bad, bad


def test_the_architecture_page_is_there_and_linked():
    page = ROOT / "docs" / "architecture.md"
    assert page.is_file()
    assert "docs/architecture.md" in (ROOT / "README.md").read_text(encoding="utf-8")
    text = page.read_text(encoding="utf-8")
    for name in PHYSICS + USES + PICTURES + DRAWING + PEOPLE:  # each layer's modules, named
        assert (PACKAGE / name).is_dir() or (PACKAGE / f"{name}.py").is_file(), name
        assert f"`{name}" in text, name
