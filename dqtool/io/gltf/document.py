"""The glTF JSON document of a ``.gltf`` or ``.glb`` file: the GLB container and the JSON, checked as they are read.

A ``.glb`` must be a GLB container (magic ``glTF``, version 2, a JSON chunk first, at most one BIN chunk right after
it, lengths that add up); a ``.gltf`` holding a GLB is read as one.  The JSON must be UTF-8, hold no bare ``NaN`` or
``Infinity`` and no number too large for a float (Python's :mod:`json` accepts all three); a document nested too
deeply for the parser (or, in :func:`dqtool.io.gltf.read_gltf`, for the copies the reader makes of it) is refused
in one line, :data:`TOO_DEEP`, rather than walked beforehand: a walk would cost a third of the read of a large
document.  Each of these refusals is an :class:`~dqtool.errors.UnparseableError`: a file that is not JSON or not a
GLB holds nothing ``validate`` could check either.
"""

from __future__ import annotations

import json
import math
import re
import struct
from pathlib import Path
from typing import Any

from dqtool.errors import InputError, UnparseableError
from dqtool.io import memory

GLB_MAGIC = b"glTF"
GLB_JSON, GLB_BIN = b"JSON", b"BIN\0"
FILE_COPIES = 3
"""What reading a file costs in copies of its size: its bytes, the JSON text or the GLB's BIN chunk, the objects
parsed from the JSON (a rough count: JSON objects take several times their text)."""
MAX_FLOAT_DIGITS = 308
"""Digits in a row a float literal can have without an exponent and stay below the largest float (1.8e308)."""
_NUMBER_SHAPE = bytes(
    ord("0") if chr(c).isdigit() and c < 128 else ord("e") if chr(c) in "eE" else c if chr(c) == "+" else ord(" ")
    for c in range(256)
)
TOO_DEEP = "invalid glTF: the JSON nests lists or objects too deeply to be read"


class _NotFinite(ValueError):
    """A JSON number that is not a finite float (its text in ``args[0]``)."""


def load_document(path: Path, budget: memory.Budget | None = None) -> tuple[dict[str, Any], bytes | None]:
    """The JSON document of ``path`` as a plain dict and the GLB binary chunk, if any.

    Args:
        path: the file.
        budget: what the read may still allocate; the file's bytes and their copies are charged to it before the
            file is read (without one, they are checked against the memory ceiling alone).

    Raises:
        InputError: unreadable file, broken GLB container, invalid or non-finite JSON, nesting too deep, more
            memory than the ceiling.
    """
    try:
        estimate = path.stat().st_size * FILE_COPIES
        what = f"reading the file ({path.stat().st_size} bytes)"
        if budget is not None:
            budget.charge(estimate, what)
        else:
            memory.check(estimate, what, str(path))
        data = path.read_bytes()
    except OSError as exc:
        raise UnparseableError(f"cannot read the file: {exc.strerror or exc}", str(path)) from exc
    if data[:4] == GLB_MAGIC or path.suffix.lower() == ".glb":
        json_bytes, bin_chunk = split_glb(data, path)
    else:
        json_bytes, bin_chunk = data, None
    return _document(parse_json(json_bytes, path), path), bin_chunk


def load_json_only(path: Path) -> dict[str, Any]:
    """The JSON document of ``path``, reading no more of a GLB than its header and JSON chunk (a baked file's
    binary chunk may be gigabytes).

    Raises:
        InputError: unreadable file, a GLB whose header or JSON chunk is broken, invalid or non-finite JSON.
    """
    try:
        with open(path, "rb") as file:
            head = file.read(20)
            if head[:4] != GLB_MAGIC and path.suffix.lower() != ".glb":
                file.close()
                return load_document(path)[0]
            size = path.stat().st_size
            if len(head) < 20:
                raise InputError(f"truncated GLB: {len(head)} bytes, less than its 20-byte headers", str(path))
            magic, version, length, json_length, kind = struct.unpack("<4sIII4s", head)
            if magic != GLB_MAGIC or version != 2 or length != size or kind != GLB_JSON or 20 + json_length > size:
                return load_document(path)[0]  # broken: the full check says what is wrong
            memory.check(json_length * FILE_COPIES, f"reading the JSON chunk ({json_length} bytes)", str(path))
            json_bytes = file.read(json_length)
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", str(path)) from exc
    return _document(parse_json(json_bytes, path), path)


def _document(doc: Any, path: Path) -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise UnparseableError("invalid glTF: the JSON top level is not an object", str(path))
    return doc


def split_glb(data: bytes, path: Path) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the BIN chunk (or None) of a GLB container; chunks of other types are skipped.

    Raises:
        InputError: saying what is wrong with the container (magic, version, lengths, chunk order).
    """
    if len(data) < 12:
        raise UnparseableError(f"not a GLB file: {len(data)} bytes, less than the 12-byte GLB header", str(path))
    magic, version, length = struct.unpack_from("<4sII", data)
    if magic != GLB_MAGIC:
        raise UnparseableError(f"not a GLB file: it starts with {magic!r}, a GLB starts with {GLB_MAGIC!r}", str(path))
    if version != 2:
        raise UnparseableError(f"GLB version {version} is not supported (only 2)", str(path))
    if length != len(data):
        problem = "truncated GLB" if length > len(data) else "invalid GLB"
        raise UnparseableError(f"{problem}: the header says {length} bytes, the file has {len(data)}", str(path))
    chunks = _glb_chunks(data, length, path)
    if not chunks or chunks[0][0] != GLB_JSON:
        first = repr(chunks[0][0]) if chunks else "missing"
        raise UnparseableError(f"invalid GLB: the first chunk must be JSON, it is {first}", str(path))
    binary = [(i, payload) for i, (kind, payload) in enumerate(chunks) if kind == GLB_BIN]
    if len(binary) > 1 or (binary and binary[0][0] != 1):
        raise UnparseableError("invalid GLB: a GLB has at most one BIN chunk, right after the JSON chunk", str(path))
    return chunks[0][1], binary[0][1] if binary else None


def _glb_chunks(data: bytes, length: int, path: Path) -> list[tuple[bytes, bytes]]:
    """``(type, payload)`` of each chunk after the 12-byte header, each checked to lie inside ``length``."""
    chunks: list[tuple[bytes, bytes]] = []
    offset = 12
    while offset < length:
        if offset + 8 > length:
            raise UnparseableError(
                f"truncated GLB: chunk {len(chunks)} has {length - offset} bytes of its 8-byte header", str(path)
            )
        size, kind = struct.unpack_from("<I4s", data, offset)
        if offset + 8 + size > length:
            raise UnparseableError(
                f"truncated GLB: chunk {len(chunks)} ({kind!r}) says {size} bytes, "
                f"{length - offset - 8} are left in the file",
                str(path),
            )
        chunks.append((kind, data[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    return chunks


def parse_json(json_bytes: bytes, path: Path) -> Any:
    """The JSON value of ``json_bytes`` (UTF-8, a BOM allowed), every number a finite float or an int."""
    try:
        text = json_bytes.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UnparseableError(
            f"not a glTF file: the JSON is not UTF-8 ({exc.reason} at byte {exc.start})", str(path)
        ) from exc
    checked = {"parse_float": _finite_float} if _may_overflow(json_bytes) else {}
    try:
        return json.loads(text, parse_constant=_refuse_constant, **checked)
    except json.JSONDecodeError as exc:
        raise UnparseableError(f"invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", str(path)) from exc
    except _NotFinite as exc:
        raise UnparseableError(
            f"invalid JSON: {exc.args[0]} {_position(text, exc.args[0])}is not a finite number "
            "(glTF numbers must be finite)",
            str(path),
        ) from None
    except RecursionError:
        raise UnparseableError(TOO_DEEP, str(path)) from None


def _may_overflow(json_bytes: bytes) -> bool:
    """Whether the text has what a float overflowing to infinity needs: an exponent of three digits or more, or
    more than 308 digits in a row.  Only such a text pays for checking every float as it is parsed (a third of
    the parse; a regular expression or numpy for the same cost nearly as much as the parse, this a tenth)."""
    shape = json_bytes.translate(_NUMBER_SHAPE)
    return b"e000" in shape or b"e+000" in shape or b"0" * (MAX_FLOAT_DIGITS + 1) in shape


def _refuse_constant(name: str) -> float:
    raise _NotFinite(name)


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _NotFinite(text)
    return value


def _position(text: str, token: str) -> str:
    """``"at line L column C "`` where ``token`` first stands as a value (after ``[``, ``:`` or ``,``)."""
    found = re.search(r"[\[:,]\s*(" + re.escape(token) + r")(?![\w.])", text)
    if found is None:
        return ""
    at = found.start(1)
    line = text.count("\n", 0, at) + 1
    return f"at line {line} column {at - (text.rfind(chr(10), 0, at) + 1) + 1} "
