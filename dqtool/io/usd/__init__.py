"""USD as a first-class format: UsdSkel rigs in and out, and point caches for ``dqtool bake``.

- :func:`read_usd` (:mod:`dqtool.io.usd.reader`): a stage's SkelRoots, Skeletons, SkelAnimations, skinned and rigid
  meshes and blend shapes into the rig model.  How USD's spaces map onto the model's glTF conventions, and what
  is repaired or left out, is documented there.
- :func:`write_usd` (:mod:`dqtool.io.usd.writer`): the rig model as a UsdSkel stage, its prims authored by
  :mod:`~dqtool.io.usd.skeleton`, :mod:`~dqtool.io.usd.skelanimation`, :mod:`~dqtool.io.usd.meshes` and
  :mod:`~dqtool.io.usd.blendshapes`; the stage metadata and start (:class:`StageSettings`) in
  :mod:`dqtool.io.usd.stage`, which the point cache writer shares.
- :func:`write_point_cache` (:mod:`dqtool.io.usd.pointcache`): posed meshes as time-sampled UsdGeom meshes
  (:class:`PointCacheWriter` takes them a batch of frames at a time).

usd-core is imported only by these modules, and only when one of these functions runs.
"""

from __future__ import annotations

from .pointcache import CacheMesh, PointCacheWriter, cache_meshes, write_point_cache
from .reader import read_usd
from .writer import StageSettings, write_usd

__all__ = [
    "CacheMesh",
    "PointCacheWriter",
    "StageSettings",
    "cache_meshes",
    "read_usd",
    "write_point_cache",
    "write_usd",
]
