"""Fixation detectors, one module each, streaming and batch, all giving ``Fixation`` (SPEC section 4):

- ``idt``: the paper's 3D dispersion threshold (``FixationDetector``), the default;
- ``ivt``: a velocity threshold on the 3D gaze direction (``VelocityFixationDetector``).

``[pipeline.fixation] method`` picks one; ``make_detector`` and ``detect_fixations`` follow it.
"""

from __future__ import annotations

import numpy as np

from pipeline.config import PipelineConfig
from pipeline.fixations import idt, ivt
from pipeline.fixations.common import StreamingDetector, unit_normal
from pipeline.fixations.idt import FixationDetector
from pipeline.fixations.ivt import VelocityFixationDetector
from pipeline.types import Fixation

__all__ = ["FixationDetector", "StreamingDetector", "VelocityFixationDetector", "detect_fixations", "make_detector",
           "unit_normal"]

_METHODS = {"idt": (FixationDetector, idt.detect_fixations), "ivt": (VelocityFixationDetector, ivt.detect_fixations)}


def make_detector(config: PipelineConfig | None = None) -> StreamingDetector:
    """The streaming detector ``config.fixation.method`` names."""
    cfg = config or PipelineConfig()
    return _METHODS[cfg.fixation.method][0](cfg)


def detect_fixations(t: np.ndarray, origin: np.ndarray, hit: np.ndarray, normal: np.ndarray, *,
                     config: PipelineConfig | None = None, flush: bool = False) -> list[Fixation]:
    """All fixations of a validated stream in H by the configured method's batch function:
    exactly what ``make_detector(config)`` returns pushed the same samples one by one (and,
    with ``flush=True``, then flushed)."""
    cfg = config or PipelineConfig()
    return _METHODS[cfg.fixation.method][1](t, origin, hit, normal, config=cfg, flush=flush)
