"""Where a JSON pointer's value starts in a JSON text: the line SARIF gives a finding in a ``.gltf``.

A glTF finding names its object by a JSON pointer (``/skins/0/joints/3``); code scanning shows a result on a line
of its file.  :func:`pointer_lines` scans the text once with a tokenising regular expression (long strings such
as base64 buffers are matched whole, not character by character) and keeps the line of each wanted pointer.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable

TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|[{}\[\]:,]|[^\s{}\[\]:,"]+')


def pointer_lines(text: str, wanted: Iterable[str]) -> dict[str, int]:
    """``{pointer: 1-based line}`` for each pointer of ``wanted`` whose value is in ``text`` (others absent).

    Malformed text yields what was found before the fault.
    """
    wanted = set(wanted)
    found: dict[str, int] = {}
    frames: list[list] = []  # per open container: [is_object, key or index, expecting a key]
    line, seen = 1, 0
    for match in TOKEN.finditer(text):
        token = match.group()
        if token in ",:":
            if token == "," and frames:
                frame = frames[-1]
                frame[1], frame[2] = (None, True) if frame[0] else (frame[1] + 1, False)
            continue
        if token in "}]":
            if frames:
                frames.pop()
            continue
        if frames and frames[-1][0] and frames[-1][2]:  # an object's key
            try:
                frames[-1][1], frames[-1][2] = json.loads(token), False
            except ValueError:
                return found
            continue
        line += text.count("\n", seen, match.start())
        seen = match.start()
        pointer = "".join("/" + str(f[1]).replace("~", "~0").replace("/", "~1") for f in frames)
        if pointer in wanted:
            found.setdefault(pointer, line)
        if token in "{[":
            frames.append([token == "{", None if token == "{" else 0, token == "{"])
    return found
