"""Load and save any supported file by suffix, through the reader and writer registries.

Writing is atomic: the writer writes into a temporary folder beside the destination and every file it produced is
renamed into place only when it succeeded, so a failed write leaves neither a half-written file nor a changed one.
The folder goes on every way out, an interruption too (SIGINT, and SIGTERM through ``dqtool.interrupts``);
the renames themselves are not interrupted, so the outputs are all in place or none is.
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .. import plugins
from ..errors import DqtoolError, InputError, ModelSkipped, UnparseableError, UsageError
from ..interrupts import held
from ..model import Asset, all_finite
from .options import STRICT, Diagnostics, ReadOptions


def suffix_of(path: str | Path) -> str:
    return Path(path).suffix.lower()


def load(path: str | Path, options: ReadOptions = STRICT, diagnostics: Diagnostics | None = None) -> Asset:
    """Read ``path`` with the reader registered for its suffix.

    Args:
        path: the file.
        options: the paths policy, memory ceiling and leniency (:class:`~dqtool.io.options.ReadOptions`), given
            to a reader that takes ``options``.
        diagnostics: where the reader's warnings go, given to a reader that takes ``diagnostics``; a reader that
            does not take it has the warnings it left in ``passthrough["warnings"]`` copied there.

    Raises:
        InputError: no such file, no reader for the suffix, or the reader could not make sense of it (it said so
            with an InputError, or a system or value error came out of reading: an OSError, a ValueError such as
            a decoding error, an IndexError of a short buffer).  Anything else (a KeyError, TypeError or
            AttributeError) is the reader's own bug and goes on as it is: the CLI reports it as an internal error.
    """
    path = Path(path)
    handler = _reader_for(path)
    offered = accepted_options(handler.function, {"options": options, "diagnostics": diagnostics})
    try:
        asset = handler.function(path, **offered)
    except DqtoolError as error:
        error.path = error.path or str(path)
        raise
    except (OSError, ValueError, IndexError) as error:
        raise InputError(f"cannot read: {error.__class__.__name__}: {error}", str(path)) from error
    if diagnostics is not None and "diagnostics" not in offered:
        diagnostics.warnings.extend(asset.passthrough.get("warnings", ()))
    return asset


def _reader_for(path: Path):
    """The registered reader of a regular file ``path``.

    Raises:
        InputError: not a regular file, or no reader for its suffix.
    """
    if not path.is_file():  # a FIFO or a device is never opened: it would block or never end
        raise InputError("not a regular file" if path.exists() else "no such file", str(path))
    handler = plugins.readers().get(suffix_of(path))
    if handler is None:
        known = ", ".join(sorted(plugins.readers()))
        raise InputError(f"no reader for {path.suffix or 'files without a suffix'} (readable: {known})", str(path))
    return handler


def load_leniently(path: str | Path, options: ReadOptions, diagnostics: Diagnostics) -> Asset | None:
    """Read ``path`` as ``validate`` does: what the input gate would refuse is recorded as a problem in
    ``diagnostics`` (:class:`~dqtool.io.options.Problem`) and the read goes on where it can.

    A reader that does not take ``options`` (or cannot go on) refuses as usual; its refusal is then the file's one
    problem.

    Returns:
        the asset, or None when the problems leave no model to build.

    Raises:
        InputError: nothing could be checked: not a regular file, no reader for the suffix, or a file that is not
            of its format at all (:class:`~dqtool.errors.UnparseableError`).
    """
    path = Path(path)
    _reader_for(path)
    try:
        return load(path, dataclasses.replace(options, lenient=True), diagnostics)
    except UnparseableError:
        raise
    except ModelSkipped:  # its problems are in diagnostics already
        return None
    except InputError as error:
        diagnostics.problem(error.kind or "structure", error)
        return None


def check_output(output: str | Path, inputs: tuple[str | Path, ...] = ()) -> Path:
    """Refuse an output that would silently replace an input under another spelling of its name.

    Naming the input itself as the output is the user's explicit choice and allowed; a hard link or symlink to
    it is not.
    """
    output = Path(output)
    for source in inputs:
        source = Path(source)
        if output.exists() and source.exists() and output.samefile(source) and output.absolute() != source.absolute():
            raise UsageError(f"refusing to overwrite the input {source} through another name", str(output))
    if output.parent and not output.parent.exists():
        raise UsageError("the output folder does not exist", str(output))
    return output


def referenced_files(asset: Asset) -> list[Path]:
    """Files the asset was read from besides its own (a ``.gltf``'s external buffers and images)."""
    return [Path(p) for p in asset.passthrough.get("referenced_files", [])]


def save(
    asset: Asset,
    path: str | Path,
    inputs: tuple[str | Path, ...] = (),
    diagnostics: Diagnostics | None = None,
    **options,
) -> list[Path]:
    """Write ``asset`` to ``path`` with the writer registered for its suffix; returns the files written, ``path``
    first.

    Args:
        asset: what to write.
        path: destination; its suffix picks the writer.
        inputs: files the command read, which must not be replaced through another name; the files they
            reference (``referenced_files``) must not be replaced at all.
        diagnostics: where the writer says what it could not keep (offered to the writer as ``diagnostics``).
        options: passed to the writer where its signature takes them (``sparse``, ``quantize_targets`` for glTF);
            ``destination`` (the final path) and ``diagnostics`` are always offered.
    """
    path = check_output(path, inputs)
    handler = plugins.writers().get(suffix_of(path))
    if handler is None:
        known = ", ".join(sorted(plugins.writers()))
        raise UsageError(f"no writer for {path.suffix or 'files without a suffix'} (writable: {known})", str(path))
    check_asset_finite(asset)
    options = accepted_options(handler.function, {"destination": path, "diagnostics": diagnostics, **options})
    with atomic_folder(path, protected=referenced_files(asset)) as staging:
        handler.function(asset, staging.path, **options)
    return staging.written


def check_asset_finite(asset: Asset) -> None:
    """Refuse to write NaN or infinity: a value the input led to that no format can hold meaningfully.

    Raises:
        InputError: naming the input file and the first object holding such a value.
    """
    where = _first_unusable_row(asset)
    if where is not None:
        raise InputError(
            f"{where} holds NaN or infinity (computed from this input); nothing written", asset.source_path
        )


def _first_unusable_row(asset: Asset) -> str | None:
    nodes = asset.nodes
    for field_name in ("translation", "rotation", "scale"):
        bad = ~np.isfinite(getattr(nodes, field_name)).all(axis=1)
        if bad.any():
            node = int(np.flatnonzero(bad)[0])
            return f"node {node} {nodes.names[node]!r} {field_name}"
    for s, skin in enumerate(asset.skins):
        if not np.isfinite(skin.inverse_bind).all():
            return f"skin {s} {skin.name!r} inverse bind matrices"
    for m, mesh in enumerate(asset.meshes):
        for p, primitive in enumerate(mesh.primitives):
            arrays = {
                "POSITION": primitive.positions,
                "NORMAL": primitive.normals,
                "TANGENT": primitive.tangents,
                "WEIGHTS": primitive.weights,
                **primitive.attributes,
            }
            arrays.update({f"TEXCOORD_{i}": t for i, t in enumerate(primitive.texcoords)})
            held = primitive.targets if isinstance(primitive.targets, list) else []  # spools check as they encode
            arrays.update({f"target {t} {key}": v for t, target in enumerate(held) for key, v in target.items()})
            for name, values in arrays.items():
                if (
                    values is not None
                    and np.issubdtype(np.asarray(values).dtype, np.floating)
                    and not np.isfinite(values).all()
                ):
                    return f"mesh {m} {mesh.name!r} primitive {p} {name}"
    for a, animation in enumerate(asset.animations):
        for c, channel in enumerate(animation.channels):
            if not (np.isfinite(channel.times).all() and all_finite(channel.values)):
                return f"animation {a} {animation.name!r} channel {c} (node {channel.node} {channel.path})"
    return None


def accepted_options(function, options: dict) -> dict:
    """The options ``function`` can take by keyword (all of them when it has ``**kwargs``)."""
    parameters = inspect.signature(function).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in parameters):
        return options
    names = {p.name for p in parameters if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    return {k: v for k, v in options.items() if k in names}


class StagedOutput:
    """A temporary path with the destination's name, and after a successful write the final files."""

    def __init__(self, destination: Path, folder: Path):
        self.destination = destination
        self.path = folder / destination.name
        self.written: list[Path] = []


@contextlib.contextmanager
def atomic_folder(path: Path, protected: list[Path] = ()) -> Iterator[StagedOutput]:
    """Stage a write in a temporary folder beside ``path``; on success move every file it holds into place.

    Every file created in the temporary folder (a ``.gltf`` and its ``.bin``, say) is renamed into ``path``'s
    folder, ``path`` last, so a reader never finds the main file before what it refers to.  Nothing is moved when
    the write fails or when a file would replace one of ``protected``.

    Raises:
        DqtoolError: the write failed on the file system or produced what the format cannot hold (one line).
        UsageError: an output file would replace a protected one.
    """
    path = Path(path)
    folder = None
    try:
        with held():  # the folder is made and known to the finally below, or not made
            folder = _staging_folder(path)
        staging = StagedOutput(path, folder)
        yield staging
        staged = sorted(folder.iterdir(), key=lambda p: (p.name == path.name, p.name))
        _refuse_protected([path.parent / p.name for p in staged], protected)
        with held():  # every file in place or none: a .gltf is never left without its .bin
            for item in staged:
                os.replace(item, path.parent / item.name)
        staging.written = [path.parent / p.name for p in reversed(staged)]
    except OSError as error:
        raise DqtoolError(f"cannot write: {error.strerror or error}", str(path)) from error
    except ValueError as error:  # a writer's "this cannot be expressed in the format"
        raise DqtoolError(f"cannot write: {error}", str(path)) from error
    finally:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)


def _staging_folder(path: Path) -> Path:
    try:
        return Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    except OSError as error:
        raise DqtoolError(f"cannot write: {error.strerror or error}", str(path)) from error


def _refuse_protected(finals: list[Path], protected: list[Path]) -> None:
    for final in finals:
        for kept in protected:
            if final.exists() and kept.exists() and final.samefile(kept):
                raise UsageError(f"refusing to overwrite {kept}, which an input refers to", str(final))


@contextlib.contextmanager
def atomic_output(path: str | Path, inputs: tuple[str | Path, ...] = ()) -> Iterator[Path]:
    """For a single-file output (npy, obj, json...): yield a temporary path; rename it onto ``path`` on success."""
    path = check_output(path, inputs)
    with atomic_folder(path) as staging:
        yield staging.path
