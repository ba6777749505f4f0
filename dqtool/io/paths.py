"""What a reader may open besides the asset itself: regular files inside the asset's folder.

A file an asset refers to (a glTF buffer or image URI, a USD sublayer or reference) is refused with one
:class:`~dqtool.errors.InputError` line when it resolves outside the folder of the asset that names it (``..``, an
absolute path, a percent-encoded ``%2e%2e/``, a symlink pointing out), unless external paths are allowed
(``ReadOptions.allow_external_paths`` of :mod:`dqtool.io.options`, the global ``dqtool --allow-external-paths``
flag), which the reader passes to :func:`inside_folder`.  Whatever the flag, a reference to anything but a regular file (a FIFO,
a device such as ``/dev/zero``, a folder) is refused, and a URI with a scheme (``http:``, ``https:``, ``file:``,
...) is refused with its own message: dqtool never fetches anything.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

from ..errors import InputError

_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]+):")  # two letters at least: "C:" is a Windows drive


def refuse_scheme(uri: str, where: str, asset: Path) -> None:
    """Refuse a URI with a scheme other than ``data:`` (never fetched); ``where`` names it (``buffer 0 uri``)."""
    match = _SCHEME.match(uri)
    if match and match.group(1).lower() != "data":
        raise InputError(
            f"{where} {uri!r}: {match.group(1).lower()}: URIs are never fetched; "
            "put the file next to the asset and name it by a relative path",
            str(asset),
            kind="references",
        )


def inside_folder(file: Path, where: str, asset: Path, shown: str, allow_external: bool = False) -> Path:
    """``file`` resolved (symlinks followed), refused when it lies outside ``asset``'s folder and that is not allowed.

    Args:
        file: the referenced file, relative paths taken from the asset's folder.
        where: the object that names it (``buffer 0 uri '...'``).
        asset: the asset file, for the message and its folder.
        shown: how the reference is spelled in the asset, for the message.
        allow_external: accept a file outside the folder (``ReadOptions.allow_external_paths``).
    """
    try:
        resolved = (asset.absolute().parent / file).resolve()
        folder = asset.absolute().parent.resolve()
    except (OSError, ValueError) as error:  # a NUL byte, a symlink loop
        raise InputError(f"{where} {shown!r}: not a usable path ({error})", str(asset), kind="references") from None
    if not allow_external and not resolved.is_relative_to(folder):
        raise InputError(
            f"{where} {shown!r}: resolves outside the asset's folder; pass --allow-external-paths to read it",
            str(asset),
            kind="references",
        )
    return resolved


def read_regular(file: Path, length: int, where: str, asset: Path, shown: str) -> bytes:
    """The first ``length`` bytes of ``file``, which must be a regular file of at least that size.

    The file is opened without blocking (a FIFO does not hang the open) and checked after opening, so what is read
    is what was checked; nothing past ``length`` is read.
    """
    try:
        handle = os.open(file, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputError(
            f"{where} {shown!r}: file {file.name!r} not found next to the asset", str(asset), kind="references"
        ) from None
    except OSError as error:
        raise InputError(
            f"{where} {shown!r}: cannot read: {error.strerror or error}", str(asset), kind="references"
        ) from None
    kind = os.fstat(handle).st_mode
    if not stat.S_ISREG(kind):
        os.close(handle)
        raise InputError(f"{where} {shown!r}: not a regular file ({_kind_name(kind)})", str(asset), kind="references")
    with os.fdopen(handle, "rb") as opened:
        data = opened.read(length)
    if len(data) < length:
        raise InputError(
            f"{where} {shown!r}: truncated: the file holds {len(data)} bytes, byteLength says {length}",
            str(asset),
            kind="references",
        )
    return data


def regular_file_or_missing(file: Path, where: str, asset: Path, shown: str) -> bool:
    """Whether ``file`` exists; one that exists must be a regular file (``os.stat`` tells without opening it, so a
    FIFO does not block): for a reference usd-core opens itself, after this check."""
    try:
        mode = os.stat(file).st_mode
    except FileNotFoundError:
        return False
    except OSError as error:
        raise InputError(
            f"{where} {shown!r}: cannot read: {error.strerror or error}", str(asset), kind="references"
        ) from None
    if not stat.S_ISREG(mode):
        raise InputError(f"{where} {shown!r}: not a regular file", str(asset), kind="references")
    return True


def _kind_name(mode: int) -> str:
    kinds = {
        stat.S_ISDIR: "a folder",
        stat.S_ISFIFO: "a FIFO",
        stat.S_ISCHR: "a character device",
        stat.S_ISBLK: "a block device",
        stat.S_ISSOCK: "a socket",
    }
    return next((name for test, name in kinds.items() if test(mode)), "not a file")
