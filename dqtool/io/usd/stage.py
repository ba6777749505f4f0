"""The stage a USD writer starts from and the metadata it authors on it.

:class:`StageSettings` holds the stage-level metadata (up axis, metersPerUnit, time codes and frames per second,
default prim, customLayerData) and the USD input to start from; :func:`open_base` opens that start (a flattened copy
of the USD input, else a new anonymous layer) and :func:`export` saves the result as text, crate or a package.
The rig writer (:mod:`dqtool.io.usd.writer`) and the point cache writer (:mod:`dqtool.io.usd.pointcache`) share it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import UsageError
from ...model import Asset
from .layers import open_stage, usd_diagnostics
from .materials import Looks
from .package import export as export_package
from .values import identifier

DEFAULT_TIME_CODES_PER_SECOND = 30.0
ROOT_NAME = "Root"


@dataclass
class StageSettings:
    """Stage-level metadata a writer authors, and the USD input to start from.

    Attributes:
        up_axis: ``"Y"`` or ``"Z"``.
        meters_per_unit: linear scale of the stage.
        time_codes_per_second: time codes per second (time code = seconds · this).
        frames_per_second: playback rate hint.
        default_prim: name of the root prim (a new stage's SkelRoot or Xform).
        source: the USD file the asset was read from, when it still exists: writers start from a flattened copy.
        custom_layer_data: entries for the root layer's customLayerData (``passthrough["usd_custom_layer_data"]``).
        source_external_paths: the source was read with external paths allowed (``passthrough["usd"]
            ["externalPathsAllowed"]``), so it is opened again so.
        source_clean_files: fingerprints of the source's crate files that reading found clean
            (``passthrough["usd"]["cleanCrateFiles"]``): not probed again when the writer opens the source.
        looks: a glTF input's materials, which a ``.usdz`` package gets (:mod:`dqtool.io.usd.materials`).
    """

    up_axis: str = "Y"
    meters_per_unit: float = 1.0
    time_codes_per_second: float = DEFAULT_TIME_CODES_PER_SECOND
    frames_per_second: float = DEFAULT_TIME_CODES_PER_SECOND
    default_prim: str = ROOT_NAME
    source: str | None = None
    custom_layer_data: dict[str, str] = field(default_factory=dict)
    source_external_paths: bool = False
    source_clean_files: frozenset = frozenset()
    looks: Looks | None = None

    @classmethod
    def for_asset(
        cls, asset: Asset, time_codes_per_second=None, up_axis=None, meters_per_unit=None, frames_per_second=None
    ) -> StageSettings:
        """The USD input's metadata (``passthrough["usd"]``) or glTF's conventions, overridden where given.

        Raises:
            UsageError: a non-positive rate or scale, or an up axis other than Y and Z.
        """
        usd = asset.passthrough.get("usd", {}) if asset.source_format == "usd" else {}
        tcps = float(time_codes_per_second or usd.get("timeCodesPerSecond") or DEFAULT_TIME_CODES_PER_SECOND)
        settings = cls(
            up_axis=str(up_axis or usd.get("upAxis") or "Y").upper(),
            meters_per_unit=float(meters_per_unit or usd.get("metersPerUnit") or 1.0),
            time_codes_per_second=tcps,
            frames_per_second=float(frames_per_second or usd.get("framesPerSecond") or tcps),
            default_prim=identifier(usd.get("defaultPrim") or ROOT_NAME),
            source=str(usd["source"]) if usd.get("source") and Path(usd["source"]).is_file() else None,
            custom_layer_data=dict(asset.passthrough.get("usd_custom_layer_data", {})),
            source_external_paths=bool(usd.get("externalPathsAllowed", False)),
            source_clean_files=frozenset(tuple(each) for each in usd.get("cleanCrateFiles", ())),
            looks=Looks.of(asset),
        )
        if settings.up_axis not in ("Y", "Z"):
            raise UsageError(f"up axis must be Y or Z, not {settings.up_axis!r}")
        for name, value in (
            ("timeCodesPerSecond", settings.time_codes_per_second),
            ("framesPerSecond", settings.frames_per_second),
            ("metersPerUnit", settings.meters_per_unit),
        ):
            if not np.isfinite(value) or value <= 0:
                raise UsageError(f"{name} must be a positive number, got {value!r}")
        return settings

    def apply(self, stage, start: float | None = None, end: float | None = None) -> None:
        """Author the metadata on ``stage`` (and the time code range when given)."""
        from pxr import UsdGeom

        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if self.up_axis == "Y" else UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, self.meters_per_unit)
        stage.SetTimeCodesPerSecond(self.time_codes_per_second)
        stage.SetFramesPerSecond(self.frames_per_second)
        if start is not None and end is not None:
            stage.SetStartTimeCode(float(start))
            stage.SetEndTimeCode(float(end))
        root = stage.GetPrimAtPath(f"/{self.default_prim}")
        if root:
            stage.SetDefaultPrim(root)
        if self.custom_layer_data:
            layer = stage.GetRootLayer()
            layer.customLayerData = {**dict(layer.customLayerData), **self.custom_layer_data}


def open_base(settings: StageSettings):
    """``(stage, layer, from_source)``: a flattened copy of the USD file ``settings.source`` if given, else a new
    stage.

    The source is opened with the reader's checks (:func:`dqtool.io.usd.layers.open_stage`), under the paths policy
    it was read with; what usd-core says about it was reported when it was read, so it is not said again.  The
    flattened layer keeps the source's own documentation, not usd-core's "Generated from Composed Stage of root
    layer /absolute/path", so that the output does not depend on the folder the source was read from.
    """
    from pxr import Sdf, Usd

    if settings.source:
        with usd_diagnostics([]):
            source = open_stage(Path(settings.source), settings.source_external_paths, settings.source_clean_files)
            layer = source.Flatten()
        layer.documentation = source.GetRootLayer().documentation
        return Usd.Stage.Open(layer), layer, True
    layer = Sdf.Layer.CreateAnonymous("dqtool.usda")
    return Usd.Stage.Open(layer), layer, False


def existing_root(stage) -> str | None:
    """Path of the stage's default prim, else of its first root SkelRoot, else of its first root prim."""
    from pxr import UsdSkel

    roots = list(stage.GetPseudoRoot().GetChildren())
    for prim in [stage.GetDefaultPrim()] + [p for p in roots if p.IsA(UsdSkel.Root)] + roots:
        if prim:
            return str(prim.GetPath())
    return None


def export(
    layer, path: Path, textures: dict[str, bytes] | None = None, source: str | None = None, allow_external: bool = False
) -> None:
    """Save ``layer`` as ``path`` (the suffix picks text, crate or a package): :func:`dqtool.io.usd.package.export`."""
    export_package(layer, path, textures, source, allow_external)
