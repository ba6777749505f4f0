"""USDZ: a stage and its textures as one package, packed by usd-core's own zip writer.

:func:`export` writes ``.usda``/``.usdc``/``.usd`` as the layer's suffix says and ``.usdz`` by writing the layer as
a crate file beside the textures in a temporary folder and packing them with usd-core's own zip writer
(``Sdf.ZipFileWriter``, what ``UsdUtils.CreateNewUsdzPackage`` uses): the layer first, then the textures,
uncompressed and 64-byte aligned, as the usdz format and AR viewers need.  The layer is a flattened copy or a new
stage already and names its textures by package-relative paths, so nothing needs localizing (usd-core's packaging
functions would save the layer again into a file of their own, stamping the package with the time of writing).
A USD input's layer, flattened, names its textures by absolute paths (into its own package, say): those are
copied in as well (:func:`localize`), each checked as the reader checks a layer it composes.  Every file in the
package gets one fixed modification time, so the package's bytes depend on its content only,
not on when or where it was written.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .layers import usd_core_errors

PACKAGE_SUFFIX = ".usdz"
FIXED_TIME = 315_532_800  # 1980-01-01, the first time a zip entry can hold
"""The modification time of every file in a package (the zip entries carry it)."""


def export(
    layer, path: Path, textures: dict[str, bytes] | None = None, source: str | None = None, allow_external: bool = False
) -> None:
    """Save ``layer`` as ``path``: text or crate by suffix, or a ``.usdz`` holding it and ``textures``.

    Args:
        layer: the stage's root layer (everything in it: a flattened copy or a new stage).
        path: destination.
        textures: ``{path relative to the layer: bytes}`` of the files its asset paths name (only a package
            holds them; other suffixes ignore them).
        source: the USD file the layer was flattened from, whose textures a package takes in.
        allow_external: the source was read with ``--allow-external-paths``: its textures may lie outside its folder.

    Raises:
        OSError: usd-core could not write it (a full disk makes it raise one error per failed write and print more):
            one line, usd-core's first error, which says why; what it printed is not passed on.
    """
    path = Path(path)
    if path.suffix.lower() != PACKAGE_SUFFIX:
        _export_layer(layer, path)
        return
    from pxr import Sdf

    textures = dict(textures or {})
    if source:
        textures.update(localize(layer, Path(source), set(textures), allow_external))
    with tempfile.TemporaryDirectory(prefix=".package.", dir=path.parent) as folder:
        inner = Path(folder) / f"{path.stem}.usdc"
        for relative, data in textures.items():
            file = Path(folder) / relative
            file.parent.mkdir(parents=True, exist_ok=True)
            file.write_bytes(data)
            os.utime(file, (FIXED_TIME, FIXED_TIME))
        _export_layer(layer, inner)
        os.utime(inner, (FIXED_TIME, FIXED_TIME))
        with usd_core_errors([]):
            package = Sdf.ZipFileWriter.CreateNew(str(path))
            added = [package.AddFile(str(inner), inner.name)]
            added += [package.AddFile(str(Path(folder) / relative), relative) for relative in sorted(textures)]
            saved = package.Save()
    if not saved or not all(added):
        raise OSError("usd-core could not make the package")


def _export_layer(layer, path: Path) -> None:
    with usd_core_errors([]):
        written = layer.Export(str(path))
    if not written:
        raise OSError("usd-core could not write the file")


def localize(layer, source: Path, taken: set[str], allow_external: bool = False) -> dict[str, bytes]:
    """Point every asset-valued attribute of ``layer`` that names a file by an absolute path at a copy of it under
    ``textures/`` in the package; returns those copies, ``{package path: bytes}``.

    Raises:
        InputError: a texture outside the source's folder (unless external paths are allowed) or not a regular
            file, as the reader refuses such a layer.
    """
    from pxr import Sdf

    copies: dict[str, str] = {}  # absolute spelling -> package path
    files: dict[str, bytes] = {}

    def visit(spec_path) -> None:
        if not spec_path.IsPropertyPath():
            return
        spec = layer.GetAttributeAtPath(spec_path)
        if spec is None or spec.typeName != Sdf.ValueTypeNames.Asset or not isinstance(spec.default, Sdf.AssetPath):
            return
        spelled = spec.default.path
        if not os.path.isabs(spelled.split("[", 1)[0]):
            return
        if spelled not in copies:
            copies[spelled] = _copy_in(spelled, source, taken | set(files), files, allow_external)
        spec.default = Sdf.AssetPath(copies[spelled])

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    return files


def _copy_in(spelled: str, source: Path, taken: set[str], files: dict[str, bytes], allow_external: bool) -> str:
    from pxr import Ar

    from ...errors import InputError
    from .. import paths

    outer = spelled.split("[", 1)[0]
    paths.inside_folder(Path(outer), "texture", source, spelled, allow_external)
    if not Path(outer).is_file():
        raise InputError(f"texture {spelled!r}: not a regular file or not there", str(source))
    found = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(spelled))
    if found is None:
        raise InputError(f"texture {spelled!r}: usd-core cannot open it", str(source))
    name = Path(spelled.rstrip("]").split("[")[-1]).name
    stem, suffix = os.path.splitext(name)
    relative, n = f"textures/{name}", 1
    while relative in taken:
        relative, n = f"textures/{stem}_{n}{suffix}", n + 1
    files[relative] = bytes(found.GetBuffer())
    return relative
