"""Load and save any supported file by suffix, through the reader and writer registries.

Writing is atomic: the writer writes into a temporary folder beside the destination and every file it produced is
renamed into place only when it succeeded, so a failed write leaves neither a half-written file nor a changed one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from .. import plugins
from ..errors import DqtoolError, InputError, UsageError
from ..model import Asset


def suffix_of(path: str | Path) -> str:
    return Path(path).suffix.lower()


def load(path: str | Path) -> Asset:
    """Read ``path`` with the reader registered for its suffix.

    Raises:
        InputError: no such file, no reader for the suffix, or the reader could not make sense of it.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", str(path))
    handler = plugins.readers().get(suffix_of(path))
    if handler is None:
        known = ", ".join(sorted(plugins.readers()))
        raise InputError(f"no reader for {path.suffix or 'files without a suffix'} (readable: {known})", str(path))
    try:
        return handler.function(path)
    except DqtoolError as error:
        error.path = error.path or str(path)
        raise
    except (OSError, ValueError, KeyError, IndexError, TypeError) as error:
        raise InputError(f"cannot read: {error.__class__.__name__}: {error}", str(path)) from error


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


def save(asset: Asset, path: str | Path, inputs: tuple[str | Path, ...] = (), **options) -> list[Path]:
    """Write ``asset`` to ``path`` with the writer registered for its suffix; returns the files written.

    Args:
        asset: what to write.
        path: destination; its suffix picks the writer.
        inputs: files the command read, which must not be replaced through another name.
        options: passed to the writer (e.g. ``quantize_targets`` for glTF).
    """
    path = check_output(path, inputs)
    handler = plugins.writers().get(suffix_of(path))
    if handler is None:
        known = ", ".join(sorted(plugins.writers()))
        raise UsageError(f"no writer for {path.suffix or 'files without a suffix'} (writable: {known})", str(path))
    try:
        with atomic_folder(path) as staging:
            handler.function(asset, staging.path, **options)
    except OSError as error:
        raise DqtoolError(f"cannot write: {error.strerror or error}", str(path)) from error
    return staging.written


class StagedOutput:
    """A temporary path with the destination's name, and after a successful write the final files."""

    def __init__(self, destination: Path, folder: Path):
        self.destination = destination
        self.path = folder / destination.name
        self.written: list[Path] = []


@contextlib.contextmanager
def atomic_folder(path: Path) -> Iterator[StagedOutput]:
    """Stage a write in a temporary folder beside ``path``; on success move every file it holds into place.

    Every file created in the temporary folder (a ``.gltf`` and its ``.bin``, say) is renamed into ``path``'s folder.
    """
    path = Path(path)
    folder = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    staging = StagedOutput(path, folder)
    try:
        yield staging
        for staged in sorted(folder.iterdir()):
            os.replace(staged, path.parent / staged.name)
            staging.written.append(path.parent / staged.name)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def atomic_output(path: str | Path, inputs: tuple[str | Path, ...] = ()) -> Iterator[Path]:
    """For a single-file output (npy, obj, json...): yield a temporary path; rename it onto ``path`` on success."""
    path = check_output(path, inputs)
    with atomic_folder(path) as staging:
        yield staging.path
