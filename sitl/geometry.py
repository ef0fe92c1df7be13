"""Two geometry engines over one world: ray casting and collision checks.

:class:`NumpyGeometry` is the batched, dependency-free engine the fast training env
uses: exact analytic intersections of rays with the world's primitives (vertical
cylinders, yaw-rotated boxes, the walls as boxes, the ground plane z = 0).
:class:`BulletGeometry` builds the same world in pybullet (DIRECT mode only: a GUI kills
a headless process) and answers the same questions with ``rayTestBatch``; it is the
independent check on the numpy engine and what the full-fidelity simulator uses.

pybullet's convex cylinder ray test is GJK-based and misses the true surface by up to
~8 mm at grazing incidence, so cylinders are built as closed triangle meshes of
:data:`CYLINDER_FACETS` facets; the chord error ``r·(1 − cos(π/n))`` is 19 µm for a 1 m
radius. Boxes are triangle meshes too, which Bullet intersects exactly.

Both engines use the world's NED frame. pybullet's world frame is z-up, so NED points
are mapped with ``(x, y, z) -> (x, y, −z)``: a mirror, harmless for geometry queries.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
from collections.abc import Iterator
from functools import cache
from types import ModuleType
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from sitl.world import Box, World

CYLINDER_FACETS = 1024
BULLET_MAX_BATCH = 16_384
"""pybullet's largest ``rayTestBatch``; bigger requests are split."""
PROBE_RADIUS_M = 1e-3
"""Radius of the sphere that stands for a point in closest-point queries [m]."""

Array = NDArray[np.float64]


class GeometryEngine(Protocol):
    """What the simulator asks of a world's geometry."""

    def cast_rays(self, origins: Array, directions: Array, max_range: float) -> Array:
        """Distance along each unit direction (N, 3) from each origin (N, 3) to the first
        surface [m], ``inf`` where nothing lies within ``max_range``."""
        ...

    def clearance(self, points: Array) -> Array:
        """Distance from each point (N, 3) to the nearest surface, ground included [m];
        negative inside a solid."""
        ...


class NumpyGeometry:
    """Analytic ray casting and signed distances, batched over rays and primitives."""

    def __init__(self, world: World) -> None:
        self.world = world
        cylinders = world.cylinders
        self._cyl = np.array([[c.x, c.y, c.radius, c.height] for c in cylinders]).reshape(-1, 4)
        boxes = (*world.boxes, *world.walls)
        self._box = np.array(
            [
                [b.x, b.y, b.half_x, b.half_y, math.cos(b.yaw), math.sin(b.yaw), b.height]
                for b in boxes
            ]
        ).reshape(-1, 7)
        # Per-world constants of :meth:`cast_fans`: boxes whose axes are north and east
        # (the walls, unrotated obstacles) skip the rotation into their frame.
        self._fan_cyl = (self._cyl[:, 0], self._cyl[:, 1], self._cyl[:, 2] ** 2, self._cyl[:, 3])
        aligned = (self._box[:, 4] == 1.0) & (self._box[:, 5] == 0.0)
        self._fan_aligned = self._box[aligned]
        self._fan_rotated = self._box[~aligned]

    def cast_rays(self, origins: Array, directions: Array, max_range: float) -> Array:
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        best = np.full(len(origins), np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            best = np.minimum(best, self._ground_hits(origins, directions))
            if len(self._cyl):
                best = np.minimum(best, self._cylinder_hits(origins, directions).min(axis=1))
            if len(self._box):
                best = np.minimum(best, self._box_hits(origins, directions).min(axis=1))
        best[best > max_range] = np.inf
        return best

    def cast_fans(self, origins: Array, directions_xy: Array, max_range: float) -> Array:
        """Distances (N, B) along B horizontal unit directions (N, B, 2) (north, east)
        from each of N origins (N, 3) [m], ``inf`` where nothing lies within ``max_range``.

        The same answer as :meth:`cast_rays` on the N·B rays (with z = 0 directions), to
        rounding, for a LIDAR fan of level vehicles: horizontal rays never meet the
        ground or a cylinder's cap, and everything that depends on the origin alone is
        computed once per origin and primitive rather than per ray. Rays parallel to a
        box face (a zero component in the box's frame, where the slab test would divide
        0 by 0) are handed to :meth:`cast_rays`.
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions_xy, dtype=np.float64).reshape(len(o), -1, 2)
        # Primitives along axis 0, so that the nearest hit is an elementwise minimum over
        # contiguous (N, B) slabs: per-origin terms are (K, N, 1), per-ray terms (N, B).
        dx, dy = d[:, :, 0], d[:, :, 1]
        px, py, pz = o[:, 0:1], o[:, 1:2], o[:, 2:3]  # (N, 1)
        best = np.full(d.shape[:2], np.inf)
        degenerate = (dx == 0) | (dy == 0) if len(self._fan_aligned) else best < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            if len(self._cyl):
                cx, cy, r2, h = (k[:, None, None] for k in self._fan_cyl)
                # −b of the quadratic (unit direction: a = 1) and c, per origin; a
                # cylinder the origin is inside of, or whose height it is not at, is
                # never entered by a horizontal ray (c = inf: no real root).
                nox, noy = cx - px, cy - py  # (C, N, 1)
                c = nox * nox + noy * noy - r2
                c[(c < 0) | (pz < -h) | (pz > 0)] = np.inf
                nb = nox * dx + noy * dy  # (C, N, B)
                t = nb - np.sqrt(nb * nb - c)
                best = np.minimum(best, np.where(t >= 0, t, np.inf).min(axis=0))
            for boxes, aligned in ((self._fan_aligned, True), (self._fan_rotated, False)):
                if not len(boxes):
                    continue
                bx, by, hx, hy, cos_yaw, sin_yaw, h = (boxes[:, k, None, None] for k in range(7))
                rx, ry = px - bx, py - by  # (K, N, 1)
                if aligned:
                    lx, ly, inv_x, inv_y = rx, ry, 1.0 / dx, 1.0 / dy
                else:
                    lx, ly = cos_yaw * rx + sin_yaw * ry, cos_yaw * ry - sin_yaw * rx
                    ldx, ldy = cos_yaw * dx + sin_yaw * dy, cos_yaw * dy - sin_yaw * dx
                    degenerate |= ((ldx == 0) | (ldy == 0)).any(axis=0)
                    inv_x, inv_y = 1.0 / ldx, 1.0 / ldy
                t1, t2 = (-hx - lx) * inv_x, (hx - lx) * inv_x
                t3, t4 = (-hy - ly) * inv_y, (hy - ly) * inv_y
                near = np.maximum(np.maximum(np.minimum(t1, t2), np.minimum(t3, t4)), 0.0)
                far = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))
                # The z slab, for a horizontal ray: inside it or never.
                near[np.broadcast_to(np.abs(pz + h / 2) > h / 2, near.shape)] = np.inf
                best = np.minimum(best, np.where(near <= far, near, np.inf).min(axis=0))
        best[best > max_range] = np.inf
        if degenerate.any():
            rows, beams = np.nonzero(degenerate)
            flat = np.column_stack([d[rows, beams], np.zeros(len(rows))])
            best[rows, beams] = self.cast_rays(o[rows], flat, max_range)
        return best

    @staticmethod
    def _ground_hits(o: Array, d: Array) -> Array:
        t = -o[:, 2] / d[:, 2]
        return np.where((d[:, 2] > 0) & (t >= 0), t, np.inf)

    def _cylinder_hits(self, o: Array, d: Array) -> Array:
        """(N, C) entry distances into each finite vertical cylinder (side or top cap)."""
        cx, cy, r, h = (self._cyl[:, k] for k in range(4))
        ox = o[:, 0:1] - cx
        oy = o[:, 1:2] - cy
        dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy
        c = ox * ox + oy * oy - r * r
        disc = b * b - a * c
        t_side = (-b - np.sqrt(disc)) / a
        z_side = o[:, 2:3] + t_side * dz
        side_ok = (disc >= 0) & (a > 0) & (t_side >= 0) & (z_side >= -h) & (z_side <= 0)
        t_cap = (-h - o[:, 2:3]) / dz
        px, py = ox + t_cap * dx, oy + t_cap * dy
        cap_ok = (dz != 0) & (t_cap >= 0) & (px * px + py * py <= r * r)
        return np.minimum(np.where(side_ok, t_side, np.inf), np.where(cap_ok, t_cap, np.inf))

    def _box_hits(self, o: Array, d: Array) -> Array:
        """(N, B) entry distances into each box: slab test in the box's own frame."""
        bx, by, hx, hy, cos_yaw, sin_yaw, h = (self._box[:, k] for k in range(7))
        rx, ry = o[:, 0:1] - bx, o[:, 1:2] - by
        lx = cos_yaw * rx + sin_yaw * ry
        ly = -sin_yaw * rx + cos_yaw * ry
        ldx = cos_yaw * d[:, 0:1] + sin_yaw * d[:, 1:2]
        ldy = -sin_yaw * d[:, 0:1] + cos_yaw * d[:, 1:2]
        lz, ldz = o[:, 2:3] + h / 2, np.broadcast_to(d[:, 2:3], lx.shape)
        half_z = np.broadcast_to(h / 2, lx.shape)
        t_near = np.zeros_like(lx)
        t_far = np.full_like(lx, np.inf)
        for pos, vel, half in ((lx, ldx, hx), (ly, ldy, hy), (lz, ldz, half_z)):
            inside_slab = np.abs(pos) <= half
            t1, t2 = (-half - pos) / vel, (half - pos) / vel
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            parallel = vel == 0
            lo = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), lo)
            hi = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), hi)
            t_near, t_far = np.maximum(t_near, lo), np.minimum(t_far, hi)
        return np.where(t_near <= t_far, t_near, np.inf)

    def clearance(self, points: Array) -> Array:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        best = p[:, 2] * -1.0  # height above the ground
        if len(self._cyl):
            cx, cy, r, h = (self._cyl[:, k] for k in range(4))
            radial = np.hypot(p[:, 0:1] - cx, p[:, 1:2] - cy) - r
            best = np.minimum(best, _extruded_sdf(radial, p[:, 2:3], h).min(axis=1))
        if len(self._box):
            bx, by, hx, hy, cos_yaw, sin_yaw, h = (self._box[:, k] for k in range(7))
            rx, ry = p[:, 0:1] - bx, p[:, 1:2] - by
            qx = np.abs(cos_yaw * rx + sin_yaw * ry) - hx
            qy = np.abs(-sin_yaw * rx + cos_yaw * ry) - hy
            planar = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(
                np.maximum(qx, qy), 0
            )
            best = np.minimum(best, _extruded_sdf(planar, p[:, 2:3], h).min(axis=1))
        return best


def _extruded_sdf(planar: Array, z: Array, height: Array) -> Array:
    """Signed distance to a footprint extruded over z ∈ [−height, 0]."""
    vertical = np.abs(z + height / 2) - height / 2
    outside = np.hypot(np.maximum(planar, 0), np.maximum(vertical, 0))
    result: Array = outside + np.minimum(np.maximum(planar, vertical), 0)
    return result


_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def _quiet_c_output() -> Iterator[None]:
    """Silence what pybullet's C code prints on import and connect (its build time,
    "argv[0]="), which would otherwise land in the output of every command."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            yield
            _LIBC.fflush(None)  # C stdio buffers its text and would print it at exit
    finally:
        for fd, original in zip((1, 2), saved, strict=True):
            os.dup2(original, fd)
            os.close(original)


@cache
def _pybullet() -> ModuleType:
    """pybullet, imported quietly (it prints its build time on import)."""
    with _quiet_c_output():
        import pybullet

    return pybullet


class BulletGeometry:
    """The world built in a private pybullet DIRECT client."""

    def __init__(self, world: World) -> None:
        self.world = world
        pybullet = _pybullet()
        from pybullet_utils import bullet_client

        with _quiet_c_output():
            self._client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        plane = self._client.createCollisionShape(pybullet.GEOM_PLANE)
        self._client.createMultiBody(baseMass=0, baseCollisionShapeIndex=plane)
        for cylinder in world.cylinders:
            vertices, indices = _cylinder_mesh(cylinder.radius, cylinder.height)
            self._add_mesh(vertices, indices, (cylinder.x, cylinder.y), 0.0)
        for box in (*world.boxes, *world.walls):
            vertices, indices = _box_mesh(box)
            self._add_mesh(vertices, indices, (box.x, box.y), box.yaw)
        self._probe_shape = self._client.createCollisionShape(
            pybullet.GEOM_SPHERE, radius=PROBE_RADIUS_M
        )

    def _add_mesh(
        self, vertices: Array, indices: list[int], xy: tuple[float, float], yaw: float
    ) -> None:
        pybullet = _pybullet()
        shape = self._client.createCollisionShape(
            pybullet.GEOM_MESH,
            vertices=vertices.tolist(),
            indices=indices,
            flags=pybullet.GEOM_FORCE_CONCAVE_TRIMESH,
        )
        # NED yaw is clockwise seen from above; in pybullet's z-up mirror the same
        # rotation is counter-clockwise about +z, which is Bullet's positive yaw.
        orientation = self._client.getQuaternionFromEuler([0.0, 0.0, yaw])
        self._client.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=shape,
            basePosition=[xy[0], xy[1], 0.0],
            baseOrientation=orientation,
        )

    def cast_rays(self, origins: Array, directions: Array, max_range: float) -> Array:
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3) * (1, 1, -1)
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3) * (1, 1, -1)
        ends = origins + max_range * directions
        result = np.full(len(origins), np.inf)
        for start in range(0, len(origins), BULLET_MAX_BATCH):
            stop = start + BULLET_MAX_BATCH
            hits = self._client.rayTestBatch(
                origins[start:stop].tolist(), ends[start:stop].tolist()
            )
            fraction = np.array([hit[2] for hit in hits])
            hit_body = np.array([hit[0] for hit in hits])
            result[start:stop] = np.where(hit_body >= 0, fraction * max_range, np.inf)
        return result

    def clearance(self, points: Array, search_radius: float = 10.0) -> Array:
        """Distance to the nearest surface via closest-point queries [m].

        Distances beyond ``search_radius`` come back as ``inf``; points inside a mesh
        solid are not detected (a triangle mesh has no inside), so this is meant for
        points in free space, where it checks :meth:`NumpyGeometry.clearance`.
        """
        client = self._client
        probe = client.createMultiBody(baseMass=0, baseCollisionShapeIndex=self._probe_shape)
        bodies = [client.getBodyUniqueId(i) for i in range(client.getNumBodies())]
        out = np.full(len(points), np.inf)
        try:
            for i, point in enumerate(np.asarray(points, dtype=np.float64).reshape(-1, 3)):
                client.resetBasePositionAndOrientation(
                    probe, [point[0], point[1], -point[2]], [0, 0, 0, 1]
                )
                for body in bodies:
                    if body == probe:
                        continue
                    for contact in client.getClosestPoints(probe, body, search_radius):
                        out[i] = min(out[i], contact[8] + PROBE_RADIUS_M)
        finally:
            client.removeBody(probe)
        return out

    def close(self) -> None:
        """Disconnect the private pybullet client."""
        self._client.disconnect()


def _cylinder_mesh(radius: float, height: float) -> tuple[Array, list[int]]:
    """A closed triangle mesh of a cylinder standing on z = 0 (pybullet z-up)."""
    n = CYLINDER_FACETS
    angles = np.arange(n) * (2 * np.pi / n)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    vertices = np.concatenate(
        [
            np.column_stack([ring, np.zeros(n)]),
            np.column_stack([ring, np.full(n, height)]),
            [[0.0, 0.0, 0.0], [0.0, 0.0, height]],
        ]
    )
    indices: list[int] = []
    bottom, top = 2 * n, 2 * n + 1
    for i in range(n):
        j = (i + 1) % n
        indices += [i, j, n + j, i, n + j, n + i, bottom, j, i, top, n + i, n + j]
    return vertices, indices


def _box_mesh(box: Box) -> tuple[Array, list[int]]:
    """A closed triangle mesh of a box standing on z = 0 in its own (unrotated) frame."""
    corners = np.array(
        [
            [sx * box.half_x, sy * box.half_y, z]
            for z in (0.0, box.height)
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
    )
    faces = [
        (0, 2, 1), (0, 3, 2),  # bottom
        (4, 5, 6), (4, 6, 7),  # top
        (0, 1, 5), (0, 5, 4),
        (1, 2, 6), (1, 6, 5),
        (2, 3, 7), (2, 7, 6),
        (3, 0, 4), (3, 4, 7),
    ]  # fmt: skip
    return corners, [i for face in faces for i in face]
