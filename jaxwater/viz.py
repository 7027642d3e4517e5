"""pyvista scenes of the water mesh and bodies, for notebooks and off-screen screenshots.

Visualisation module: takes the same arrays as `jaxwater.render` (water vertices (V, 3)
without waves, a `Mesh`, the body dict) and never imports the solver's internals. The
deformed surface is coloured by displacement, the rest grid drawn as a wireframe.
Headless: ``screenshot`` renders off-screen (VTK picks EGL when there is no display).
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["body_meshes", "rest_wireframe", "scene", "screenshot", "water_polydata"]

if not os.environ.get("DISPLAY"):
    # without an X display go straight to VTK's EGL window (no failed X connection first)
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def _faces(triangles) -> np.ndarray:
    t = np.asarray(triangles, dtype=np.int64)
    return np.hstack([np.full((len(t), 1), 3, np.int64), t]).ravel()


def _checked_vertices(mesh, vertices) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    n = mesh.shape[0] * mesh.shape[1]
    if v.shape != (n, 3):
        raise ValueError(f"vertices must have shape ({n}, 3) for mesh {mesh.shape}; got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices must be finite (no NaN or inf)")
    return v


def water_polydata(mesh, vertices, waves=None, t: float = 0.0):
    """The deformed water surface as a `pyvista.PolyData`.

    Args:
        mesh: the grid (`jaxwater.grid_mesh`).
        vertices: (V, 3) deformed positions without waves (world units).
        waves: optional `jaxwater.Waves`, added at each vertex's (x, z) at time t (s).

    Returns:
        PolyData with point arrays "displacement" (|vertices - rest|, world units) and
        "height" (y, world units); "displacement" is active.
    """
    import pyvista as pv

    v = _checked_vertices(mesh, vertices)
    rest = np.asarray(mesh.rest, dtype=np.float64)
    disp = np.linalg.norm(v - rest, axis=1)
    if waves is not None:
        from .render._frame import wave_arrays, wave_height_np

        v = v.copy()
        v[:, 1] += wave_height_np(wave_arrays(waves), v[:, 0], v[:, 2], t)
    poly = pv.PolyData(v, _faces(mesh.triangles))
    poly.point_data["height"] = v[:, 1]
    poly.point_data["displacement"] = disp
    poly.set_active_scalars("displacement")
    return poly


def rest_wireframe(mesh):
    """The rest grid as a `pyvista.PolyData` of its triangle edges (for a wireframe)."""
    import pyvista as pv

    return pv.PolyData(np.asarray(mesh.rest, dtype=np.float64), _faces(mesh.triangles))


def body_meshes(bodies) -> list:
    """One (PolyData, rgb) per active body of the renderer's body dict (world placement)."""
    import pyvista as pv

    from ._kinds import BOX, CAPSULE
    from .render._bodies import check_bodies, rotation_matrices

    b = check_bodies(bodies)
    if b is None:
        return []
    out = []
    rot = rotation_matrices(b["quaternion"].astype(np.float64))
    for i in np.flatnonzero(b["active"]):
        size = b["size"][i].astype(np.float64)
        kind = int(b["kind"][i])
        if kind == BOX:
            m = pv.Box(bounds=(-size[0], size[0], -size[1], size[1], -size[2], size[2]))
        elif kind == CAPSULE:
            m = pv.Capsule(
                center=(0, 0, 0),
                direction=(1, 0, 0),
                radius=size[0],
                cylinder_length=2 * size[1],
                resolution=24,
            )
        else:
            m = pv.Sphere(radius=size[0], theta_resolution=24, phi_resolution=16)
        T = np.eye(4)
        T[:3, :3] = rot[i]
        T[:3, 3] = b["position"][i]
        out.append((m.transform(T, inplace=False), tuple(float(c) for c in b["color"][i])))
    return out


def scene(
    mesh,
    vertices,
    bodies=None,
    waves=None,
    t: float = 0.0,
    plotter=None,
    window_size=(960, 540),
    camera="three_quarter",
    clim=None,
    wireframe: bool = True,
    off_screen: bool | None = None,
):
    """A pyvista scene: the deformed water coloured by displacement, the rest grid as a
    wireframe, and the bodies in their colours.

    Args:
        mesh, vertices, bodies, waves, t: as for `jaxwater.render.Renderer.render`.
        plotter: add to this `pyvista.Plotter` (default: a new one of ``window_size``).
        camera: "three_quarter", "top" or a `jaxwater.render.Camera` (same presets).
        clim: (min, max) colour range of the displacement (world units); default automatic.
        wireframe: draw the rest grid.
        off_screen: passed to a new Plotter (default: pyvista.OFF_SCREEN).

    Returns:
        the `pyvista.Plotter` (call ``.show()`` in a notebook).
    """
    import pyvista as pv

    from .render._camera import Camera

    if plotter is None:
        kw = {"window_size": tuple(int(s) for s in window_size)}
        if off_screen is not None:
            kw["off_screen"] = off_screen
        plotter = pv.Plotter(**kw)
    water = water_polydata(mesh, vertices, waves, t)
    plotter.add_mesh(
        water,
        scalars="displacement",
        cmap="viridis",
        clim=clim,
        smooth_shading=True,
        scalar_bar_args={
            "title": "displacement",
            "vertical": True,
            "position_x": 0.88,
            "position_y": 0.2,
            "height": 0.6,
            "width": 0.05,
        },
    )
    if wireframe:
        plotter.add_mesh(
            rest_wireframe(mesh), style="wireframe", color=(0.35, 0.35, 0.4), opacity=0.35
        )
    for poly, rgb in body_meshes(bodies):
        plotter.add_mesh(poly, color=rgb, smooth_shading=True)
    w, h = plotter.window_size
    cam = Camera.resolve(camera, mesh.bounds, w / h)
    plotter.camera_position = [cam.eye, cam.target, cam.up]
    if cam.ortho:
        plotter.enable_parallel_projection()
        plotter.camera.parallel_scale = cam.ortho_height / 2
    else:
        plotter.camera.view_angle = cam.fov_y
    plotter.set_background((0.93, 0.95, 0.97))
    return plotter


def screenshot(mesh, vertices, bodies=None, path=None, window_size=(960, 540), **kwargs):
    """An off-screen pyvista picture of `scene` as an (H, W, 3) uint8 array (and a PNG at
    ``path``, written atomically, when given)."""
    p = scene(mesh, vertices, bodies, window_size=window_size, off_screen=True, **kwargs)
    try:
        img = np.asarray(p.screenshot(return_img=True))[..., :3].copy()
    finally:
        p.close()
    if path is not None:
        from .render._writers import save_png

        save_png(path, img)
    return img
