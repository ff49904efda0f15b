"""A simulated person leading the load by a handle (human-guided carrying).

The person walks a scripted intention — where they want the handle to go, unknown to the
robots — and pulls the handle toward it like a spring-damper (an arm's impedance), horizontally,
never harder than their force limit:

    F_h = sat_{F_max}( K_h (x_int − x_handle) + D_h (ẋ_int − ẋ_handle) )      (N, world x–y)

The force is applied to the load at the handle (MuJoCo ``xfrc_applied`` of body ``object``:
the force and its moment about the load's centre of mass).
"""

from __future__ import annotations

import mujoco
import numpy as np

from opspace._math import cross3
from opspace.cooperation.reference import WaypointPath
from opspace.errors import ConfigError
from opspace.sim.plant import Plant


class SimulatedPerson:
    """``intention``: a :class:`WaypointPath` of the handle (world, m, s from the start of the
    guidance); ``stiffness`` K_h (N/m), ``damping`` D_h (N·s/m), ``force_max`` (N)."""

    def __init__(self, plant: Plant, intention: WaypointPath, *, stiffness: float = 150.0,
                 damping: float = 30.0, force_max: float = 60.0, start: float = 0.0):
        if not (stiffness > 0 and damping >= 0 and force_max > 0):
            raise ConfigError("person: stiffness > 0, damping ≥ 0, force_max > 0 required")
        self.plant, self.intention = plant, intention
        self.K, self.D, self.F_max = float(stiffness), float(damping), float(force_max)
        self.start = float(start)
        m = plant.model
        self.body = plant.body_id("object")
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "handle")
        if self.site < 0:
            raise ConfigError("the scene has no 'handle' site on the load")
        self.force = np.zeros(3)
        self.target = np.zeros(3)
        self._jac = np.zeros((3, m.nv))
        self.active = False

    def handle_position(self) -> np.ndarray:
        """The handle's position (3,), world (m; a copy)."""
        return self.plant.data.site_xpos[self.site].copy()

    def handle_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The handle's position (3,) and velocity (3,), world (m, m/s)."""
        m, d = self.plant.model, self.plant.data
        mujoco.mj_jacSite(m, d, self._jac, None, self.site)
        return self.handle_position(), self._jac @ d.qvel

    def apply(self, t: float) -> np.ndarray:
        """Compute and apply the person's force at time ``t`` (plant time, s); returns it (3,)."""
        d = self.plant.data
        if not self.active:
            d.xfrc_applied[self.body] = 0.0
            self.force = np.zeros(3)
            return self.force
        x_int, _, v_int, _ = self.intention.sample(t - self.start)
        self.target = x_int
        p, v = self.handle_state()
        F = self.K * (x_int - p) + self.D * (v_int[:3] - v)
        F[2] = 0.0  # the person pulls horizontally; the robots carry the weight
        n = np.linalg.norm(F)
        if n > self.F_max:
            F *= self.F_max / n
        self.force = F
        c = d.xipos[self.body]
        d.xfrc_applied[self.body, :3] = F
        d.xfrc_applied[self.body, 3:] = cross3(p - c, F)
        return F
