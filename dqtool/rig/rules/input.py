"""What the reader found (DQ101-DQ105): the problems the input gate refuses in the other commands, one rule per
kind of problem, reported by ``validate`` from its lenient read (``context.problems``).

These rules need no model: they run whether or not the file's problems left one to build.  What a model rule
reports itself is let into the model instead (a negative weight is DQ007, a vertex without weight DQ004, a singular
or non-finite inverse bind matrix DQ011, a joint listed twice DQ013, a joint index out of range DQ008).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator

from ...io.options import KINDS
from .core import Finding, Rule, Severity, ValidationContext

POINTED = {"nodes": "node", "skins": "skin", "meshes": "mesh", "animations": "animation"}
_POINTER = re.compile(r"^/(nodes|skins|meshes|animations)/(\d+)(?:/primitives/(\d+))?")


def located(pointer: str) -> dict[str, int | dict[str, str]]:
    """The :class:`Finding` location fields a JSON pointer gives (``/meshes/0/primitives/1`` -> mesh 0,
    primitive 1), and the pointer itself in ``data`` (for the objects a finding has no field for, ``/accessors/3``)."""
    fields: dict[str, int | dict[str, str]] = {"data": {"pointer": pointer}} if pointer else {}
    match = _POINTER.match(pointer)
    if match:
        fields[POINTED[match.group(1)]] = int(match.group(2))
        if match.group(3) is not None:
            fields["primitive"] = int(match.group(3))
    return fields


def problems_of(kind: str) -> Callable[[ValidationContext], Iterator[Finding]]:
    """The check reporting each problem of ``kind`` the read recorded, in the order found."""

    def check(context: ValidationContext) -> Iterator[Finding]:
        for problem in context.problems:
            if problem.kind == kind:
                yield Finding(problem.message, **located(problem.pointer))

    check.__doc__ = f"Every {kind} problem the lenient read recorded."
    return check


def _input_rule(code: str, kind: str, name: str, summary: str, fix: str, help: str, example: str) -> Rule:
    if kind not in KINDS:
        raise ValueError(f"unknown problem kind {kind!r}")
    return Rule(
        code, name, Severity.ERROR, summary, fix, problems_of(kind), help=help, example=example, needs_model=False
    )


STRUCTURE = _input_rule(
    "DQ101",
    "structure",
    "input-structure",
    "the document breaks glTF's structure (a wrong type, a missing or null property, an unknown enum value)",
    "re-export the asset; the other dqtool commands refuse it",
    "Every other command refuses the file at its first such problem; validate lists the first of every object. "
    "A file with one cannot be turned into a model, so the rules that check the model do not run on it.",
    "`node 2 must be an object, got a number 7`; `mesh 0 primitive 0: mode 99 is not a glTF primitive mode`.",
)
REFERENCE = _input_rule(
    "DQ102",
    "references",
    "input-reference",
    "an index names no object, or a file the asset names cannot be read",
    "fix the index, or put the file next to the asset (inside its folder) and name it by a relative path",
    "An index out of range, a buffer or image URI outside the asset's folder (unless --allow-external-paths), a "
    "missing, truncated or non-regular file, or a URI with a scheme (dqtool never fetches anything).",
    "`buffer 0 uri '../secret.bin': resolves outside the asset's folder; pass --allow-external-paths to read it`.",
)
ACCESSOR = _input_rule(
    "DQ103",
    "accessors",
    "input-accessor",
    "an accessor's layout does not fit its bufferView and buffer, or not what uses it",
    "re-export the asset; its binary data does not match its accessors",
    "Offsets, strides, counts and component types are checked against the bytes they describe before anything "
    "is decoded, then against what uses the accessor (a POSITION's vertex count, a MAT4 per joint).",
    "`accessor 3: byteOffset -4 is not an offset (an integer >= 0)`.",
)
VALUE = _input_rule(
    "DQ104",
    "values",
    "input-value",
    "a decoded value dqtool cannot compute with (NaN or infinity, beyond 1e15, a zero rotation, key times that "
    "do not increase)",
    "re-export the asset with finite values and increasing key times",
    "The mesh or animation holding such a value is left out of the model (the other rules check the rest); a "
    "node or skin holding one leaves no model to check.",
    "`animation 0 sampler 1: input accessor 5: key 2 (0.5 s) is not after key 1 (0.5 s)`.",
)
MEMORY = _input_rule(
    "DQ105",
    "memory",
    "input-memory",
    "reading the file would need more memory than the ceiling",
    "raise the ceiling with dqtool --max-memory SIZE if the file is what you expect",
    "The reader estimates what each buffer and accessor will cost before allocating it.",
    "`accessor 0: decoding 268435456 VEC3 needs about 12 GiB of memory, above the ceiling of 4 GiB`.",
)

RULES = (STRUCTURE, REFERENCE, ACCESSOR, VALUE, MEMORY)
RULE_OF_KIND = {kind: rule for kind, rule in zip(KINDS, RULES, strict=True)}
