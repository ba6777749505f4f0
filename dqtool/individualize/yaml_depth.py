"""A bound on how deeply a small YAML file nests, checked before PyYAML composes it.

PyYAML composes nested collections recursively in pure Python: a file of a few kilobytes nested a thousand levels
deep takes seconds to end in a RecursionError, and the readers compose a file more than once.  Measurement and
profile files nest four levels; anything past MAX_DEPTH is refused at once.
"""

from __future__ import annotations

import re

import numpy as np

MAX_DEPTH = 64
"""Deepest nesting accepted, counted in flow brackets (``[``, ``{``) and in levels of block indentation."""

_QUOTED = re.compile(r"'[^'\n]*'|\"(?:[^\"\\\n]|\\.)*\"|#[^\n]*")


def too_deep(text: str) -> bool:
    """Whether ``text`` nests deeper than MAX_DEPTH (brackets inside quotes and comments do not count)."""
    bare = _QUOTED.sub("", text)
    codes = np.frombuffer(bare.encode("utf-8", "replace"), dtype=np.uint8)
    steps = np.zeros(len(codes), dtype=np.int64)
    steps[(codes == ord("[")) | (codes == ord("{"))] = 1
    steps[(codes == ord("]")) | (codes == ord("}"))] = -1
    if len(steps) and int(np.cumsum(steps).max()) > MAX_DEPTH:
        return True
    indents = [len(line) - len(line.lstrip(" -")) for line in bare.splitlines()]
    return bool(indents) and max(indents) > 2 * MAX_DEPTH
