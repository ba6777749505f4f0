"""A measurement file's YAML as a node tree, and how its nodes are named in problem lines.

The file is read with a size limit, decoded as UTF-8 (UTF-16 refused with a hint), and composed with the safe
loader into nodes that keep their line numbers; nothing is constructed, so no tag can build an object. Every
failure is a :class:`~.measurement_model.MeasurementErrors` with the file and line.
"""

from __future__ import annotations

import codecs
import difflib
import os

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from .measurement_model import MAX_FILE_BYTES, SCHEMA, MeasurementErrors
from .yaml_depth import MAX_DEPTH, too_deep

PLAIN_TAGS = frozenset(
    f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "map", "seq", "timestamp", "merge")
)  # merge keys: refused apart


def read_bytes(path: str) -> bytes:
    """The file's bytes, refused beyond ``MAX_FILE_BYTES`` or when unreadable (one line: why)."""
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise MeasurementErrors(
                [f"{path}: {size} bytes is too large for a measurement file (at most {MAX_FILE_BYTES} bytes)"], path
            )
        with open(path, "rb") as handle:
            return handle.read()
    except OSError as error:
        raise MeasurementErrors(
            [f"{path}: cannot read the measurement file: {error.strerror or error}"], path
        ) from None


def decode_text(data: bytes, path: str) -> str:
    """The bytes as UTF-8 text (a BOM dropped); UTF-16 and bytes that are not UTF-8 refused with their line."""
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise MeasurementErrors([f"{path}: the file is UTF-16 text; save it as UTF-8"], path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        raise MeasurementErrors(
            [f"{path}:{line}: not UTF-8 text (byte 0x{data[error.start]:02x}); save the file as UTF-8"], path
        ) from None


def compose_document(text: str, path: str) -> Node:
    """The text's one YAML document as nodes (safe loader, nothing constructed); refused when too deep, not
    YAML or empty, with the line of the problem."""
    if too_deep(text):
        raise MeasurementErrors([f"{path}: not a measurement file: nested deeper than {MAX_DEPTH} levels"], path)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        where = f"{path}:{mark.line + 1}" if mark else path
        what = error.problem or error.context
        if error.context and what.startswith("but "):  # "expected a single document in the stream, but found ..."
            what = f"{error.context}, {what}"
        raise MeasurementErrors([f"{where}: not valid YAML: {what}"], path) from None
    except yaml.reader.ReaderError as error:
        line = text[: error.position].count("\n") + 1
        code = error.character if isinstance(error.character, int) else ord(error.character)
        raise MeasurementErrors([f"{path}:{line}: not valid YAML: {error.reason} (U+{code:04X})"], path) from None
    except yaml.YAMLError as error:
        raise MeasurementErrors([f"{path}: not valid YAML: {str(error).splitlines()[0]}"], path) from None
    except RecursionError:
        raise MeasurementErrors([f"{path}: not a measurement file: nested too deeply"], path) from None
    if root is None or (isinstance(root, ScalarNode) and root.tag.endswith(":null")):
        raise MeasurementErrors([f"{path}: the file is empty (expected 'schema: {SCHEMA}' and 'measurements:')"], path)
    return root


def key_text(node: ScalarNode) -> str:
    """A key as shown in a problem line: as written when short and printable, quoted and escaped otherwise."""
    return node.value if node.value.isprintable() and 0 < len(node.value) <= 60 else shown(node.value)


def line_of(node: Node) -> int:
    """The 1-based line the node starts on."""
    return node.start_mark.line + 1


def is_text(node: Node) -> bool:
    """Whether the node is a plain text scalar (not a number, boolean or null)."""
    return isinstance(node, ScalarNode) and node.tag.endswith(":str")


def kind_of(node: Node) -> str:
    """What the node is, as a problem line says it: "a mapping", "a list", "a number", "nothing" ..."""
    if isinstance(node, MappingNode):
        return "a mapping"
    if isinstance(node, SequenceNode):
        return "a list"
    if node.tag.endswith(":null"):
        return "nothing"
    if node.tag.endswith((":int", ":float")):
        return "a number"
    if node.tag.endswith(":bool"):
        return "true/false"
    return "text"


def shown(text: str) -> str:
    """Text quoted and escaped for a problem line, cut to 40 characters."""
    return repr(text if len(text) <= 40 else text[:37] + "...")


def short_tag(tag: str) -> str:
    """A YAML tag as written: ``!!binary`` for YAML's own, other tags whole."""
    return "!!" + tag[len("tag:yaml.org,2002:") :] if tag.startswith("tag:yaml.org,2002:") else tag


def did_you_mean(name: str, valid) -> str:
    """The end of an "unknown NAME" line: the nearest valid name, or the list of them."""
    close = difflib.get_close_matches(name.lower(), list(valid), n=1, cutoff=0.6)
    return f"; did you mean {close[0]}?" if close else f" (known: {', '.join(valid)})"
