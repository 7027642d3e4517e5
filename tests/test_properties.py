"""Property-based tests (hypothesis) of the public constructors, the fit TOML loader and the
CLI arguments of `jaxwater play` and `jaxwater render`.

The property: every input gives either a clear error (ValueError or TypeError whose message
names the parameter) or a finite result; never another kind of exception, never NaN. The
examples are kept few and construction-time (no compiles), so the file stays fast.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxwater as jw
from jaxwater import _checks
from jaxwater import bodies as B
from jaxwater import scene as S
from jaxwater._mesh import grid_shape
from jaxwater.fit import _targets

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)

# Numbers of every kind a user may type, the edges of float32 included, and non-numbers.
EDGES = [0.0, -0.0, 1e-50, 1e-40, 1e-30, 1e-7, 1e30, 1e39, 1e300, 2.0**31, -1.0, 0.5, 20.0]
NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=1e3),
    st.sampled_from(EDGES),
    st.integers(min_value=-(10**40), max_value=10**40),
)
ANY = st.one_of(NUMBER, NUMBER, st.none(), st.text(max_size=3), st.booleans(), st.just([1.0]))


def clear_or_result(fn, names):
    """fn(), or None when it raised a ValueError/TypeError naming one of ``names``."""
    try:
        return fn()
    except (ValueError, TypeError) as e:
        msg = str(e)
        assert any(n in msg for n in names), f"{type(e).__name__} names none of {names}: {msg}"
        return None


def _finite_leaves(tree) -> bool:
    import jax

    return all(
        np.isfinite(np.asarray(a, np.float64)).all()
        for a in jax.tree_util.tree_leaves(tree)
        if np.asarray(a).dtype.kind in "fc"
    )


PARAM_NAMES = ("spring", "damping", "force_offset", "dt", "wave_speed")


@SETTINGS
@given(spring=ANY, damping=ANY, force_offset=ANY, dt=ANY, wave_speed=ANY)
def test_water_params(spring, damping, force_offset, dt, wave_speed):
    p = clear_or_result(
        lambda: jw.WaterParams(spring, damping, force_offset, dt, wave_speed), PARAM_NAMES
    )
    if p is None:
        return
    assert _finite_leaves(p)
    s, c, h = (np.asarray(x, np.float64) for x in (p.spring, p.damping, p.dt))
    assert np.all(s > 0) and np.all(c >= 0) and np.all(h >= _checks.MIN_DT)
    assert np.all(c * h < 1) and np.all(h * np.sqrt(s) < 2)


@SETTINGS
@given(values=st.lists(NUMBER, min_size=1, max_size=4))
def test_batched_water_params(values):
    a = np.asarray(values, np.float64)
    p = clear_or_result(lambda: jw.WaterParams(spring=a), PARAM_NAMES)
    if p is not None:
        assert _finite_leaves(p) and p.spring.shape == a.shape


@SETTINGS
@given(sx=ANY, sz=ANY, spacing=ANY)
def test_grid(sx, sz, spacing):
    shape = clear_or_result(lambda: grid_shape((sx, sz), spacing), ("size", "spacing"))
    if shape is None:
        return
    nx, nz = shape
    assert nx >= 2 and nz >= 2 and nx * nz <= 50_000_000
    if nx * nz <= 4000:  # build the small ones
        mesh = jw.grid_mesh((sx, sz), spacing)
        assert mesh.shape == (nx, nz) and _finite_leaves(mesh)


BODY_NAMES = ("mass", "radius", "half_length", "half_extents", "size", "position", "density")


@SETTINGS
@given(
    kind=st.sampled_from(["sphere", "capsule", "box"]),
    mass=st.one_of(st.none(), ANY),
    size=ANY,
    x=NUMBER,
    y=NUMBER,
)
def test_bodies(kind, mass, size, x, y):
    def make():
        if kind == "sphere":
            return B.sphere(mass, size, (x, y, 0.0))
        if kind == "capsule":
            return B.capsule(mass, 0.5, size, (x, y, 0.0))
        return B.box(mass, (size, 0.5, 0.5), (x, y, 0.0))

    b = clear_or_result(make, BODY_NAMES)
    if b is None:
        return
    assert 0 < b.mass <= _checks.MAX_MASS
    assert all(math.isfinite(v) for v in (*b.size, *b.position, b.volume, *b.inertia))
    assert all(np.isfinite(np.float32(v)) for v in (*b.size, *b.position, b.mass))


@pytest.fixture(scope="module")
def small_mesh():
    return jw.grid_mesh((4.0, 4.0), 0.5)


INSIDE = st.one_of(st.floats(-1.5, 1.5), NUMBER)  # mostly over the small grid


@settings(max_examples=15, deadline=None, database=None)
@given(
    x=INSIDE,
    z=INSIDE,
    gravity=ANY,
    floor_y=ANY,
    drag=ANY,
    collider_window=st.one_of(st.integers(-2, 5), ANY),
)
def test_scene(small_mesh, x, z, gravity, floor_y, drag, collider_window):
    def make():
        return S.Scene(
            [B.sphere(1.0, 0.3, (x, 0.5, z))],
            small_mesh,
            gravity=gravity,
            floor_y=floor_y,
            linear_drag=drag,
            collider_window=collider_window,
            player=None,
        )

    names = ("bodies[0]", "gravity", "floor_y", "linear_drag", "collider_window", "position")
    scene = clear_or_result(make, names)
    if scene is not None:
        assert _finite_leaves(scene) and _finite_leaves(scene.initial_state())


@settings(max_examples=12, deadline=None, database=None)
@given(spring=ANY, damping=ANY, body=st.sampled_from(["small", "large", None, "huge"]), bx=NUMBER)
def test_paper_pool(spring, damping, body, bx):
    names = ("spring", "damping", "body", "bodies[", "position", "dt")
    scene = clear_or_result(
        lambda: S.paper_pool(spring, damping, body=body, body_position=(bx, 1.0, 0.0)), names
    )
    if scene is not None:
        assert _finite_leaves(scene)


# ----------------------------------------------------------------------------- fit TOML

BASE = {
    "test": {"kind": "landing", "mass": 2.0, "duration": 6.0},
    "target": {"sag": 0.6},
    "free": {"spring": [2.0, 100.0]},
}
TOML_VALUE = st.one_of(
    NUMBER, st.lists(NUMBER, min_size=0, max_size=3), st.text(max_size=4), st.booleans()
)
TOML_KEYS = st.sampled_from(
    [
        ("test", "mass"),
        ("test", "duration"),
        ("test", "spacing"),
        ("test", "pool"),
        ("test", "speed"),
        ("test", "kind"),
        ("target", "sag"),
        ("target", "overshoot"),
        ("target", "settling_time"),
        ("free", "spring"),
        ("free", "damping"),
        ("free", "dt"),
        ("fixed", "dt"),
        ("fixed", "force_offset"),
        ("start", "spring"),
        ("target", "curve_tolerance"),
    ]
)


@settings(max_examples=80, deadline=None, database=None)
@given(changes=st.lists(st.tuples(TOML_KEYS, TOML_VALUE), min_size=1, max_size=3))
def test_toml_targets(changes):
    raw = {k: dict(v) for k, v in BASE.items()}
    for (sec, key), value in changes:
        raw.setdefault(sec, {})[key] = value
    keys = [f"[{sec}] {key}" for (sec, key), _ in changes] + ["[test]", "[free]", "[target]"]
    t = clear_or_result(lambda: _targets.target_from_dict(raw), keys)
    if t is None:
        return
    vals = [*t.fixed.values(), *t.start.values(), *t.metrics.values(), t.test.duration]
    vals += [x for b in t.free.values() for x in b]
    assert all(math.isfinite(v) for v in vals)
    assert t.test.mesh  # its grid was checked, not built


@settings(max_examples=40, deadline=None, database=None)
@given(data=st.binary(max_size=60))
def test_toml_files_of_any_bytes(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("toml") / "look.toml"
    path.write_bytes(data)
    try:
        _targets.load_target(path)
    except ValueError as e:
        assert str(path) in str(e)
    else:  # pragma: no cover - random bytes are never a whole target
        tomllib.loads(data.decode())


# ----------------------------------------------------------------------------- the CLI

# What a user may type as an option's value: numbers of every kind, as text, and non-numbers.
TYPED = st.one_of(
    NUMBER.map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e999", "-0", "0x10", "", " ", "1,5", "abc", "1280x"]),
    st.text(max_size=6),
)
# Each command's options that take a value, and the validation its `main` runs before any
# work (the parser is the real one, `jaxwater.cli.build_parser`).
CLI_OPTIONS = {
    "play": (
        ["--spring", "--damping", "--size", "--click-force", "--frames", "--fps",
         "--render-scale", "--quit-after", "--camera", "--preset", "--keys", "--seed"],
        ["--frames", "5"],
    ),
    "render": (
        ["--width", "--height", "--time", "--mp4-seconds", "--fps", "--colors", "--seconds"],
        ["experiments"],
    ),
}  # fmt: skip


def _validate(command, args):
    if command == "play":
        from jaxwater.play import validate
    else:
        from jaxwater.figures import validate
    return validate(args)


@settings(SETTINGS, max_examples=400)  # parsing and checking only: fast
@given(
    command=st.sampled_from(sorted(CLI_OPTIONS)),
    data=st.data(),
)
def test_cli_arguments_give_a_one_line_error_naming_the_option_or_pass(
    tmp_path_factory, command, data
):
    """Any value typed for one option of `jaxwater play` or `jaxwater render`: argparse's own
    usage error (exit 2, naming the option), or the command's check before any work raises a
    ValueError/TypeError naming it, or the arguments pass. Never another exception."""
    import contextlib
    import io

    from jaxwater.cli import build_parser

    options, base = CLI_OPTIONS[command]
    option = data.draw(st.sampled_from(options), label="option")
    value = data.draw(TYPED, label="value")
    out = tmp_path_factory.mktemp("cli") / "out"
    argv = [command, *base, "--out", str(out), f"{option}={value}"]
    if command == "play" and option == "--quit-after":
        argv = [command, f"{option}={value}"]  # a window option: not with headless --frames
    parser = build_parser(command)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            args = parser.parse_args(argv)
    except SystemExit as e:
        assert e.code == 2 and option in err.getvalue(), err.getvalue()
        return
    checked = clear_or_result(lambda: _validate(command, args), (option,))
    assert not out.exists()  # checked, nothing written
    if command == "play" and checked is not None:  # what passed can be used
        config, _ = checked
        np.random.default_rng(config.seed)
        assert config.width > 0 and math.isfinite(config.spring)
