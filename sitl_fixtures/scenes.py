"""Virtual inspection scenes: planar surfaces, defects and distractors with known ground truth.

Everything is in the pipeline frame ``H`` (x right, y down, z forward, metres; SPEC section 2),
so gravity is +y and "up" is -y. A scene is a handful of bounded planes that a gaze ray can be
cast against (the stand-in for the HoloLens 2 spatial mesh), the defects lying on them as
planar polygons, small distractors (stains, bolts, joints) that draw a glance but are not
defects, and where the inspector stands.

Ready-made scenes mirror the paper's experiments (``paper/gaze-hri-inspection.tex``, section
"Experimental results"): :func:`demo_scene` (a 3.5 m x 2 m wall with three 20-40 cm defects),
:func:`table2_scenes` (the attention-level test: ~10 cm defects among many distractors) and
:func:`table3_shapes` with :func:`placed` (the defect-inspection test: 16 shapes, small and
large, on a wall or a ceiling at a chosen distance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from scipy.spatial import ConvexHull

from pipeline.types import SurfaceKind

__all__ = [
    "Surface",
    "Defect",
    "Distractor",
    "DefectShape",
    "ScanRegion",
    "Scene",
    "demo_scene",
    "table2_scenes",
    "table3_shapes",
    "placed",
    "yaw_matrix",
]

_EPS = 1e-12


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def yaw_matrix(yaw_deg: float) -> np.ndarray:
    """Right-handed rotation about H's y axis (gravity), ``Ry``: +z turns toward +x."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# --------------------------------------------------------------------------- planar geometry


def polygon_area(xy: np.ndarray) -> float:
    """Unsigned shoelace area of a simple polygon (N, 2)."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def polygon_centroid(xy: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon (N, 2)."""
    x, y = xy[:, 0], xy[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    a = cross.sum() / 2.0
    return np.array([((x + x1) * cross).sum() / (6 * a), ((y + y1) * cross).sum() / (6 * a)])


def principal_extents(xy: np.ndarray) -> tuple[float, float, float]:
    """Extents ``(w, h, axis_deg)`` of the convex hull of ``xy`` along its principal axes.

    The axes come from the hull polygon's second area moments (not its vertices, so the answer
    does not depend on how densely an outline is sampled); ``w >= h``; ``axis_deg`` is the angle
    of the axis along which ``w`` is measured, from the local x axis, in (-90, 90].
    """
    hull = xy[ConvexHull(xy).vertices]
    c = polygon_centroid(hull)
    x, y = (hull - c).T
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    ixx = ((y**2 + y * y1 + y1**2) * cross).sum()
    iyy = ((x**2 + x * x1 + x1**2) * cross).sum()
    ixy = ((x * y1 + 2 * x * y + 2 * x1 * y1 + x1 * y) * cross).sum()
    # Covariance-like matrix of the area: [[iyy, ixy/2], [ixy/2, ixx]] up to a common factor.
    cov = np.array([[iyy, ixy / 2.0], [ixy / 2.0, ixx]])
    evals, evecs = np.linalg.eigh(cov)
    major = evecs[:, int(np.argmax(evals))]
    minor = np.array([-major[1], major[0]])
    w = float(np.ptp((hull - c) @ major))
    h = float(np.ptp((hull - c) @ minor))
    if w < h:  # the largest moment's axis is not always the longest extent (a T, say)
        w, h, major = h, w, minor
    ang = math.degrees(math.atan2(major[1], major[0]))
    if ang <= -90.0:
        ang += 180.0
    elif ang > 90.0:
        ang -= 180.0
    return w, h, ang


def _rot2(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s], [s, c]])


# --------------------------------------------------------------------------- scene elements


@dataclass(frozen=True, eq=False)
class Surface:
    """A bounded plane: centre, in-plane unit axes ``u``/``v`` and the outward unit normal.

    Local coordinates ``(a, b)`` are metres along ``u`` and ``v`` from the centre; the surface
    spans ``|a| <= half_extent_m[0]``, ``|b| <= half_extent_m[1]``. The normal points out of the
    surface toward where an inspector stands (the side the spatial mesh faces).
    """

    name: str
    kind: SurfaceKind
    centre_m: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    half_extent_m: tuple[float, float]

    def to_world(self, ab: np.ndarray) -> np.ndarray:
        ab = np.asarray(ab, dtype=float)
        return self.centre_m + ab[..., :1] * self.u + ab[..., 1:2] * self.v

    def to_local(self, p: np.ndarray) -> np.ndarray:
        d = np.asarray(p, dtype=float) - self.centre_m
        return np.stack([d @ self.u, d @ self.v], axis=-1)

    def contains_local(self, ab: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        ab = np.asarray(ab, dtype=float)
        return (np.abs(ab[..., 0]) <= self.half_extent_m[0] - margin_m) & (
            np.abs(ab[..., 1]) <= self.half_extent_m[1] - margin_m
        )

    def transformed(self, r: np.ndarray, t: np.ndarray) -> Surface:
        return replace(
            self, centre_m=r @ self.centre_m + t, u=r @ self.u, v=r @ self.v, normal=r @ self.normal
        )


@dataclass(frozen=True, eq=False)
class DefectShape:
    """A defect outline in its own plane frame (metres, centred at its area centroid)."""

    name: str
    size: Literal["small", "large"]
    outline_m: np.ndarray  # (N, 2), counter-clockwise

    @property
    def area_m2(self) -> float:
        return polygon_area(self.outline_m)

    @property
    def hull_area_m2(self) -> float:
        return float(ConvexHull(self.outline_m).volume)

    @property
    def diameter_m(self) -> float:
        """Largest distance between two outline points (the longest side is never longer)."""
        d = self.outline_m[:, None, :] - self.outline_m[None, :, :]
        return float(np.sqrt((d**2).sum(-1)).max())

    def scaled(self, factor: float, size: Literal["small", "large"] | None = None) -> DefectShape:
        return DefectShape(self.name, size or self.size, self.outline_m * factor)


@dataclass(frozen=True, eq=False)
class Defect:
    """A defect lying on a surface, with its ground truth.

    ``outline_m`` holds the world vertices (N, 3); ``outline_local_m`` the same polygon in the
    surface's ``(a, b)`` coordinates. ``width_m``/``height_m``/``axis_deg`` are the convex hull's
    extents along its principal axes (``w >= h``), measured as the pipeline measures a hull
    (SPEC section 7.5), so they compare like for like.
    """

    name: str
    surface: str
    kind: SurfaceKind
    outline_m: np.ndarray
    outline_local_m: np.ndarray
    centre_m: np.ndarray  # area centroid, world
    normal: np.ndarray  # outward, unit
    rotation_deg: float  # in-plane rotation of the shape, from the surface's u toward v
    area_m2: float
    hull_area_m2: float
    width_m: float
    height_m: float
    axis_deg: float  # major axis angle in the surface's (a, b) frame, (-90, 90]
    shape: str = ""

    @property
    def radius_m(self) -> float:
        """Largest distance from the centre to the outline."""
        return float(np.linalg.norm(self.outline_m - self.centre_m, axis=1).max())

    @property
    def perimeter_m(self) -> float:
        return float(np.linalg.norm(np.roll(self.outline_m, -1, axis=0) - self.outline_m, axis=1).sum())

    @staticmethod
    def on_surface(
        surface: Surface,
        shape: DefectShape,
        centre_ab_m: tuple[float, float],
        rotation_deg: float = 0.0,
        name: str | None = None,
    ) -> Defect:
        local = shape.outline_m - polygon_centroid(shape.outline_m)
        ab = local @ _rot2(rotation_deg).T + np.asarray(centre_ab_m, dtype=float)
        if not surface.contains_local(ab).all():
            raise ValueError(f"defect {name or shape.name!r} does not fit on surface {surface.name!r}")
        w, h, axis = principal_extents(ab)
        return Defect(
            name=name or shape.name,
            surface=surface.name,
            kind=surface.kind,
            outline_m=surface.to_world(ab),
            outline_local_m=ab,
            centre_m=surface.to_world(polygon_centroid(ab)),
            normal=surface.normal.copy(),
            rotation_deg=rotation_deg,
            area_m2=polygon_area(ab),
            hull_area_m2=float(ConvexHull(ab).volume),
            width_m=w,
            height_m=h,
            axis_deg=axis,
            shape=shape.name,
        )

    def transformed(self, r: np.ndarray, t: np.ndarray) -> Defect:
        return replace(
            self, outline_m=self.outline_m @ r.T + t, centre_m=r @ self.centre_m + t, normal=r @ self.normal
        )


DistractorKind = Literal["stain", "bolt", "joint", "patch"]


@dataclass(frozen=True, eq=False)
class Distractor:
    """A small non-defect feature that catches the eye: a stain, a bolt head, a joint."""

    name: str
    kind: DistractorKind
    surface: str
    centre_m: np.ndarray
    size_m: float

    def transformed(self, r: np.ndarray, t: np.ndarray) -> Distractor:
        return replace(self, centre_m=r @ self.centre_m + t)


@dataclass(frozen=True)
class ScanRegion:
    """The part of a surface the inspector is asked to inspect, in its local (a, b) metres."""

    surface: str
    a_range_m: tuple[float, float]
    b_range_m: tuple[float, float]


@dataclass(frozen=True, eq=False)
class Scene:
    """Surfaces to cast gaze rays against, the defects and distractors on them, the viewpoint.

    ``viewpoint_m`` is the inspector's eye position and ``forward`` the horizontal unit
    direction they face; the inspector model expresses head sway and its noise axes relative to
    these, so a rigidly moved scene yields rigidly moved gaze.
    """

    name: str
    surfaces: tuple[Surface, ...]
    defects: tuple[Defect, ...]
    distractors: tuple[Distractor, ...]
    scan_region: ScanRegion
    viewpoint_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    forward: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def surface(self, name: str) -> Surface:
        for s in self.surfaces:
            if s.name == name:
                return s
        raise KeyError(name)

    def cast(self, origin, direction) -> tuple[np.ndarray, np.ndarray] | None:
        """Nearest surface hit of one ray: ``(hit, normal)`` in H, or None when it meets nothing."""
        hits, normals, idx = self.cast_many(np.asarray(origin, float)[None], np.asarray(direction, float)[None])
        if idx[0] < 0:
            return None
        return hits[0], normals[0]

    def cast_many(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`cast` over (N, 3) rays: hits and normals (NaN rows on a miss), surface index (-1)."""
        o = np.asarray(origins, dtype=float).reshape(-1, 3)
        d = np.asarray(directions, dtype=float).reshape(-1, 3)
        n = len(o)
        best_t = np.full(n, np.inf)
        best_i = np.full(n, -1)
        for i, s in enumerate(self.surfaces):
            denom = d @ s.normal
            with np.errstate(divide="ignore", invalid="ignore"):
                t = ((s.centre_m - o) @ s.normal) / denom
            ok = (np.abs(denom) > _EPS) & (t > 1e-9)
            p = o + np.where(ok, t, 0.0)[:, None] * d
            ok &= s.contains_local(s.to_local(p))
            closer = ok & (t < best_t)
            best_t[closer] = t[closer]
            best_i[closer] = i
        hits = np.full((n, 3), np.nan)
        normals = np.full((n, 3), np.nan)
        m = best_i >= 0
        hits[m] = o[m] + best_t[m, None] * d[m]
        if m.any():
            all_normals = np.stack([s.normal for s in self.surfaces])
            normals[m] = all_normals[best_i[m]]
        return hits, normals, best_i

    def transformed(self, yaw_deg: float, translation_m=(0.0, 0.0, 0.0)) -> Scene:
        """The scene moved rigidly: a yaw about gravity (``Ry``), then a translation, in H."""
        r = yaw_matrix(yaw_deg)
        t = np.asarray(translation_m, dtype=float)
        return replace(
            self,
            surfaces=tuple(s.transformed(r, t) for s in self.surfaces),
            defects=tuple(d.transformed(r, t) for d in self.defects),
            distractors=tuple(x.transformed(r, t) for x in self.distractors),
            viewpoint_m=r @ self.viewpoint_m + t,
            forward=r @ self.forward,
        )


# --------------------------------------------------------------------------- surfaces


def wall(name: str, centre_m, width_m: float, height_m: float) -> Surface:
    """A vertical wall facing the inspector at the origin looking along +z (normal -z)."""
    return Surface(
        name,
        "wall",
        np.asarray(centre_m, dtype=float),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        np.array([0.0, 0.0, -1.0]),
        (width_m / 2, height_m / 2),
    )


def ceiling(name: str, centre_m, width_m: float, depth_m: float) -> Surface:
    """A horizontal ceiling/soffit above the inspector (normal +y, pointing down)."""
    return Surface(
        name,
        "ceiling",
        np.asarray(centre_m, dtype=float),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 0.0, 1.0]),
        np.array([0.0, 1.0, 0.0]),
        (width_m / 2, depth_m / 2),
    )


def floor(name: str, centre_m, width_m: float, depth_m: float) -> Surface:
    """A horizontal floor/deck below the inspector (normal -y, pointing up)."""
    return Surface(
        name,
        "floor",
        np.asarray(centre_m, dtype=float),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 0.0, 1.0]),
        np.array([0.0, -1.0, 0.0]),
        (width_m / 2, depth_m / 2),
    )


# --------------------------------------------------------------------------- shapes


def _closed(pts) -> np.ndarray:
    """Outline as a float array, counter-clockwise, centred at its area centroid."""
    p = np.asarray(pts, dtype=float)
    x, y = p[:, 0], p[:, 1]
    if np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) < 0:
        p = p[::-1]
    return p - polygon_centroid(p)


def rectangle(w: float, h: float) -> np.ndarray:
    return _closed([(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)])


def ellipse(a: float, b: float, n: int = 48) -> np.ndarray:
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return _closed(np.stack([a * np.cos(th), b * np.sin(th)], axis=1))


def regular_polygon(r: float, n: int) -> np.ndarray:
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + np.pi / n
    return _closed(np.stack([r * np.cos(th), r * np.sin(th)], axis=1))


def radial_blob(seed: int, n: int, roughness: float, harmonics: int = 0) -> np.ndarray:
    """An irregular star-shaped outline (spall-like): radius 1 +- ``roughness`` per vertex."""
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    if harmonics:
        r = np.ones(n)
        for k in range(2, 2 + harmonics):
            r += roughness / k * np.cos(k * th + rng.uniform(0, 2 * np.pi))
    else:
        th = th + rng.uniform(-0.3, 0.3, n) * (2 * np.pi / n)
        r = 1.0 + rng.uniform(-roughness, roughness, n)
    return _closed(np.stack([r * np.cos(th), r * np.sin(th)], axis=1))


def band(path, width: float) -> np.ndarray:
    """A polyline thickened to ``width`` (mitred corners): a crack zone or a long spall."""
    p = np.asarray(path, dtype=float)
    seg = _unit(np.diff(p, axis=0))
    nrm = np.stack([-seg[:, 1], seg[:, 0]], axis=1)
    offs = []
    for i in range(len(p)):
        if i == 0:
            m = nrm[0]
        elif i == len(p) - 1:
            m = nrm[-1]
        else:
            m = _unit(nrm[i - 1] + nrm[i])
            m = m / max(float(m @ nrm[i]), 0.3)
        offs.append(m * width / 2)
    offs = np.asarray(offs)
    return _closed(np.concatenate([p + offs, (p - offs)[::-1]]))


_TABLE3_SMALL: tuple[tuple[str, np.ndarray, float], ...] = (
    # name, outline (any scale), target area m^2 (600-1400 cm^2); the diameter cap applies after
    ("square", rectangle(1, 1), 0.090),
    ("rectangle", rectangle(2, 1), 0.080),
    ("rectangle_long", rectangle(3.2, 1), 0.064),
    ("circle", ellipse(1, 1, 40), 0.120),
    ("ellipse", ellipse(2, 1), 0.088),
    ("ellipse_long", ellipse(3, 1), 0.062),
    ("l_shape", _closed([(0, 0), (1, 0), (1, 0.45), (0.45, 0.45), (0.45, 1), (0, 1)]), 0.085),
    ("t_shape", _closed([(-1, 1), (1, 1), (1, 0.6), (0.2, 0.6), (0.2, -0.9), (-0.2, -0.9), (-0.2, 0.6), (-1, 0.6)]), 0.075),
    ("triangle", regular_polygon(1, 3), 0.075),
    ("hexagon", regular_polygon(1, 6), 0.125),
    ("spall_a", radial_blob(11, 9, 0.3), 0.100),
    ("spall_b", radial_blob(23, 12, 0.25), 0.115),
    ("blob", radial_blob(37, 40, 0.35, harmonics=4), 0.105),
    ("crescent", _closed(np.concatenate([ellipse(1, 1, 32)[8:25], 0.55 * ellipse(1, 1, 32)[24:7:-1]])), 0.070),
    ("crack_band", band([(-1, -0.1), (0, 0.1), (1, -0.05)], 0.56), 0.066),
    ("crack_zigzag", band([(-1, 0), (-0.35, 0.22), (0.3, -0.18), (1, 0.08)], 0.6), 0.068),
)


def table3_shapes(size: Literal["small", "large", "both"] = "both") -> list[DefectShape]:
    """The 16 defect outlines of the paper's Table III, small and/or large.

    Small: area 600-1400 cm^2 and longest extent (the outline's diameter) under 50 cm, as the
    paper's defect-inspection experiment specifies. Large: the same outline at 4x the area
    (2x linear). ``"both"`` gives the 16 small ones, then the 16 large ones.
    """
    small: list[DefectShape] = []
    for name, outline, target_area in _TABLE3_SMALL:
        s = DefectShape(name, "small", outline)
        s = s.scaled(math.sqrt(target_area / s.area_m2))
        if s.diameter_m > 0.49:
            s = s.scaled(0.49 / s.diameter_m)
        small.append(s)
    large = [s.scaled(2.0, "large") for s in small]
    return {"small": small, "large": large, "both": small + large}[size]


# --------------------------------------------------------------------------- ready-made scenes


_DISTRACTOR_SIZES_M: dict[DistractorKind, tuple[float, float]] = {
    "stain": (0.05, 0.15),
    "bolt": (0.02, 0.04),
    "joint": (0.02, 0.03),
    "patch": (0.06, 0.12),
}


def _scatter_distractors(
    rng: np.random.Generator,
    surface: Surface,
    count: int,
    avoid_ab: list[tuple[float, float, float]],
    region: ScanRegion,
    prefix: str = "d",
) -> tuple[Distractor, ...]:
    """``count`` distractors at random in the region, keeping clear of ``(a, b, radius)`` discs."""
    kinds: tuple[DistractorKind, ...] = ("stain", "bolt", "joint", "patch")
    out: list[Distractor] = []
    taken = list(avoid_ab)
    for _ in range(count * 50):
        if len(out) == count:
            break
        a = rng.uniform(region.a_range_m[0] + 0.05, region.a_range_m[1] - 0.05)
        b = rng.uniform(region.b_range_m[0] + 0.05, region.b_range_m[1] - 0.05)
        if any(math.hypot(a - x, b - y) < r + 0.12 for x, y, r in taken):
            continue
        kind = kinds[int(rng.integers(len(kinds)))]
        size = float(rng.uniform(*_DISTRACTOR_SIZES_M[kind]))
        out.append(Distractor(f"{prefix}{len(out)}", kind, surface.name, surface.to_world(np.array([a, b])), size))
        taken.append((a, b, size / 2))
    return tuple(out)


def _wall_scene(name: str, distance_m: float) -> tuple[Surface, Surface, ScanRegion]:
    """A 3.5 m x 2 m wall ``distance_m`` ahead (centre 0.2 m below eye height) and the floor."""
    w = wall("wall", (0.0, 0.2, distance_m), 3.5, 2.0)
    f = floor("floor", (0.0, 1.6, distance_m / 2), 8.0, distance_m + 4.0)
    return w, f, ScanRegion("wall", (-1.75, 1.75), (-1.0, 1.0))


def demo_scene(distance_m: float = 1.5) -> Scene:
    """A 3.5 m x 2 m wall ``distance_m`` ahead (default 1.5 m) with three 20-40 cm defects and a
    dozen distractors; the defects and distractors keep their places on the wall at any distance.

    At 1.5 m the paper's metric thresholds (MSL <= 0.15 m for inspecting) are reachable by
    boundary tracing; 3.5 m and 5 m are where a drone can pass between the inspector and the
    wall (the distance table of ``gaze-inspect evaluate``).
    """
    if not (math.isfinite(distance_m) and distance_m > 0):
        raise ValueError(f"distance_m must be a positive finite number, got {distance_m!r}")
    w, f, region = _wall_scene("demo", distance_m)
    defects = (
        Defect.on_surface(w, DefectShape("spall", "small", radial_blob(5, 10, 0.28) * 0.15), (-0.8, -0.45), 15.0, "spall"),
        Defect.on_surface(w, DefectShape("efflorescence", "small", ellipse(0.19, 0.10)), (0.1, 0.45), 25.0, "efflorescence"),
        Defect.on_surface(w, DefectShape("delamination", "small", rectangle(0.28, 0.22)), (0.85, -0.3), 10.0, "delamination"),
    )
    avoid = [(*d.outline_local_m.mean(axis=0), d.radius_m + 0.1) for d in defects]
    distractors = _scatter_distractors(np.random.default_rng(2024), w, 12, avoid, region)
    return Scene("demo" if distance_m == 1.5 else f"demo_{distance_m:g}m", (w, f), defects, distractors, region)


def table2_scenes(distance_m: float = 1.5, seed: int = 2) -> tuple[Scene, Scene, Scene]:
    """The attention-level test (paper, Table II): three scenes with 3, 2 and 1 defects.

    Each is the 3.5 m x 2 m wall with randomly placed ~10 cm defects (8-12 cm across, irregular)
    and 24 distractors. The paper does not give the viewing distance; 1.5 m is the default.
    """
    scenes = []
    for k, n_defects in enumerate((3, 2, 1)):
        rng = np.random.default_rng([seed, k])
        w, f, region = _wall_scene(f"table2_{k + 1}", distance_m)
        defects: list[Defect] = []
        while len(defects) < n_defects:
            a, b = rng.uniform(-1.5, 1.5), rng.uniform(-0.8, 0.8)
            if any(math.hypot(a - d.outline_local_m[:, 0].mean(), b - d.outline_local_m[:, 1].mean()) < 0.7 for d in defects):
                continue
            across = rng.uniform(0.08, 0.12)
            shape = DefectShape("blob", "small", radial_blob(int(rng.integers(1 << 30)), 9, 0.25) * across / 2)
            defects.append(Defect.on_surface(w, shape, (a, b), float(rng.uniform(-90, 90)), f"defect{len(defects)}"))
        avoid = [(*d.outline_local_m.mean(axis=0), d.radius_m + 0.1) for d in defects]
        distractors = _scatter_distractors(rng, w, 24, avoid, region)
        scenes.append(Scene(f"table2_{k + 1}", (w, f), tuple(defects), distractors, region))
    return scenes[0], scenes[1], scenes[2]


def placed(
    shape: DefectShape,
    surface: Literal["wall", "ceiling"] = "wall",
    distance_m: float = 1.5,
    rotation_deg: float = 0.0,
    elevation_deg: float = 60.0,
    distractors: int = 4,
    seed: int = 0,
) -> Scene:
    """One Table III defect at ``distance_m`` from the eye, on a wall or a ceiling.

    Wall: the defect is straight ahead at eye height on a 6 m x 4 m wall. Ceiling: it is on a
    soffit ahead and above, seen at ``elevation_deg`` above the horizon (the ceiling is
    ``distance_m * sin(elevation)`` above the eye), since nobody inspects by staring straight up.
    The scan region is the surrounding +-20 deg x +-14 deg or so (at least 1.2 m x 0.8 m).
    """
    if surface == "wall":
        s = wall("wall", (0.0, 0.0, distance_m), 6.0, 4.0)
        centre_ab = (0.0, 0.0)
    elif surface == "ceiling":
        el = math.radians(elevation_deg)
        s = ceiling("ceiling", (0.0, -distance_m * math.sin(el), distance_m * math.cos(el)), 6.0, 6.0)
        centre_ab = (0.0, 0.0)
    else:
        raise ValueError(f"surface must be 'wall' or 'ceiling', not {surface!r}")
    d = Defect.on_surface(s, shape, centre_ab, rotation_deg, shape.name)
    ha = min(max(0.6, distance_m * math.tan(math.radians(20))), s.half_extent_m[0] - 0.1)
    hb = min(max(0.4, distance_m * math.tan(math.radians(14))), s.half_extent_m[1] - 0.1)
    region = ScanRegion(s.name, (-ha, ha), (-hb, hb))
    rng = np.random.default_rng([seed, 3])
    ds = _scatter_distractors(rng, s, distractors, [(*centre_ab, d.radius_m + 0.1)], region)
    return Scene(f"table3_{shape.name}_{shape.size}_{surface}_{distance_m:g}m", (s,), (d,), ds, region)
