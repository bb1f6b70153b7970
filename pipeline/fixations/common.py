"""What the fixation detectors share: the fixation's unit normal, the open candidate tuple, the
sphere radius factor, and the batch functions' last step (``Fixation`` objects from sums
accumulated in the streaming order)."""

from __future__ import annotations

import math

import numpy as np

from pipeline.attention import OpenCandidate
from pipeline.config import PipelineConfig
from pipeline.types import Fixation, Vec3

open_candidate_tuple = tuple.__new__  # OpenCandidate(...) without NamedTuple's Python-level __new__

__all__ = ["OpenCandidate", "fixations_from_sums", "open_candidate_tuple", "sphere_k2", "unit_normal"]


def unit_normal(nx: float, ny: float, nz: float, centre: Vec3, origin: Vec3) -> Vec3:
    """The normalised sum of a fixation's normals; if they cancel out (a mesh seen edge-on),
    the direction from the centre toward the eye (the surface faces the viewer); if even that
    is zero, -z."""
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm > 0.0:
        return (nx / norm, ny / norm, nz / norm)
    fx, fy, fz = origin[0] - centre[0], origin[1] - centre[1], origin[2] - centre[2]
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    return (fx / norm, fy / norm, fz / norm) if norm > 0.0 else (0.0, 0.0, -1.0)


def sphere_k2(config: PipelineConfig) -> float:
    """``tan^2(diameter/2)``: the squared sphere radius per metre of eye distance."""
    return math.tan(math.radians(config.fixation.diameter_deg / 2.0)) ** 2


def fixations_from_sums(sums: np.ndarray, counts: np.ndarray, t_start: np.ndarray, t_end: np.ndarray,
                        cfg: PipelineConfig) -> list[Fixation]:
    """``Fixation`` objects, indexed 0, 1, ..., from each fixation's sums of its samples' hits,
    eye origins and unit normals (rows of ``sums``, 9 columns, accumulated in the streaming
    order), sample counts and first/last sample times, with the streaming detectors' arithmetic
    (``centre = S / n``, the normal by ``unit_normal``, ``duration = t_end - t_start + dt``)."""
    nf = counts.astype(np.float64)
    centre = sums[:, 0:3] / nf[:, None]
    mean_origin = sums[:, 3:6] / nf[:, None]
    nx, ny, nz = sums[:, 6], sums[:, 7], sums[:, 8]
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = sums[:, 6:9] / norm[:, None]
    for k in np.flatnonzero(~(norm > 0.0)).tolist():  # normals that cancel out: rare
        unit[k] = unit_normal(0.0, 0.0, 0.0, tuple(centre[k].tolist()), tuple(mean_origin[k].tolist()))
    duration = (t_end - t_start) + cfg.sample_interval_s
    return list(map(Fixation, range(len(counts)), map(tuple, centre.tolist()), map(tuple, unit.tolist()),
                    map(tuple, mean_origin.tolist()), t_start.tolist(), t_end.tolist(), duration.tolist(),
                    counts.tolist()))
