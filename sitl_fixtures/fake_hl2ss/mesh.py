"""A scene's surfaces as hl2ss spatial-mapping surfaces: tiled, triangulated, in hl2ss's world.

Each scene surface (a bounded plane in H) is cut into tiles of at most ``tile_m`` a side; each
tile is one spatial-mapping surface with its own GUID, update time and pose (mesh coordinates:
the tile's in-plane axes and normal, origin at its centre), triangulated on a ``cell_m`` grid.
Vertex normals point out of the surface; the triangles wind the other way (clockwise seen from
outside, as HoloLens meshes do: hl2ss's samples swap the winding for Open3D), so a reader
must orient faces by the vertex normals, not the winding.
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass

import numpy as np

from pipeline.frames import from_paper

_TO_HL2SS = np.asarray(from_paper("openxr", (1.0, 1.0, 1.0)))  # H -> hl2ss world: per-axis signs


@dataclass
class FakeSurface:
    """One spatial-mapping surface as the fake server sends it."""

    surface_id: bytes  # 16-byte GUID
    update_time: int  # FILETIME-like counter; bumped on every change
    positions: np.ndarray  # (N, 4) float32 mesh coordinates, w = 1
    indices: np.ndarray  # (M, 3) uint32
    normals: np.ndarray  # (N, 4) float32 mesh coordinates, w = 0
    pose: np.ndarray  # (4, 4) float32, mesh -> world, row-vector convention
    centre: np.ndarray  # world
    radius_m: float  # bounding sphere (world)

    @property
    def triangle_count(self) -> int:
        return len(self.indices)

    def bounds(self) -> np.ndarray:
        """Oriented box: centre, extents, orientation (identity); what SpatialSurfaceInfo gives."""
        r = self.radius_m
        return np.array([*self.centre, r, r, r, 0.0, 0.0, 0.0, 1.0], dtype=np.float32)

    def world_vertices(self) -> np.ndarray:
        return self.positions[:, :3].astype(np.float64) @ self.pose[:3, :3].astype(np.float64) + self.pose[3, :3]


def _grid(a_lo: float, a_hi: float, b_lo: float, b_hi: float, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    na = max(2, math.ceil((a_hi - a_lo) / cell_m))
    nb = max(1, math.ceil((b_hi - b_lo) / cell_m))
    a = np.linspace(a_lo, a_hi, na + 1)
    b = np.linspace(b_lo, b_hi, nb + 1)
    aa, bb = np.meshgrid(a, b)
    verts = np.stack([aa.ravel(), bb.ravel()], axis=1)
    i, j = np.meshgrid(np.arange(na), np.arange(nb))
    k = (j * (na + 1) + i).ravel()
    # counter-clockwise in (a, b) would be (k, k+1, k+na+1); clockwise as HoloLens winds them:
    tris = np.concatenate([np.stack([k, k + na + 1, k + 1], 1), np.stack([k + 1, k + na + 1, k + na + 2], 1)])
    return verts, tris.astype(np.uint32)


def scene_surfaces(scene, cell_m: float = 0.1, tile_m: float = 2.0, seed: int = 0) -> list[FakeSurface]:
    """The spatial-mapping surfaces of ``scene`` (its planes), in hl2ss's world frame."""
    rng = np.random.default_rng(seed)
    out = []
    for s in scene.surfaces:
        ha, hb = s.half_extent_m
        n_a, n_b = max(1, math.ceil(2 * ha / tile_m)), max(1, math.ceil(2 * hb / tile_m))
        edges_a, edges_b = np.linspace(-ha, ha, n_a + 1), np.linspace(-hb, hb, n_b + 1)
        u, v, n = (np.asarray(x, float) * _TO_HL2SS for x in (s.u, s.v, s.normal))
        for ia in range(n_a):
            for ib in range(n_b):
                a0, a1, b0, b1 = edges_a[ia], edges_a[ia + 1], edges_b[ib], edges_b[ib + 1]
                ca, cb = (a0 + a1) / 2, (b0 + b1) / 2
                centre = np.asarray(s.to_world(np.array([ca, cb])), float) * _TO_HL2SS
                verts, tris = _grid(a0 - ca, a1 - ca, b0 - cb, b1 - cb, cell_m)
                sign = 1.0 if np.linalg.det(np.stack([u, v, n])) > 0 else -1.0  # a proper rotation
                verts[:, 0] *= sign
                pose = np.zeros((4, 4), dtype=np.float32)
                pose[0, :3], pose[1, :3], pose[2, :3], pose[3, :3], pose[3, 3] = sign * u, v, n, centre, 1.0
                w = verts @ np.stack([sign * u, v])[:, :]  # world offsets of the vertices
                e1, e2 = w[tris[0, 1]] - w[tris[0, 0]], w[tris[0, 2]] - w[tris[0, 0]]
                if np.cross(e1, e2) @ n > 0:  # make them clockwise seen from outside
                    tris = tris[:, ::-1].copy()
                positions = np.zeros((len(verts), 4), dtype=np.float32)
                positions[:, :2], positions[:, 3] = verts, 1.0
                normals = np.zeros((len(verts), 4), dtype=np.float32)
                normals[:, 2] = 1.0  # +normal in mesh coordinates
                radius = float(math.hypot(a1 - a0, b1 - b0) / 2)
                out.append(FakeSurface(uuid.UUID(int=int(rng.integers(0, 2**63)) << 64 | len(out)).bytes, 1, positions, tris,
                                       normals, pose, centre, radius))  # fmt: skip
    return out


def cell_for_triangles(scene, triangles: int) -> float:
    """The grid cell that gives about ``triangles`` triangles over the scene's surfaces."""
    area = sum(4.0 * s.half_extent_m[0] * s.half_extent_m[1] for s in scene.surfaces)
    return math.sqrt(2.0 * area / max(triangles, 1))


def add_degenerate_triangles(surface: FakeSurface, count: int) -> None:
    """Append ``count`` bad triangles: repeated vertices, collinear (zero area), out of range."""
    n = len(surface.positions)
    bad = []
    for i in range(count):
        kind = i % 3
        if kind == 0:
            bad.append((i % n, i % n, (i + 1) % n))  # repeated vertex
        elif kind == 1:
            bad.append((0, 1, 2))  # collinear: three vertices of the first grid row (zero area)
        else:
            bad.append((0, 1, n + 5))  # out of range
    surface.indices = np.concatenate([surface.indices, np.asarray(bad, dtype=np.uint32)])
    surface.update_time += 1
