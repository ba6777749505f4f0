"""Reading a crate layer's values in a forked child first, so that a corrupt crate file is refused, not a crash.

usd-core unpacks a crate (``.usdc``) value only when it is asked for, and some corrupt files make that unpacking
crash the process (SIGSEGV in C++: no exception, no message).  :func:`refuse_crashing_layers` forks a child
(:func:`dqtool.io.forked.run_in_child`) that reads every field of every spec of the crate layers dqtool has opened
(their ``default`` values, time samples, metadata, list ops, one byte of every page of an array so that a zero-copy
array mapped past the file is touched too), then leaves with ``os._exit(0)``; the parent waits.  A child killed by a
signal, or still reading after :func:`_timeout` seconds (it is then killed), means the layer is refused in one line.

Forking a process that runs threads is safe here because the child only runs code that takes no lock another
thread could hold: dqtool's own threads start later (the skinning kernels), usd-core's worker threads are idle
between calls, and usd-core's concurrency is 1 while the child is forked, so what the child calls runs serially in
its one thread.  The child writes nothing but its result to the parent: its stdout and stderr go to
``/dev/null``, it ignores SIGINT (the parent acts on a Ctrl-C and kills it), and ``os._exit`` runs no ``atexit``
handler and flushes no buffer.

Text layers (``.usda``) are not probed: their values were parsed when the layer was opened.  Where there is no
``os.fork`` (Windows) nothing is probed.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Collection
from pathlib import Path

from ...errors import InputError
from .. import forked

CRATE_MAGIC = b"PXR-USDC"
Fingerprint = tuple[str, int, int]
_PAGE = 4096


def refuse_crashing_layers(layers: list, asset: Path, known_clean: Collection[Fingerprint] = ()) -> None:
    """Refuse ``asset`` when reading the values of one of its crate ``layers`` (``Sdf.Layer``) crashes or hangs
    usd-core; a layer that reads cleanly costs one fork and one more unpacking of its values.

    A layer whose file still has a fingerprint in ``known_clean`` (read cleanly before, by this process: the reader's
    :func:`clean_fingerprints`, handed to a writer that starts from the same file) is not read again.
    """
    crate = [layer for layer in layers if _is_crate(layer)]
    if known_clean:
        crate = [layer for layer in crate if fingerprint(layer) not in known_clean]
    if not crate or not hasattr(os, "fork"):
        return
    if _probe(crate, _timeout(crate)) is None:
        return
    for layer in crate:  # which one: a second probe of each, only when a file is refused
        problem = _probe([layer], _timeout([layer]))
        if problem is not None:
            raise InputError(_layer_name(layer, asset) + problem, str(asset))
    raise InputError("usd-core crashed reading the layers' values (a corrupt crate file?)", str(asset))


def clean_fingerprints(layers: list) -> list[Fingerprint]:
    """The fingerprints of the crate files among ``layers``, once they have been read cleanly (files that cannot
    be stat'ed have none)."""
    found = (fingerprint(layer) for layer in layers if _is_crate(layer))
    return [each for each in found if each is not None]


def fingerprint(layer) -> Fingerprint | None:
    """``(real path, size, modification time in ns)`` of the file behind ``layer`` (a package's, for a file inside
    one), or None when it cannot be stat'ed: a file changed since it was probed gets another fingerprint."""
    real = (layer.realPath or "").split("[", 1)[0]
    try:
        status = os.stat(real)
    except OSError:
        return None
    return (real, status.st_size, status.st_mtime_ns)


def _is_crate(layer) -> bool:
    """Whether ``layer`` holds crate data: a ``.usdc``, a ``.usd`` starting with the crate magic, a ``.usdz``
    package or a file inside one (its layers are crate files, rarely text)."""
    real = layer.realPath or ""
    if not real or layer.anonymous:
        return False
    outer, _, inner = real.partition("[")
    suffix = Path(inner.rstrip("]") or outer).suffix.lower()
    if suffix in (".usdc", ".usdz") or inner or Path(outer).suffix.lower() == ".usdz":
        return suffix != ".usda"
    if suffix != ".usd":
        return False
    try:
        with open(outer, "rb") as file:
            return file.read(len(CRATE_MAGIC)) == CRATE_MAGIC
    except OSError:
        return False


def _timeout(layers: list) -> float:
    """Seconds the child may take: generous (a loaded machine, a slow disk), growing with the files' size."""
    size = 0
    for layer in layers:
        with contextlib.suppress(OSError):
            size += os.path.getsize(layer.realPath.split("[", 1)[0])
    return 30.0 + size / 5e6


def _layer_name(layer, asset: Path) -> str:
    """'' for the asset's root file, ``layer 'sub/x.usdc': `` for another layer (the message's object)."""
    real = layer.realPath.split("[", 1)[0]
    if Path(real).resolve() == asset.resolve():
        return ""
    return f"layer {os.path.relpath(real, asset.absolute().parent)!r}: "


def _probe(layers: list, timeout: float) -> str | None:
    """None when a forked child read every value of ``layers`` and exited; else what went wrong, for a message."""
    from pxr import Work

    limit = Work.GetConcurrencyLimit()
    Work.SetConcurrencyLimit(1)
    try:
        forked.run_in_child(lambda: _read_layers(layers), "reading the layers' values", timeout)
    except forked.ChildTimedOut:
        return f"usd-core did not finish reading the layer's values in {timeout:.3g} s (a corrupt crate file?)"
    except forked.ChildCrashed:
        return "usd-core crashed reading the layer's values (a corrupt crate file?)"
    except forked.ChildFailed:  # usd-core raised: an error for the reader to say, not a crash
        return None
    finally:
        if Work.GetConcurrencyLimit() != limit:
            Work.SetConcurrencyLimit(limit)
    return None


def _read_layers(layers: list) -> None:
    for layer in layers:
        _read_every_value(layer)


def _read_every_value(layer) -> None:
    """Every field of every spec of ``layer``, unpacked (what the stage reader and composition may ask for)."""
    from pxr import Sdf

    paths: list = []
    layer.Traverse(Sdf.Path.absoluteRootPath, paths.append)  # reads the children fields
    for path in paths:
        spec = layer.GetObjectAtPath(path)
        if spec is None:  # a relationship target or connection path: no spec object
            continue
        for key in spec.ListInfoKeys():
            try:
                value = spec.GetInfo(key)
            except Exception:  # a value usd-core refuses to unpack is an error for the reader to say, not a crash
                continue
            for each in dict(value).values() if key == "timeSamples" else (value,):
                _touch(each)


def _touch(value) -> None:
    """Read one byte of every page of an array value (a zero-copy array is a view of the mapped file)."""
    try:
        view = memoryview(value)
    except TypeError:
        return
    if view.nbytes and view.c_contiguous:
        view.cast("B")[::_PAGE].tobytes()
