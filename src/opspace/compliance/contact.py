"""Plant-side contact physics and measurements between a tool and the surfaces it works on.

**Why friction is applied here.** MuJoCo's soft contacts resolve a contact's normal and friction
rows as one cost, so a *sliding* contact is pushed out of the surface: with pyramidal cones the
active pyramid edge asks for a normal velocity ``≈ μ v_t``, i.e. a shift of the equilibrium
penetration of ``≈ 2 τ μ v_t`` (τ the contact time constant), and elliptic cones trade normal and
tangential residuals in the same way. For a stiffly loaded tool that slides (30 N, 0.05 m/s,
μ = 0.15, τ = 4 ms: a 60 µm shift against a 30 µm penetration) the tool hops at ~150 Hz and the
normal force jumps between 0 and 4× its mean (measured: zero on 57 % of the steps, for a free box
as much as for the robot's tool). So the tool's contact pairs are frictionless in MuJoCo
(``condim = 1``: normal force only, with the stiff/soft ``solref``/``solimp`` of
:data:`opspace.compliance.scenes.CONTACTS`) and :class:`SurfaceFriction` adds Coulomb friction at
every contact point, regularised at low speed,

    f_t = − μ f_n v_t / sqrt(|v_t|² + v_s²)        (N; v_t the contact point's sliding velocity),

as an external wrench on the tool body (``xfrc_applied``), so that the wrist force/torque sensor
feels it like any contact force. ``f_n`` is the previous step's normal force of that contact.

:func:`normal_force` sums the normal forces (``mj_contactForce``) of the contacts between given
geoms: the plant's measurement used by the force metrics (never by the controller).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from opspace.errors import ConfigError

_object_velocity, _BODY = mujoco.mj_objectVelocity, mujoco.mjtObj.mjOBJ_BODY  # looked up once


def _geom_ids(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    ids = []
    for n in names:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)
        if i < 0:
            raise ConfigError(f"geom {n!r} not in the scene")
        ids.append(i)
    return np.array(ids, dtype=int)


class ContactSet:
    """The contacts between ``tool_geoms`` and ``surface_geoms`` (names) of a compiled model."""

    def __init__(self, model: mujoco.MjModel, tool_geoms: Sequence[str],
                 surface_geoms: Sequence[str]):
        self.model = model
        self.tool = set(_geom_ids(model, tool_geoms).tolist())
        self.surface = set(_geom_ids(model, surface_geoms).tolist())
        self.surface_names = list(surface_geoms)
        self._c6 = np.zeros(6)

    def contacts(self, data: mujoco.MjData):
        """Yield ``(i, surface_geom_id, sign)`` for the active contacts of the set; ``sign`` = +1
        when the contact normal points from the surface to the tool."""
        for i in range(data.ncon):
            c = data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 in self.surface and g2 in self.tool:
                yield i, g1, 1.0
            elif g2 in self.surface and g1 in self.tool:
                yield i, g2, -1.0

    def normal_force(self, data: mujoco.MjData, surface: str | None = None) -> float:
        """Sum of the contacts' normal forces (N, ≥ 0), optionally only with geom ``surface``."""
        sid = None if surface is None else int(_geom_ids(self.model, [surface])[0])
        f = 0.0
        for i, g, _ in self.contacts(data):
            if sid is None or g == sid:
                mujoco.mj_contactForce(self.model, data, i, self._c6)
                f += self._c6[0]
        return f


def normal_force(model, data, tool_geoms: Sequence[str], surface_geoms: Sequence[str]) -> float:
    """Total normal force (N) between the tool geoms and the surface geoms, from the plant."""
    return ContactSet(model, tool_geoms, surface_geoms).normal_force(data)


class SurfaceFriction:
    """Regularised Coulomb friction between a tool and surfaces (see the module docstring).

    ``mu``: friction coefficient per surface geom name (dict) or one number; ``v_s`` (m/s): the
    speed below which friction is viscous (``μ f_n / v_s`` N·s/m). Call :meth:`apply` once per
    step, before ``mj_step``: it writes ``data.xfrc_applied`` of the tool body (overwriting it).
    ``last_force`` is the friction force (world, N) applied at the last call, ``last_normal`` the
    total normal force (N) of the tool's contacts it saw (= ``set.normal_force(data)``).
    """

    def __init__(self, model: mujoco.MjModel, tool_body: str, tool_geoms: Sequence[str],
                 surface_geoms: Sequence[str], mu: float | dict = 0.2, v_s: float = 0.004):
        self.model = model
        self.set = ContactSet(model, tool_geoms, surface_geoms)
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, tool_body)
        if bid < 0:
            raise ConfigError(f"body {tool_body!r} not in the scene")
        self.body = bid
        if isinstance(mu, dict):
            self.mu = {int(_geom_ids(model, [k])[0]): float(v) for k, v in mu.items()}
        else:
            self.mu = {g: float(mu) for g in self.set.surface}
        if any(not (v >= 0) for v in self.mu.values()) or not v_s > 0:
            raise ConfigError(f"friction needs mu ≥ 0 and v_s > 0, got {mu}, {v_s}")
        self.v_s = float(v_s)
        self.last_force = np.zeros(3)
        self.last_normal = 0.0  # N: total normal force of the contacts at the last call
        self._c6 = np.zeros(6)
        self._vel = np.zeros(6)
        self._sel: dict[bytes, list] = {}  # contact geom pairs → the set's contacts in them
        self._data = None  # the MjData of the views below (bound at the first apply)

    def _bind(self, data: mujoco.MjData) -> None:
        """Views of ``data``'s fixed-size rows of the tool body (its origin, centre of mass and
        applied wrench), taken once: MuJoCo keeps these arrays where they are."""
        b = self.body
        self._data = data
        self._xpos, self._xipos, self._xfrc = data.xpos[b], data.xipos[b], data.xfrc_applied[b]

    def _select(self, con) -> list:
        """``[(i, surface_geom, sign, condim)]`` of the set's contacts among the contacts ``con``
        (``data.contact``), sign = +1 when geom1 is the surface; memoised on their geom pairs
        (they change only at make/break; a pair's condim is the model's)."""
        geom = con.geom
        key = geom.tobytes()
        sel = self._sel.get(key)
        if sel is None:
            surface, tool, dims = self.set.surface, self.set.tool, con.dim.tolist()
            sel = [(i, g1, 1.0, dims[i]) if g1 in surface else (i, g2, -1.0, dims[i])
                   for i, (g1, g2) in enumerate(geom.tolist())
                   if (g1 in surface and g2 in tool) or (g2 in surface and g1 in tool)]
            if len(self._sel) > 256:  # bounded: a long run meets many contact sets
                self._sel.clear()
            self._sel[key] = sel
        return sel

    def apply(self, data: mujoco.MjData) -> None:
        """Write the friction wrench of this step into ``data.xfrc_applied`` of the tool body.

        Per contact (a handful: 3-vectors), Python floats: the contacts' arrays are read once
        (``data.contact.*``), normal forces from ``efc_force`` for the frictionless (condim 1)
        pairs of the tool, ``mj_contactForce`` otherwise."""
        if data is not self._data:
            self._bind(data)
        m, b = self.model, self.body
        sel = ()
        if data.ncon:
            con = data.contact
            sel = self._select(con)
        Fx = Fy = Fz = Tx = Ty = Tz = 0.0
        fn_total = 0.0
        if sel:
            adrs, pos, frame = con.efc_address.tolist(), con.pos.tolist(), con.frame.tolist()
            efc = data.efc_force
            cx, cy, cz = self._xipos.tolist()
            # [ω; v] of the tool body at its origin, world axes
            _object_velocity(m, data, _BODY, b, self._vel, 0)
            wx, wy, wz, ux, uy, uz = self._vel.tolist()
            ox, oy, oz = self._xpos.tolist()
            vs2 = self.v_s * self.v_s
            for i, g, sign, dim in sel:
                if dim == 1:
                    fn = float(efc[adrs[i]]) if adrs[i] >= 0 else 0.0
                else:
                    mujoco.mj_contactForce(m, data, i, self._c6)
                    fn = float(self._c6[0])
                fn_total += fn
                mu = self.mu.get(g, 0.0)
                if fn <= 0.0 or mu == 0.0:
                    continue
                px, py, pz = pos[i]
                nx, ny, nz = frame[i][:3]
                nx, ny, nz = sign * nx, sign * ny, sign * nz  # from the surface to the tool
                rx, ry, rz = px - ox, py - oy, pz - oz
                vx, vy, vz = ux + wy * rz - wz * ry, uy + wz * rx - wx * rz, uz + wx * ry - wy * rx
                vn = vx * nx + vy * ny + vz * nz
                vx, vy, vz = vx - vn * nx, vy - vn * ny, vz - vn * nz  # sliding velocity
                k = -mu * fn / math.sqrt(vx * vx + vy * vy + vz * vz + vs2)
                fx, fy, fz = k * vx, k * vy, k * vz
                Fx, Fy, Fz = Fx + fx, Fy + fy, Fz + fz
                rx, ry, rz = px - cx, py - cy, pz - cz
                Tx, Ty, Tz = Tx + ry * fz - rz * fy, Ty + rz * fx - rx * fz, Tz + rx * fy - ry * fx
        self._xfrc[:] = Fx, Fy, Fz, Tx, Ty, Tz
        self.last_force[:] = Fx, Fy, Fz
        self.last_normal = fn_total
