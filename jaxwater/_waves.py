"""Procedural vertex waves: y += sum_j A_j sin(kx_j x + kz_j z + omega_j t + phase_j).

Physics module. The same function feeds the collider (`jaxwater.bodies`) and the shader
(`jaxwater.render` evaluates the identical sum in GLSL from `Waves.as_arrays()`), so what a
body rides is what the picture shows. The paper's default is ``sin(x + z + t) * 0.34``.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import in_dtype
from ._mesh import float_dtype

__all__ = ["Waves", "wave_gradient", "wave_height", "wave_height_np", "wave_rate"]

MAX_WAVES = 8  # the shader's uniform arrays hold this many components


class Waves(eqx.Module):
    """A sum of W sine waves; every field is (W,) float and differentiable.

    Attributes:
        amplitude: A_j, world units.
        kx, kz: wave numbers along x and z, radians per world unit.
        omega: angular frequency, radians per second.
        phase: phase offset, radians.
    """

    amplitude: Float[Array, " W"]
    kx: Float[Array, " W"]
    kz: Float[Array, " W"]
    omega: Float[Array, " W"]
    phase: Float[Array, " W"]

    def __init__(self, amplitude=(), kx=(), kz=(), omega=(), phase=None):
        arrs = [np.atleast_1d(np.asarray(a, dtype=float)) for a in (amplitude, kx, kz, omega)]
        w = arrs[0].shape[0]
        phase_arr = np.zeros(w) if phase is None else np.atleast_1d(np.asarray(phase, float))
        arrs.append(phase_arr)
        names = ("amplitude", "kx", "kz", "omega", "phase")
        for name, a in zip(names, arrs, strict=True):
            if a.ndim != 1 or a.shape[0] != w:
                raise ValueError(
                    f"Waves.{name} must have shape ({w},) like amplitude; got {a.shape}"
                )
            if not np.all(np.isfinite(a)):
                raise ValueError(f"Waves.{name} must be finite; got {a.tolist()}")
        if w > MAX_WAVES:
            raise ValueError(f"Waves: at most {MAX_WAVES} components are allowed; got {w}")
        dt = float_dtype()
        for name, a in zip(names, arrs, strict=True):  # the values that run: 1e39 is inf in f32
            in_dtype(f"Waves.{name}", a, dt)
        # the height is at most sum |A_j|: it must not overflow either
        in_dtype("the sum of |Waves.amplitude|", np.abs(arrs[0]).sum(), dt)
        self.amplitude, self.kx, self.kz, self.omega, self.phase = (
            jnp.asarray(a, dtype=dt) for a in arrs
        )

    @classmethod
    def paper(cls) -> Waves:
        """The paper's Unity shader: y += sin(x + z + t) * 0.34."""
        return cls(amplitude=[0.34], kx=[1.0], kz=[1.0], omega=[1.0], phase=[0.0])

    @classmethod
    def none(cls) -> Waves:
        """No waves (W = 0)."""
        return cls()

    @classmethod
    def directional(
        cls, amplitude: float, wavelength: float, direction_deg: float = 45.0, speed=None
    ) -> Waves:
        """One travelling wave of a wavelength (world units) along a compass direction.

        ``speed`` (world units per second) defaults to the deep-water value sqrt(g / k).
        """
        k = 2 * math.pi / wavelength
        c = math.sqrt(9.81 / k) if speed is None else speed
        th = math.radians(direction_deg)
        return cls([amplitude], [k * math.cos(th)], [k * math.sin(th)], [-k * c], [0.0])

    @property
    def n_waves(self) -> int:
        return int(self.amplitude.shape[0])

    def as_arrays(self) -> dict[str, np.ndarray]:
        """The components as float32 NumPy arrays, for the shader's uniforms."""
        return {
            name: np.asarray(getattr(self, name), dtype=np.float32)
            for name in ("amplitude", "kx", "kz", "omega", "phase")
        }


def wave_height(waves: Waves, x, z, t) -> Float[Array, ...]:
    """Wave height sum_j A_j sin(kx_j x + kz_j z + omega_j t + phase_j) at (x, z), time t (s)."""
    x = jnp.asarray(x)[..., None]
    z = jnp.asarray(z)[..., None]
    arg = waves.kx * x + waves.kz * z + waves.omega * t + waves.phase
    return jnp.sum(waves.amplitude * jnp.sin(arg), axis=-1)


def wave_gradient(waves: Waves, x, z, t) -> tuple[Float[Array, ...], Float[Array, ...]]:
    """(dh/dx, dh/dz) of `wave_height` at (x, z), time t."""
    x = jnp.asarray(x)[..., None]
    z = jnp.asarray(z)[..., None]
    c = waves.amplitude * jnp.cos(waves.kx * x + waves.kz * z + waves.omega * t + waves.phase)
    return jnp.sum(c * waves.kx, axis=-1), jnp.sum(c * waves.kz, axis=-1)


def wave_rate(waves: Waves, x, z, t) -> Float[Array, ...]:
    """dh/dt of `wave_height` at (x, z), time t (world units per second): how fast the
    surface rises there (the collider's surface velocity)."""
    x = jnp.asarray(x)[..., None]
    z = jnp.asarray(z)[..., None]
    c = waves.amplitude * jnp.cos(waves.kx * x + waves.kz * z + waves.omega * t + waves.phase)
    return jnp.sum(c * waves.omega, axis=-1)


def wave_height_np(arrays: dict, x, z, t: float) -> np.ndarray:
    """sum_j A_j sin(kx_j x + kz_j z + omega_j t + phase_j) at world (x, z), float64, NumPy.

    The NumPy twin of `wave_height` (the shader has the GLSL one), for the few heights the
    renderer and `jaxwater.viz` need on the host. ``arrays``: `Waves.as_arrays()`.
    """
    x = np.asarray(x, np.float64)
    if not arrays or not len(arrays["amplitude"]):
        return np.zeros_like(x)
    z = np.asarray(z, np.float64)
    a = {k: np.asarray(v, np.float64) for k, v in arrays.items()}
    arg = x[..., None] * a["kx"] + z[..., None] * a["kz"] + (a["omega"] * t + a["phase"])
    return (a["amplitude"] * np.sin(arg)).sum(-1)
