"""A scenario's primitives as one-sided planar faces and vertical cylinders, in the world frame.

The world frame is the scenario's (DESIGN.md): on the ground at the walk's start, y up, z the
initial heading, x right. Every face is a convex polygon in its plane with an outward normal
(the side it is seen from); the renderer culls faces seen from behind. A level or ramp below
the ground is a pit: a hole in the ground whose inner walls face into it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_HORIZONTAL, LABEL_OTHER, LABEL_VERTICAL
from wearaid.sim.config import SimRenderConfig
from wearaid.sim.scenario import (
    TEXTURES,
    Box,
    Level,
    Overhang,
    Pole,
    Ramp,
    Scenario,
    Stairs,
    Wall,
)

_UP = np.array([0.0, 1.0, 0.0])
_POLE_CAP_SIDES = 12


@dataclass(frozen=True)
class Hole:
    """A rectangle cut out of a horizontal face (a pit's footprint), in a yawed frame."""

    pivot_xz: tuple[float, float]
    yaw_rad: float
    x: tuple[float, float]
    z: tuple[float, float]

    def contains(self, x: NDArray[np.float32], z: NDArray[np.float32]) -> NDArray[np.bool_]:
        """Which world points (x, z) lie inside."""
        lx, lz = to_local(self.pivot_xz, self.yaw_rad, x, z)
        return (lx > self.x[0]) & (lx < self.x[1]) & (lz > self.z[0]) & (lz < self.z[1])


@dataclass
class Face:
    """One planar convex polygon.

    Attributes
    ----------
    vertices : (K, 3) float64, world frame, in order around the polygon
    normal : (3,) float64 unit outward normal
    axis_u, axis_v : (3,) float64 unit in-plane axes; texture coordinates are p·axis_u, p·axis_v
    half_planes : (K, 3) float64 rows (a, b, c): a point is inside when a·u + b·v <= c for every
        row, with (u, v) = ((p - vertices[0])·axis_u, (p - vertices[0])·axis_v)
    material : index into TEXTURES
    label : LABEL_* of the surface
    walkable : whether the walker can stand on it
    holes : rectangles cut out of it
    plane_id : id of its plane (set by :func:`build_scene`)
    same_plane_as : the face whose plane this one continues (a painted strip of a tread)
    """

    vertices: NDArray[np.float64]
    normal: NDArray[np.float64]
    axis_u: NDArray[np.float64]
    axis_v: NDArray[np.float64]
    half_planes: NDArray[np.float64]
    material: int
    label: int
    walkable: bool
    holes: list[Hole] = field(default_factory=list)
    plane_id: int = -1
    same_plane_as: Face | None = None

    @property
    def offset(self) -> float:
        """d in the plane equation normal·p = d."""
        return float(self.normal @ self.vertices[0])

    def local_uv(
        self, x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """In-plane coordinates of world points (relative to the first vertex)."""
        o = self.vertices[0]
        u = (x - o[0]) * self.axis_u[0] + (y - o[1]) * self.axis_u[1] + (z - o[2]) * self.axis_u[2]
        v = (x - o[0]) * self.axis_v[0] + (y - o[1]) * self.axis_v[1] + (z - o[2]) * self.axis_v[2]
        return u, v

    def inside(self, u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which in-plane points lie within the polygon (holes not considered)."""
        ok = np.ones(np.shape(u), dtype=bool)
        for a, b, c in self.half_planes:
            ok &= a * u + b * v <= c
        return ok


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder's mantle (its cap is a Face)."""

    centre_xz: tuple[float, float]
    radius_m: float
    y_range: tuple[float, float]
    material: int


@dataclass
class ShadowCaster:
    """A convex block that casts shadows on the scene.

    Attributes
    ----------
    corners : (8, 3) float64, 0-3 bottom and 4-7 top, in order around
    faces : the block's own faces (a convex block never shades itself beyond Lambert's law)
    cylinder : index of its pole's mantle in Scene.cylinders, or -1
    """

    corners: NDArray[np.float64]
    faces: list[Face]
    cylinder: int = -1


@dataclass
class Scene:
    """Everything the renderer casts rays against.

    Attributes
    ----------
    faces : planar faces; face i has plane id i
    cylinders : pole mantles; a hit on cylinder j is stored with id len(faces) + j
    shadow_casters : convex blocks that cast shadows (boxes, walls, overhangs, and poles as their
        bounding boxes)
    """

    faces: list[Face]
    cylinders: list[Cylinder]
    shadow_casters: list[ShadowCaster]

    def surface_height(self, x: float, z: float) -> float:
        """Height of the highest walkable surface at world (x, z) (the ground's when none)."""
        best = -math.inf
        for face in self.faces:
            if not face.walkable or abs(face.normal[1]) < 1e-6:
                continue
            n = face.normal
            y = (face.offset - n[0] * x - n[2] * z) / n[1]
            xs, ys, zs = np.array([x]), np.array([y]), np.array([z])
            u, v = face.local_uv(xs, ys, zs)
            if not face.inside(u, v)[0]:
                continue
            if any(h.contains(xs.astype(np.float32), zs.astype(np.float32))[0] for h in face.holes):
                continue
            best = max(best, float(y))
        return best if math.isfinite(best) else 0.0


def to_local(
    pivot_xz: tuple[float, float], yaw_rad: float, x: NDArray[np.float32], z: NDArray[np.float32]
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """World (x, z) to an object's frame yawed by ``yaw_rad`` (positive right) about a pivot."""
    px, pz = np.float32(pivot_xz[0]), np.float32(pivot_xz[1])
    dx, dz = x - px, z - pz
    c, s = np.float32(math.cos(yaw_rad)), np.float32(math.sin(yaw_rad))
    # the object's +z is (sin, cos) and its +x is (cos, -sin) in the world
    return (px + dx * c - dz * s, pz + dx * s + dz * c)


def _to_world(
    pivot_xz: tuple[float, float], yaw_rad: float, lx: float, lz: float
) -> tuple[float, float]:
    dx, dz = lx - pivot_xz[0], lz - pivot_xz[1]
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (pivot_xz[0] + dx * c + dz * s, pivot_xz[1] - dx * s + dz * c)


def _classify(normal: NDArray[np.float64], config: SimRenderConfig) -> int:
    up = abs(float(normal[1]))
    if up >= math.cos(math.radians(config.horizontal_tolerance_deg)):
        return LABEL_HORIZONTAL
    if up <= math.sin(math.radians(config.vertical_tolerance_deg)):
        return LABEL_VERTICAL
    return LABEL_OTHER


def make_face(
    vertices: NDArray[np.float64],
    toward: NDArray[np.float64],
    material: str,
    config: SimRenderConfig,
    *,
    walkable: bool = False,
) -> Face:
    """A face through ``vertices`` (a planar convex polygon) whose normal points to ``toward``.

    Parameters
    ----------
    vertices : (K, 3) world points, in order around the polygon
    toward : (3,) direction the visible side faces (its sign decides the normal's)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    normal = np.cross(vertices[1] - vertices[0], vertices[2] - vertices[0])
    k = 3
    while np.linalg.norm(normal) < 1e-12 and k < len(vertices):
        normal = np.cross(vertices[1] - vertices[0], vertices[k] - vertices[0])
        k += 1
    normal = normal / np.linalg.norm(normal)
    if normal @ toward < 0:
        normal = -normal
    if abs(normal[1]) > 0.999:
        axis_u, axis_v = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    else:
        axis_v = _UP - normal * normal[1]
        axis_v /= np.linalg.norm(axis_v)
        axis_u = np.cross(axis_v, normal)
    rel = vertices - vertices[0]
    uv = np.stack([rel @ axis_u, rel @ axis_v], axis=1)
    centre = uv.mean(axis=0)
    rows = []
    for i in range(len(uv)):
        p, q = uv[i], uv[(i + 1) % len(uv)]
        edge = q - p
        outward = np.array([edge[1], -edge[0]])
        if outward @ (centre - p) > 0:
            outward = -outward
        norm = np.linalg.norm(outward)
        if norm < 1e-12:
            continue
        outward /= norm
        rows.append((outward[0], outward[1], float(outward @ p)))
    return Face(
        vertices=vertices,
        normal=normal,
        axis_u=axis_u,
        axis_v=axis_v,
        half_planes=np.array(rows, dtype=np.float64),
        material=TEXTURES.index(material),
        label=_classify(normal, config),
        walkable=walkable,
    )


def _block_faces(
    corners: NDArray[np.float64], material: str, config: SimRenderConfig, *, bottom: bool
) -> list[Face]:
    """The faces of a convex hexahedron given as (8, 3) corners: 0-3 bottom, 4-7 top, in order."""
    centre = corners.mean(axis=0)
    quads = [(4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    if bottom:
        quads.append((0, 1, 2, 3))
    faces = []
    for quad in quads:
        verts = corners[list(quad)]
        faces.append(make_face(verts, verts.mean(axis=0) - centre, material, config))
    return faces


def _yawed_corners(
    pivot_xz: tuple[float, float],
    yaw_rad: float,
    x: tuple[float, float],
    z: tuple[float, float],
    *,
    y: tuple[float, float],
) -> NDArray[np.float64]:
    ring = [(x[0], z[0]), (x[1], z[0]), (x[1], z[1]), (x[0], z[1])]
    world = [_to_world(pivot_xz, yaw_rad, lx, lz) for lx, lz in ring]
    return np.array([(wx, y[0], wz) for wx, wz in world] + [(wx, y[1], wz) for wx, wz in world])


def _rect(
    pivot_xz: tuple[float, float],
    yaw_rad: float,
    x: tuple[float, float],
    *,
    z: tuple[float, float],
    y_near: float,
    y_far: float | None = None,
) -> NDArray[np.float64]:
    """A horizontal (or, with y_far, sloped along z) rectangle's four corners."""
    far = y_near if y_far is None else y_far
    ring = [(x[0], z[0], y_near), (x[1], z[0], y_near), (x[1], z[1], far), (x[0], z[1], far)]
    out = []
    for lx, lz, y in ring:
        wx, wz = _to_world(pivot_xz, yaw_rad, lx, lz)
        out.append((wx, y, wz))
    return np.array(out)


def _vertical(
    pivot_xz: tuple[float, float],
    yaw_rad: float,
    a: tuple[float, float],
    b: tuple[float, float],
    *,
    y_a: tuple[float, float],
    y_b: tuple[float, float] | None = None,
) -> NDArray[np.float64]:
    """A vertical polygon over the local segment a -> b, spanning heights y_a at a, y_b at b."""
    yb = y_a if y_b is None else y_b
    wa, wb = _to_world(pivot_xz, yaw_rad, *a), _to_world(pivot_xz, yaw_rad, *b)
    pts = [
        (wa[0], y_a[0], wa[1]),
        (wb[0], yb[0], wb[1]),
        (wb[0], yb[1], wb[1]),
        (wa[0], y_a[1], wa[1]),
    ]
    # drop a repeated corner (a triangle's zero-height side)
    out: list[tuple[float, float, float]] = []
    for p in pts:
        if not out or math.dist(out[-1], p) > 1e-9:
            out.append(p)
    if len(out) > 3 and math.dist(out[0], out[-1]) < 1e-9:
        out.pop()
    return np.array(out)


def _direction(
    pivot_xz: tuple[float, float], yaw_rad: float, dx: float, dz: float
) -> NDArray[np.float64]:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([dx * c + dz * s, 0.0, -dx * s + dz * c])


class _Builder:
    def __init__(self, scenario: Scenario, config: SimRenderConfig) -> None:
        self.config = config
        self.ground_y = scenario.ground.height_m
        self.faces: list[Face] = []
        self.cylinders: list[Cylinder] = []
        self.casters: list[ShadowCaster] = []
        self.ground_holes: list[Hole] = []
        far = config.far_m
        g = self.ground_y
        self.ground = make_face(
            np.array([(-far, g, -far), (far, g, -far), (far, g, far), (-far, g, far)]),
            _UP,
            scenario.ground.texture,
            config,
            walkable=True,
        )
        self.ground.holes = self.ground_holes

    def add(
        self,
        verts: NDArray[np.float64],
        toward: NDArray[np.float64],
        material: str,
        *,
        walkable: bool = False,
        same_plane_as: Face | None = None,
    ) -> Face:
        face = make_face(verts, toward, material, self.config, walkable=walkable)
        face.same_plane_as = same_plane_as
        self.faces.append(face)
        return face

    def strip(
        self,
        pivot: tuple[float, float],
        yaw: float,
        x: tuple[float, float],
        z: tuple[float, float],
        *,
        y: float,
        material: str,
        paint: tuple[float, float] | None,
        plane_of: Face | None = None,
    ) -> None:
        """A walkable horizontal rectangle, with a painted band ``paint`` = (z0, z1) inside it.

        ``plane_of``: a face this rectangle is coplanar with (a patch flush with the ground).
        """
        if paint is None:
            self.add(
                _rect(pivot, yaw, x, z=z, y_near=y),
                _UP,
                material,
                walkable=True,
                same_plane_as=plane_of,
            )
            return
        cuts = sorted({z[0], z[1], *paint})
        base: Face | None = plane_of
        for za, zb in itertools.pairwise(cuts):
            if zb - za < 1e-9:
                continue
            painted = paint[0] <= za and zb <= paint[1]
            face = self.add(
                _rect(pivot, yaw, x, z=(za, zb), y_near=y),
                _UP,
                "paint" if painted else material,
                walkable=True,
                same_plane_as=base,
            )
            base = base or face

    def level(self, obj: Level) -> None:
        pivot = ((obj.x[0] + obj.x[1]) / 2.0, obj.z[0])
        yaw = math.radians(obj.yaw_deg)
        side = obj.side_texture or obj.texture
        g, h = self.ground_y, obj.height_m
        w = obj.edge_paint_m
        raised = h > g
        top_paint = (obj.z[0], obj.z[0] + w) if w > 0 and raised else None
        flush = abs(h - g) < 1e-9
        self.strip(
            pivot,
            yaw,
            obj.x,
            obj.z,
            y=h,
            material=obj.texture,
            paint=top_paint,
            plane_of=self.ground if flush else None,
        )
        self._sides(pivot, yaw, obj.x, obj.z, y_near_far=(h, h), material=side)
        if not raised:
            # a pit, or a patch of other material flush with the ground (no coplanar overlap)
            self.ground_holes.append(Hole(pivot, yaw, obj.x, obj.z))
            if w > 0:
                self._ground_band(pivot, yaw, obj.x, (obj.z[0] - w, obj.z[0]))

    def _ground_band(
        self,
        pivot: tuple[float, float],
        yaw: float,
        x: tuple[float, float],
        z: tuple[float, float],
    ) -> None:
        """A painted band on the ground (cut out of it), e.g. before a curb down."""
        self.ground_holes.append(Hole(pivot, yaw, x, z))
        self.add(
            _rect(pivot, yaw, x, z=z, y_near=self.ground_y),
            _UP,
            "paint",
            walkable=True,
            same_plane_as=self.ground,
        )

    def ramp(self, obj: Ramp) -> None:
        pivot = ((obj.x[0] + obj.x[1]) / 2.0, obj.z[0])
        yaw = math.radians(obj.yaw_deg)
        g = self.ground_y if obj.base_m is None else obj.base_m
        top = g + obj.rise_m
        self.add(
            _rect(pivot, yaw, obj.x, z=obj.z, y_near=g, y_far=top), _UP, obj.texture, walkable=True
        )
        self._sides(pivot, yaw, obj.x, obj.z, y_near_far=(g, top), material=obj.texture)
        if top < self.ground_y - 1e-9:
            self.ground_holes.append(Hole(pivot, yaw, obj.x, obj.z))

    def _sides(
        self,
        pivot: tuple[float, float],
        yaw: float,
        x: tuple[float, float],
        z: tuple[float, float],
        *,
        y_near_far: tuple[float, float],
        material: str,
    ) -> None:
        """Side faces between a (possibly sloped) surface and the ground, facing open space."""
        g = self.ground_y
        yn, yf = y_near_far
        # (segment a -> b, outward direction in the local frame when the block is raised)
        sides = [
            ((x[0], z[0]), (x[1], z[0]), (0.0, -1.0), yn, yn),
            ((x[1], z[1]), (x[0], z[1]), (0.0, 1.0), yf, yf),
            ((x[0], z[1]), (x[0], z[0]), (-1.0, 0.0), yf, yn),
            ((x[1], z[0]), (x[1], z[1]), (1.0, 0.0), yn, yf),
        ]
        for a, b, out, ya, yb in sides:
            if abs(ya - g) < 1e-9 and abs(yb - g) < 1e-9:
                continue
            verts = _vertical(
                pivot, yaw, a, b, y_a=(min(g, ya), max(g, ya)), y_b=(min(g, yb), max(g, yb))
            )
            if len(verts) < 3:
                continue
            raised = (ya + yb) / 2.0 > g
            d = _direction(pivot, yaw, *out)
            self.add(verts, d if raised else -d, material)

    def stairs(self, obj: Stairs) -> None:
        pivot = ((obj.x[0] + obj.x[1]) / 2.0, obj.z_start)
        yaw = math.radians(obj.yaw_deg)
        base = self.ground_y if obj.base_m is None else obj.base_m
        sign = 1.0 if obj.direction == "up" else -1.0
        side = obj.side_texture or obj.texture
        x0, x1 = obj.x
        n, t = obj.steps, obj.tread_m
        end = obj.z_start + (n - 1) * t + obj.landing_m + (t if obj.landing_m <= 0 else 0.0)
        for k in range(1, n + 1):
            z_edge = obj.z_start + (k - 1) * t
            z_next = end if k == n else z_edge + t
            y_low, y_high = base + sign * (k - 1) * obj.riser_m, base + sign * k * obj.riser_m
            y_tread = y_high
            nose = obj.nosing_m
            paint: tuple[float, float] | None = None
            if nose > 0 and sign > 0:
                paint = (z_edge, z_edge + nose)  # going up, the edge is the tread's front
            elif nose > 0 and k < n:
                paint = (z_next - nose, z_next)  # going down, it is where the tread drops
            self.strip(
                pivot, yaw, obj.x, (z_edge, z_next), y=y_tread, material=obj.texture, paint=paint
            )
            riser = _vertical(
                pivot, yaw, (x0, z_edge), (x1, z_edge), y_a=(min(y_low, y_high), max(y_low, y_high))
            )
            self.add(riser, _direction(pivot, yaw, 0.0, -sign), side)
            # side columns: from the ground (up) or from the tread up to the ground (down)
            span = (base, y_tread) if sign > 0 else (y_tread, base)
            for xs, out in ((x0, -1.0), (x1, 1.0)):
                verts = _vertical(pivot, yaw, (xs, z_edge), (xs, z_next), y_a=span)
                d = _direction(pivot, yaw, out, 0.0)
                self.add(verts, d if sign > 0 else -d, side)
        top = base + sign * n * obj.riser_m
        back = _vertical(pivot, yaw, (x1, end), (x0, end), y_a=(min(base, top), max(base, top)))
        d = _direction(pivot, yaw, 0.0, 1.0)
        self.add(back, d if sign > 0 else -d, side)
        if sign < 0:
            self.ground_holes.append(Hole(pivot, yaw, obj.x, (obj.z_start, end)))
            if obj.nosing_m > 0:
                self._ground_band(pivot, yaw, obj.x, (obj.z_start - obj.nosing_m, obj.z_start))

    def box(self, obj: Box | Overhang) -> None:
        cx, cz = (obj.min[0] + obj.max[0]) / 2.0, (obj.min[2] + obj.max[2]) / 2.0
        corners = _yawed_corners(
            (cx, cz),
            math.radians(obj.yaw_deg),
            (obj.min[0], obj.max[0]),
            (obj.min[2], obj.max[2]),
            y=(obj.min[1], obj.max[1]),
        )
        bottom = isinstance(obj, Overhang) or obj.min[1] > self.ground_y + 1e-6
        faces = _block_faces(corners, obj.texture, self.config, bottom=bottom)
        self.faces.extend(faces)
        self.casters.append(ShadowCaster(corners, faces))

    def wall(self, obj: Wall) -> None:
        (ax, az), (bx, bz) = obj.start, obj.to
        length = math.hypot(bx - ax, bz - az)
        ux, uz = (bx - ax) / length, (bz - az) / length
        # thickness to the left of start -> to, seen from above (x right, z forward)
        lx, lz = -uz * obj.thickness_m, ux * obj.thickness_m
        base = self.ground_y if obj.base_m is None else obj.base_m
        ring = [(ax, az), (bx, bz), (bx + lx, bz + lz), (ax + lx, az + lz)]
        corners = np.array(
            [(x, base, z) for x, z in ring] + [(x, base + obj.height_m, z) for x, z in ring]
        )
        faces = _block_faces(corners, obj.texture, self.config, bottom=False)
        self.faces.extend(faces)
        self.casters.append(ShadowCaster(corners, faces))

    def pole(self, obj: Pole) -> None:
        base = self.ground_y if obj.base_m is None else obj.base_m
        top = base + obj.height_m
        self.cylinders.append(
            Cylinder(obj.at, obj.radius_m, (base, top), TEXTURES.index(obj.texture))
        )
        angles = np.linspace(0.0, 2 * math.pi, _POLE_CAP_SIDES, endpoint=False)
        cap = np.stack(
            [
                obj.at[0] + obj.radius_m * np.cos(angles),
                np.full_like(angles, top),
                obj.at[1] + obj.radius_m * np.sin(angles),
            ],
            axis=1,
        )
        cap_face = self.add(cap, _UP, obj.texture)
        r = obj.radius_m
        corners = _yawed_corners(
            obj.at,
            0.0,
            (obj.at[0] - r, obj.at[0] + r),
            (obj.at[1] - r, obj.at[1] + r),
            y=(base, top),
        )
        self.casters.append(ShadowCaster(corners, [cap_face], len(self.cylinders) - 1))


def build_scene(scenario: Scenario, config: SimRenderConfig) -> Scene:
    """The faces, cylinders and shadow casters of a scenario."""
    b = _Builder(scenario, config)
    for obj in scenario.objects:
        if isinstance(obj, Level):
            b.level(obj)
        elif isinstance(obj, Ramp):
            b.ramp(obj)
        elif isinstance(obj, Stairs):
            b.stairs(obj)
        elif isinstance(obj, Box | Overhang):
            b.box(obj)
        elif isinstance(obj, Wall):
            b.wall(obj)
        elif isinstance(obj, Pole):
            b.pole(obj)
    faces = [b.ground, *b.faces]
    for i, face in enumerate(faces):
        face.plane_id = i
    for face in faces:
        if face.same_plane_as is not None:
            face.plane_id = face.same_plane_as.plane_id
    return Scene(faces=faces, cylinders=b.cylinders, shadow_casters=b.casters)
