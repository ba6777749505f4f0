"""One fuzz target per reader: how a case is made from a seed and which command reads it.

A target's :meth:`Target.make` copies a seed folder into ``ROOT/asset``, lays the bait of
:func:`fuzz.mutate.prepare_bait`, mutates the main file and returns the :class:`fuzz.execute.Trial` to run.
"""

from __future__ import annotations

import json
import random
import shutil
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

from .execute import Trial
from .mutate import mutate_bytes, mutate_tree, mutate_usda, mutate_yaml_text, prepare_bait

MESH_COMMANDS = ("inspect", "validate", "convert", "pose", "bake")


def _json_dumps(doc) -> str:
    """JSON as a hostile writer would emit it: bare NaN and Infinity allowed (json's default)."""
    try:
        return json.dumps(doc)
    except RecursionError:
        return "[" * 100_000 + "]" * 100_000


def mesh_argv(rng: random.Random, main: Path, out: Path, usd: bool) -> list[str]:
    """A random mesh command on ``main`` writing into ``out``."""
    command = rng.choice(MESH_COMMANDS)
    if command == "inspect":
        return ["inspect", str(main)] + (["--format", "json"] if rng.random() < 0.3 else [])
    if command == "validate":  # one draw, as before: the seeds of earlier findings still make the same cases
        draw = rng.random()
        extra = ["--axis", "auto"] if draw < 0.3 else ["--format", "sarif"] if draw < 0.6 else []
        return ["validate", "-j", "1", str(main)] + extra
    if command == "convert":
        return ["convert", str(main), str(out / rng.choice(("copy.glb", "copy.gltf", "copy.usda", "copy.usdc")))]
    if command == "pose":
        time = rng.choice(("0", "0.5", "1", "1e9", "-1"))
        return ["pose", str(main), "--time", time, "-o", str(out / rng.choice(("posed.npy", "posed.obj", "posed.glb")))]
    suffix = ".usda" if usd and rng.random() < 0.5 else ".glb"
    return ["bake", str(main), "-o", str(out / f"baked{suffix}"), "--fps", rng.choice(("10", "30"))]


def _copy_seed(seed: Path, root: Path) -> Path:
    asset = root / "asset"
    shutil.copytree(seed, asset)
    (root / "out").mkdir()
    prepare_bait(asset)
    return asset


@dataclass
class Target:
    name: str
    seeds: str  # key of fuzz.seeds.make_seeds
    mutate: Callable[[random.Random, Path], list[str]]
    argv: Callable[[random.Random, Path, Path], list[str]]
    several_lines_ok: bool = False

    def make(self, rng: random.Random, seed: Path, root: Path, name: str) -> tuple[Trial, list[str]]:
        asset = _copy_seed(seed, root)
        done = self.mutate(rng, asset)
        argv = self.argv(rng, asset, root / "out")
        return Trial(name=name, root=str(root), argv=argv, several_lines_ok=self.several_lines_ok), done


def _mutate_gltf(rng: random.Random, asset: Path) -> list[str]:
    main = asset / "main.gltf"
    done = []
    if rng.random() < 0.85:
        doc = json.loads(main.read_text())
        done = mutate_tree(rng, doc, rng.choice((1, 1, 2, 3)))
        main.write_text(_json_dumps(doc))
    if (asset / "main.bin").exists() and rng.random() < 0.3:
        data, more = mutate_bytes(rng, (asset / "main.bin").read_bytes(), rng.choice((1, 3, 10)))
        (asset / "main.bin").write_bytes(data)
        done += ["bin " + d for d in more]
    if rng.random() < 0.05:
        text, more = mutate_yaml_text(rng, main.read_text(), 1)  # text edits break the JSON itself
        main.write_text(text)
        done += more
    return done


def split_glb(data: bytes) -> tuple[dict, bytes]:
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + length])
    rest = data[20 + length :]
    return doc, rest[8:] if len(rest) >= 8 else b""


def pack_glb(doc: dict, binary: bytes) -> bytes:
    text = _json_dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    chunks = struct.pack("<II", len(text), 0x4E4F534A) + text
    if binary:
        binary += b"\0" * (-len(binary) % 4)
        chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks


def _mutate_glb(rng: random.Random, asset: Path) -> list[str]:
    main = asset / "main.glb"
    data = main.read_bytes()
    if rng.random() < 0.6:
        doc, binary = split_glb(data)
        done = mutate_tree(rng, doc, rng.choice((1, 1, 2, 3)))
        data = pack_glb(doc, binary)
        if rng.random() < 0.2:
            data, more = mutate_bytes(rng, data, 1)
            done += more
    else:
        data, done = mutate_bytes(rng, data, rng.choice((1, 2, 4, 16)))
    main.write_bytes(data)
    return done


def _mutate_usda(rng: random.Random, asset: Path) -> list[str]:
    main = asset / "main.usda"
    text, done = mutate_usda(rng, main.read_text(), rng.choice((1, 1, 2, 3)))
    main.write_text(text)
    return done


def _mutate_usdc(rng: random.Random, asset: Path) -> list[str]:
    main = asset / "main.usdc"
    data, done = mutate_bytes(rng, main.read_bytes(), rng.choice((1, 2, 4, 16)))
    main.write_bytes(data)
    return done


def _mutate_yaml_file(name: str) -> Callable[[random.Random, Path], list[str]]:
    def mutate(rng: random.Random, asset: Path) -> list[str]:
        path = asset / name
        text = path.read_text()
        if rng.random() < 0.5:
            document = yaml.safe_load(text)
            done = mutate_tree(rng, document, rng.choice((1, 2)))
            try:
                text = yaml.safe_dump(document, sort_keys=False, allow_unicode=True)
            except RecursionError:
                text = "[" * 100_000 + "]" * 100_000
            path.write_text(text)
            return done
        text, done = mutate_yaml_text(rng, text, rng.choice((1, 2)))
        path.write_bytes(text.encode("utf-8", errors="surrogateescape"))
        return done

    return mutate


def _individualize(asset: Path, out: Path, *extra: str) -> list[str]:
    return [
        "individualize",
        str(asset / "template.glb"),
        str(asset / "main.yaml"),
        "-o",
        str(out / "twin.glb"),
        "--report",
        str(out / "report.json"),
        *extra,
    ]


def _profile_argv(rng: random.Random, asset: Path, out: Path) -> list[str]:
    if rng.random() < 0.5:
        return ["measure", str(asset / "template.glb"), "--profile", str(asset / "profile.yaml"), "--format", "json"]
    return _individualize(asset, out, "--profile", str(asset / "profile.yaml"))


def _mesh(suffix: str, usd: bool):
    return lambda rng, asset, out: mesh_argv(rng, asset / f"main{suffix}", out, usd)


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("gltf", "gltf", _mutate_gltf, _mesh(".gltf", False)),
        Target("glb", "glb", _mutate_glb, _mesh(".glb", False)),
        Target("usda", "usda", _mutate_usda, _mesh(".usda", True)),
        Target("usdc", "usdc", _mutate_usdc, _mesh(".usdc", True)),
        Target(
            "measurements",
            "measurements",
            _mutate_yaml_file("main.yaml"),
            lambda rng, asset, out: _individualize(asset, out),
            several_lines_ok=True,
        ),
        Target("profile", "profile", _mutate_yaml_file("profile.yaml"), _profile_argv, several_lines_ok=True),
    )
}
