"""Opening a USD stage safely, and usd-core's diagnostics as dqtool lines.

Before usd-core composes a stage, :func:`open_stage` walks the layer graph itself: it opens the root layer with
Sdf (which reads that one file and nothing it names), then checks every asset path of its composition
dependencies (sublayers, references, payloads, in every variant) with :mod:`dqtool.io.paths` before opening that
layer in turn.  So a layer that names a FIFO or a device is refused before anything opens it (usd-core would block
on a FIFO while composing), whatever ``--allow-external-paths`` says, and one outside the asset's folder is refused
unless that flag is given.  The layers opened stay open while the stage is composed, so usd-core uses them rather
than opening the files again.  After composing, :func:`check_layer_paths` checks every layer the stage used (a
resolver may find one the walk did not spell the same way), and :func:`check_value_clips` the clip layers a prim's
``clips`` metadata names, which usd-core opens only when a value is read.

usd-core reports problems on file descriptor 2 (TF warnings, each with the C++ function and source line) and
raises ``Tf.ErrorException`` carrying every pending error: :func:`usd_diagnostics` captures the former,
:func:`tf_message` condenses the latter to the one message that says what went wrong.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

from ..errors import InputError
from . import paths

# "Warning: in _Init at line 109 of /opt/USD/pxr/usd/usdSkel/x.cpp -- " before usd-core's message
_DIAGNOSTIC = re.compile(r"^[A-Za-z ]+: in \S+ at line \d+ of \S+ -- ")
# "Error in 'pxr::ArFilesystemWritableAsset::Write' at line 78 in file /opt/USD/x.cpp : 'what went wrong'"
_TF_ERROR = re.compile(r"^\s*Error in '[^']*' at line \d+ in file \S+ : '(.*?)'?\s*$")
_CPP_NAMESPACE = re.compile(r"pxrInternal_v\w+?__pxrReserved__::")


def open_stage(path: Path):
    """The composed ``Usd.Stage`` of ``path``, every layer it names checked before usd-core opens it.

    Raises:
        InputError: a layer names a file outside the asset's folder (unless allowed) or anything but a regular file,
            or usd-core cannot read a layer (one line, usd-core's first error).
    """
    from pxr import Tf, Usd

    try:
        layers = checked_layers(path)
        stage = Usd.Stage.Open(layers[0])
    except Tf.ErrorException as error:
        raise InputError(f"cannot open as USD: {tf_message(error)}", str(path)) from None
    if stage is None:
        raise InputError("cannot open as USD", str(path))
    check_layer_paths(stage, path)
    check_value_clips(stage, path)
    return stage


def checked_layers(path: Path) -> list:
    """The root layer of ``path`` and every layer it composes, each dependency checked before it is opened.

    Returns:
        the opened ``Sdf.Layer`` objects, root first (keep them while composing: usd-core then reuses them).
    """
    from pxr import Sdf

    root = Sdf.Layer.FindOrOpen(str(path))
    if root is None:
        raise InputError("cannot open as USD", str(path))
    opened, pending, seen = [root], [root], {root.identifier}
    while pending:
        layer = pending.pop()
        for spelled in filter(None, layer.GetCompositionAssetDependencies()):  # '': a reference inside the layer
            identifier = _checked_dependency(layer, str(spelled), path, layer is root)
            if identifier is None or identifier in seen:
                continue
            seen.add(identifier)
            child = Sdf.Layer.FindOrOpen(identifier)
            if child is not None:  # a missing or unreadable one is usd-core's warning when composing
                opened.append(child)
                pending.append(child)
    return opened


def _checked_dependency(layer, spelled: str, asset: Path, in_root: bool) -> str | None:
    """The identifier of the layer ``spelled`` in ``layer`` names, after the path checks; None when it is missing."""
    where = _dependency_name(layer, spelled, asset, in_root)
    if spelled.startswith("`"):
        raise InputError(f"{where} {spelled!r}: asset path expressions are not followed (what they name cannot be "
                         "checked before usd-core opens it)", str(asset))
    paths.refuse_scheme(spelled, where, asset)
    identifier = layer.ComputeAbsolutePath(spelled)
    file = paths.inside_folder(Path(identifier.split("[", 1)[0]), where, asset, spelled)  # "pkg.usdz[inner.usdc]"
    return identifier if paths.regular_file_or_missing(file, where, asset, spelled) else None


def _dependency_name(layer, spelled: str, asset: Path, in_root: bool) -> str:
    """How a dependency is named in a message: ``subLayer``, ``reference of /Extra``, ``payload of /Extra``, with the
    layer that names it when that is not the asset's root layer."""
    if spelled in list(layer.subLayerPaths):
        kind = "subLayer"
    else:
        kind = _arc_naming(layer, spelled)
    if in_root:
        return kind
    shown = os.path.relpath(layer.realPath or layer.identifier, asset.absolute().parent)
    return f"layer {shown!r}: {kind}"


def _arc_naming(layer, spelled: str) -> str:
    """``reference of /Prim`` or ``payload of /Prim`` for the first prim spec of ``layer`` that names ``spelled``
    (only called to word a message, so walking the layer's prims is no cost on a good file)."""
    from pxr import Sdf

    found: list[str] = []

    def visit(spec_path):
        if found or not spec_path.IsPrimPath() and not spec_path.IsPrimVariantSelectionPath():
            return
        spec = layer.GetPrimAtPath(spec_path)
        for kind, items in (("reference", spec.referenceList.GetAddedOrExplicitItems()),
                            ("payload", spec.payloadList.GetAddedOrExplicitItems())):
            if any(item.assetPath == spelled for item in items):
                found.append(f"{kind} of {spec_path.StripAllVariantSelections()}")
                return

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    return found[0] if found else "reference"


def check_layer_paths(stage, path: Path) -> None:
    """Refuse a stage that composed a layer (sublayer, reference, payload) from outside the asset's folder, unless
    ``--allow-external-paths`` (``dqtool.io.paths``); checked after opening, before anything of the stage is used."""
    root = stage.GetRootLayer()
    for layer in stage.GetUsedLayers():
        if layer.anonymous or not layer.realPath or layer == root:
            continue
        real = layer.realPath.split("[", 1)[0]  # a file inside a package: "pkg.usdz[inner.usdc]"
        paths.inside_folder(Path(real), "layer", path, real)


def check_value_clips(stage, path: Path) -> None:
    """The clip layers of every prim's ``clips`` metadata pass the same checks before a value is read (usd-core
    opens them when it reads a value at a time the clips cover)."""
    from pxr import Usd

    for prim in stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)):
        if not prim.HasMetadata("clips"):
            continue
        for clip_set, clip in Usd.ClipsAPI(prim).GetClips().items():
            for asset_path in clip.get("assetPaths", []):
                where = f"clip set {clip_set!r} of {prim.GetPath()}"
                spelled = asset_path.path
                paths.refuse_scheme(spelled, where, path)
                file = paths.inside_folder(Path(asset_path.resolvedPath or spelled), where, path, spelled)
                paths.regular_file_or_missing(file, where, path, spelled)


@contextlib.contextmanager
def usd_diagnostics(sink: list[str]) -> Iterator[None]:
    """Collect what usd-core prints on stderr (its C++ warnings) into ``sink``, one condensed line each, instead of
    letting it reach the terminal, so that a command's output stays its own.

    Python warnings raised meanwhile (numpy's, on values the input gate did not refuse) are kept off the terminal
    too and not attributed to usd-core: a repair dqtool makes is its own warning line.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as capture, warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        os.dup2(capture.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            capture.seek(0)
            for line in capture.read().decode(errors="replace").splitlines():
                if line.strip():
                    sink.append(_DIAGNOSTIC.sub("", line.strip()))


def tf_message(error: Exception) -> str:
    """The message of a ``Tf.ErrorException`` that says what went wrong, without the C++ function and source file:
    its first error (a full disk makes usd-core raise one error per write that failed, the first says why)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    for line in lines:
        quoted = _TF_ERROR.match(line)
        if quoted:
            return _CPP_NAMESPACE.sub("", quoted.group(1))
    return _CPP_NAMESPACE.sub("", lines[0]) if lines else error.__class__.__name__
