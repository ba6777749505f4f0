"""dqtool-cor: skinning with optimized centres of rotation (Le and Hodgins, SIGGRAPH 2016), method ``cor``.

The centres are precomputed once per bind mesh and weights (:mod:`dqtool_cor.centres`), kept in the job's
``cache`` for the primitive's next frame batches and on disk under a content hash (:mod:`dqtool_cor.cache`); the
deformation is :mod:`dqtool_cor.deform`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

import dqtool
from dqtool.extension import Deformed, InputError, Param, SkinningJob, UsageError, check_options, job_influences

from . import cache
from .centres import EPSILON, MIN_EPSILON, SIGMA, optimized_centres
from .deform import bind_mesh, cor_skin
from .progress import progress_bar

__all__ = ["CentresOfRotationSkinning", "Centres", "job_centres", "register_skinning_methods"]


@dataclass
class Centres:
    """A primitive's centres, as kept in ``job.cache``.

    Attributes:
        centres: ``(N, 3)`` float64 centres in bind space (the space of ``job.positions``), NaN rows for vertices
            without one: what the disk cache holds.
        bind: the same with the vertex's bind position where it has no centre (what the deformation uses).
        has_centre: ``(N,)`` bool.
        source: ``"computed"`` or ``"disk"``: where ``centres`` came from for the first batch.
        key: the content hash (the disk file's name).
        seconds: time spent getting them (precompute or disk read).
    """

    centres: np.ndarray
    bind: np.ndarray
    has_centre: np.ndarray
    source: str
    key: str
    seconds: float


def _triangles(job: SkinningJob, vertex_count: int) -> np.ndarray:
    triangles = np.asarray(job.triangles, dtype=np.int64).reshape(-1, 3)
    if triangles.size and (triangles.min() < 0 or triangles.max() >= vertex_count):
        raise InputError(f"triangle indices must lie in 0..{vertex_count - 1}")
    return triangles


def job_centres(job: SkinningJob, sigma: float = SIGMA, epsilon: float = EPSILON) -> tuple[Centres, str]:
    """The job's centres: from ``job.cache``, else the disk cache, else computed (and written to both).

    Returns:
        (the centres, ``"memory"``, ``"disk"`` or ``"computed"``).
    """
    key = ("cor", "centres", float(sigma), float(epsilon))
    if key in job.cache:
        return job.cache[key], "memory"
    joints, weights = job_influences(job)
    started = time.perf_counter()
    mesh, identity = bind_mesh(job, joints, weights)
    triangles = _triangles(job, len(joints))
    digest = cache.content_key(identity, triangles, joints, weights, sigma, epsilon)
    centres = cache.load(digest, len(joints))
    source = "disk"
    if centres is None:
        source = "computed"
        with progress_bar(f"cor: centres of rotation ({len(joints)} vertices)") as update:
            centres = optimized_centres(mesh, triangles, joints, weights, sigma, epsilon, progress=update)
        cache.save(digest, centres)
    has = np.isfinite(centres).all(axis=1)
    bind = np.where(has[:, None], centres, mesh)
    entry = Centres(centres, bind, has, source, digest, time.perf_counter() - started)
    job.cache[key] = entry
    return entry, source


def _positive(name: str, value: Any, least: float = 0.0) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"cor: {name} must be a number, got {value!r}") from None
    if not math.isfinite(value) or value <= 0 or value < least:
        bound = f"at least {least}" if least else "positive"
        raise UsageError(f"cor: {name} must be {bound}, got {value}")
    return value


class CentresOfRotationSkinning:
    """The ``cor`` method."""

    name = "cor"
    description = "Skinning with optimized centres of rotation (Le and Hodgins 2016)."
    params: tuple[Param, ...] = (
        Param("sigma", SIGMA, "width of the weight-similarity kernel"),
        Param("epsilon", EPSILON, f"subdivide until neighbouring weights differ by at most this (>= {MIN_EPSILON})"),
    )

    def deform(self, job: SkinningJob, **options: Any) -> Deformed:
        options = check_options(self, options)
        sigma = _positive("sigma", options["sigma"])
        epsilon = _positive("epsilon", options["epsilon"], MIN_EPSILON)
        joints, weights = job_influences(job)
        centres, source = job_centres(job, sigma, epsilon)
        deformed = cor_skin(job, joints, weights, centres.bind)
        deformed.stats = {
            "centred_vertices": int(centres.has_centre.sum()),
            "linear_vertices": int((~centres.has_centre).sum()),
            "centres": source,
            "centres_seconds": centres.seconds if source != "memory" else 0.0,
        }
        return deformed


@dqtool.hookimpl
def register_skinning_methods(register):
    register(CentresOfRotationSkinning())
