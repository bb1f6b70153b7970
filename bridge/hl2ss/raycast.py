"""Gaze rays against the spatial-mapping meshes: the hit point and the hit triangle's normal.

Why not Embree: embreex (and trimesh's Embree back end over it) casts one ray in ~10 us, but it
builds a scene while holding Python's GIL (~3-6 us a triangle on this kind of machine: 6-25 ms
for one 2,000-triangle spatial-mapping surface), and the relay rebuilds surfaces while gaze
streams in, so every mesh update would stall the gaze path by more than its 5 ms budget
(``benchmarks/hl2ss_relay.py --compare-embree`` measures both). Here a mesh update is a few
short numpy operations (the gaze thread gets the GIL back between them), and a cast is two
vectorised steps:

1. a slab test of the ray against the bounding boxes of small leaves of spatially sorted
   triangles (Morton order within each surface, ``LEAF_TRIANGLES`` a leaf);
2. a two-sided Moller-Trumbore test against the triangles of the leaves it passes, keeping the
   nearest hit.

The normal is the hit triangle's face normal, turned to agree with the mesh's vertex normals,
which point out of the surface into observed space (so the triangle winding does not matter).
A ray that meets a triangle from behind (``back_face``) starts behind or inside a surface.
Triangles with repeated or out-of-range vertices, non-finite coordinates or no area are dropped
when a surface is built, and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LEAF_TRIANGLES = 64
MIN_TRIANGLE_AREA_M2 = 1e-10
_EPS_DET = 1e-12
_BIG = 1e300


@dataclass(frozen=True, eq=False)
class SurfaceMesh:
    """One spatial-mapping surface ready for casting (world frame, float64)."""

    surface_id: bytes
    update_time: int
    v0: np.ndarray  # (M, 3) first vertex of each triangle, in leaf order
    e1: np.ndarray  # (M, 3) v1 - v0
    e2: np.ndarray  # (M, 3) v2 - v0
    normal: np.ndarray  # (M, 3) unit face normals, outward
    leaf_lo: np.ndarray  # (3, L) axis-major: each slab step runs on a contiguous row
    leaf_hi: np.ndarray  # (3, L)
    leaf_start: np.ndarray  # (L + 1,) triangle offsets
    dropped: dict[str, int] = field(default_factory=dict)  # reason -> triangles dropped

    @property
    def triangle_count(self) -> int:
        return len(self.v0)


def _morton_order(points: np.ndarray) -> np.ndarray:
    """Indices sorting ``points`` along a 3D Z-order curve (10 bits an axis)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    q = ((points - lo) / np.where(hi > lo, hi - lo, 1.0) * 1023.0).astype(np.uint64)
    code = np.zeros(len(points), dtype=np.uint64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return np.argsort(code, kind="stable")


def build_surface(surface_id: bytes, update_time: int, vertices, triangles, vertex_normals=None,
                  leaf_triangles: int = LEAF_TRIANGLES) -> SurfaceMesh:  # fmt: skip
    """A castable surface from world-frame vertices (N, 3), triangle indices (M, 3) and
    optional vertex normals (N, 3); bad triangles are dropped and counted in ``dropped``."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(triangles).reshape(-1, 3).astype(np.int64)
    dropped: dict[str, int] = {}

    def drop(mask: np.ndarray, reason: str) -> None:
        nonlocal t
        if mask.any():
            dropped[reason] = dropped.get(reason, 0) + int(mask.sum())
            t = t[~mask]

    drop(((t < 0) | (t >= len(v))).any(axis=1), "index_out_of_range")
    drop(~np.isfinite(v[t]).all(axis=(1, 2)) if len(t) else np.zeros(0, bool), "non_finite")
    drop((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 0] == t[:, 2]), "repeated_vertex")
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    norm = np.linalg.norm(n, axis=1)
    small = ~(norm > 2.0 * MIN_TRIANGLE_AREA_M2)
    if small.any():
        dropped["zero_area"] = int(small.sum())
        keep = ~small
        t, a, e1, e2, n, norm = t[keep], a[keep], e1[keep], e2[keep], n[keep], norm[keep]
    n = n / norm[:, None] if len(n) else n.reshape(0, 3)
    if vertex_normals is not None and len(t):
        vn = np.asarray(vertex_normals, dtype=np.float64).reshape(-1, 3)
        s = vn[t[:, 0]] + vn[t[:, 1]] + vn[t[:, 2]]
        flip = np.einsum("ij,ij->i", n, s) < 0
        n[flip] = -n[flip]
    if len(t):
        order = _morton_order(a + (e1 + e2) / 3.0)
        a, e1, e2, n = a[order], e1[order], e2[order], n[order]
    starts = np.arange(0, len(a), leaf_triangles)
    leaf_start = np.append(starts, len(a))
    if len(a):
        pts = np.stack([a, a + e1, a + e2], axis=1)  # (M, 3 vertices, 3)
        leaf_lo = np.ascontiguousarray(np.minimum.reduceat(pts.min(axis=1), starts, axis=0).T)
        leaf_hi = np.ascontiguousarray(np.maximum.reduceat(pts.max(axis=1), starts, axis=0).T)
    else:
        leaf_lo = leaf_hi = np.zeros((3, 0))
    return SurfaceMesh(surface_id, update_time, a, e1, e2, n, leaf_lo, leaf_hi, leaf_start, dropped)


def _slab(lo: np.ndarray, hi: np.ndarray, o: np.ndarray, inv: np.ndarray, max_distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Which of the axis-major boxes ``lo``/``hi`` (3, K) the ray ``o + t d`` (``inv = 1/d``) meets
    for some ``0 <= t <= max_distance_m``, and where it enters each."""
    with np.errstate(over="ignore", invalid="ignore"):
        t1 = (lo[0] - o[0]) * inv[0]
        t2 = (hi[0] - o[0]) * inv[0]
        near, far = np.minimum(t1, t2), np.maximum(t1, t2)
        for k in (1, 2):
            t1 = (lo[k] - o[k]) * inv[k]
            t2 = (hi[k] - o[k]) * inv[k]
            np.maximum(near, np.minimum(t1, t2), out=near)
            np.minimum(far, np.maximum(t1, t2), out=far)
    return (far >= np.maximum(near, 0.0)) & (near <= max_distance_m), near


def _nearest_triangle(s: SurfaceMesh, o: np.ndarray, d: np.ndarray, inv: np.ndarray, max_distance_m: float) -> tuple[float, int] | None:
    """Distance and index of the nearest triangle of ``s`` the unit ray meets (two-sided
    Moller-Trumbore on the triangles of the leaves its slab test passes)."""
    hit, _ = _slab(s.leaf_lo, s.leaf_hi, o, inv, max_distance_m)
    leaves = np.flatnonzero(hit)
    if not len(leaves):
        return None
    a, b = s.leaf_start[leaves], s.leaf_start[leaves + 1]
    counts = b - a
    idx = np.repeat(a - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
    v0, e1, e2 = s.v0[idx], s.e1[idx], s.e2[idx]
    dx, dy, dz = d
    # p = d x e2
    px = dy * e2[:, 2] - dz * e2[:, 1]
    py = dz * e2[:, 0] - dx * e2[:, 2]
    pz = dx * e2[:, 1] - dy * e2[:, 0]
    det = e1[:, 0] * px + e1[:, 1] * py + e1[:, 2] * pz
    ok = np.abs(det) > _EPS_DET
    inv_det = 1.0 / np.where(ok, det, 1.0)
    sv = o - v0
    u = (sv[:, 0] * px + sv[:, 1] * py + sv[:, 2] * pz) * inv_det
    # q = s x e1
    qx = sv[:, 1] * e1[:, 2] - sv[:, 2] * e1[:, 1]
    qy = sv[:, 2] * e1[:, 0] - sv[:, 0] * e1[:, 2]
    qz = sv[:, 0] * e1[:, 1] - sv[:, 1] * e1[:, 0]
    v = (dx * qx + dy * qy + dz * qz) * inv_det
    t = (e2[:, 0] * qx + e2[:, 1] * qy + e2[:, 2] * qz) * inv_det
    ok &= (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t > 1e-6) & (t <= max_distance_m)
    if not ok.any():
        return None
    k = int(np.argmin(np.where(ok, t, np.inf)))
    return float(t[k]), int(idx[k])


@dataclass(frozen=True, slots=True)
class RayHit:
    distance_m: float
    point: np.ndarray  # (3,)
    normal: np.ndarray  # (3,) outward face normal
    surface_id: bytes
    back_face: bool  # the ray met the triangle from behind (eye behind or inside the surface)


class SurfaceSet:
    """An immutable set of surfaces cast against together; ``with_surfaces`` makes the next one.

    Each surface keeps its own arrays (making the next set copies no triangles), and the relay
    swaps the whole set in one assignment, so a cast always sees one consistent snapshot and
    never waits for an update.
    """

    def __init__(self, surfaces: dict[bytes, SurfaceMesh] | None = None):
        self.surfaces: dict[bytes, SurfaceMesh] = dict(surfaces or {})
        self._parts = [s for s in self.surfaces.values() if s.triangle_count]
        if self._parts:
            self._s_lo = np.stack([s.leaf_lo.min(axis=1) for s in self._parts], axis=1)
            self._s_hi = np.stack([s.leaf_hi.max(axis=1) for s in self._parts], axis=1)
        self.triangle_count = sum(s.triangle_count for s in self._parts)

    def with_surfaces(self, updated: dict[bytes, SurfaceMesh], removed: set[bytes] = frozenset()) -> SurfaceSet:  # type: ignore[assignment]
        merged = {k: v for k, v in self.surfaces.items() if k not in removed}
        merged.update(updated)
        return SurfaceSet(merged)

    def cast(self, origin, direction, max_distance_m: float = 20.0) -> RayHit | None:
        """The nearest triangle the ray meets within ``max_distance_m``, or None."""
        if not self._parts:
            return None
        o = np.asarray(origin, dtype=np.float64)
        d = np.asarray(direction, dtype=np.float64)
        length = float(np.sqrt(d @ d))
        if not length > 0 or not np.isfinite(length) or not np.isfinite(o).all():
            return None
        d = d / length
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            inv = np.where(np.abs(d) > 1e-300, 1.0 / np.where(d == 0, 1.0, d), _BIG)
        hit, near = _slab(self._s_lo, self._s_hi, o, inv, max_distance_m)
        candidates = np.flatnonzero(hit)
        best: tuple[float, int, SurfaceMesh] | None = None
        for i in candidates[np.argsort(near[candidates])]:  # nearest box first
            if best is not None and near[i] > best[0]:
                break
            s = self._parts[int(i)]
            found = _nearest_triangle(s, o, d, inv, max_distance_m if best is None else best[0])
            if found is not None and (best is None or found[0] < best[0]):
                best = (found[0], found[1], s)
        if best is None:
            return None
        distance, tri, s = best
        normal = s.normal[tri]
        return RayHit(distance, o + distance * d, normal, s.surface_id, bool(normal @ d > 0.0))
