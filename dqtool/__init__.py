"""dqtool: dual quaternion skinning with bulge compensation for skinned glTF 2.0 and USD assets."""

from __future__ import annotations

import pluggy

__version__ = "0.1.0"

hookimpl = pluggy.HookimplMarker("dqtool")
"""Decorate a plugin's hook implementations with this (``@dqtool.hookimpl``)."""

__all__ = ["__version__", "hookimpl"]
