"""The glTF reader's gate on the JSON document: every type, index and enum it will look at, before any buffer is
read or array allocated.

:func:`check_document` walks the document once (linear in its size) and refuses the first problem in one
:class:`~dqtool.errors.InputError` line naming the object (``node 4 'leg_L': mesh 7 does not exist (the file has 2
meshes)``).  After it, the reader may index every list it follows and call ``.get`` on every object it finds.
Given a lenient :class:`~dqtool.io.options.Gate` (``validate``), it records the first problem of every object
instead, each with a JSON pointer to it (an index that names nothing is a ``references`` problem, anything else a
``structure`` one), and the reader builds no model when there is one.
What needs the decoded arrays (finite values, key times, quaternions, weights) is checked in
:mod:`dqtool.io.gltf.values`; accessors and bufferViews are checked as they are decoded
(:mod:`dqtool.io.gltf.accessors`).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import MappingProxyType
from typing import Any

from dqtool.errors import InputError
from dqtool.io.options import STRICT, Checking, Gate
from dqtool.model import INTERPOLATIONS

OBJECT_LISTS = MappingProxyType(
    {
        "accessors": "accessor",
        "animations": "animation",
        "buffers": "buffer",
        "bufferViews": "bufferView",
        "cameras": "camera",
        "images": "image",
        "materials": "material",
        "meshes": "mesh",
        "nodes": "node",
        "samplers": "sampler",
        "scenes": "scene",
        "skins": "skin",
        "textures": "texture",
    }
)
PLURALS = MappingProxyType({"mesh": "meshes"})
STRING_LISTS = ("extensionsUsed", "extensionsRequired")
OBJECT_KEYS = ("asset", "extensions")
PRIMITIVE_MODES = ("points", "lines", "line loop", "line strip", "triangles", "triangle strip", "triangle fan")
NODE_VECTORS = MappingProxyType({"translation": 3, "rotation": 4, "scale": 3, "matrix": 16})
SHOWN_CHARACTERS = 40
MAX_FLOAT = int(sys.float_info.max)
MAX_PRIMITIVES = 16_384
"""Primitives (over all meshes) a file may hold: each costs the reader about 0.3 ms of Python, so a few megabytes
of JSON repeating one primitive would otherwise keep every command busy for minutes.  Skinned characters hold tens."""
MAX_ANIMATIONS = 4_096
"""Animations a file may hold, for the same reason (each becomes its own clip, USD prim or bake): tens are usual."""
_NUMBER, _INT = frozenset({float, int}), frozenset({int})  # JSON floats are finite: the parser refuses the others


def check_document(doc: dict[str, Any], path: Path, gate: Gate | None = None) -> None:
    """Refuse the first wrong type, missing required property, index out of range or unknown enum the reader
    would meet in ``doc`` (a lenient ``gate``: record the first of every object).

    Raises:
        InputError: one line naming the object and what was expected.
    """
    checker = _Checker(doc, path, gate or Gate(STRICT, None, str(path)))
    checker.top_level()
    checker.scenes()
    checker.nodes()
    checker.skins()
    checker.meshes()
    checker.animations()


def label(kind: str, index: int, obj: Any) -> str:
    """``node 4 'leg_L'``, or ``node 4`` when the object has no name."""
    name = obj.get("name") if isinstance(obj, dict) else None
    return f"{kind} {index} {name!r}" if isinstance(name, str) and name else f"{kind} {index}"


def shown(value: Any) -> str:
    """A JSON value as a message shows it: its repr, cut short."""
    text = repr(value)
    return text if len(text) <= SHOWN_CHARACTERS else text[: SHOWN_CHARACTERS - 3] + "..."


def is_index(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A JSON number a float64 holds: finite, and an integer no larger than the largest float."""
    if isinstance(value, float):
        return math.isfinite(value)
    return isinstance(value, int) and not isinstance(value, bool) and abs(value) <= MAX_FLOAT


def _type_name(value: Any) -> str:
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}
    return names.get(type(value), "a number")


class _Checker:
    """One pass over a document; ``self.counts[key]`` is the length of each top-level object list."""

    def __init__(self, doc: dict[str, Any], path: Path, gate: Gate):
        self.doc = doc
        self.path = path
        self.gate = gate
        self.counts = {key: 0 for key in OBJECT_LISTS}
        self.usable: dict[str, list[tuple[int, dict[str, Any]]]] = {key: [] for key in OBJECT_LISTS}

    def fail(self, message: str, kind: str | None = None) -> InputError:
        return InputError(message, str(self.path), kind=kind)

    def objects(self, key: str) -> list[tuple[int, dict[str, Any]]]:
        """``(index, object)`` of the top-level list ``key`` (in lenient mode, those that are objects)."""
        return self.usable[key]

    def each(self, key: str, pointer: str = "") -> Checking:
        """The gate's context for the checks of one object (``/nodes/3``)."""
        return self.gate.checking("structure", pointer or f"/{key}")

    # ----------------------------------------------------------------------------------------------- generic

    def no_nulls(self, obj: dict[str, Any], where: str) -> None:
        """glTF has no null properties; the reader would take one for a value (one C-level test per object)."""
        if None in obj.values():
            key = next(k for k, v in obj.items() if v is None)
            raise self.fail(f"{where}: {key} is null; leave it out or give it a value")

    def top_level(self) -> None:
        with self.each("", "/"):
            self.no_nulls(self.doc, "the document")
        for key, kind in OBJECT_LISTS.items():
            items = self.doc.get(key, [])
            with self.each(key):
                if not isinstance(items, list):
                    raise self.fail(f"{key} must be a list of objects, got {_type_name(items)}")
                self.counts[key] = len(items)
            for i, item in enumerate(items if isinstance(items, list) else []):
                if type(item) is dict and None not in item.values():
                    self.usable[key].append((i, item))  # the common case, without a context per object
                    continue
                with self.each(key, f"/{key}/{i}") as checking:
                    if not isinstance(item, dict):
                        raise self.fail(f"{kind} {i} must be an object, got {_type_name(item)} {shown(item)}")
                    self.no_nulls(item, label(kind, i, item))
                if not checking.failed:
                    self.usable[key].append((i, item))
        for key in STRING_LISTS:
            names = self.doc.get(key, [])
            with self.each(key):
                if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
                    raise self.fail(f"{key} must be a list of extension names (strings), got {shown(names)}")
        for key in OBJECT_KEYS:
            with self.each(key):
                if not isinstance(self.doc.get(key, {}), dict):
                    raise self.fail(f"{key} must be an object, got {_type_name(self.doc[key])}")

    def index(self, obj: dict[str, Any], key: str, target: str, where: str, *, required: bool = False) -> None:
        """``obj[key]`` must index the top-level list ``target`` (``"nodes"``); absent is fine unless required."""
        value = obj.get(key)
        if value is None:
            if required:
                raise self.fail(f"{where}: has no {key}")
            return
        self.index_value(value, f"{key} {shown(value)}", target, where)

    def index_value(self, value: Any, shown_as: str, target: str, where: str) -> None:
        if not is_index(value):
            raise self.fail(f"{where}: {shown_as} is not an index (an integer >= 0)", "references")
        count = self.counts[target]
        if not 0 <= value < count:
            kind = OBJECT_LISTS[target]
            raise self.fail(
                f"{where}: {shown_as} does not exist (the file has {count} "
                f"{PLURALS.get(kind, kind + 's') if count != 1 else kind})",
                "references",
            )

    def index_list(self, obj: dict[str, Any], key: str, target: str, where: str) -> None:
        values = obj.get(key, [])
        if not isinstance(values, list):
            raise self.fail(f"{where}: {key} must be a list of indices, got {_type_name(values)}")
        kind = OBJECT_LISTS[target]
        for value in values:
            self.index_value(value, f"{kind} {shown(value)} in {key}", target, where)

    def name(self, obj: dict[str, Any], where: str) -> None:
        if not isinstance(obj.get("name", ""), str):
            raise self.fail(f"{where}: name must be a string, got {_type_name(obj['name'])}")

    def object_at(self, obj: dict[str, Any], key: str, where: str, *, required: bool = False) -> dict[str, Any]:
        value = obj.get(key)
        if value is None and not required:
            return {}
        if not isinstance(value, dict):
            raise self.fail(f"{where}: {key} must be an object, got {_type_name(value)}")
        return value

    def numbers(self, obj: dict[str, Any], key: str, where: str, length: int | None = None) -> None:
        values = obj.get(key)
        if values is None:
            return
        if (
            not isinstance(values, list)
            or not all(is_number(v) for v in values)
            or (length is not None and len(values) != length)
        ):
            count = f"{length} numbers" if length is not None else "a list of numbers"
            raise self.fail(f"{where}: {key} must be {count}, got {shown(values)}")

    # ------------------------------------------------------------------------------------------------ objects

    def scenes(self) -> None:
        if "scene" in self.doc:
            with self.each("scene"):
                self.index(self.doc, "scene", "scenes", "the default scene")
        for i, scene in self.objects("scenes"):  # null properties were refused in top_level()
            with self.each("scenes", f"/scenes/{i}"):
                self.index_list(scene, "nodes", "nodes", label("scene", i, scene))

    def nodes(self) -> None:
        for i, node in self.objects("nodes"):
            if self.plain_node(node):
                continue
            with self.each("nodes", f"/nodes/{i}"):
                self.node(node, label("node", i, node))

    def node(self, node: dict[str, Any], where: str) -> None:
        self.name(node, where)
        self.index_list(node, "children", "nodes", where)
        for key, target in (("mesh", "meshes"), ("skin", "skins"), ("camera", "cameras")):
            self.index(node, key, target, where)
        for key, length in NODE_VECTORS.items():
            self.numbers(node, key, where, length)
        self.numbers(node, "weights", where)

    def plain_node(self, node: dict[str, Any]) -> bool:
        """True when a node passes :meth:`nodes` for certain: the common case, tested in a third of the time
        (a False only means the full checks run)."""
        if type(node.get("name", "")) is not str:
            return False
        for key, length in NODE_VECTORS.items():
            values = node.get(key)
            if values is not None and (
                type(values) is not list
                or len(values) != length
                or not _NUMBER.issuperset(map(type, values))
                or max(map(abs, values)) > MAX_FLOAT
            ):
                return False
        children = node.get("children")
        if children is not None and (
            type(children) is not list
            or not _INT.issuperset(map(type, children))
            or (children and not (min(children) >= 0 and max(children) < self.counts["nodes"]))
        ):
            return False
        for key, target in (("mesh", "meshes"), ("skin", "skins"), ("camera", "cameras")):
            value = node.get(key)
            if value is not None and not (type(value) is int and 0 <= value < self.counts[target]):
                return False
        return "weights" not in node

    def skins(self) -> None:
        for i, skin in self.objects("skins"):
            where = label("skin", i, skin)
            with self.each("skins", f"/skins/{i}"):
                self.name(skin, where)
                self.index(skin, "inverseBindMatrices", "accessors", where)
                self.index(skin, "skeleton", "nodes", where)

    def meshes(self) -> None:
        with self.each("meshes"):
            self.primitive_count()
        for m, mesh in self.objects("meshes"):
            where = label("mesh", m, mesh)
            with self.each("meshes", f"/meshes/{m}"):
                self.name(mesh, where)
                self.numbers(mesh, "weights", where)
                primitives = mesh.get("primitives", [])
                if not isinstance(primitives, list):
                    raise self.fail(f"{where}: primitives must be a list of objects, got {_type_name(primitives)}")
            for p, primitive in enumerate(primitives if isinstance(primitives, list) else []):
                with self.each("meshes", f"/meshes/{m}/primitives/{p}"):
                    self.primitive(primitive, f"mesh {m} primitive {p}")

    def primitive_count(self) -> None:
        meshes = [mesh for _, mesh in self.objects("meshes")]
        count = sum(len(m["primitives"]) for m in meshes if isinstance(m.get("primitives"), list))
        if count > MAX_PRIMITIVES:
            raise self.fail(
                f"{len(meshes)} meshes hold {count} primitives, above the {MAX_PRIMITIVES} dqtool reads "
                "(a skinned character holds tens; split the file)"
            )

    def primitive(self, primitive: Any, where: str) -> None:
        if not isinstance(primitive, dict):
            raise self.fail(f"{where} must be an object, got {_type_name(primitive)}")
        self.no_nulls(primitive, where)
        self.attribute_map(self.object_at(primitive, "attributes", where, required=True), "attributes", where)
        self.index(primitive, "indices", "accessors", where)
        self.index(primitive, "material", "materials", where)
        self.object_at(primitive, "extensions", where)
        mode = primitive.get("mode", 4)
        if not is_index(mode) or not 0 <= mode < len(PRIMITIVE_MODES):
            modes = ", ".join(f"{i} {name}" for i, name in enumerate(PRIMITIVE_MODES))
            raise self.fail(
                f"{where}: mode {shown(mode)} is not a glTF primitive mode ({modes}); dqtool skins the "
                "vertices of any of them and needs triangles (4, 5 or 6) for surface checks"
            )
        targets = primitive.get("targets", [])
        if not isinstance(targets, list):
            raise self.fail(f"{where}: targets must be a list of objects, got {_type_name(targets)}")
        for t, target in enumerate(targets):
            if not isinstance(target, dict):
                raise self.fail(f"{where}: target {t} must be an object, got {_type_name(target)}")
            self.no_nulls(target, f"{where}: target {t}")
            self.attribute_map(target, f"target {t}", where)

    def attribute_map(self, attributes: dict[str, Any], what: str, where: str) -> None:
        self.no_nulls(attributes, f"{where}: {what}")
        for name, accessor in attributes.items():
            self.index_value(accessor, f"{what} {name} accessor {shown(accessor)}", "accessors", where)

    def animations(self) -> None:
        if self.counts["animations"] > MAX_ANIMATIONS:
            with self.each("animations"):
                count = self.counts["animations"]
                raise self.fail(f"{count} animations, above the {MAX_ANIMATIONS} dqtool reads (split the file)")
        for a, animation in self.objects("animations"):
            with self.each("animations", f"/animations/{a}"):
                self.animation(animation, label("animation", a, animation))

    def animation(self, animation: dict[str, Any], where: str) -> None:
        self.name(animation, where)
        samplers = self.object_list(animation, "samplers", where)
        for s, sampler in enumerate(samplers):
            self.sampler(sampler, (where, "sampler", s))
        for c, channel in enumerate(self.object_list(animation, "channels", where)):
            self.channel(channel, len(samplers), (where, "channel", c))

    def object_list(self, obj: dict[str, Any], key: str, where: str) -> list[dict[str, Any]]:
        items = obj.get(key, [])
        if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
            raise self.fail(f"{where}: {key} must be a list of objects, got {shown(items)}")
        for i, item in enumerate(items):
            self.no_nulls(item, f"{where} {key[:-1]} {i}")
        return items

    def sampler(self, sampler: dict[str, Any], at: tuple[str, str, int]) -> None:
        accessors = self.counts["accessors"]
        interpolation = sampler.get("interpolation", "LINEAR")
        if (
            is_index(sampler.get("input"))
            and is_index(sampler.get("output"))
            and interpolation in INTERPOLATIONS
            and 0 <= sampler["input"] < accessors
            and 0 <= sampler["output"] < accessors
        ):
            return  # the common case, in a quarter of the time of the checks below
        where = " ".join(map(str, at))
        self.index(sampler, "input", "accessors", where, required=True)
        self.index(sampler, "output", "accessors", where, required=True)
        if interpolation not in INTERPOLATIONS:
            raise self.fail(f"{where}: interpolation {shown(interpolation)} is not one of {', '.join(INTERPOLATIONS)}")

    def channel(self, channel: dict[str, Any], sampler_count: int, at: tuple[str, str, int]) -> None:
        sampler, target = channel.get("sampler"), channel.get("target")
        if (
            is_index(sampler)
            and 0 <= sampler < sampler_count
            and isinstance(target, dict)
            and isinstance(target.get("path"), str)
            and is_index(target.get("node"))
            and 0 <= target["node"] < self.counts["nodes"]
        ):
            return  # the common case, as in sampler()
        where = " ".join(map(str, at))
        if not is_index(sampler) or not 0 <= sampler < sampler_count:
            raise self.fail(
                f"{where}: sampler {shown(sampler)} does not exist (the animation has {sampler_count})", "references"
            )
        target = self.object_at(channel, "target", where, required=True)
        self.no_nulls(target, f"{where} target")
        self.index(target, "node", "nodes", f"{where} target")
        if not isinstance(target.get("path"), str):
            raise self.fail(f"{where}: target path must be a string, got {shown(target.get('path'))}")
