"""Batches on workers without shared storage (``--scheduler ADDRESS --upload``): the files travel as bytes.

:class:`Uploading` wraps an executor (a :class:`~dqtool.batch.executors.DaskCluster`) and keeps its one method,
``map_as_completed``.  For each ``(path, kwargs)`` item the client reads the input and the files it refers to
(:func:`bundle_of`: a ``.gltf``'s or ``.glb``'s external buffers and images; a USD layer alone, refused by the
worker when it names other files; a ``.usdz`` as it is) just as the item is handed out (the executor reads its items one window at a time, so a
batch of thousands holds a few bundles in memory, not all).  The worker (:class:`UploadedJob`) writes them into a
private temporary folder at their paths relative to the folder the input, its references and its output share,
runs the same task there, and sends back the result and the bytes of the files it wrote beside the output; the
client writes those atomically to the planned output (:func:`write_outputs`).

Keeping the relative layout keeps the outputs byte-identical to a local run: a baked glTF's image URIs point from
the output's folder to the input's images, and that relative path is the same in the temporary folder.  The
paths in a result (its line, its JSON, an error message) are spelled as on the client again
(:func:`spelled_back`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from ..errors import DqtoolError, InputError
from .files import FileResult, output_folder

USD_LAYERS = (".usda", ".usdc", ".usd")
GLTF = (".gltf", ".glb")


@dataclass(frozen=True)
class Bundle:
    """One file's upload.

    Attributes:
        spelled: the input as the client spells it (what its result names).
        input: its path relative to the bundle's root (POSIX separators).
        output: the output's path relative to the root, or None (``validate``).
        spelled_output: the output as the client spells it, or None.
        root: the absolute folder on the client the relative paths count from.
        files: relative path -> bytes, the input and the files it refers to.
    """

    spelled: str
    input: str
    output: str | None
    spelled_output: str | None
    root: str
    files: dict[str, bytes]


@dataclass(frozen=True)
class Refused:
    """An input that cannot be uploaded; ``message`` is its one line (naming the file)."""

    spelled: str
    message: str


@dataclass(frozen=True)
class Downloaded:
    """What a worker sends back: the file's result and the files it wrote beside the output (their paths relative
    to the output's folder -> bytes)."""

    result: FileResult
    files: dict[str, bytes]


def referenced_paths(path: str, allow_external: bool = False) -> list[str]:
    """Absolute paths of the files ``path`` refers to that a read would open: regular files, inside the input's
    folder (symlinks followed) unless ``allow_external``.  A reference the read refuses (a URL, a file outside
    the folder) or misses is not uploaded, and the worker's read reports it as the local one would.

    A USD layer is sent alone (a ``.usdz`` holds its files): the worker refuses one that refers to other files
    (:func:`refuse_usd_dependencies`), where usd-core is imported once for many files, not in this process.
    """
    if Path(path).suffix.lower() in GLTF:
        return _gltf_references(Path(path), allow_external)
    return []


def _gltf_references(path: Path, allow_external: bool) -> list[str]:
    from ..io.gltf.document import load_json_only
    from ..io.gltf.writer import is_relative_file

    try:
        doc = load_json_only(path)
    except InputError:
        return []  # the worker's read says what is wrong with it
    folder = path.absolute().parent
    found = []
    for key in ("buffers", "images"):
        for item in doc.get(key) or []:
            uri = item.get("uri") if isinstance(item, dict) else None
            if isinstance(uri, str) and is_relative_file(uri):
                file = Path(os.path.abspath(folder / unquote(uri)))
                if file.is_file() and (allow_external or file.resolve().is_relative_to(folder.resolve())):
                    found.append(str(file))
    return sorted(set(found))


def refuse_usd_dependencies(path: str, shown: str) -> None:
    """Refuse the USD layer ``path`` (``shown`` as the client spells it) when it names other files: sublayers,
    references, payloads, asset paths (textures).  usd-core lists them in a forked child (a corrupt crate file
    may crash it); a layer it cannot list goes on to the read, which says what is wrong with it.

    Raises:
        InputError: the layer refers to other files, naming the first.
    """
    if Path(path).suffix.lower() not in USD_LAYERS:
        return
    from pxr import UsdUtils  # here, once: the children inherit it

    from ..io.forked import ChildFailed, run_in_child

    def named_files() -> tuple[list[str], list[str], list[str]]:
        return tuple(list(found) for found in UsdUtils.ExtractExternalReferences(path))

    try:
        sublayers, references, payloads = run_in_child(named_files, f"listing the files {path} refers to")
    except ChildFailed:
        return
    named = [*sublayers, *references, *payloads]
    if named:
        raise InputError(
            f"refers to {named[0]!r}{f' and {len(named) - 1} more' if len(named) > 1 else ''}: --upload sends "
            "only USD layers that stand alone (or a .usdz); pack it with `dqtool convert FILE OUT.usdz` or use "
            "shared storage",
            shown,
        )


def bundle_of(spelled: str, output: str | None, allow_external: bool = False, companions: Sequence[str] = ()) -> Bundle:
    """The bytes of ``spelled``, of the files it refers to and of ``companions`` (the configuration file that
    applies to it, say), laid out relative to the folder they and the output's folder share.

    Raises:
        InputError: the input or a file it refers to cannot be read.
    """
    absolute = os.path.abspath(spelled)
    exists = os.path.isfile(absolute)  # else nothing is sent: the worker's read says "no such file" as here
    paths = (
        [absolute, *referenced_paths(spelled, allow_external), *map(os.path.abspath, companions)]
        if exists
        else [absolute]
    )
    folders = [os.path.dirname(p) for p in paths] + ([os.path.dirname(os.path.abspath(output))] if output else [])
    root = os.path.commonpath(folders)

    def relative(path: str) -> str:
        return Path(os.path.relpath(path, root)).as_posix()

    try:
        files = {relative(p): Path(p).read_bytes() for p in paths} if exists else {}
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror or error}", error.filename or spelled) from None
    planned = relative(os.path.abspath(output)) if output else None
    return Bundle(spelled, relative(absolute), planned, output, root, files)


class UploadedJob:
    """The worker's side: ``function((path, kwargs))`` on a bundle written into a private temporary folder."""

    def __init__(self, function: Callable[[tuple[str, dict[str, Any]]], FileResult]):
        self.function = function

    def __call__(self, item: tuple[Bundle | Refused, dict[str, Any]]) -> Downloaded:
        bundle, own = item
        if isinstance(bundle, Refused):
            return Downloaded(FileResult.failed(bundle.spelled, bundle.message), {})
        try:
            return self._run(bundle, own)
        except InputError as refused:  # a USD layer that needs other files
            return Downloaded(FileResult.failed(bundle.spelled, str(refused)), {})

    def _run(self, bundle: Bundle, own: dict[str, Any]) -> Downloaded:
        folder = Path(tempfile.mkdtemp(prefix="dqtool-upload-"))
        try:
            for relative, data in bundle.files.items():
                (folder / relative).parent.mkdir(parents=True, exist_ok=True)
                (folder / relative).write_bytes(data)
            here = str(folder / bundle.input)
            if bundle.files:
                refuse_usd_dependencies(here, bundle.spelled)
            if bundle.output is not None:
                own = {**own, "output": str(folder / bundle.output)}
            result = self.function((here, own))
            written = _written_beside(folder, bundle) if result.exit_code != 2 else {}
            pairs = [(here, bundle.spelled), (str(folder), bundle.root)]
            if bundle.output is not None:
                pairs.insert(1, (str(folder / bundle.output), bundle.spelled_output))
            return Downloaded(spelled_back(result, pairs), written)
        finally:
            shutil.rmtree(folder, ignore_errors=True)


def _written_beside(folder: Path, bundle: Bundle) -> dict[str, bytes]:
    """The files under the output's folder that were not uploaded, by their POSIX paths relative to it: what the
    task wrote (a .gltf and its .bin)."""
    if bundle.output is None:
        return {}
    there = (folder / bundle.output).parent
    uploaded = {folder / relative for relative in bundle.files}
    written = [p for p in sorted(there.rglob("*")) if p.is_file() and p not in uploaded]
    return {p.relative_to(there).as_posix(): p.read_bytes() for p in written}


def spelled_back(value: Any, pairs: list[tuple[str, str]]) -> Any:
    """``value`` (a FileResult, or what its JSON holds) with each temporary path of ``pairs`` spelled as on the
    client, the pairs replaced in order (the input and the output, then the folder for any other file)."""
    if isinstance(value, FileResult):
        return replace(
            value,
            path=spelled_back(value.path, pairs),
            line=spelled_back(value.line, pairs),
            data=spelled_back(value.data, pairs),
        )
    if isinstance(value, str):
        for temporary, client in pairs:
            value = value.replace(temporary, client)
        return value
    if isinstance(value, dict):
        return {key: spelled_back(item, pairs) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(spelled_back(item, pairs) for item in value)
    return value


def write_outputs(output: str, files: dict[str, bytes]) -> None:
    """Write a worker's ``files`` (paths relative to ``output``'s folder) atomically: all in place, ``output``
    last, or none (:func:`dqtool.io.files.atomic_folder`)."""
    from ..io.files import atomic_folder

    with output_folder(output), atomic_folder(Path(output)) as staging:
        for name, data in files.items():
            file = staging.path.parent / name
            file.parent.mkdir(parents=True, exist_ok=True)
            file.write_bytes(data)


class _Bundles(Sequence):
    """The items as bundles, each read from disk only when the executor takes it."""

    def __init__(self, items: Sequence[tuple[str, dict[str, Any]]], allow_external: bool, companions: Callable):
        self.items, self.allow_external, self.companions = items, allow_external, companions

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index):
        path, own = self.items[index]
        rest = {key: value for key, value in own.items() if key != "output"}
        try:
            return bundle_of(path, own.get("output"), self.allow_external, self.companions(path)), rest
        except InputError as error:
            return Refused(path, str(error)), rest


class Uploading:
    """An executor whose items' files travel as bytes: see the module docstring.

    Args:
        executor: where the work runs (a :class:`~dqtool.batch.executors.DaskCluster`); it must take its items
            from the sequence as it hands them out.
        allow_external: upload references outside an input's folder too (``--allow-external-paths``).
        companions: ``companions(path)``, further files the task reads for the input at ``path`` (the
            configuration ``validate`` finds above it), uploaded with it at their relative place.
    """

    def __init__(self, executor, allow_external: bool = False, companions: Callable[[str], list[str]] | None = None):
        self.executor, self.allow_external = executor, allow_external
        self.companions = companions or (lambda path: [])

    def map_as_completed(self, function, items) -> Iterator[tuple[int, Any]]:
        bundles = _Bundles(items, self.allow_external, self.companions)
        for index, outcome in self.executor.map_as_completed(UploadedJob(function), bundles):
            if isinstance(outcome, Downloaded):
                yield index, self._kept(outcome, items[index][1].get("output"))
            else:
                yield index, outcome

    @staticmethod
    def _kept(downloaded: Downloaded, output: str | None) -> FileResult:
        """The result, once the files it wrote are in place (a write that fails is the file's failure)."""
        result = downloaded.result
        if output is None or not downloaded.files:
            return result
        try:
            write_outputs(output, downloaded.files)
        except DqtoolError as error:  # cannot write: nothing half-written
            return FileResult.failed(result.path, str(error) if error.path else f"{output}: {error}")
        return result
