"""The package uses its libraries through their public APIs only.

Every module of `jaxwater` is read with `ast` (nothing is imported): no import of, and no
attribute path into, `jax._src` or any other private module or name (one starting with an
underscore) of jax, jaxlib, lineax, optimistix, equinox, numpy or scipy, nor
`equinox.internal`. A private name of a public object (``optx.RESULTS._name_to_item``) counts
too when it is reached from a library's name. jaxwater's own private modules are its own.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxwater"
LIBRARIES = ("jax", "jaxlib", "lineax", "optimistix", "equinox", "numpy", "scipy")


def _private_part(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def is_private(dotted: str) -> bool:
    """True when ``dotted`` (``jax._src.lax``, ``equinox.internal.Static``) names a private
    part of one of `LIBRARIES`."""
    root, *parts = dotted.split(".")
    if root not in LIBRARIES:
        return False
    if root == "equinox" and parts[:1] == ["internal"]:
        return True
    return any(_private_part(p) for p in parts)


def _dotted(node: ast.AST, names: dict[str, str]) -> str | None:
    """The library path of ``a.b.c`` when ``a`` is bound to a library module or name."""
    attrs = []
    while isinstance(node, ast.Attribute):
        attrs.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name) and node.id in names:
        return ".".join([names[node.id], *reversed(attrs)])
    return None


def violations(source: str, filename: str = "<string>") -> list[str]:
    """``file:line: path`` for every private library path that ``source`` reaches."""
    tree = ast.parse(source, filename)
    names: dict[str, str] = {}  # local name -> the library path it is bound to
    found: list[tuple[int, str]] = []
    # Imports first (wherever they sit), so that uses above a late import are seen too.
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append((node.lineno, alias.name))
                if alias.asname:
                    names[alias.asname] = alias.name
                else:
                    root = alias.name.split(".")[0]
                    names[root] = root
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
            for alias in node.names:
                path = f"{node.module}.{alias.name}"
                found.append((node.lineno, path))
                names[alias.asname or alias.name] = path
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            path = _dotted(node, names)
            if path is not None:
                found.append((node.lineno, path))
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            arg = node.args[0]
            if name in ("import_module", "__import__") and isinstance(arg, ast.Constant):
                if isinstance(arg.value, str):
                    found.append((node.lineno, arg.value))
    bad = sorted({(line, path) for line, path in found if is_private(path)})
    return [f"{filename}:{line}: {path}" for line, path in bad]


@pytest.mark.parametrize(
    "source",
    [
        "import jax._src.lax",
        "from jax._src.lax import linalg",
        "from jax import _src",
        "import jax\njax._src.config",
        "from lineax._solver.misc import ravel_vector",
        "import lineax._solver",
        "from optimistix._solver import gauss_newton",
        "import optimistix as optx\noptx.RESULTS._name_to_item",
        "import equinox.internal as eqxi",
        "from equinox import internal",
        "import equinox as eqx\nx = eqx.internal.Static(1)",
        "from numpy._core import multiarray",
        "import numpy as np\nnp._core.multiarray",
        "from scipy.optimize._minpack_py import leastsq",
        "import importlib\nimportlib.import_module('jax._src.lax')",
        "def f():\n    return np.lib._index_tricks_impl\nimport numpy as np",
    ],
)
def test_the_checker_finds_private_paths(source):
    assert violations(source)


@pytest.mark.parametrize(
    "source",
    [
        "import jax.numpy as jnp\nfrom jax import lax\njnp.zeros(3)",
        "import jax\njax.experimental.compilation_cache.compilation_cache.reset_cache()",
        "import numpy as np\nnp.__version__",
        "import optimistix as optx\noptx.RESULTS.successful",
        "import equinox as eqx\neqx.Module",
        "from ._water import _step_rows",
        "from .. import _io",
        "class A:\n    def f(self):\n        return self._x",
        "import os\nos._exit",
    ],
)
def test_the_checker_passes_public_paths(source):
    assert violations(source) == []


def test_the_package_uses_only_public_library_apis():
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 10
    bad = []
    for f in files:
        bad += violations(f.read_text(), str(f.relative_to(PACKAGE.parent)))
    assert not bad, "private library names used:\n" + "\n".join(bad)
