"""Physics behind `jaxwater play`: the paper's scene (`jaxwater.scene`) behind a small adapter.

Part of `jaxwater.play`. The game loop calls `ScenePhysics.advance` once per frame with the
whole steps its clock allows, which runs `jaxwater.scene.advance`; spring, damping and the
wave term's speed (V toggles it) change by swapping pytree leaves, so neither a keypress nor
a different step count recompiles anything (`jaxwater.scene._ADVANCE_TRACES` counts).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxwater._checks import NonFiniteError

__all__ = ["PRESET_BODIES", "ScenePhysics"]

# ----------------------------------------------------------------------------- the scene

PRESET_BODIES = {"paper-pool": "small", "paper-pool-large": "large", "paper-pool-both": "both"}
N_DROP_SLOTS = 6  # pre-allocated, inactive bodies that space drops into the pool
POOL_DEPTH = 3.7  # the paper pool's floor below the water: waves run at sqrt(g depth) with V


@jax.jit
def _frame_data(rest, state):
    """What a frame reads from the physics, as one float32 array (one device-to-host copy):
    the (V, 3) vertices rest + displacement, then per body position (3), orientation (4),
    velocity (3) and active (1), then t. `ScenePhysics._unpack` splits it."""
    b = state.bodies
    parts = (rest + state.water.displacement, b.position, b.orientation, b.velocity, b.active)
    return jnp.concatenate([jnp.ravel(x).astype(jnp.float32) for x in (*parts, state.t)])


class ScenePhysics:
    """The paper's pool from `jaxwater.scene`: water, the purple player, pink bodies, waves.

    Args:
        preset: "paper-pool" (small sphere), "paper-pool-large" (capsule), "paper-pool-both".
        spring, damping: the water's F_s (1/s^2) and damping (1/s).
        drop_slots: inactive sphere slots (m = 1, radius 0.5) that `drop` activates.
    """

    warm_steps = (1,)

    def __init__(
        self, preset: str = "paper-pool", spring=20.0, damping=5.0, drop_slots=N_DROP_SLOTS
    ):
        from jaxwater import bodies as B
        from jaxwater import scene as S

        self._S = S
        x0, z1 = -7.5, 10.0  # the paper pool's corner
        # Parked slots sit apart from each other and the start bodies (inactive: no contacts).
        extra = [
            B.sphere(1.0, 0.5, (x0 + 1.0 + 2.0 * i, 0.5, z1 - 1.0), color=B.PINK, active=False)
            for i in range(drop_slots)
        ]
        self.scene = S.paper_pool(spring, damping, body=PRESET_BODIES[preset], extra=extra)
        self.wave_speed = float(np.sqrt(9.81 * POOL_DEPTH))  # V: the speed of long waves
        self.waves_on = False
        self._set_water(spring, damping)
        self.mesh = self.scene.mesh
        self.waves = self.scene.waves
        self.player = int(self.scene.player)
        self.drop_slots = list(range(self.scene.n_bodies - drop_slots, self.scene.n_bodies))
        self._body_consts = None
        self.reset()

    @property
    def params(self):
        return self.scene.params

    @property
    def dt(self) -> float:
        return float(self.scene.params.dt)

    def reset(self) -> None:
        self.state = self.scene.initial_state()
        self.t = 0.0
        self._refresh()

    def _set_water(self, spring: float, damping: float) -> None:
        # The wave term stays switched on at trace time (waves=True), with c = 0 while it is
        # off (that step is the paper's rule bit for bit, tests/test_play_waves.py): V then
        # swaps a leaf.
        c = self.wave_speed if self.waves_on else 0.0
        params = self.scene.params.replace(spring=spring, damping=damping, wave_speed=c, waves=True)
        self.scene = self.scene.replace(params=params)

    def set_params(self, spring: float, damping: float) -> None:
        # Same pytree structure, new leaves: `scene.advance` reuses its executable.
        self._set_water(spring, damping)

    def set_waves(self, on: bool) -> None:
        """Switch the wave term (c = sqrt(g * 3.7)) on or off; no recompile."""
        self.waves_on = bool(on)
        p = self.scene.params
        self.set_params(float(p.spring), float(p.damping))

    def drop(self, rng: np.random.Generator) -> bool:
        """Activate a free slot (or one whose body left the pool) 4 units above the water."""
        free = [i for i in self.drop_slots if not self._bodies["active"][i]]
        if not free:
            return False
        x0, x1, z0, z1 = self.scene.open_bounds  # between the walls
        pos = (rng.uniform(x0 + 1, x1 - 1), 4.0, rng.uniform(z0 + 1, z1 - 1))
        self.state = self._S.drop(self.scene, self.state, free[0], pos)
        self._refresh()
        return True

    def advance(self, move, n: int, click_point=None, click_force: float = 0.0) -> bool:
        """n whole steps of the scene (`jaxwater.scene.advance`), then the frame's arrays.

        False, and the state before them kept, when they made the scene non-finite."""
        if n <= 0:
            return True
        cf = 0.0 if click_point is None else click_force
        try:
            state = self._S.advance(self.scene, self.state, move, n, click_point, cf)
        except NonFiniteError:
            return False  # the guard: keep the last good state (and its frame data)
        self.state = state
        self._refresh()
        return True

    def _refresh(self) -> None:
        self._unpack(_frame_data(self.mesh.rest, self.state))

    def _unpack(self, data) -> None:
        # One host copy per physics update; every reader this frame shares it.
        d = np.asarray(data)
        nv, nb = self.mesh.n_vertices, self.scene.n_bodies
        self._vertices = d[: 3 * nv].reshape(nv, 3)
        o = 3 * nv
        pos, quat, vel = (
            d[o : o + 3 * nb],
            d[o + 3 * nb : o + 7 * nb],
            d[o + 7 * nb : o + 10 * nb],
        )
        if self._body_consts is None:  # kind, size, colour: fixed for this scene
            full = self._S.body_arrays(self.scene, self.state)
            self._body_consts = {k: full[k] for k in ("kind", "size", "color")}
        self._bodies = {
            **self._body_consts,
            "position": pos.reshape(nb, 3),
            "quaternion": quat.reshape(nb, 4),
            "velocity": vel.reshape(nb, 3),
            "active": d[o + 10 * nb : o + 11 * nb] > 0.5,
        }
        self.t = float(d[o + 11 * nb])

    def water_vertices(self) -> np.ndarray:
        return self._vertices

    def bodies(self) -> dict[str, np.ndarray]:
        return self._bodies
