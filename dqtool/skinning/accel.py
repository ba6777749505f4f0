"""Which path skins a job: the compiled kernels (:mod:`dqtool.skinning.kernels`, numba) or numpy.

``DQTOOL_ACCELERATOR`` chooses: ``numpy`` (never compile), ``numba`` (always, when numba is installed), or ``auto``
(the default): the kernels for a job of at least ``AUTO_VERTEX_FRAMES`` vertex-frames.  A small job (one pose
of a small asset, the tests' rigs) so never waits for numba's import and the kernels' loading; a bake passes its
whole clip's size as a hint (:func:`work_hint`), so all its batches take the kernels.  Without numba everything
runs on numpy.
"""

from __future__ import annotations

import functools
import os
from typing import Any

ENV = "DQTOOL_ACCELERATOR"
CHOICES = ("auto", "numpy", "numba")
AUTO_VERTEX_FRAMES = 4_000_000
"""From about here numpy takes longer (about 0.5 s) than importing numba and loading the cached kernels (about
0.75 s together, once per process) plus the kernels' own time."""

HINT_KEY = ("pipeline", "vertex-frames")
"""Key of ``SkinningJob.cache`` where a caller says how many vertex-frames the whole task skins."""

def choice() -> str:
    value = os.environ.get(ENV, "auto").strip().lower() or "auto"
    return value if value in CHOICES else "auto"


@functools.cache
def available() -> bool:
    """True when numba can be imported (checked without importing it)."""
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def kernels():
    """The kernels module (importing numba, and loading or compiling the kernels)."""
    from . import kernels as module

    return module


def use_kernels(vertex_frames: int, cache: dict[Any, Any] | None = None) -> bool:
    """Whether a job of ``vertex_frames`` (with its ``SkinningJob.cache``) runs on the compiled kernels."""
    mode = choice()
    if mode == "numpy" or not available():
        return False
    if mode == "numba":
        return True
    hint = 0 if cache is None else int(cache.get(HINT_KEY, 0))
    return max(vertex_frames, hint) >= AUTO_VERTEX_FRAMES


def work_hint(cache: dict[Any, Any], vertex_frames: int) -> None:
    """Record in a primitive's cache that the task skins ``vertex_frames`` in all (frame batches of a bake)."""
    cache[HINT_KEY] = max(int(vertex_frames), int(cache.get(HINT_KEY, 0)))


def influence_cached(cache: dict[Any, Any], key: Any, inputs: tuple, compute):
    """``compute()``, kept in a job's cache for the next frame batch of the same primitive.

    What depends only on the influences (pivots, ranks, pairs) is computed once per bake.  The entry remembers the
    influences it was computed from and is recomputed when they differ (a cache dict shared between jobs whose
    weights differ, as ``dataclasses.replace`` makes them), so it can never answer for other weights.

    Args:
        inputs: the arrays the value is computed from (joints, weights, radii...).
    """
    import numpy as np

    entry = cache.get(key)
    if entry is not None and len(entry[0]) == len(inputs) and all(
            np.array_equal(a, b) for a, b in zip(entry[0], inputs)):
        return entry[1]
    value = compute()
    cache[key] = (tuple(np.array(a, copy=True) for a in inputs), value)
    return value
