"""MJCF → viser scene: every geom as a viser primitive, posed from ``MjData``; session visuals.

Colours are fixed by what a body *is*, read from its name, so every scene looks alike:

- robots — bodies sharing a name prefix (``platform1/``, ``platform2/`` …; no prefix = one robot)
  whose group has ≥ 3 joints — get one hue each, in prefix order (:data:`ROBOT_COLORS`,
  Okabe–Ito, colour-blind safe), shaded by the MJCF colour's lightness so links stay distinct;
- people (mocap bodies ``person…``) are violet, obstacles (``obstacle…``) vermillion;
- other moving bodies (loads, doors) keep their MJCF colour; the static room is grey, its
  walls translucent so the camera sees through them; the floor plane gets a 0.5 m grid.

Protective hulls, bubbles and the elastic tunnel are translucent spheres in the robot's hue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from opspace.viewer.live import Arrows, FrameVisual, StripVisual, Visuals

ROBOT_COLORS = [(0, 114, 178), (230, 159, 0), (0, 158, 115), (86, 180, 233), (240, 228, 66),
                (120, 94, 240)]
PERSON_COLOR = (204, 121, 167)
OBSTACLE_COLOR = (213, 94, 0)
STATIC_COLOR = (200, 200, 196)
FLOOR_COLOR = (226, 224, 218)
FORCE_COLORS = {"force": (0, 170, 70), "internal": (200, 0, 160), "strip": (0, 170, 200)}
TARGET_COLOR = (230, 30, 30)

_G = mujoco.mjtGeom


def _name(model, obj, i) -> str:
    return mujoco.mj_id2name(model, obj, i) or ""


def mat_to_wxyz(R) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _mix(c, other, t: float) -> tuple[int, int, int]:
    c, o = np.asarray(c, float), np.asarray(other, float)
    return tuple(int(round(x)) for x in np.clip((1 - t) * c + t * o, 0, 255))


def lighter(c, t: float = 0.45):
    return _mix(c, (255, 255, 255), t)


def darker(c, t: float = 0.35):
    return _mix(c, (0, 0, 0), t)


@dataclass(frozen=True)
class BodyRole:
    """What a body is, for colouring: ``kind`` robot / person / obstacle / object / static."""

    kind: str
    group: str  # robot prefix ("platform1/"), or the body name
    color: tuple[int, int, int]


def robot_prefixes(model: mujoco.MjModel) -> list[str]:
    """Name prefixes (``"platform1/"`` …, ``""`` for unprefixed) of the robots of a scene, in
    model order: groups of bodies with at least 3 joints, mocap bodies excluded."""
    joints: dict[str, int] = {}
    order: list[str] = []
    for b in range(1, model.nbody):
        name = _name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        if model.body_mocapid[b] >= 0 or name.startswith(("obstacle", "person")):
            continue
        prefix = name.split("/")[0] + "/" if "/" in name else ""
        if prefix not in joints:
            joints[prefix] = 0
            order.append(prefix)
        joints[prefix] += int(model.body_jntnum[b])
    return [p for p in order if joints[p] >= 3]


def body_roles(model: mujoco.MjModel) -> list[BodyRole]:
    """The :class:`BodyRole` of every body (index = body id)."""
    robots = robot_prefixes(model)
    roles = []
    for b in range(model.nbody):
        name = _name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        prefix = name.split("/")[0] + "/" if "/" in name else ""
        moving = model.body_weldid[b] != 0 or model.body_mocapid[b] >= 0
        if name.startswith("person"):
            roles.append(BodyRole("person", name, PERSON_COLOR))
        elif name.startswith("obstacle"):
            roles.append(BodyRole("obstacle", name, OBSTACLE_COLOR))
        elif b > 0 and prefix in robots and model.body_mocapid[b] < 0:
            roles.append(BodyRole("robot", prefix, ROBOT_COLORS[robots.index(prefix) % len(ROBOT_COLORS)]))
        elif moving:
            roles.append(BodyRole("object", name, (150, 150, 150)))
        else:
            roles.append(BodyRole("static", name, STATIC_COLOR))
    return roles


def robot_color(model_roles: list[BodyRole], prefix: str) -> tuple[int, int, int]:
    for r in model_roles:
        if r.kind == "robot" and r.group == prefix:
            return r.color
    return ROBOT_COLORS[0]


def _geom_color(model, g: int, role: BodyRole) -> tuple[tuple[int, int, int], float | None]:
    rgba = np.asarray(model.geom_rgba[g], float)
    matid = int(model.geom_matid[g])
    if matid >= 0 and np.allclose(rgba, [0.5, 0.5, 0.5, 1.0]):
        rgba = np.asarray(model.mat_rgba[matid], float)
    lum = float(0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2])
    if role.kind == "robot":
        # the robot's hue, darker for dark MJCF parts (chassis, flange), lighter for light links
        base = np.asarray(role.color, float)
        col = base * (0.3 + 0.6 * lum)
        return tuple(int(x) for x in np.clip(col, 0, 255)), None
    if role.kind in ("person", "obstacle"):
        return role.color, 0.85 if role.kind == "obstacle" else None
    if role.kind == "object":
        return tuple(int(255 * x) for x in rgba[:3]), (None if rgba[3] >= 0.99 else float(rgba[3]))
    name = _name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
    if name.startswith("wall"):
        return STATIC_COLOR, 0.28
    return tuple(int(255 * x) for x in rgba[:3]), (None if rgba[3] >= 0.99 else float(rgba[3]))


_ICO: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def unit_icosphere(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a unit icosphere (for batched spheres): 20 · 4^subdivisions faces
    (0: 20 for small markers, 1: 80 for translucent hulls; software WebGL draws every one)."""
    if subdivisions not in _ICO:
        import trimesh

        s = trimesh.creation.icosphere(subdivisions=subdivisions)
        _ICO[subdivisions] = (np.asarray(s.vertices, np.float32), np.asarray(s.faces, np.uint32))
    return _ICO[subdivisions]


class MjScene:
    """The geoms of a MuJoCo model as viser scene nodes under ``/mj``; :meth:`update` poses them.

    Each drawn body is a viser frame ``/mj/b<id>`` posed from ``data.xpos``/``xquat``; its geoms
    are children with their constant local poses, so a frame update moves a whole link.
    """

    def __init__(self, server, model: mujoco.MjModel, *, labels: bool = True):
        self.server, self.model = server, model
        self.roles = body_roles(model)
        self.prefixes = robot_prefixes(model)
        self._body_nodes: dict[int, object] = {}
        self._last: dict[int, np.ndarray] = {}
        self.labels = []
        self.floor = None
        self._build(labels)

    # ------------------------------------------------------------------ building
    def _build(self, labels: bool) -> None:
        m, sc = self.model, self.server.scene
        for g in range(m.ngeom):
            if m.geom_group[g] > 2 or m.geom_rgba[g][3] == 0:
                continue
            b = int(m.geom_bodyid[g])
            role = self.roles[b]
            if b == 0:
                parent, pos, quat = "/mj/world", m.geom_pos[g], m.geom_quat[g]
            else:
                parent = self._body_node(b)
                pos, quat = m.geom_pos[g], m.geom_quat[g]
            self._add_geom(sc, f"{parent}/g{g}", g, role, pos, quat)
        if labels:
            self._add_labels()

    def _body_node(self, b: int) -> str:
        name = f"/mj/b{b}"
        if b not in self._body_nodes:
            self._body_nodes[b] = self.server.scene.add_frame(name, show_axes=False)
        return name

    def _add_geom(self, sc, name, g, role, pos, quat) -> None:
        m = self.model
        typ, size = int(m.geom_type[g]), m.geom_size[g]
        color, opacity = _geom_color(m, g, role)
        kw = dict(position=tuple(pos), wxyz=tuple(quat))
        if typ == _G.mjGEOM_PLANE:
            lx = 2 * size[0] if size[0] > 0 else 20.0
            ly = 2 * size[1] if size[1] > 0 else 20.0
            sc.add_box(name, color=FLOOR_COLOR, dimensions=(lx, ly, 0.002),
                       position=(pos[0], pos[1], pos[2] - 0.0012), wxyz=tuple(quat),
                       receive_shadow=True, cast_shadow=False)
            self.floor = (lx, ly, np.asarray(pos, float))
            sc.add_grid(f"{name}_grid", width=lx, height=ly, cell_size=0.5, section_size=1.0,
                        cell_color=(205, 203, 196), section_color=(170, 168, 160),
                        position=(pos[0], pos[1], pos[2] + 0.001), wxyz=tuple(quat),
                        infinite_grid=False, fade_distance=200.0, shadow_opacity=0.2)
        elif typ == _G.mjGEOM_BOX:
            sc.add_box(name, color=color, dimensions=tuple(2 * size), opacity=opacity, **kw)
        elif typ == _G.mjGEOM_SPHERE:
            sc.add_icosphere(name, radius=float(size[0]), color=color, opacity=opacity, **kw)
        elif typ == _G.mjGEOM_ELLIPSOID:
            sc.add_icosphere(name, radius=1.0, color=color, opacity=opacity,
                             scale=tuple(float(x) for x in size), **kw)
        elif typ == _G.mjGEOM_CYLINDER:
            sc.add_cylinder(name, radius=float(size[0]), height=float(2 * size[1]), color=color,
                            opacity=opacity, **kw)
        elif typ == _G.mjGEOM_CAPSULE:
            import trimesh

            mesh = trimesh.creation.capsule(height=float(2 * size[1]), radius=float(size[0]),
                                            count=[16, 16])
            sc.add_mesh_simple(name, vertices=np.asarray(mesh.vertices, np.float32),
                               faces=np.asarray(mesh.faces, np.uint32), color=color,
                               opacity=opacity, flat_shading=False, **kw)
        elif typ == _G.mjGEOM_MESH:
            mid = int(m.geom_dataid[g])
            v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
            sc.add_mesh_simple(name, vertices=np.asarray(m.mesh_vert[v0:v0 + nv], np.float32),
                               faces=np.asarray(m.mesh_face[f0:f0 + nf], np.uint32), color=color,
                               opacity=opacity, flat_shading=False, **kw)
        # heightfields / SDFs: not drawn

    def _add_labels(self) -> None:
        m, sc = self.model, self.server.scene
        done = set()
        for b in range(1, m.nbody):
            role = self.roles[b]
            if role.kind not in ("robot", "person", "obstacle") or role.group in done:
                continue
            if b not in self._body_nodes:
                continue
            done.add(role.group)
            text = role.group.rstrip("/") or "robot"
            height = float(m.body_subtreemass[b] > 0) * 0.0
            height = 0.55 if role.kind == "robot" else (1.05 if role.kind == "person" else 0.35)
            self.labels.append(sc.add_label(f"/mj/b{b}/label", text, position=(0, 0, height),
                                            anchor="bottom-center", font_screen_scale=0.85))

    # ------------------------------------------------------------------ posing
    def update(self, data: mujoco.MjData, *, force: bool = False) -> None:
        """Pose every drawn body from ``data`` (only those that moved, unless ``force``)."""
        for b, node in self._body_nodes.items():
            pose = np.concatenate([data.xpos[b], data.xquat[b]])
            last = self._last.get(b)
            if not force and last is not None and np.max(np.abs(pose - last)) < 1e-5:
                continue
            self._last[b] = pose
            node.position = tuple(float(x) for x in data.xpos[b])
            node.wxyz = tuple(float(x) for x in data.xquat[b])

    def set_robot_visible(self, prefix: str, visible: bool) -> None:
        """Show or hide every body of the robot ``prefix`` (its geoms and label)."""
        for b, node in self._body_nodes.items():
            if self.roles[b].kind == "robot" and self.roles[b].group == prefix:
                node.visible = visible

    def set_labels_visible(self, visible: bool) -> None:
        for h in self.labels:
            h.visible = visible

    def extent(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        """Centre and radius (m) of the moving bodies' bounding spheres (for the camera)."""
        m = self.model
        moving = [g for g in range(m.ngeom)
                  if (m.body_weldid[m.geom_bodyid[g]] != 0 or m.body_mocapid[m.geom_bodyid[g]] >= 0)
                  and m.geom_type[g] != _G.mjGEOM_PLANE]
        if not moving:
            return np.zeros(3), 2.0
        p = data.geom_xpos[moving]
        r = m.geom_rbound[moving]
        lo, hi = (p - r[:, None]).min(0), (p + r[:, None]).max(0)
        return 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))


CAMERA_FOV = 60.0  # deg, vertical field of view of the browser's camera
CAMERA_ASPECT = 1.25  # width/height of the canvas assumed when framing (the side panel is fixed)


def default_camera(scene: MjScene, data: mujoco.MjData, model: mujoco.MjModel):
    """(position, look_at) of a camera that sees the whole floor (the room) and every moving
    body, from the scene's ``<visual><global azimuth elevation>`` (elevation at least 30° down).

    The distance fits the floor rectangle in a ``CAMERA_FOV`` × ``CAMERA_ASPECT`` view: its
    half-width across the line of sight over tan(horizontal half-angle), its half-depth along it
    (foreshortened by the elevation) over tan(vertical half-angle), 10 % margin."""
    centre, radius = scene.extent(data)
    az = math.radians(float(model.vis.global_.azimuth))
    el = math.radians(min(-30.0, float(model.vis.global_.elevation)))
    fwd = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    half_v = math.radians(CAMERA_FOV) / 2
    half_h = math.atan(CAMERA_ASPECT * math.tan(half_v))
    if scene.floor is not None:
        lx, ly, fpos = scene.floor
        centre = np.array([fpos[0], fpos[1], centre[2]])
        across = abs(lx / 2 * math.sin(az)) + abs(ly / 2 * math.cos(az))
        along = abs(lx / 2 * math.cos(az)) + abs(ly / 2 * math.sin(az))
        dist = 1.1 * max(across / math.tan(half_h), along * abs(math.sin(el)) / math.tan(half_v))
    else:
        dist = max(radius, 1.5) / math.tan(half_v)
    look = np.array([centre[0], centre[1], 0.4])
    return look - dist * fwd, look


# --------------------------------------------------------------------------------------------
# Session visuals
# --------------------------------------------------------------------------------------------


def _finite_rows(a: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1) if a.size else np.zeros(0, bool)


#: m: an array of a drawn overlay is resent only when some point moved more than this (what a
#: person can see of a room on a screen); the arrays last sent are kept to compare with
SEND_TOLERANCE = 5e-4
#: what :meth:`VisualsLayer.draw` with ``overlays=False`` leaves as it is: the strips, spheres
#: and polylines, which the live viewer redraws at a lower rate than body poses and arrows
OVERLAYS = ("/visuals/strip/", "/visuals/spheres/", "/visuals/lines/")


class VisualsLayer:
    """Draws :class:`~opspace.viewer.live.Visuals` under ``/visuals``; reuses nodes whose
    shape did not change (their arrays are resent only when a point moved by more than
    ``SEND_TOLERANCE``) and removes what is gone."""

    def __init__(self, server, roles: list[BodyRole]):
        self.server, self.roles = server, roles
        self._nodes: dict[str, tuple[tuple, object]] = {}
        self._sent: dict[tuple[str, str], np.ndarray] = {}  # (node, field) -> array last sent
        self.show = {"strips": True, "bubbles": True, "spheres": True, "frames": True,
                     "arrows": True, "lines": True}

    # node bookkeeping -------------------------------------------------------------------
    def _get(self, name: str, sig: tuple, make):
        cur = self._nodes.get(name)
        if cur is not None and cur[0] == sig:
            return cur[1], False
        if cur is not None:
            cur[1].remove()
        h = make()
        self._nodes[name] = (sig, h)
        for key in [k for k in self._sent if k[0] == name]:
            del self._sent[key]
        return h, True

    def _resend(self, name: str, field: str, h, value: np.ndarray) -> None:
        """Set ``h.<field> = value`` (float32) unless it is within ``SEND_TOLERANCE`` of what
        was last sent for it."""
        value = np.asarray(value, np.float32)
        last = self._sent.get((name, field))
        if last is not None and last.shape == value.shape \
                and float(np.max(np.abs(value - last), initial=0.0)) <= SEND_TOLERANCE:
            return
        setattr(h, field, value)
        self._sent[(name, field)] = value

    def clear(self) -> None:
        for _, h in self._nodes.values():
            h.remove()
        self._nodes.clear()
        self._sent.clear()

    def _spheres(self, name, centres, radii, color, opacity, detail: int = 1):
        ok = np.isfinite(radii) & np.all(np.isfinite(centres), axis=1) & (radii > 0)
        centres, radii = centres[ok], radii[ok]
        if len(centres) == 0:
            return None
        v, f = unit_icosphere(detail)
        n = len(centres)
        quats = np.tile([1.0, 0, 0, 0], (n, 1))

        def make():
            return self.server.scene.add_batched_meshes_simple(
                name, v, f, batched_wxyzs=quats, batched_positions=centres,
                batched_scales=radii, batched_colors=color, opacity=opacity, lod="off",
                cast_shadow=False, receive_shadow=False, side="front")

        h, _ = self._get(name, ("spheres", n, tuple(color), opacity), make)
        # (a node just made has these already: viser sends no equal array, _sent learns them)
        self._resend(name, "batched_positions", h, centres)
        self._resend(name, "batched_scales", h, radii)
        return h

    def _segments(self, name, seg, color, thickness):
        seg = seg[np.all(np.isfinite(seg.reshape(len(seg), -1)), axis=1)] if len(seg) else seg
        if len(seg) == 0:
            return None

        def make():
            return self.server.scene.add_line_segments(name, seg, colors=color, thickness=thickness)

        h, _ = self._get(name, ("lines", len(seg), tuple(color), thickness), make)
        self._resend(name, "points", h, seg)
        return h

    # drawing ----------------------------------------------------------------------------
    def draw(self, vis: Visuals, *, overlays: bool = True) -> None:
        """Draw ``vis``; ``overlays=False``: only its frames and arrows, the strips, spheres and
        polylines drawn before stay as they are (:data:`OVERLAYS`)."""
        seen: set[str] = set()

        def keep(h, name):
            if h is not None:
                seen.add(name)

        if not overlays:
            seen.update(n for n in self._nodes if n.startswith(OVERLAYS))
        if self.show["strips"] and overlays:
            for s in vis.strips:
                self._draw_strip(s, keep)
        if self.show["spheres"] and overlays:
            for sp in vis.spheres:
                col = sp.color or lighter(robot_color(self.roles, sp.robot), 0.3)
                name = f"/visuals/spheres/{sp.name}"
                keep(self._spheres(name, np.asarray(sp.centres, float).reshape(-1, 3),
                                   np.asarray(sp.radii, float).reshape(-1), col, sp.opacity), name)
        if self.show["frames"]:
            for fr in vis.frames:
                self._draw_frame(fr, keep)
        if self.show["arrows"]:
            for ar in vis.arrows:
                self._draw_arrows(ar, keep)
        if self.show["lines"] and overlays:
            for pl in vis.lines:
                p = np.asarray(pl.points, float).reshape(-1, 3)
                if len(p) >= 2:
                    name = f"/visuals/lines/{pl.name}"
                    keep(self._segments(name, np.stack([p[:-1], p[1:]], axis=1), pl.color,
                                        pl.thickness), name)
        for name in [n for n in self._nodes if n not in seen]:
            self._nodes.pop(name)[1].remove()

    def _draw_strip(self, s: StripVisual, keep) -> None:
        P = np.asarray(s.points, float)
        if P.ndim == 2:
            P = P[None]
        if P.ndim != 3 or P.shape[-1] != 3 or P.shape[0] == 0:
            return
        K, N = P.shape[:2]
        col = robot_color(self.roles, s.robot)
        base = f"/visuals/strip/{s.name}"
        # control points of every configuration
        name = f"{base}/points"
        keep(self._spheres(name, P.reshape(-1, 3), np.full(K * N, 0.018), darker(col, 0.2), None,
                           detail=0), name)
        # each configuration: its control points joined in order (a ghost of the robot)
        if N >= 2:
            seg = np.stack([P[:, :-1], P[:, 1:]], axis=2).reshape(-1, 2, 3)
            name = f"{base}/configurations"
            keep(self._segments(name, seg, lighter(col, 0.35), 0.006), name)
        # the tunnel's spine: each (spine) control point through consecutive configurations
        if K >= 2:
            S = P if s.spine is None else P[:, list(s.spine)]
            seg = np.stack([S[:-1], S[1:]], axis=2).reshape(-1, 2, 3)
            name = f"{base}/tunnel"
            keep(self._segments(name, seg, darker(col, 0.1), 0.01), name)
        if s.current is not None and 0 <= s.current < K and N >= 2:
            c = P[s.current]
            name = f"{base}/current"
            keep(self._segments(name, np.stack([c[:-1], c[1:]], axis=1), darker(col, 0.45), 0.016),
                 name)
        if s.radii is not None and self.show["bubbles"]:
            R = np.asarray(s.radii, float).reshape(K * N)
            name = f"{base}/bubbles"
            keep(self._spheres(name, P.reshape(-1, 3), R, lighter(col, 0.35), 0.13), name)

    def _draw_frame(self, fr: FrameVisual, keep) -> None:
        name = f"/visuals/frames/{fr.name}"
        target = fr.kind == "target"
        pos = tuple(float(x) for x in np.asarray(fr.position, float).reshape(3))
        wxyz = tuple(float(x) for x in mat_to_wxyz(fr.rotation))

        def make():
            return self.server.scene.add_frame(
                name, axes_length=fr.length * (1.25 if target else 1.0),
                axes_radius=0.004 if target else 0.009,
                origin_radius=0.025 if target else 0.016,
                origin_color=TARGET_COLOR if target else (40, 40, 40))

        h, _ = self._get(name, ("frame", fr.kind, fr.length), make)
        h.position, h.wxyz = pos, wxyz
        keep(h, name)

    def _draw_arrows(self, ar: Arrows, keep) -> None:
        o = np.asarray(ar.origins, float).reshape(-1, 3)
        v = np.asarray(ar.vectors, float).reshape(-1, 3) * float(ar.scale)
        ok = np.all(np.isfinite(o), axis=1) & np.all(np.isfinite(v), axis=1) & (
            np.linalg.norm(v, axis=1) > 1e-4)
        if not ok.any():
            return
        pts = np.stack([o[ok], o[ok] + v[ok]], axis=1)
        col = ar.color or FORCE_COLORS.get(ar.kind, FORCE_COLORS["force"])
        name = f"/visuals/arrows/{ar.name}"

        def make():
            return self.server.scene.add_arrows(name, pts, colors=col, shaft_radius=0.008,
                                                head_radius=0.02, head_length=0.045)

        h, _ = self._get(name, ("arrows", len(pts), tuple(col)), make)
        self._resend(name, "points", h, pts)
        keep(h, name)
