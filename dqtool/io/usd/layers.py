"""Opening a USD stage safely, and usd-core's diagnostics as dqtool lines.

Before usd-core composes a stage, :func:`open_stage` walks the layer graph itself: it opens the root layer with
Sdf (which reads that one file and nothing it names), then checks every asset path of its composition
dependencies (sublayers, references, payloads, in every variant) and of the value clips its prims name with
:mod:`dqtool.io.paths` before opening that layer in turn.  So a layer that names a FIFO or a device is refused
before anything opens it (usd-core would block on a FIFO while composing), whatever ``--allow-external-paths``
says, and one outside the asset's folder is refused unless that flag is given.  The layers opened stay open while
the stage is composed, so usd-core uses them rather than opening the files again.  After composing,
:func:`check_layer_paths` checks every layer the stage used (a resolver may find one the walk did not spell the
same way; clips named by a ``templateAssetPath`` pattern are only checked there, after usd-core opened them).
Every crate layer is read first in a forked child (:mod:`dqtool.io.usd.probe`) as soon as it is opened, before
anything reads its fields (a layer only composing found, after composing): a corrupt crate file that crashes
usd-core is refused in one line.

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
from collections.abc import Collection, Iterator
from pathlib import Path

from ...errors import InputError, UnparseableError
from .. import paths
from .probe import Fingerprint, refuse_crashing_layers

# "Warning: in _Init at line 109 of /opt/USD/pxr/usd/usdSkel/x.cpp -- " before usd-core's message
_DIAGNOSTIC = re.compile(r"^[A-Za-z ]+: in \S+ at line \d+ of \S+ -- ")
# "Error in 'pxr::ArFilesystemWritableAsset::Write' at line 78 in file /opt/USD/x.cpp : 'what went wrong'"
_TF_ERROR = re.compile(r"^\s*Error in '[^']*' at line \d+ in file \S+ : '(.*?)'?\s*$")
_CPP_NAMESPACE = re.compile(r"pxrInternal_v\w+?__pxrReserved__::")


def open_stage(path: Path, allow_external: bool = False, known_clean: Collection[Fingerprint] = ()):
    """The composed ``Usd.Stage`` of ``path``, every layer it names checked before usd-core opens it (layers outside
    the asset's folder allowed when ``allow_external``: ``ReadOptions.allow_external_paths``); crate files with a
    fingerprint in ``known_clean`` are not probed again (:func:`dqtool.io.usd.probe.refuse_crashing_layers`).

    Raises:
        InputError: a layer names a file outside the asset's folder (unless allowed) or anything but a regular file,
            or usd-core cannot read a layer (one line, usd-core's first error), or crashes or hangs reading the
            values of a crate layer.
    """
    from pxr import Tf, Usd

    try:
        layers = checked_layers(path, allow_external, known_clean)
        stage = Usd.Stage.Open(layers[0])
    except Tf.ErrorException as error:
        raise UnparseableError(f"cannot open as USD: {tf_message(error)}", str(path)) from None
    if stage is None:
        raise UnparseableError("cannot open as USD", str(path))
    check_layer_paths(stage, path, allow_external)
    walked = {layer.identifier for layer in layers}
    unwalked = [layer for layer in stage.GetUsedLayers() if layer.identifier not in walked]
    refuse_crashing_layers(unwalked, path, known_clean)
    return stage


def checked_layers(path: Path, allow_external: bool = False, known_clean: Collection[Fingerprint] = ()) -> list:
    """The root layer of ``path`` and every layer it composes, each dependency checked before it is opened.

    Every crate layer is probed (:mod:`dqtool.io.usd.probe`) as soon as it is opened, before its fields are read.

    Returns:
        the opened ``Sdf.Layer`` objects, root first (keep them while composing: usd-core then reuses them).
    """
    from pxr import Sdf

    root = Sdf.Layer.FindOrOpen(str(path))
    if root is None:
        raise UnparseableError("cannot open as USD", str(path))
    refuse_crashing_layers([root], path, known_clean)
    opened, pending, seen = [root], [root], {root.identifier}
    while pending:
        layer = pending.pop()
        found = []
        named = [(str(spelled), None) for spelled in layer.GetCompositionAssetDependencies()]
        for spelled, where in filter(lambda item: item[0], named + _clip_asset_paths(layer)):  # '': in this layer
            identifier = _checked_dependency(layer, spelled, path, layer is root, where, allow_external)
            if identifier in seen:
                continue
            seen.add(identifier)
            child = Sdf.Layer.FindOrOpen(identifier)
            if child is not None:  # a missing or unreadable one is usd-core's warning when composing
                found.append(child)
        refuse_crashing_layers(found, path, known_clean)  # before anything reads their fields
        opened += found
        pending += found
    return opened


def _checked_dependency(
    layer, spelled: str, asset: Path, in_root: bool, kind: str | None, allow_external: bool
) -> str | None:
    """The identifier of the layer ``spelled`` in ``layer`` names, after the path checks (a missing one is refused).

    The message of a refusal names the dependency (:func:`_dependency_name`), worked out only then: naming a
    reference means walking the layer's specs.
    """
    try:
        if spelled.startswith("`"):
            raise InputError(
                f" {spelled!r}: asset path expressions are not followed (what they name cannot be "
                "checked before usd-core opens it)",
                str(asset),
            )
        paths.refuse_scheme(spelled, "", asset)
        identifier = layer.ComputeAbsolutePath(spelled)
        inner = Path(identifier.split("[", 1)[0])  # "pkg.usdz[inner.usdc]"
        file = paths.inside_folder(inner, "", asset, spelled, allow_external)
        if not paths.regular_file_or_missing(file, "", asset, spelled):
            # usd-core would compose without it, with a warning: the stage would silently lack what it names
            raise InputError(f" {spelled!r}: no such file", str(asset))
        return identifier
    except InputError as error:  # its message starts " 'spelled': ...", after the empty name
        named = _dependency_name(layer, spelled, asset, in_root, kind) + error.message
        raise InputError(named, str(asset), kind="references") from None


def _dependency_name(layer, spelled: str, asset: Path, in_root: bool, kind: str | None) -> str:
    """How a dependency is named in a message: ``subLayer``, ``reference of /Extra``, ``payload of /Extra``, ``clip
    set 'default' of /Extra``, with the layer that names it when that is not the asset's root layer."""
    if kind is None:
        kind = "subLayer" if spelled in list(layer.subLayerPaths) else _arc_naming(layer, spelled)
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
        for kind, items in (
            ("reference", spec.referenceList.GetAddedOrExplicitItems()),
            ("payload", spec.payloadList.GetAddedOrExplicitItems()),
        ):
            if any(item.assetPath == spelled for item in items):
                found.append(f"{kind} of {spec_path.StripAllVariantSelections()}")
                return

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    return found[0] if found else "reference"


def _clip_asset_paths(layer) -> list[tuple[str, str]]:
    """``(asset path, "clip set 'NAME' of /Prim")`` of every value clip the prim specs of ``layer`` name (usd-core
    opens clip layers while composing, and they are not among the layer's composition dependencies).  Only prim
    specs are visited, not their properties: a few per asset."""
    found = []
    pending = list(layer.rootPrims)
    while pending:
        spec = pending.pop()
        if spec.HasInfo("clips"):
            for name, clip in dict(spec.GetInfo("clips")).items():
                where = f"clip set {name!r} of {spec.path.StripAllVariantSelections()}"
                found += [(str(asset_path.path), where) for asset_path in clip.get("assetPaths", [])]
        pending += list(spec.nameChildren)
        pending += [
            variant.primSpec for variant_set in spec.variantSets.values() for variant in variant_set.variants.values()
        ]
    return found


def check_layer_paths(stage, path: Path, allow_external: bool = False) -> None:
    """Refuse a stage that composed a layer (sublayer, reference, payload) from outside the asset's folder, unless
    ``allow_external`` (``dqtool.io.paths``); checked after opening, before anything of the stage is used."""
    root = stage.GetRootLayer()
    for layer in stage.GetUsedLayers():
        if layer.anonymous or not layer.realPath or layer == root:
            continue
        real = layer.realPath.split("[", 1)[0]  # a file inside a package: "pkg.usdz[inner.usdc]"
        paths.inside_folder(Path(real), "layer", path, real, allow_external)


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


@contextlib.contextmanager
def usd_core_errors(sink: list[str]) -> Iterator[None]:
    """For a writer: usd-core's printed diagnostics into ``sink`` (:func:`usd_diagnostics`) and its
    ``Tf.ErrorException`` as an ``OSError`` of one line (:func:`tf_message`), which ``dqtool.io.files`` reports as
    "cannot write" naming the output."""
    from pxr import Tf

    try:
        with usd_diagnostics(sink):
            yield
    except Tf.ErrorException as error:
        raise OSError(tf_message(error)) from None


def tf_message(error: Exception) -> str:
    """The message of a ``Tf.ErrorException`` that says what went wrong, without the C++ function and source file:
    its first error (a full disk makes usd-core raise one error per write that failed, the first says why)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    for line in lines:
        quoted = _TF_ERROR.match(line)
        if quoted:
            return _CPP_NAMESPACE.sub("", quoted.group(1))
    return _CPP_NAMESPACE.sub("", lines[0]) if lines else error.__class__.__name__
