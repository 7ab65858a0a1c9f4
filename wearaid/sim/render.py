"""Ray casting of a scenario into a rectified stereo pair with per-pixel ground truth.

Both cameras are the ideal pinhole rig of :meth:`StereoCalibration.ideal` (its K exactly), the
right one ``sim.rig.baseline_m`` along the left camera's +x. Rays are cast for every pixel at
once with numpy; the loop is over faces, each limited to the image rectangle its polygon
projects into (and skipped when seen from behind), which is what keeps a frame within a few
tens of milliseconds.

Shading is Lambertian under a sun and an ambient sky, with soft shadows of out-of-view tree
crowns and buildings and hard shadows of the scene's own blocks, textures sampled by pixel
footprint from mip pyramids, vignetting, a darker right camera and independent sensor noise.
Off by default, a real rig's imperfections: a right camera turned from the calibration
(``sim.noise.right_misalignment_deg``) or exposing late (``right_delay_ms``), and motion blur
(``exposure_ms``), each made by resampling the rendered image (through the turn's homography,
or along each pixel's image motion), as the band-limited image of a real camera would be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.capture.base import LABEL_NONE
from wearaid.depth.alignment import camera_turn
from wearaid.depth.calibration import StereoCalibration
from wearaid.sim.config import SimConfig
from wearaid.sim.geometry import Face, Scene
from wearaid.sim.scenario import BuildingShade, CanopyShade, Scenario
from wearaid.sim.textures import (
    leaves_pyramid,
    macro_tile,
    sample_bilinear,
    texture_atlas,
)
from wearaid.sim.walker import camera_pose, scene_of, up_in_camera

#: Depth at which motion blur takes a pixel that sees no surface (the sky).
_SKY_DEPTH_M = 1000.0
#: Most samples along a pixel's motion-blur path.
_MAX_BLUR_SAMPLES = 24
#: Texel of the leaf-occlusion pattern of tree crowns.
_LEAF_TEXEL_M = 0.04
#: Softness of a tree crown's rim relative to its radius.
_CROWN_RIM_FRACTION = 0.15
#: Surfaces seen this close to edge-on are sampled as if at this cosine (limits blur).
_MIN_COS_INCIDENCE = 0.05
#: Auto-exposure keeps this percentile of the left image below sim.light.highlight_grey.
_HIGHLIGHT_PERCENTILE = 99.0
#: Offset along a shadow ray that keeps a surface from shadowing itself.
_SHADOW_EPS_M = 1e-3
#: The scene's grey through a hand over the lens (``sim.noise.covered_s``; the
#: auto-exposure raises it).
_COVERED_GREY = 2.0


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered stereo pair with its ground truth.

    Attributes
    ----------
    left, right : (H, W) uint8 rectified grey images
    depth : (H, W) float32 metres along the left camera's optical axis, NaN where nothing is hit
    labels : (H, W) uint8 LABEL_* (1 horizontal, 2 vertical, 3 other, 0 sky)
    planes : (H, W) int32 id of the planar face hit, -1 for sky and curved surfaces
    world_from_camera : (4, 4) float64 pose of the left camera in the scenario's world
    up_true : (3,) float64 gravity-up unit vector in the camera frame
    up_imu : (3,) float64 the same as an IMU reports it (tilted by sim.noise.imu_sigma_deg)
    t_s : the walk time rendered
    """

    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    depth: NDArray[np.float32]
    labels: NDArray[np.uint8]
    planes: NDArray[np.int32]
    world_from_camera: NDArray[np.float64]
    up_true: NDArray[np.float64]
    up_imu: NDArray[np.float64]
    t_s: float


def rig_calibration(sim: SimConfig) -> StereoCalibration:
    """The simulated rig's ideal, rectified calibration."""
    rig = sim.rig
    return StereoCalibration.ideal(rig.width_px, rig.height_px, rig.hfov_deg, rig.baseline_m)


@dataclass
class _Hits:
    depth: NDArray[np.float32]  # (H, W), inf where nothing was hit
    hit: NDArray[np.int32]  # (H, W), face index, len(faces) + cylinder index, or -1


def _clip_near(points_cam: NDArray[np.float64], near: float) -> NDArray[np.float64]:
    """Sutherland-Hodgman clip of a polygon (K, 3) against the plane z = near."""
    out = []
    n = len(points_cam)
    for i in range(n):
        p, q = points_cam[i], points_cam[(i + 1) % n]
        p_in, q_in = p[2] >= near, q[2] >= near
        if p_in:
            out.append(p)
        if p_in != q_in:
            s = (near - p[2]) / (q[2] - p[2])
            out.append(p + s * (q - p))
    return np.array(out) if out else np.empty((0, 3))


class Renderer:
    """Renders one scenario with one configuration (geometry and rays prepared once)."""

    def __init__(self, scenario: Scenario, sim: SimConfig) -> None:
        self.scenario = scenario
        self.sim = sim
        self.scene: Scene = scene_of(scenario, sim)
        self.calibration = rig_calibration(sim)
        K = self.calibration.K1
        self.f = float(K[0, 0])
        self.cx, self.cy = float(K[0, 2]), float(K[1, 2])
        w, h = sim.rig.width_px, sim.rig.height_px
        self.size = (h, w)
        self.ray_x = ((np.arange(w) - self.cx) / self.f).astype(np.float32)
        self.ray_y = ((np.arange(h) - self.cy) / self.f).astype(np.float32)
        self.ray_len = np.sqrt(self.ray_x[None, :] ** 2 + self.ray_y[:, None] ** 2 + 1.0).astype(
            np.float32
        )
        faces = self.scene.faces
        n_f, n_c = len(faces), len(self.scene.cylinders)
        self.normal = np.zeros((n_f + n_c, 3), np.float32)
        self.axis_u = np.zeros((n_f + n_c, 3), np.float32)
        self.axis_v = np.zeros((n_f + n_c, 3), np.float32)
        self.material = np.zeros(n_f + n_c, np.int32)
        self.label = np.zeros(n_f + n_c, np.uint8)
        self.plane = np.full(n_f + n_c, -1, np.int32)
        for i, face in enumerate(faces):
            self.normal[i], self.axis_u[i], self.axis_v[i] = face.normal, face.axis_u, face.axis_v
            self.material[i], self.label[i] = face.material, face.label
            self.plane[i] = face.plane_id
        for j, cyl in enumerate(self.scene.cylinders):
            self.material[n_f + j] = cyl.material
            self.label[n_f + j] = 2  # LABEL_VERTICAL: a pole's mantle is plumb
        self.lowest_y = min(float(f.vertices[:, 1].min()) for f in faces if f.walkable)
        light = sim.light
        lighting = scenario.lighting
        elev = math.radians(
            lighting.sun_elevation_deg
            if lighting.sun_elevation_deg is not None
            else light.sun_elevation_deg
        )
        azim = math.radians(
            lighting.sun_azimuth_deg
            if lighting.sun_azimuth_deg is not None
            else light.sun_azimuth_deg
        )
        self.sun = np.array(
            [math.cos(elev) * math.sin(azim), math.sin(elev), math.cos(elev) * math.cos(azim)]
        )
        self.ambient = lighting.ambient if lighting.ambient is not None else light.ambient
        self.tan_penumbra = math.tan(math.radians(light.penumbra_deg))
        self.sun_samples = _sun_disc(
            self.sun, math.radians(light.penumbra_deg), sim.render.shadow_samples
        )
        self.components = np.ascontiguousarray(
            np.vstack(
                [
                    self.normal.T,
                    self.axis_u.T,
                    self.axis_v.T,
                    np.maximum(self.normal @ self.sun.astype(np.float32), 0.0)[None, :],
                ]
            ),
            dtype=np.float32,
        )
        # per shadow-casting block: corners, face planes, and how far the penumbra reaches
        face_index = {id(face): i for i, face in enumerate(faces)}
        self.casters = []
        for caster in self.scene.shadow_casters:
            corners = caster.corners
            reach = (float(corners[:, 1].max()) - self.lowest_y) / max(self.sun[1], 1e-3)
            own = [face_index[id(f)] for f in caster.faces]
            if caster.cylinder >= 0:
                own.append(n_f + caster.cylinder)
            self.casters.append(
                (
                    corners,
                    _box_planes(corners),
                    1.5 * self.tan_penumbra * reach,
                    np.array(own, np.int32),
                )
            )
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        self.pixel_grid = (xx, yy)
        r2 = ((xx - self.cx) ** 2 + (yy - self.cy) ** 2) / (self.cx**2 + self.cy**2)
        self.vignette = (1.0 - sim.noise.vignetting * r2).astype(np.float32)
        pitch, yaw, roll = sim.noise.right_misalignment_deg
        #: the turned right camera's pixel -> the aligned one's (K turn K^-1), None if aligned
        self.right_warp = (None if not any(sim.noise.right_misalignment_deg) else
                           K @ camera_turn(pitch, roll, yaw) @ np.linalg.inv(K))

    # -- geometry -------------------------------------------------------------------------

    def _window(
        self,
        points_world: NDArray[np.float64],
        origin: NDArray[np.float64],
        rot: NDArray[np.float64],
        *,
        polygon: bool,
    ) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (r0, r1, c0, c1) that the points (a polygon, or a cloud) cover."""
        near = self.sim.render.near_m
        cam = (points_world - origin) @ rot
        if polygon:
            cam = _clip_near(cam, near)
        elif np.any(cam[:, 2] < near):
            h, w = self.size
            return (0, h, 0, w) if np.any(cam[:, 2] >= near) else None
        if len(cam) == 0:
            return None
        u = self.f * cam[:, 0] / cam[:, 2] + self.cx
        v = self.f * cam[:, 1] / cam[:, 2] + self.cy
        h, w = self.size
        c0, c1 = max(0, math.floor(u.min())), min(w, math.ceil(u.max()) + 1)
        r0, r1 = max(0, math.floor(v.min())), min(h, math.ceil(v.max()) + 1)
        if c0 >= c1 or r0 >= r1:
            return None
        return r0, r1, c0, c1

    def _directions(
        self, rot: NDArray[np.float64]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
        """World directions of the pixel rays (camera-frame z = 1, so t is depth)."""
        r = rot.astype(np.float32)
        rx, ry = self.ray_x[None, :], self.ray_y[:, None]
        return (
            r[0, 0] * rx + r[0, 1] * ry + r[0, 2],
            r[1, 0] * rx + r[1, 1] * ry + r[1, 2],
            r[2, 0] * rx + r[2, 1] * ry + r[2, 2],
        )

    def _cast_face(
        self,
        i: int,
        face: Face,
        *,
        origin: NDArray[np.float64],
        rot: NDArray[np.float64],
        dirs: tuple[NDArray[np.float32], ...],
        hits: _Hits,
    ) -> None:
        o = face.vertices[0]
        rel = origin - o
        if float(face.normal @ rel) <= 0.0:
            return  # seen from behind
        win = self._window(face.vertices, origin, rot, polygon=True)
        if win is None:
            return
        r0, r1, c0, c1 = win
        dx, dy, dz = (d[r0:r1, c0:c1] for d in dirs)
        n, a, b = face.normal, face.axis_u, face.axis_v
        # rays parallel to the plane give inf or nan, which every comparison below rejects
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32(-(n @ rel)) / (n[0] * dx + n[1] * dy + n[2] * dz)
            u = np.float32(a @ rel) + t * (a[0] * dx + a[1] * dy + a[2] * dz)
            v = np.float32(b @ rel) + t * (b[0] * dx + b[1] * dy + b[2] * dz)
            depth_w = hits.depth[r0:r1, c0:c1]
            mask = (t > self.sim.render.near_m) & (t < depth_w)
            for ha, hb, hc in face.half_planes:
                mask &= np.float32(ha) * u + np.float32(hb) * v <= np.float32(hc)
            if face.holes and mask.any():
                x = np.float32(origin[0]) + t * dx
                z = np.float32(origin[2]) + t * dz
                for hole in face.holes:
                    mask &= ~hole.contains(x, z)
        depth_w[mask] = t[mask]
        hits.hit[r0:r1, c0:c1][mask] = i

    def _cast_cylinders(
        self,
        origin: NDArray[np.float64],
        rot: NDArray[np.float64],
        dirs: tuple[NDArray[np.float32], ...],
        hits: _Hits,
    ) -> None:
        base = len(self.scene.faces)
        for j, cyl in enumerate(self.scene.cylinders):
            ox, oz = origin[0] - cyl.centre_xz[0], origin[2] - cyl.centre_xz[1]
            c = ox * ox + oz * oz - cyl.radius_m**2
            if c <= 0:
                continue  # the camera is inside the pole
            r = cyl.radius_m
            box = np.array(
                [
                    (cyl.centre_xz[0] + sx * r, y, cyl.centre_xz[1] + sz * r)
                    for sx in (-1, 1)
                    for sz in (-1, 1)
                    for y in cyl.y_range
                ]
            )
            win = self._window(box, origin, rot, polygon=False)
            if win is None:
                continue
            r0, r1, c0, c1 = win
            dx, dy, dz = (d[r0:r1, c0:c1] for d in dirs)
            qa = dx * dx + dz * dz
            qb = np.float32(2.0 * ox) * dx + np.float32(2.0 * oz) * dz
            disc = qb * qb - np.float32(4.0 * c) * qa
            ok = disc > 0
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (-qb - np.sqrt(np.where(ok, disc, 0.0))) / (2.0 * qa)
            y = np.float32(origin[1]) + t * dy
            depth_w = hits.depth[r0:r1, c0:c1]
            ok &= (t > self.sim.render.near_m) & (t < depth_w)
            ok &= (y >= cyl.y_range[0]) & (y <= cyl.y_range[1])
            depth_w[ok] = t[ok]
            hits.hit[r0:r1, c0:c1][ok] = base + j

    def cast(
        self, origin: NDArray[np.float64], rot: NDArray[np.float64]
    ) -> tuple[_Hits, tuple[NDArray[np.float32], ...]]:
        """Depth and hit id of every pixel of a camera at ``origin`` with rotation ``rot``."""
        h, w = self.size
        hits = _Hits(np.full((h, w), np.inf, np.float32), np.full((h, w), -1, np.int32))
        dirs = self._directions(rot)
        for i, face in enumerate(self.scene.faces):
            self._cast_face(i, face, origin=origin, rot=rot, dirs=dirs, hits=hits)
        self._cast_cylinders(origin, rot, dirs, hits)
        return hits, dirs

    # -- shading --------------------------------------------------------------------------

    def _shade_factor(
        self,
        px: NDArray[np.float32],
        py: NDArray[np.float32],
        pz: NDArray[np.float32],
        seed: int,
    ) -> NDArray[np.float32]:
        """Fraction of sunlight reaching each point past the out-of-view casters, (N,)."""
        lit = np.ones(px.shape, np.float32)
        sx, sy, sz = (float(c) for c in self.sun)
        for shade in self.scenario.shadows:
            if isinstance(shade, CanopyShade):
                s = (np.float32(shade.height_m) - py) / np.float32(sy)
                s = s.astype(np.float32, copy=False)  # (numpy's stubs widen it)
                qx, qz = px + s * np.float32(sx), pz + s * np.float32(sz)
                dist = np.hypot(qx - shade.at[0], qz - shade.at[1])
                rim = _CROWN_RIM_FRACTION * shade.radius_m
                crown = np.clip((shade.radius_m - dist) / rim, 0.0, 1.0) * (s > 0)
                sel = np.flatnonzero(crown > 0)
                if sel.size == 0:
                    continue
                # the penumbra is nearly the same over the crown's shadow: one pyramid level
                blur = float(np.mean(s[sel])) * self.tan_penumbra
                pyramid = leaves_pyramid(seed)
                level = int(
                    np.clip(round(math.log2(max(blur, 1e-3) / _LEAF_TEXEL_M)), 0, len(pyramid) - 1)
                )
                scale = np.float32(1.0 / (_LEAF_TEXEL_M * 2.0**level))
                leaves = sample_bilinear(pyramid[level], qx[sel] * scale, qz[sel] * scale)
                lit[sel] *= 1.0 - np.float32(shade.density) * crown[sel] * leaves
            elif isinstance(shade, BuildingShade):
                (ax, az), (bx, bz) = shade.start, shade.to
                length = math.hypot(bx - ax, bz - az)
                ux, uz = (bx - ax) / length, (bz - az) / length
                mx, mz = -uz, ux
                denom = mx * sx + mz * sz
                if abs(denom) < 1e-9:
                    continue
                s = (np.float32(mx) * (ax - px) + np.float32(mz) * (az - pz)) / np.float32(denom)
                qx, qy, qz = px + s * sx, py + s * sy, pz + s * sz
                along = (qx - ax) * ux + (qz - az) * uz
                width = np.maximum(s * np.float32(self.tan_penumbra), 0.01)
                cover = np.clip(0.5 + (shade.height_m - qy) / width, 0.0, 1.0)
                inside = np.clip(0.5 + np.minimum(along, length - along) / width, 0.0, 1.0)
                lit *= 1.0 - cover * inside * (s > 0)
        return lit

    def _object_shadows(
        self,
        idx: NDArray[np.intp],
        *,
        hits_fid: NDArray[np.int32],
        px: NDArray[np.float32],
        py: NDArray[np.float32],
        pz: NDArray[np.float32],
        origin: NDArray[np.float64],
        rot: NDArray[np.float64],
        lit: NDArray[np.float32],
    ) -> None:
        """Darken points whose rays to the sun's disc pass through one of the scene's blocks.

        Each block is tested along ``len(self.sun_samples)`` directions spread over the
        penumbra cone, so its shadow has a soft edge that widens with distance.
        """
        w = self.size[1]
        rows, cols = idx // w, idx % w
        weight = np.float32(1.0 / len(self.sun_samples))
        hit_ids = hits_fid
        for corners, planes, margin, own in self.casters:
            volume = [corners]
            for sun in self.sun_samples:
                drop = (corners[:, 1] - self.lowest_y) / sun[1]
                volume.append(corners - drop[:, None] * sun[None, :])
            win = self._window(np.vstack(volume), origin, rot, polygon=False)
            if win is None:
                continue
            r0, r1, c0, c1 = win
            sel = np.flatnonzero(
                (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1) & ~np.isin(hit_ids, own)
            )
            if sel.size == 0:
                continue
            # first the central ray against the block grown by the penumbra's reach: points it
            # misses are fully lit, and only the rest are tested against the whole disc
            near = _ray_hits_block(px[sel], py[sel], pz[sel], self.sun, planes, grow_m=margin)
            sel = sel[near]
            if sel.size == 0:
                continue
            x, y, z = px[sel], py[sel], pz[sel]
            blocked = np.zeros(sel.shape, np.float32)
            for sun in self.sun_samples:
                blocked += weight * _ray_hits_block(x, y, z, sun, planes, grow_m=0.0)
            lit[sel] *= 1.0 - blocked

    def shade(
        self,
        hits: _Hits,
        dirs: tuple[NDArray[np.float32], ...],
        origin: NDArray[np.float64],
        rot: NDArray[np.float64],
        seed: int,
    ) -> NDArray[np.float32]:
        """Radiance (grey levels, before vignetting and noise) of every pixel, (H, W) float32."""
        sim = self.sim
        h, w = self.size
        image = np.empty((h, w), np.float32)
        dx, dy, dz = (d.reshape(-1) for d in dirs)
        flat_hit = hits.hit.reshape(-1)
        idx = np.flatnonzero(flat_hit >= 0)
        sky = np.flatnonzero(flat_hit < 0)
        # the sky: brighter toward the horizon
        elev = np.clip(dy[sky] / (self.ray_len.reshape(-1)[sky]), 0.0, 1.0)
        light = sim.light
        image.reshape(-1)[sky] = light.sky_horizon + (light.sky_zenith - light.sky_horizon) * (
            np.sqrt(elev)
        )
        if idx.size == 0:
            return image
        fid = flat_hit[idx]
        t = hits.depth.reshape(-1)[idx]
        ddx, ddy, ddz = dx[idx], dy[idx], dz[idx]
        px = np.float32(origin[0]) + t * ddx
        py = np.float32(origin[1]) + t * ddy
        pz = np.float32(origin[2]) + t * ddz
        comp = self.components  # per-face normal and texture axes, one contiguous row each
        nx, ny, nz = comp[0][fid], comp[1][fid], comp[2][fid]
        tex_u = px * comp[3][fid] + py * comp[4][fid] + pz * comp[5][fid]
        tex_v = px * comp[6][fid] + py * comp[7][fid] + pz * comp[8][fid]
        diffuse = comp[9][fid]
        n_faces = len(self.scene.faces)
        on_cyl = np.flatnonzero(fid >= n_faces)
        for j, cyl in enumerate(self.scene.cylinders):
            sel = on_cyl[fid[on_cyl] == n_faces + j]
            if sel.size == 0:
                continue
            rx = (px[sel] - cyl.centre_xz[0]) / cyl.radius_m
            rz = (pz[sel] - cyl.centre_xz[1]) / cyl.radius_m
            nx[sel], ny[sel], nz[sel] = rx, 0.0, rz
            tex_u[sel] = np.arctan2(rx, rz) * np.float32(cyl.radius_m)
            tex_v[sel] = py[sel]
            diffuse[sel] = np.maximum(
                rx * np.float32(self.sun[0]) + rz * np.float32(self.sun[2]), 0
            )
        cos_view = np.abs(nx * ddx + ny * ddy + nz * ddz)
        ray_len = self.ray_len.reshape(-1)[idx]
        cos_view = np.maximum(cos_view / ray_len, _MIN_COS_INCIDENCE)
        footprint = t * ray_len / np.float32(self.f) / np.sqrt(cos_view)
        texel = sim.render.texel_m
        level = np.log2(np.maximum(footprint / np.float32(texel), 1e-6)).astype(np.float32)
        atlas = texture_atlas(seed, sim.render.texture_px, texel)
        albedo = atlas.sample(self.material[fid], tex_u, tex_v, level)
        macro_scale = np.float32(1.0 / sim.render.macro_texel_m)
        albedo *= sample_bilinear(macro_tile(seed), tex_u * macro_scale, tex_v * macro_scale)
        lit = np.ones(idx.shape, np.float32)
        if sim.noise.shadows:
            lit = self._shade_factor(px, py, pz, seed)
            self._object_shadows(
                idx, hits_fid=fid, px=px, py=py, pz=pz, origin=origin, rot=rot, lit=lit
            )
        radiance = np.float32(self.ambient) + np.float32(1.0 - self.ambient) * diffuse * lit
        image.reshape(-1)[idx] = np.float32(light.exposure) * albedo * radiance
        return image

    # -- the frame ------------------------------------------------------------------------

    def _flow(
        self, t_from: float, t_to: float, depth: NDArray[np.float32],
        dirs: tuple[NDArray[np.float32], ...], origin: NDArray[np.float64], offset_m: float,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(x, y) image motion of each pixel's scene point between the camera's poses at walk
        times ``t_from`` and ``t_to``, pixels, (H, W) float32 each (a static scene: the
        walker's own motion is all that moves).

        The point is ``origin + depth * dirs`` (world frame, as cast); ``offset_m`` is the
        camera's distance along the rig's x from the left camera (0 for the left, the
        baseline for the right). A pixel that sees no surface (the sky) is taken far away:
        its motion is the head's rotation.
        """
        far = np.where(np.isfinite(depth), depth, np.float32(_SKY_DEPTH_M))
        world = [np.float32(origin[k]) + far * dirs[k] for k in range(3)]
        pixels = []
        for t in (t_from, t_to):
            pose = camera_pose(self.scenario, t, self.sim)
            centre = pose[:3, 3] + offset_m * pose[:3, 0]
            r = pose[:3, :3].astype(np.float32)
            rel = [world[k] - np.float32(centre[k]) for k in range(3)]
            cam = [r[0, j] * rel[0] + r[1, j] * rel[1] + r[2, j] * rel[2] for j in range(3)]
            z = np.maximum(cam[2], np.float32(self.sim.render.near_m))
            pixels.append((self.f * cam[0] / z + self.cx, self.f * cam[1] / z + self.cy))
        return pixels[1][0] - pixels[0][0], pixels[1][1] - pixels[0][1]

    def _motion_blur(
        self, image: NDArray[np.float32], flow: tuple[NDArray[np.float32], NDArray[np.float32]]
    ) -> NDArray[np.float32]:
        """``image`` averaged along each pixel's ``flow`` over the exposure (centred on it),
        sampled every pixel or less."""
        flow_x, flow_y = flow
        longest = float(np.sqrt(np.max(flow_x**2 + flow_y**2)))
        samples = int(min(_MAX_BLUR_SAMPLES, max(2, math.ceil(longest) + 1)))
        xx, yy = self.pixel_grid
        out = np.zeros_like(image)
        for s in np.linspace(-0.5, 0.5, samples, dtype=np.float32):
            out += cv2.remap(image, xx + s * flow_x, yy + s * flow_y, cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE)
        return out / np.float32(samples)

    def _exposure(self, t_s: float) -> tuple[float, float]:
        """Walk times of an exposure centred on ``t_s`` (clipped at the walk's start)."""
        half = 0.5e-3 * self.sim.noise.exposure_ms
        start = max(t_s - half, 0.0)
        return start, start + 2.0 * half

    def render(self, t_s: float, seed: int) -> RenderedFrame:
        """Render walk time ``t_s``; the same seed gives the same frame."""
        sim = self.sim
        pose = camera_pose(self.scenario, t_s, sim)
        noise = sim.noise
        rot, origin = pose[:3, :3], pose[:3, 3]
        origin_right = origin + sim.rig.baseline_m * rot[:, 0]
        hits_l, dirs = self.cast(origin, rot)
        hits_r, dirs_r = self.cast(origin_right, rot)
        img_l = self.shade(hits_l, dirs, origin, rot, seed)
        img_r = self.shade(hits_r, dirs_r, origin_right, rot, seed)
        if noise.covered_s[0] <= t_s < noise.covered_s[1]:
            # A hand over both lenses: little light, no texture; what follows (exposure,
            # vignetting, the cameras' gains, sensor noise) still happens.
            img_l = np.full(self.size, _COVERED_GREY, dtype=np.float32)
            img_r = img_l.copy()
        baseline = sim.rig.baseline_m
        t_right = t_s + 1e-3 * noise.right_delay_ms
        if noise.right_delay_ms > 0:
            # The right camera exposes later: its image at t_right is the one at t_s seen
            # from where the head has moved to (each pixel fetched from where its scene point
            # was; the image is band-limited, so resampling it is what the camera would see).
            flow_x, flow_y = self._flow(t_s, t_right, hits_r.depth, dirs_r, origin_right,
                                        baseline)
            xx, yy = self.pixel_grid
            img_r = np.asarray(cv2.remap(img_r, xx - flow_x, yy - flow_y, cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_REPLICATE), dtype=np.float32)
        if noise.exposure_ms > 0:
            img_l = self._motion_blur(img_l, self._flow(*self._exposure(t_s), hits_l.depth,
                                                        dirs, origin, 0.0))
            img_r = self._motion_blur(img_r, self._flow(*self._exposure(t_right),
                                                        hits_r.depth, dirs_r, origin_right,
                                                        baseline))
        if self.right_warp is not None:
            # The turned right camera sees what the aligned one does, resampled through the
            # turn's homography: a real camera's image is band-limited, so that is exact. (Rays
            # cast 0.86 px apart instead sample the textures' under-filtered vertical detail
            # anew: on stairs_up_6's treads that read as 1 px of false disparity.)
            img_r = np.asarray(cv2.warpPerspective(
                img_r, self.right_warp, (self.size[1], self.size[0]),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE),
                dtype=np.float32)
        rng = np.random.default_rng([seed, round(t_s * 1e6), 11])
        if sim.light.target_grey > 0:
            # one auto-exposure for both cameras, as a synchronised stereo head does
            # aim at a mean grey, but keep highlights off the clip (concrete next to asphalt)
            bright = float(np.percentile(img_l[::4, ::4], _HIGHLIGHT_PERCENTILE))
            gain = np.float32(
                min(
                    sim.light.target_grey / max(float(img_l.mean()), 1.0),
                    sim.light.highlight_grey / max(bright, 1.0),
                )
            )
            img_l *= gain
            img_r *= gain
        if noise.blur_sigma_px > 0:
            img_l = np.asarray(cv2.GaussianBlur(img_l, (0, 0), noise.blur_sigma_px), np.float32)
            img_r = np.asarray(cv2.GaussianBlur(img_r, (0, 0), noise.blur_sigma_px), np.float32)
        img_l *= self.vignette
        img_r *= self.vignette
        img_r = img_r * np.float32(noise.gain_right) + np.float32(noise.offset_right)
        if noise.sensor_sigma > 0:
            sigma = np.float32(noise.sensor_sigma)
            img_l += sigma * rng.standard_normal(self.size, dtype=np.float32)
            img_r += sigma * rng.standard_normal(self.size, dtype=np.float32)
        left = np.clip(np.rint(img_l), 0, 255).astype(np.uint8)
        right = np.clip(np.rint(img_r), 0, 255).astype(np.uint8)
        if noise.jpeg_quality > 0:
            left, right = (_jpeg(image, noise.jpeg_quality) for image in (left, right))
        hit = hits_l.hit
        valid = hit >= 0
        depth = np.where(valid, hits_l.depth, np.float32(np.nan)).astype(np.float32)
        labels = np.where(valid, self.label[np.maximum(hit, 0)], LABEL_NONE).astype(np.uint8)
        planes = np.where(valid, self.plane[np.maximum(hit, 0)], -1).astype(np.int32)
        up_true = up_in_camera(pose)
        up_imu = _tilted(_mount_error(up_true, noise.imu_mount_error_deg),
                         math.radians(noise.imu_sigma_deg), rng)
        return RenderedFrame(
            left=left,
            right=right,
            depth=depth,
            labels=labels,
            planes=planes,
            world_from_camera=pose,
            up_true=up_true,
            up_imu=up_imu,
            t_s=float(t_s),
        )


def _ray_hits_block(
    x: NDArray[np.float32],
    y: NDArray[np.float32],
    z: NDArray[np.float32],
    direction: NDArray[np.float64],
    planes: list[tuple[NDArray[np.float64], float]],
    *,
    grow_m: float,
) -> NDArray[np.bool_]:
    """Which rays from points (N,) along ``direction`` pass through a convex block.

    The block is the intersection of the half-spaces n·p <= d + grow_m (slab clipping of the
    ray's parameter interval, starting just off the surface the point lies on).
    """
    s_lo = np.full(x.shape, _SHADOW_EPS_M, np.float32)
    s_hi = np.full(x.shape, np.inf, np.float32)
    for n, d in planes:
        num = np.float32(d + grow_m) - (
            np.float32(n[0]) * x + np.float32(n[1]) * y + np.float32(n[2]) * z
        )
        denom = float(n @ direction)
        if abs(denom) < 1e-12:
            s_hi = np.where(num < 0, np.float32(-np.inf), s_hi)
        elif denom > 0:
            s_hi = np.minimum(s_hi, num / np.float32(denom))
        else:
            s_lo = np.maximum(s_lo, num / np.float32(denom))
    hit: NDArray[np.bool_] = s_hi > s_lo
    return hit


def _box_planes(corners: NDArray[np.float64]) -> list[tuple[NDArray[np.float64], float]]:
    """Outward unit normals and offsets (n, d: n·p <= d inside) of a hexahedron's six faces."""
    centre = corners.mean(axis=0)
    planes = []
    for quad in (
        (4, 5, 6, 7),
        (0, 1, 2, 3),
        (0, 1, 5, 4),
        (1, 2, 6, 5),
        (2, 3, 7, 6),
        (3, 0, 4, 7),
    ):
        p0, p1, p2 = corners[quad[0]], corners[quad[1]], corners[quad[3]]
        n = np.cross(p1 - p0, p2 - p0)
        n /= np.linalg.norm(n)
        if n @ (p0 - centre) < 0:
            n = -n
        planes.append((n, float(n @ p0)))
    return planes


def _sun_disc(
    sun: NDArray[np.float64], half_angle_rad: float, samples: int
) -> list[NDArray[np.float64]]:
    """Directions toward the sun's disc: its centre and a ring at ``half_angle_rad``."""
    if samples <= 1 or half_angle_rad <= 0:
        return [sun]
    e1 = np.cross(sun, [0.0, 1.0, 0.0])
    if np.linalg.norm(e1) < 1e-9:
        e1 = np.array([1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(sun, e1)
    out = [sun]
    for k in range(samples - 1):
        a = 2.0 * math.pi * k / (samples - 1)
        d = sun + math.tan(half_angle_rad) * (math.cos(a) * e1 + math.sin(a) * e2)
        out.append(d / np.linalg.norm(d))
    return out


def _jpeg(image: NDArray[np.uint8], quality: int) -> NDArray[np.uint8]:
    """``image`` after a round trip through JPEG at ``quality``."""
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("sim: OpenCV could not encode a JPEG")
    return np.asarray(cv2.imdecode(data, cv2.IMREAD_GRAYSCALE), dtype=np.uint8)


def _mount_error(up: NDArray[np.float64], pitch_roll_deg: tuple[float, float]) -> (
    NDArray[np.float64]
):
    """``up`` turned about the camera's x axis by the pitch, then its z axis by the roll."""
    if not any(pitch_roll_deg):
        return up
    return np.asarray(camera_turn(*pitch_roll_deg) @ up, dtype=np.float64)


def _tilted(
    up: NDArray[np.float64], sigma_rad: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """``up`` tilted by Gaussian angles of ``sigma_rad`` about two axes perpendicular to it."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = np.cross(up, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    a, b = rng.normal(0.0, sigma_rad, 2) if sigma_rad > 0 else (0.0, 0.0)
    tilted = up + math.tan(a) * e1 + math.tan(b) * e2
    return np.asarray(tilted / np.linalg.norm(tilted), dtype=np.float64)


@lru_cache(maxsize=8)
def renderer_for(scenario: Scenario, sim: SimConfig) -> Renderer:
    """A cached renderer (scenarios and configs are frozen, so they key the cache)."""
    return Renderer(scenario, sim)


def render_frame(scenario: Scenario, t_s: float, sim: SimConfig, seed: int) -> RenderedFrame:
    """Render the stereo pair and ground truth of ``scenario`` at walk time ``t_s``.

    Parameters
    ----------
    scenario : the street and the walk
    t_s : walk time, seconds
    sim : rig, noise, lighting and sampling settings
    seed : seeds the textures, the sensor noise and the IMU noise (same seed, same frame)
    """
    return renderer_for(scenario, sim).render(t_s, seed)

