"""Which path skins a job: the compiled kernels (:mod:`dqtool.skinning.kernels`, numba) or numpy.

``DQTOOL_ACCELERATOR`` chooses: ``numpy`` (never compile), ``numba`` (always, when numba is installed), or ``auto``
(the default): the kernels for a job of at least ``AUTO_VERTEX_FRAMES`` vertex-frames.  A small job (one pose
of a small asset, the tests' rigs) so never waits for numba's import and the kernels' loading.  A bake decides
once for its whole clip by cost (:func:`cheaper_on_kernels`: the measured cost per vertex-frame of each path, and
the kernels' loading unless they are loaded already) and records the decision in each primitive's job cache
(:func:`decide`), so all its batches go the same way.  Without
numba everything runs on numpy.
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

KERNEL_LOAD_SECONDS = 0.75
"""What the kernels cost before their first vertex: importing numba and loading the cached kernels (once per
process; nothing once they are loaded)."""

BAKE_SECONDS_PER_VERTEX_FRAME = {"full": (0.3e-6, 0.15e-6), "corrective": (0.55e-6, 0.3e-6)}
"""A whole bake's cost per vertex-frame on (numpy, the kernels), posing, deltas and encoding together, measured on
the bent cylinder with dqs-bc (``benchmarks/RESULTS.md``, "Whole bakes"; ``full`` stands for a point cache too):
a bake goes to the kernels where they cost less than numpy, their loading included (:func:`cheaper_on_kernels`)."""


def cheaper_on_kernels(vertex_frames: int, mode: str = "full") -> bool:
    """Whether a bake of ``vertex_frames`` in ``mode`` costs less on the kernels than on numpy, counting their
    loading unless this process has loaded them already."""
    on_numpy, on_kernels = BAKE_SECONDS_PER_VERTEX_FRAME.get(mode, BAKE_SECONDS_PER_VERTEX_FRAME["full"])
    loading = 0.0 if loaded() else KERNEL_LOAD_SECONDS
    return vertex_frames * on_kernels + loading < vertex_frames * on_numpy


def loaded() -> bool:
    """True when this process has imported the kernels (and numba) already."""
    import sys

    return __package__ + ".kernels" in sys.modules


DECISION_KEY = ("pipeline", "kernels")
"""Key of ``SkinningJob.cache`` holding a task's decision (True: the kernels) for all its jobs."""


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


def use_kernels(
    vertex_frames: int,
    cache: dict[Any, Any] | None = None,
    threshold: int = AUTO_VERTEX_FRAMES,
    bake_mode: str | None = None,
) -> bool:
    """Whether a job of ``vertex_frames`` (with its ``SkinningJob.cache``, which may hold its task's decision)
    runs on the compiled kernels: at ``threshold`` vertex-frames or more, or for a bake (``bake_mode``) where
    :func:`cheaper_on_kernels` says so."""
    mode = choice()
    if mode == "numpy" or not available():
        return False
    if mode == "numba":
        return True
    if cache is not None and DECISION_KEY in cache:
        wanted = bool(cache[DECISION_KEY])
    elif bake_mode is not None:
        wanted = cheaper_on_kernels(vertex_frames, bake_mode)
    else:
        wanted = vertex_frames >= threshold
    return wanted and loadable()


@functools.cache
def loadable() -> bool:
    """True when the kernels import (numba installed but broken, say for a numpy it does not support yet, gives
    one warning on stderr and the numpy path)."""
    try:
        kernels()
    except Exception as error:  # any failure of a third-party import: fall back, never stop the command
        import sys

        print(
            f"dqtool: warning: the compiled kernels are unavailable ({error.__class__.__name__}: {error}); "
            "skinning on numpy",
            file=sys.stderr,
        )
        return False
    return True


def decide(cache: dict[Any, Any], compiled: bool) -> None:
    """Record a task's decision in a primitive's cache (every frame batch of a bake goes the same way)."""
    cache[DECISION_KEY] = bool(compiled)


def influence_cached(cache: dict[Any, Any], key: Any, inputs: tuple, compute):
    """``compute()``, kept in a job's cache for the next frame batch of the same primitive.

    What depends only on the influences (pivots, ranks, pairs) is computed once per bake.  The entry remembers the
    influences it was computed from (the arrays themselves, not copies: copying 14 MB would cost more than a
    batch's check) and is recomputed when they differ in value (a cache dict shared between jobs whose weights
    differ, as ``dataclasses.replace`` makes them); only changing those very arrays in place between two calls
    would go unseen.

    Args:
        inputs: the arrays the value is computed from (joints, weights, radii...).
    """
    import numpy as np

    entry = cache.get(key)
    if (
        entry is not None
        and len(entry[0]) == len(inputs)
        and all(np.array_equal(a, b) for a, b in zip(entry[0], inputs))
    ):
        return entry[1]
    value = compute()
    cache[key] = (tuple(inputs), value)
    return value
