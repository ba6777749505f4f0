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

usd-core is imported only by these modules, and only when one of these functions runs.  The names are imported
from their modules on first use (PEP 562), so a point cache does not load the rig writer, nor a read the writers.
"""

from __future__ import annotations

from types import MappingProxyType

from ...lazy_names import lazy_names

_MODULE_OF = MappingProxyType(
    {
        "CacheMesh": ".pointcache",
        "PointCacheWriter": ".pointcache",
        "cache_meshes": ".pointcache",
        "write_point_cache": ".pointcache",
        "read_usd": ".reader",
        "StageSettings": ".stage",
        "write_usd": ".writer",
    }
)

__all__ = sorted(_MODULE_OF)


__getattr__, __dir__ = lazy_names(__name__, _MODULE_OF)
