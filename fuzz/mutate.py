"""Mutations, all driven by a seeded ``random.Random`` so that (seed, target, trial) makes the same case again.

- :func:`mutate_tree`: structural edits of a parsed JSON or YAML document (drop, duplicate, retarget indices,
  wrong types, huge, negative, NaN, deep nesting, URIs that leave the folder);
- :func:`mutate_bytes`: flips, truncation, splices and interesting integers, for binary files;
- :func:`mutate_usda`: token edits of USD text (numbers, lines, joint paths, layers that leave the folder, time
  ranges).
"""

from __future__ import annotations

import math
import os
import random
import re
import struct
from pathlib import Path
from typing import Any

HUGE_INTS = (2**31 - 1, 2**31, 2**32, 2**40, 2**53 + 1, 2**63, 2**64 + 7, 10**30, 1 << 24, 1 << 28)
SMALL_INTS = (-1, -2, -(2**31), 0, 1, 2, 3, 4, 99, 65535, 65536, 5120, 5126, 34962)
FLOATS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-310, 0.0, -0.0, 1.5, -1e9, 3.4028236e38)
OUTSIDE_URIS = (
    "../outside/secret.bin",
    "%2e%2e/outside/secret.bin",
    "..%2Foutside%2Fsecret.bin",
    "/etc/passwd",
    "/proc/self/environ",
    "/dev/zero",
    "/dev/urandom",
    "pipe.bin",
    "link-out.bin",
    "sub",
    "http://127.0.0.1:9/x.bin",
    "file:///etc/passwd",
    "data:application/octet-stream;base64,AAAA====",
    "data:application/octet-stream;base64," + "A" * 4096,
    "main.bin?x=1",
    "",
    "main.bin#frag",
)


def prepare_bait(folder: Path) -> None:
    """The files mutations point at: ``pipe.bin`` and ``pipe.usda`` (FIFOs), ``link-out.bin`` and ``link-out.usda``
    (symlinks out of the folder), ``sub/`` (a folder), and ``../outside/secret.*`` (bait the read watch sees)."""
    outside = folder.parent / "outside"
    outside.mkdir(exist_ok=True)
    (outside / "secret.bin").write_bytes(b"SECRET-BYTES-OUTSIDE-THE-FOLDER:" * 4096)
    (outside / "secret.usda").write_text('#usda 1.0\n\ndef Xform "SecretPrim"\n{\n}\n')
    (outside / "secret.yaml").write_text("schema: dqtool-profile/1\nname: secret\nmeasurements: {}\n")
    for name in ("pipe.bin", "pipe.usda", "pipe.yaml"):
        os.mkfifo(folder / name)
    for name, target in (("link-out.bin", "secret.bin"), ("link-out.usda", "secret.usda")):
        (folder / name).symlink_to(outside / target)
    (folder / "sub").mkdir()


def deep(depth: int, inner: Any = 0) -> Any:
    """A value nested ``depth`` lists deep, built without recursion."""
    value = inner
    for _ in range(depth):
        value = [value]
    return value


def _slots(tree: Any) -> list[tuple[Any, Any]]:
    """Every (container, key) pair in ``tree``, iteratively (the tree may already be deep)."""
    found, stack = [], [tree]
    while stack and len(found) < 200_000:
        node = stack.pop()
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for key, value in items:
            found.append((node, key))
            if isinstance(value, (dict, list)):
                stack.append(value)
    return found


def _replacement(rng: random.Random, key: Any, value: Any) -> Any:
    choice = rng.random()
    if isinstance(key, str) and key in ("uri",) or (isinstance(value, str) and value.endswith((".bin", ".png"))):
        return rng.choice(OUTSIDE_URIS)
    if isinstance(value, bool) or choice < 0.08:
        return rng.choice([None, True, "8", [], {}, "text", [1, 2], {"a": 1}])
    if isinstance(value, int):
        return rng.choice(HUGE_INTS + SMALL_INTS + (value + 1, value - 1, -value, value * 1000))
    if isinstance(value, float):
        return rng.choice(FLOATS + (value * 1e30, -value))
    if isinstance(value, str):
        return rng.choice(["", "x" * 10_000, value + "\n2nd line", "\x00", "é", value * 2, "../" + value, 7])
    if isinstance(value, list) and value:
        return rng.choice(
            [
                [],
                value * rng.choice((2, 100)),
                value[::-1],
                value[:1],
                [value[0]] * 70_000,
                value + [len(value)],
                [v + 1 if isinstance(v, int) else v for v in value],
                deep(50) if rng.random() < 0.5 else deep(100_000),
            ]
        )
    if isinstance(value, dict):
        return rng.choice([{}, [], {"extras": value}, dict(value, extras=deep(rng.choice((500, 100_000))))])
    return rng.choice(FLOATS + HUGE_INTS)


def mutate_tree(rng: random.Random, tree: Any, edits: int) -> list[str]:
    """Apply ``edits`` random structural edits to ``tree`` in place; returns a short description of each."""
    done = []
    for _ in range(edits):
        slots = _slots(tree)
        if not slots:
            break
        container, key = rng.choice(slots)
        value = container[key]
        action = rng.random()
        if action < 0.12 and isinstance(container, dict):
            del container[key]
            done.append(f"drop {key}")
        elif action < 0.2 and isinstance(container, list):
            container.insert(key, value)
            done.append(f"duplicate [{key}]")
        elif action < 0.26 and isinstance(container, list):
            del container[key]
            done.append(f"delete [{key}]")
        elif action < 0.28 and isinstance(value, (int, float)) and not isinstance(value, bool) and rng.random() < 0.3:
            container[key] = deep(rng.choice((100, 3000, 200_000)), value)
            done.append(f"nest {key}")
        else:
            container[key] = _replacement(rng, key, value)
            done.append(f"set {key}")
    return done


def interesting_int(rng: random.Random) -> bytes:
    return struct.pack(
        "<I",
        rng.choice((0, 1, 0xFFFFFFFF, 0x7FFFFFFF, 0x80000000, 0x46546C67, 0x4E4F534A, 0x004E4942, 0xFFFF, 1 << 24)),
    )


def mutate_bytes(rng: random.Random, data: bytes, edits: int) -> tuple[bytes, list[str]]:
    """Byte-level edits of a binary file; returns the new bytes and what was done."""
    data = bytearray(data)
    done = []
    for _ in range(edits):
        if not data:
            break
        at = rng.randrange(len(data)) if rng.random() < 0.6 else rng.randrange(min(len(data), 64))
        action = rng.random()
        if action < 0.35:
            data[at] ^= 1 << rng.randrange(8)
            done.append(f"flip {at}")
        elif action < 0.5:
            del data[at:]
            done.append(f"truncate {at}")
        elif action < 0.65:
            start = rng.randrange(len(data))
            data[at:at] = data[start : start + rng.randrange(1, 512)]
            done.append(f"splice {at}")
        elif action < 0.85:
            data[at : at + 4] = interesting_int(rng)
            done.append(f"int {at}")
        else:
            data[at : at + rng.randrange(1, 64)] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
            done.append(f"random {at}")
    return bytes(data), done


USD_NUMBER = re.compile(r"(?<![\w.@])-?\d+(\.\d+)?(e[-+]?\d+)?(?![\w@])")
USD_EXTRAS = (
    "subLayers = [@../outside/secret.usda@]",
    "subLayers = [@link-out.usda@]",
    "subLayers = [@pipe.usda@]",
    "subLayers = [@/dev/zero@]",
    "subLayers = [@main.usda@]",
    "subLayers = [@http://127.0.0.1:9/x.usda@]",
    "startTimeCode = -1e300",
    "endTimeCode = 1e300",
    "timeCodesPerSecond = 1e-300",
    "timeCodesPerSecond = 0",
    "framesPerSecond = 1e9",
    "endTimeCode = 16777216",
    "startTimeCode = nan",
    "metersPerUnit = 0",
)
USD_PRIMS = (
    'def "Extra" ( references = @../outside/secret.usda@</SecretPrim> ) {}',
    'def "Extra" ( payload = @%2e%2e/outside/secret.usda@</SecretPrim> ) {}',
    'def "Extra" ( references = @pipe.usda@ ) {}',
    'def "Extra" ( references = @/etc/passwd@ ) {}',
    'over "Extra" ( references = @./main.usda@ ) {}',
)
USD_VALUES = (
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "16777216",
    "2147483648",
    "99",
    "1e-320",
    "-2147483649",
    "3.4e38",
)


def mutate_usda(rng: random.Random, text: str, edits: int) -> tuple[str, list[str]]:
    """Token-level edits of USD text; returns the new text and what was done."""
    done = []
    for _ in range(edits):
        lines = text.split("\n")
        action = rng.random()
        if action < 0.4:
            numbers = list(USD_NUMBER.finditer(text))
            if numbers:
                match = rng.choice(numbers)
                text = text[: match.start()] + rng.choice(USD_VALUES) + text[match.end() :]
                done.append(f"number at {match.start()}")
                continue
        if action < 0.5 and len(lines) > 3:
            del lines[rng.randrange(1, len(lines))]
            done.append("drop line")
        elif action < 0.58 and len(lines) > 3:
            at = rng.randrange(1, len(lines))
            lines.insert(at, lines[at])
            done.append("duplicate line")
        elif action < 0.72:
            lines = _with_layer_metadata(lines, rng.choice(USD_EXTRAS))
            done.append("layer metadata")
        elif action < 0.8:
            lines.append(rng.choice(USD_PRIMS))
            done.append("prim")
        elif action < 0.9:
            joints = [i for i, line in enumerate(lines) if "joints" in line and "[" in line and '"' in line]
            if joints:
                at = rng.choice(joints)
                lines[at] = re.sub(
                    r'"[^"]*"',
                    rng.choice(['"../x"', '"A"', '""', '"/Abs/Path"', '"a//b"', '"1bad"']),
                    lines[at],
                    count=rng.choice((1, 2)),
                )
                done.append("joint path")
        else:
            lines = _truncated_lines(rng, text, done)
        text = "\n".join(lines)
    return text, done


def _with_layer_metadata(lines: list[str], entry: str) -> list[str]:
    """``entry`` added to the layer's metadata block (created after the ``#usda`` line when there is none)."""
    for at, line in enumerate(lines[1:6], start=1):
        if line.strip() == "(":
            return lines[: at + 1] + ["    " + entry] + lines[at + 1 :]
        if line.strip():
            break
    return lines[:1] + ["(", "    " + entry, ")"] + lines[1:]


YAML_TEXT_EDITS = (
    "!!python/object/apply:os.getcwd []",
    "&a [*a]",
    ".nan",
    ".inf",
    "-.inf",
    "-1",
    "0",
    "1e400",
    "'171'",
    "true",
    "null",
    "[" * 5000 + "]" * 5000,
    "{" * 2000 + "}" * 2000,
    "!custom 3",
    "!!binary AAAA",
    "0x10",
    "1_000",
    "~",
    "171 cm",
    "1.7e2 mm",
)
BILLION_LAUGHS = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + k)}: &{chr(98 + k)} [*{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, "
    f"*{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}, *{chr(97 + k)}]\n"
    for k in range(8)
)


def mutate_yaml_text(rng: random.Random, text: str, edits: int) -> tuple[str, list[str]]:
    """Text-level edits of a YAML file: values swapped for hostile scalars, tags, anchors, deep nesting, duplicate
    keys, bad bytes, truncation."""
    done = []
    for _ in range(edits):
        lines = text.split("\n")
        values = [i for i, line in enumerate(lines) if ":" in line and not line.lstrip().startswith("#")]
        action = rng.random()
        if action < 0.5 and values:
            at = rng.choice(values)
            head = lines[at].split(":", 1)[0]
            lines[at] = f"{head}: {rng.choice(YAML_TEXT_EDITS)}"
            done.append(f"value line {at}")
        elif action < 0.6 and values:
            at = rng.choice(values)
            lines.insert(at, lines[at])
            done.append(f"duplicate key line {at}")
        elif action < 0.68:
            lines.append(BILLION_LAUGHS if rng.random() < 0.5 else "extra: " + "[" * 100_000 + "]" * 100_000)
            done.append("anchors or nesting")
        elif action < 0.76:
            lines.insert(
                rng.randrange(len(lines) + 1),
                rng.choice(
                    [
                        "\t- x",
                        "\xff\xfe",
                        "name: Jane Doe",
                        "date_of_birth: 1970-01-01",
                        "%YAML 9.9",
                        "---",
                        "...",
                        "? [a, b]\n: c",
                        "<<: *undefined",
                    ]
                ),
            )
            done.append("odd line")
        elif action < 0.85 and lines:
            del lines[rng.randrange(len(lines))]
            done.append("drop line")
        else:
            lines = _truncated_lines(rng, text, done)
        text = "\n".join(lines)
    return text, done


def _truncated_lines(rng: random.Random, text: str, done: list[str]) -> list[str]:
    """The lines of ``text`` cut at a random character (said in ``done``)."""
    cut = rng.randrange(len(text)) if text else 0
    done.append(f"truncate {cut}")
    return text[:cut].split("\n")
