"""The hostile-input corpus: one generator per case family, each case a folder to build,
the dqtool command(s) to run on it and the outcome the contract promises.

Every case is built in a scratch folder ``ROOT`` laid out as ``ROOT/asset`` (the input and what it references),
``ROOT/outside`` (bait files outside the asset's folder) and ``ROOT/out`` (outputs). The inputs are the project's
procedural bent cylinder written by dqtool's own writers, edited (JSON, buffer bytes or USD layers), or a shared
asset copied into ``ROOT/asset`` and mutated there; nothing is ever written into the repository.

Expected outcomes (:class:`Refusal`, :class:`Repair`, :class:`Finishes`) are checked by
``tests/test_corpus.py``; ``FAILS_ON_MAIN`` lists the cases main does not yet handle (strict xfail there).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .guard import REPO

SHARED = REPO.parent / "shared" / "assets"
SECRET = b"SECRET-BYTES-OUTSIDE-THE-FOLDER:" * 128
COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# ------------------------------------------------------------------------------------------------ expectations


@dataclass
class Refusal:
    """Exit 2, one stderr line ``dqtool: FILE: ...`` matching ``pattern`` (which names the object), nothing written.

    ``repair``: a documented repair is as good (exit 0, one warning line matching it, a valid output).
    ``names_file``: False for a refused command-line option (a usage error names the option, not a file).
    """

    pattern: str
    repair: str | None = None
    names_file: bool = True


@dataclass
class Repair:
    """Exit 0, exactly one ``dqtool: warning:`` line matching ``pattern``; a glTF output passes the validator."""

    pattern: str


@dataclass
class Finishes:
    """Exit 0 or 1 (or a one-line refusal naming the file, when ``or_refused``), in bounded time and memory."""

    or_refused: bool = True


@dataclass
class Case:
    """One corpus case: ``build(root)`` writes the inputs and returns the main input; ``commands(main, out)`` gives
    the argument lists to run (each run separately, each held to ``expect``)."""

    name: str
    family: str
    build: Callable[[Path], Path]
    expect: Refusal | Repair | Finishes
    commands: Callable[[Path, Path], list[list[str]]] = field(
        default=lambda main, out: [["convert", str(main), str(out / "copy.glb")]]
    )
    timeout: float = 60.0


def run_inspect(main: Path, out: Path) -> list[list[str]]:
    return [["inspect", str(main)]]


def run_validate(main: Path, out: Path) -> list[list[str]]:
    return [["validate", "-j", "1", str(main)]]


def run_pose(main: Path, out: Path) -> list[list[str]]:
    return [["pose", str(main), "--time", "0.5", "-o", str(out / "posed.npy")]]


def run_bake(main: Path, out: Path) -> list[list[str]]:
    return [["bake", str(main), "-o", str(out / "baked.glb")]]


def run_reading_commands(main: Path, out: Path) -> list[list[str]]:
    """Every command that reads the asset and writes its bytes somewhere: the leaks of the issue."""
    return [
        ["inspect", str(main)],
        ["convert", str(main), str(out / "copy.glb")],
        ["bake", str(main), "-o", str(out / "baked.glb")],
        ["radii", str(main), "-o", str(out / "radii.glb")],
    ]


def run_everything(main: Path, out: Path) -> list[list[str]]:
    return [
        ["inspect", str(main)],
        ["validate", "-j", "1", str(main)],
        *run_pose(main, out),
        *run_bake(main, out),
        ["convert", str(main), str(out / "copy.glb")],
    ]


def to_gltf(main: Path, out: Path) -> list[list[str]]:
    return [["convert", str(main), str(out / "copy.glb")]]


# ------------------------------------------------------------------------------------------------ building blocks


def layout(root: Path) -> Path:
    """``root/asset``, ``root/outside/secret.*`` (bait) and ``root/out``; returns the asset folder."""
    for name in ("asset", "outside", "out"):
        (root / name).mkdir(parents=True, exist_ok=True)
    (root / "outside" / "secret.bin").write_bytes(SECRET)
    (root / "outside" / "secret.usda").write_text('#usda 1.0\n\ndef Xform "SecretPrim"\n{\n}\n')
    return root / "asset"


def cylinder_asset(frames: int = 3):
    from fixtures.rigs import bent_cylinder

    return bent_cylinder(rings=4, segments=6, frames=frames)


class Gltf:
    """A ``rig.gltf`` + ``rig.bin`` written by dqtool from the bent cylinder, to edit as JSON and as buffer bytes."""

    def __init__(self, root: Path, asset=None, name: str = "rig"):
        from dqtool.io.gltf import write_gltf

        self.folder = layout(root)
        self.path = self.folder / f"{name}.gltf"
        write_gltf(asset if asset is not None else cylinder_asset(), self.path)
        self.doc = json.loads(self.path.read_text())
        self.bin_path = self.folder / self.doc["buffers"][0]["uri"]
        self.data = bytearray(self.bin_path.read_bytes())

    def accessor(self, semantic: str) -> int:
        """The index of a named accessor: a primitive attribute, ``indices``, ``ibm``, ``times`` or ``values``."""
        if semantic == "ibm":
            return self.doc["skins"][0]["inverseBindMatrices"]
        if semantic in ("times", "values"):
            sampler = self.doc["animations"][0]["samplers"][0]
            return sampler["input" if semantic == "times" else "output"]
        primitive = self.doc["meshes"][0]["primitives"][0]
        return primitive["indices"] if semantic == "indices" else primitive["attributes"][semantic]

    def array(self, index: int) -> np.ndarray:
        """A writable view (count, width) of accessor ``index`` in the buffer (tightly packed, as dqtool writes)."""
        accessor = self.doc["accessors"][index]
        view = self.doc["bufferViews"][accessor["bufferView"]]
        start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
        dtype = COMPONENT[accessor["componentType"]]
        count, width = accessor["count"], WIDTH[accessor["type"]]
        return np.frombuffer(self.data, dtype=dtype, count=count * width, offset=start).reshape(count, width)

    def save(self, text: str | None = None) -> Path:
        self.bin_path.write_bytes(bytes(self.data))
        self.path.write_text(text if text is not None else json.dumps(self.doc))
        return self.path


def gltf_case(edit: Callable[[Gltf], object], asset=None) -> Callable[[Path], Path]:
    """A builder: the cylinder as glTF, ``edit`` applied (it may return replacement JSON text)."""

    def build(root: Path) -> Path:
        gltf = Gltf(root, asset() if asset else None)
        text = edit(gltf)
        return gltf.save(text if isinstance(text, str) else None)

    return build


def glb_bytes_case(edit: Callable[[bytearray], bytearray | bytes]) -> Callable[[Path], Path]:
    def build(root: Path) -> Path:
        from dqtool.io.gltf import write_gltf

        folder = layout(root)
        path = folder / "rig.glb"
        write_gltf(cylinder_asset(), path)
        path.write_bytes(bytes(edit(bytearray(path.read_bytes()))))
        return path

    return build


def usd_case(edit: Callable[[Path, str], str], suffix: str = ".usda") -> Callable[[Path], Path]:
    """A builder: the cylinder saved by dqtool as ``rig.usda``, its text replaced by ``edit(asset folder, text)``."""

    def build(root: Path) -> Path:
        from dqtool.io.files import save

        folder = layout(root)
        path = folder / f"rig{suffix}"
        save(cylinder_asset(), path)
        path.write_text(edit(folder, path.read_text()))
        return path

    return build


def with_layer_metadata(text: str, entry: str) -> str:
    """``entry`` added inside the layer's metadata block ``#usda 1.0 ( ... )``."""
    head, rest = text.split("(", 1)
    return f"{head}(\n    {entry}\n{rest}"


def shared_glb_case(relative: str, edit: Callable[[dict], None]) -> Callable[[Path], Path]:
    """A builder: a shared GLB copied into the asset folder, its JSON chunk edited (the BIN chunk kept)."""

    def build(root: Path) -> Path:
        folder = layout(root)
        data = (SHARED / "gltf" / relative).read_bytes()
        length = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20 : 20 + length])
        edit(doc)
        text = json.dumps(doc).encode()
        text += b" " * (-len(text) % 4)
        rest = data[20 + length :]
        body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
        path = folder / Path(relative).name
        path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
        return path

    return build


def named(obj: str, what: str = "", repair: str | None = None) -> Refusal:
    """A refusal naming the object ``obj`` (a regex) and saying ``what`` (a regex) after it."""
    return Refusal(obj + (r".*(" + what + ")" if what else ""), repair)


# ----------------------------------------------------------------------------------------------------- family: paths


def buffer_uri(uri: str | Callable[[Path], str], prepare: Callable[[Path], None] | None = None):
    def edit(gltf: Gltf):
        if prepare is not None:
            prepare(gltf.folder)
        gltf.doc["buffers"][0]["uri"] = uri(gltf.folder) if callable(uri) else uri

    return gltf_case(edit)


def _symlink_out(folder: Path) -> None:
    (folder / "link.bin").symlink_to(folder.parent / "outside" / "secret.bin")


def _fifo(folder: Path) -> None:
    os.mkfifo(folder / "pipe.bin")


def _huge_sparse(folder: Path) -> None:
    data = (folder / "rig.bin").read_bytes()
    with open(folder / "huge.bin", "wb") as handle:
        handle.write(data)
        handle.truncate(64 << 30)


OUTSIDE = r"resolves outside the asset's folder"
PATH_CASES = [
    Case(
        "buffer-climbing",
        "paths",
        buffer_uri("../outside/secret.bin"),
        named(r"buffer 0 uri", OUTSIDE),
        run_reading_commands,
    ),
    Case(
        "buffer-absolute",
        "paths",
        buffer_uri(lambda f: str(f.parent / "outside" / "secret.bin")),
        named("buffer 0 uri", OUTSIDE),
        run_reading_commands,
    ),
    Case("buffer-percent-encoded", "paths", buffer_uri("%2e%2e/outside/secret.bin"), named("buffer 0 uri", OUTSIDE)),
    Case(
        "buffer-percent-encoded-slash", "paths", buffer_uri("..%2Foutside%2Fsecret.bin"), named("buffer 0 uri", OUTSIDE)
    ),
    Case(
        "buffer-symlink-out",
        "paths",
        buffer_uri("link.bin", _symlink_out),
        named("buffer 0 uri", OUTSIDE),
        run_reading_commands,
    ),
    Case("buffer-etc-passwd", "paths", buffer_uri("/etc/passwd"), named("buffer 0 uri", OUTSIDE)),
    Case("buffer-proc-environ", "paths", buffer_uri("/proc/self/environ"), named("buffer 0 uri", OUTSIDE), run_inspect),
    Case("buffer-https", "paths", buffer_uri("https://example.com/rig.bin"), named("buffer 0 uri", "never fetched")),
    Case(
        "buffer-http-localhost",
        "paths",
        buffer_uri("http://127.0.0.1:9/rig.bin"),
        named("buffer 0 uri", "never fetched"),
    ),
    Case("buffer-file-scheme", "paths", buffer_uri("file:///etc/passwd"), named("buffer 0 uri", "never fetched")),
    Case(
        "buffer-fifo", "paths", buffer_uri("pipe.bin", _fifo), named("buffer 0 uri", "not a regular file"), timeout=30
    ),
    Case(
        "buffer-folder",
        "paths",
        buffer_uri("sub", lambda f: (f / "sub").mkdir()),
        named("buffer 0 uri", "not a regular file"),
    ),
    Case(
        "buffer-dev-zero",
        "paths",
        buffer_uri("/dev/zero"),
        named("buffer 0 uri", OUTSIDE + "|not a regular file"),
        timeout=30,
    ),
    Case(
        "buffer-huge-data-uri",
        "paths",
        buffer_uri("data:application/octet-stream;base64," + "A" * (8 << 20)),
        Finishes(),
        run_reading_commands,
    ),
    Case(
        "image-climbing",
        "paths",
        gltf_case(lambda g: g.doc.update(images=[{"uri": "../outside/secret.bin"}])),
        named("image 0 uri", OUTSIDE),
    ),
    Case(
        "image-https",
        "paths",
        gltf_case(lambda g: g.doc.update(images=[{"uri": "https://example.com/t.png"}])),
        named("image 0 uri", "never fetched"),
    ),
]


# ------------------------------------------------------------------------------------------- family: hangs and kills


def _position_edit(**changes):
    def edit(gltf: Gltf):
        gltf.doc["accessors"][gltf.accessor("POSITION")].update(changes)

    return edit


def _unbacked_count(count: int):
    def edit(gltf: Gltf):
        accessor = gltf.doc["accessors"][gltf.accessor("POSITION")]
        accessor.pop("bufferView")
        accessor["count"] = count

    return edit


def _many_joints(count: int):
    def edit(gltf: Gltf):
        first = len(gltf.doc["nodes"])
        gltf.doc["nodes"] += [{"name": f"j{k}"} for k in range(count)]
        gltf.doc["skins"][0]["joints"] = list(range(first, first + count))
        gltf.doc["skins"][0].pop("inverseBindMatrices")

    return edit


def _unused_nodes(count: int):
    return lambda gltf: gltf.doc["nodes"].extend({} for _ in range(count))


def _unbacked_keys(count: int):
    def edit(gltf: Gltf):
        for semantic in ("times", "values"):
            accessor = gltf.doc["accessors"][gltf.accessor(semantic)]
            accessor.pop("bufferView")
            accessor["count"] = count
            accessor.pop("min", None), accessor.pop("max", None)

    return edit


def _scaled_times(factor: float):
    def edit(gltf: Gltf):
        times = gltf.array(gltf.accessor("times"))
        times[:] = times * np.float32(factor)
        accessor = gltf.doc["accessors"][gltf.accessor("times")]
        accessor["min"], accessor["max"] = [float(times.min())], [float(times.max())]

    return edit


def _usd_time_range(folder: Path, text: str) -> str:
    return text.replace("endTimeCode = 30", "endTimeCode = 1e15")


def _usd_samples_far_apart(folder: Path, text: str) -> str:
    return re.sub(r"(rotations\.timeSamples = \{\s*)(\d+):", r"\g<1>-1e15:", text, count=1)


HANG_CASES = [
    Case(
        "huge-sparse-buffer-file",
        "hangs",
        buffer_uri("huge.bin", _huge_sparse),
        Finishes(or_refused=False),
        run_inspect,
        timeout=30,
    ),
    *[
        Case(
            f"unbacked-accessor-count-2^{p}",
            "hangs",
            gltf_case(_unbacked_count(1 << p)),
            named(r"accessor \d+", "without a bufferView|above the ceiling|count|elements"),
            run_inspect,
            timeout=30,
        )
        for p in (25, 28)
    ],
    Case(
        "count-beyond-bytes-2^40",
        "hangs",
        gltf_case(_position_edit(count=1 << 40)),
        named(r"accessor \d+"),
        run_inspect,
        timeout=30,
    ),
    Case(
        "huge-byte-length",
        "hangs",
        gltf_case(lambda g: g.doc["buffers"][0].update(byteLength=1 << 40)),
        named("buffer 0", "byteLength|truncated|holds"),
        run_inspect,
        timeout=30,
    ),
    Case(
        "huge-view-byte-length",
        "hangs",
        gltf_case(lambda g: g.doc["bufferViews"][0].update(byteLength=1 << 40)),
        named(r"bufferView 0|accessor 0"),
        run_inspect,
        timeout=30,
    ),
    Case(
        "skin-200000-joints-repeated",
        "hangs",
        gltf_case(lambda g: g.doc["skins"][0].update(joints=[0] * 200_000)),
        named("skin 0", "joints"),
        run_validate,
        timeout=30,
    ),
    Case(
        "skin-70000-joints",
        "hangs",
        gltf_case(_many_joints(70_000)),
        named("skin 0", "joints"),
        run_inspect,
        timeout=30,
    ),
    Case(
        "200000-unused-nodes",
        "hangs",
        gltf_case(_unused_nodes(200_000)),
        Finishes(),
        lambda m, o: [["inspect", str(m)], ["validate", "-j", "1", str(m)]],
        timeout=30,
    ),
    Case(
        "2^24-unbacked-animation-keys",
        "hangs",
        gltf_case(_unbacked_keys(1 << 24)),
        Finishes(),
        lambda m, o: [["inspect", str(m)], *run_bake(m, o)],
        timeout=30,
    ),
    Case(
        "bake-fps-1e6",
        "hangs",
        gltf_case(lambda g: None),
        Refusal(r"--fps", names_file=False),
        lambda m, o: [["bake", str(m), "--fps", "1e6", "-o", str(o / "baked.glb")]],
    ),
    Case(
        "key-times-10000-s",
        "hangs",
        gltf_case(_scaled_times(10_000)),
        named("animation 0", "frames.*ceiling"),
        run_bake,
        timeout=30,
    ),
    Case(
        "mesh-70000-primitives",
        "hangs",
        gltf_case(lambda g: g.doc["meshes"][0].update(primitives=g.doc["meshes"][0]["primitives"] * 70_000)),
        Finishes(),
        run_inspect,
        timeout=30,
    ),
    Case(
        "usd-huge-time-range",
        "hangs",
        usd_case(_usd_time_range),
        Finishes(),
        lambda m, o: [["inspect", str(m)], ["bake", str(m), "-o", str(o / "baked.usda")], *to_gltf(m, o)],
        timeout=30,
    ),
    Case(
        "usd-time-samples-1e15-apart",
        "hangs",
        usd_case(_usd_samples_far_apart),
        Finishes(),
        lambda m, o: [["bake", str(m), "-o", str(o / "baked.usda")]],
        timeout=30,
    ),
]


# --------------------------------------------------------------------------------- family: errors that must say what


def _set_values(semantic: str, value: float, rows=slice(0, 1)):
    def edit(gltf: Gltf):
        array = gltf.array(gltf.accessor(semantic))
        array[rows] = value

    return edit


def _key_times(values):
    def edit(gltf: Gltf):
        times = gltf.array(gltf.accessor("times"))
        times[:, 0] = np.asarray(values, dtype=np.float32)
        accessor = gltf.doc["accessors"][gltf.accessor("times")]
        finite = times[np.isfinite(times)]
        accessor["min"], accessor["max"] = [float(finite.min())], [float(finite.max())]

    return edit


def _deep_json(gltf: Gltf) -> str:
    text = json.dumps(gltf.doc)
    return text[:-1] + ', "extras": ' + "[" * 100_000 + "]" * 100_000 + "}"


def _wrong_magic(data: bytearray) -> bytearray:
    data[0:4] = b"glTX"
    return data


def _glb_length_lies(data: bytearray) -> bytearray:
    data[8:12] = struct.pack("<I", 1 << 31)
    return data


def _glb_json_chunk_huge(data: bytearray) -> bytearray:
    data[12:16] = struct.pack("<I", 0xFFFFFFF0)
    return data


def _profile_case(text: str) -> Callable[[Path], Path]:
    """A builder: the cylinder as glTF beside a profile YAML holding ``text`` (``measure --profile`` reads it)."""

    def build(root: Path) -> Path:
        gltf = Gltf(root)
        (gltf.folder / "profile.yaml").write_text(text)
        return gltf.save()

    return build


def _measure_with_profile(main: Path, out: Path) -> list[list[str]]:
    return [["measure", str(main), "--profile", str(main.parent / "profile.yaml")]]


ERROR_CASES = [
    Case(
        "nan-weights",
        "errors",
        gltf_case(_set_values("WEIGHTS_0", np.nan)),
        named(r"(WEIGHTS_0|accessor \d+|weights)", r"NaN|finite"),
        run_everything,
    ),
    Case(
        "nan-inverse-bind",
        "errors",
        gltf_case(_set_values("ibm", np.nan)),
        named(r"(skin 0|accessor \d+|inverse bind)", r"NaN|finite"),
        run_everything,
    ),
    Case(
        "decreasing-key-times",
        "errors",
        gltf_case(_key_times([0.0, 1.0, 0.5])),
        named(r"(animation 0|accessor \d+|sampler)", r"increas"),
        run_everything,
    ),
    Case(
        "nan-key-time",
        "errors",
        gltf_case(_key_times([0.0, np.nan, 1.0])),
        named(r"(animation 0|accessor \d+|sampler)", r"NaN|finite"),
        run_everything,
    ),
    Case(
        "huge-key-time",
        "errors",
        gltf_case(_key_times([0.0, 0.5, 3e38])),
        named(r"(animation 0|accessor \d+|sampler)", r"frames|ceiling|time|huge"),
        run_bake,
        timeout=30,
    ),
    Case(
        "deep-json-nesting",
        "errors",
        gltf_case(_deep_json),
        named("", "nest|deep|JSON"),
        lambda m, o: [["inspect", str(m)], ["validate", "-j", "1", str(m)]],
    ),
    Case("glb-wrong-magic", "errors", glb_bytes_case(_wrong_magic), named("", r"magic|not a GLB|glTF"), run_inspect),
    Case(
        "glb-length-lies", "errors", glb_bytes_case(_glb_length_lies), named("", r"length|truncated|bytes"), run_inspect
    ),
    Case(
        "glb-json-chunk-huge",
        "errors",
        glb_bytes_case(_glb_json_chunk_huge),
        named("", r"chunk|length|bytes"),
        run_inspect,
    ),
    Case(
        "skins-is-an-object",
        "errors",
        gltf_case(lambda g: g.doc.update(skins={"0": g.doc["skins"][0]})),
        named("skins", "list|array"),
    ),
    Case(
        "node-is-a-number",
        "errors",
        gltf_case(lambda g: g.doc["nodes"].__setitem__(2, 7)),
        named("node 2", "object|mapping"),
    ),
    Case(
        "children-is-a-string",
        "errors",
        gltf_case(lambda g: g.doc["nodes"][0].update(children="1")),
        named("node 0", "child"),
    ),
    Case(
        "accessor-count-is-a-string", "errors", gltf_case(_position_edit(count="32")), named(r"accessor \d+", "count")
    ),
    Case(
        "primitive-attribute-index-out-of-range",
        "errors",
        gltf_case(lambda g: g.doc["meshes"][0]["primitives"][0]["attributes"].update(NORMAL=99)),
        named(r"(accessor 99|mesh 0|NORMAL)"),
    ),
    Case(
        "profile-deep-nesting",
        "errors",
        _profile_case("measurements: " + "[" * 50_000 + "]" * 50_000 + "\n"),
        Refusal(r"profile\.yaml"),
        _measure_with_profile,
    ),
    Case(
        "profile-measurement-not-a-mapping",
        "errors",
        _profile_case("schema: dqtool-profile/1\nname: p\nmeasurements:\n  stature: [1, 2]\n"),
        Refusal(r"profile\.yaml.*stature"),
        _measure_with_profile,
    ),
    Case(
        "channel-node-out-of-range",
        "errors",
        gltf_case(lambda g: g.doc["animations"][0]["channels"][0]["target"].update(node=99)),
        named(r"(animation 0|channel|node 99)"),
    ),
]


# ---------------------------------------------------------------------------------------- family: non-finite outputs


def _overflowing_scales(gltf: Gltf) -> None:
    for node in gltf.doc["nodes"][:2]:
        node["scale"] = [1e200, 1e200, 1e200]


def _huge_positions(gltf: Gltf) -> None:
    positions = gltf.array(gltf.accessor("POSITION"))
    positions[:] = np.float32(3e38)
    gltf.doc["accessors"][gltf.accessor("POSITION")].update(min=[3e38] * 3, max=[3e38] * 3)


NON_FINITE_CASES = [
    Case(
        "overflowing-joint-scales",
        "non-finite",
        gltf_case(_overflowing_scales),
        named("", r"NaN or infinity|finite|overflow"),
        lambda m, o: [
            *run_pose(m, o),
            *run_bake(m, o),
            ["radii", str(m), "-o", str(o / "radii.glb")],
            ["align", str(m), "-o", str(o / "a.glb")],
        ],
    ),
    # Each scale is a valid number: commands that only copy the nodes may write them as they are.
    Case(
        "overflowing-joint-scales-copied",
        "non-finite",
        gltf_case(_overflowing_scales),
        Finishes(),
        lambda m, o: [["convert", str(m), str(o / "copy.glb")], ["reorder", str(m), "-o", str(o / "r.glb")]],
    ),
    Case(
        "positions-near-float32-max",
        "non-finite",
        gltf_case(_huge_positions),
        Finishes(),
        lambda m, o: [*run_pose(m, o), *run_bake(m, o), ["radii", str(m), "-o", str(o / "radii.glb")]],
    ),
]


# ------------------------------------------------------------------------------------- family: invalid input refused


def _byte_offset(value):
    return lambda gltf: gltf.doc["accessors"][gltf.accessor("POSITION")].update(byteOffset=value)


def _bare_nan(gltf: Gltf) -> str:
    gltf.doc["nodes"][1]["translation"] = [0.0, 12345.678, 0.0]
    return json.dumps(gltf.doc).replace("12345.678", "NaN")


def _duplicate_joint(gltf: Gltf) -> None:
    joints = gltf.doc["skins"][0]["joints"]
    joints[1] = joints[0]


def _zero_quaternion_keys(gltf: Gltf) -> None:
    gltf.array(gltf.accessor("values"))[1] = 0.0


def _equal_key_times(gltf: Gltf) -> None:
    _key_times([0.0, 0.5, 0.5])(gltf)


def _zero_weights(gltf: Gltf) -> None:
    gltf.array(gltf.accessor("WEIGHTS_0"))[:] = 0.0


def _joint_index_out_of_range(gltf: Gltf) -> None:
    gltf.array(gltf.accessor("JOINTS_0"))[0, 0] = 9


INVALID_CASES = [
    Case("negative-accessor-byte-offset", "invalid", gltf_case(_byte_offset(-4)), named(r"accessor \d+", "byteOffset")),
    Case(
        "negative-view-byte-offset",
        "invalid",
        gltf_case(
            lambda g: g.doc["bufferViews"][g.doc["accessors"][g.accessor("POSITION")]["bufferView"]].update(
                byteOffset=-12
            )
        ),
        named(r"accessor \d+|bufferView", "byteOffset"),
    ),
    Case(
        "bare-nan-in-json",
        "invalid",
        gltf_case(_bare_nan),
        named(r"(node 1|NaN|JSON)", ""),
        lambda m, o: [["validate", "-j", "1", str(m)], *to_gltf(m, o)],
    ),
    Case(
        "skeleton-index-out-of-range",
        "invalid",
        gltf_case(lambda g: g.doc["skins"][0].update(skeleton=99)),
        named("skin 0", "skeleton"),
    ),
    Case(
        "primitive-mode-99",
        "invalid",
        gltf_case(lambda g: g.doc["meshes"][0]["primitives"][0].update(mode=99)),
        named(r"mesh 0.*primitive 0|mode"),
    ),
    Case("duplicate-skin-joints", "invalid", gltf_case(_duplicate_joint), named("skin 0", "more than once")),
    Case(
        "zero-node-matrix",
        "invalid",
        gltf_case(lambda g: (g.doc["nodes"][1].pop("translation"), g.doc["nodes"][1].update(matrix=[0.0] * 16))),
        named("node 1", "matrix"),
    ),
    Case(
        "zero-node-rotation",
        "invalid",
        gltf_case(lambda g: g.doc["nodes"][1].update(rotation=[0, 0, 0, 0])),
        named("node 1", "rotation|quaternion"),
    ),
    Case(
        "zero-quaternion-key",
        "invalid",
        gltf_case(_zero_quaternion_keys),
        named(r"(animation 0|accessor \d+|sampler)", "quaternion|zero|unit"),
        run_everything,
    ),
    Case(
        "zero-inverse-bind",
        "invalid",
        gltf_case(_set_values("ibm", 0.0, slice(1, 2))),
        named(r"(skin 0|accessor \d+|inverse bind)", "singular|invert|zero"),
    ),
    Case(
        "equal-key-times",
        "invalid",
        gltf_case(_equal_key_times),
        named(r"(animation 0|accessor \d+|sampler)", "increas"),
        run_everything,
    ),
    Case(
        "all-zero-weights",
        "invalid",
        gltf_case(_zero_weights),
        named(r"(mesh 0|WEIGHTS_0|accessor \d+|weights)", "zero|weight"),
        run_everything,
    ),
    Case(
        "joint-index-out-of-range",
        "invalid",
        gltf_case(_joint_index_out_of_range),
        named(r"(mesh 0|JOINTS_0|accessor \d+|skin 0)", "joint"),
        run_everything,
    ),
    Case(
        "node-cycle",
        "invalid",
        gltf_case(lambda g: g.doc["nodes"][2].setdefault("children", []).append(0)),
        named("node", "cycle"),
        run_inspect,
    ),
    Case(
        "shared-asset-duplicate-joints",
        "invalid",
        shared_glb_case(
            "RiggedSimple/RiggedSimple.glb",
            lambda d: d["skins"][0]["joints"].__setitem__(1, d["skins"][0]["joints"][0]),
        ),
        named("skin 0", "more than once"),
    ),
    Case(
        "shared-asset-mode-99",
        "invalid",
        shared_glb_case("RiggedSimple/RiggedSimple.glb", lambda d: d["meshes"][0]["primitives"][0].update(mode=99)),
        named(r"mesh 0|mode"),
    ),
]


# ------------------------------------------------------------------------------------------------------- family: USD


def _usd_sublayer(target: str):
    return lambda folder, text: with_layer_metadata(text, f"subLayers = [@{target}@]")


def _usd_reference(target: str):
    return lambda folder, text: text + f'\ndef "Extra" (\n    references = @{target}@</SecretPrim>\n)\n{{\n}}\n'


def _usd_fifo_reference(folder: Path, text: str) -> str:
    os.mkfifo(folder / "pipe.usda")
    return text + '\ndef "Extra" (\n    references = @pipe.usda@\n)\n{\n}\n'


def _usd_zero_weights(folder: Path, text: str) -> str:
    return re.sub(
        r"(float\[\] primvars:skel:jointWeights = \[)([^\]]*)\]",
        lambda m: m.group(1) + ", ".join("0" for _ in m.group(2).split(",")) + "]",
        text,
    )


def _usd_negative_time_codes(folder: Path, text: str) -> str:
    text = text.replace("startTimeCode = 0", "startTimeCode = -30")
    return re.sub(r"(rotations\.timeSamples = \{\s*)0:", r"\g<1>-30:", text, count=1)


def _usd_bad_joint_paths(folder: Path, text: str) -> str:
    return text.replace('joints = ["root", "root/elbow", "root/elbow/tip"]', 'joints = ["root", "../elbow", "a//b"]')


def _usd_nan_points(folder: Path, text: str) -> str:
    return re.sub(r"(point3f\[\] points = \[\()[^,]*", r"\g<1>nan", text, count=1)


USD_CASES = [
    Case(
        "usd-sublayer-climbing",
        "usd",
        usd_case(_usd_sublayer("../outside/secret.usda")),
        named("subLayer", OUTSIDE),
        lambda m, o: [["inspect", str(m)], *to_gltf(m, o)],
    ),
    Case(
        "usd-sublayer-absolute",
        "usd",
        usd_case(lambda f, t: _usd_sublayer(str(f.parent / "outside" / "secret.usda"))(f, t)),
        named("subLayer", OUTSIDE),
    ),
    Case(
        "usd-sublayer-http",
        "usd",
        usd_case(_usd_sublayer("http://127.0.0.1:9/x.usda")),
        named("subLayer", "never fetched"),
        lambda m, o: [["inspect", str(m)], *to_gltf(m, o)],
    ),
    Case(
        "usd-sublayer-dev-zero",
        "usd",
        usd_case(_usd_sublayer("/dev/zero")),
        named("subLayer", OUTSIDE + "|regular"),
        timeout=30,
    ),
    Case(
        "usd-reference-climbing",
        "usd",
        usd_case(_usd_reference("../outside/secret.usda")),
        named("", OUTSIDE),
        lambda m, o: [["inspect", str(m)], *to_gltf(m, o)],
    ),
    Case(
        "usd-payload-percent-encoded",
        "usd",
        usd_case(lambda f, t: _usd_reference("%2e%2e/outside/secret.usda")(f, t).replace("references", "payload")),
        named("", OUTSIDE + "|not|cannot|no such file"),
    ),
    Case("usd-fifo-reference", "usd", usd_case(_usd_fifo_reference), named("", "not a regular file"), timeout=30),
    Case("usd-huge-time-range-to-gltf", "usd", usd_case(_usd_time_range), Finishes(), to_gltf, timeout=30),
    Case(
        "usd-zero-weights-to-gltf",
        "usd",
        usd_case(_usd_zero_weights),
        Refusal(r"/Root/cylinder.*weight", repair=r"weight"),
        to_gltf,
    ),
    Case(
        "usd-negative-time-codes-to-gltf",
        "usd",
        usd_case(_usd_negative_time_codes),
        Refusal(r"time", repair=r"time|negative|shift"),
        to_gltf,
    ),
    Case(
        "usd-invalid-joint-paths",
        "usd",
        usd_case(_usd_bad_joint_paths),
        named(r"/Root/cylinder", "joint"),
        lambda m, o: [["validate", "-j", "1", str(m)], *to_gltf(m, o)],
    ),
    Case(
        "usd-nan-points",
        "usd",
        usd_case(_usd_nan_points),
        named(r"/Root/cylinder", "NaN|finite"),
        lambda m, o: [*run_pose(m, o), *to_gltf(m, o)],
    ),
]

CASES: list[Case] = PATH_CASES + HANG_CASES + ERROR_CASES + NON_FINITE_CASES + INVALID_CASES + USD_CASES
FAMILIES = sorted({case.family for case in CASES})

# Cases main refuses or handles wrongly today (see tests/test_corpus.py): name -> what main does now. Filled in
# from a run of the corpus on main; a strict xfail turns red the day a reader fix lands, and the entry goes.
FAILS_ON_MAIN: dict[str, str] = {}


# ------------------------------------------------------------------------------------------------ checking a run


def build_case(case: Case, root: Path) -> tuple[Path, list[list[str]]]:
    """Build ``case`` under ``root``; returns the main input and the commands to run."""
    main = case.build(root)
    return main, case.commands(main, root / "out")


def breaches(case: Case, main: Path, argv: list[str], run, out: Path) -> list[str]:
    """What ``run`` (a :class:`fuzz.outcome.Run` of ``argv`` on ``case``) did against its expectation; empty: kept."""
    from .outcome import RAW_DIAGNOSTIC

    found = []
    lines = run.stderr.strip().splitlines()
    command = argv[0]
    if run.timed_out:
        return [f"{command}: hang: still running after {case.timeout:.0f} s"]
    if run.code < 0 or run.code >= 128:
        return [f"{command}: killed (exit {run.code}) after {run.seconds:.1f} s; stderr {run.stderr[-300:]!r}"]
    if run.outside:
        found.append(f"{command}: opened outside the folder: {', '.join(run.outside)}")
    if "Traceback" in run.stderr or "internal error" in run.stderr:
        return found + [f"{command}: {lines[-1] if lines else 'traceback'}"]
    if SECRET[:32].decode() in run.stdout + run.stderr:
        found.append(f"{command}: printed the bytes of a file outside the folder")
    if run.inputs_changed:
        found.append(f"{command}: changed the inputs {run.inputs_changed}")
    if RAW_DIAGNOSTIC.search(run.stderr):
        found.append(f"{command}: raw library diagnostic on stderr")
    expect = case.expect
    if command == "validate" and isinstance(expect, Refusal) and expect.names_file:
        found += _validate_breaches(main, run, lines)
    elif isinstance(expect, Refusal):
        if run.code == 0 and expect.repair is not None:
            found += _repair_breaches(Repair(expect.repair), command, run, out)
        else:
            found += _refusal_breaches(expect, command, main, run, lines)
    elif isinstance(expect, Repair):
        found += _repair_breaches(expect, command, run, out)
    elif run.code == 2 and expect.or_refused:
        found += _refusal_breaches(Refusal(""), command, main, run, lines)
    elif run.code not in (0, 1):
        found.append(f"{command}: exit {run.code}, expected it to finish: {' | '.join(lines)[:300]}")
    return found


def _validate_breaches(main: Path, run, lines: list[str]) -> list[str]:
    """``validate`` reads leniently: what the other commands refuse is a finding (exit 1, nothing on stderr); only
    a file that is not JSON or GLB at all (or not a USD layer) is refused, in one line naming it."""
    from .lenient import parseable

    said = " | ".join(lines)[:400]
    if main.suffix.lower() in (".gltf", ".glb") and not parseable(main):
        if run.code != 2 or len(lines) != 1 or not lines[0].startswith(f"dqtool: {main}: "):
            return [f"validate: an unparseable file: exit {run.code}, expected one refusal line: {said}"]
        return []
    if run.code == 2 and len(lines) == 1 and "cannot open as USD" in lines[0]:
        return []
    if run.code != 1 or lines or not re.search(r"\bDQ\d{3} error\b", run.stdout):
        return [f"validate: exit {run.code}, expected error findings (exit 1) and no stderr; stderr: {said or '-'}"]
    return []


def _refusal_breaches(expect: Refusal, command: str, main: Path, run, lines: list[str]) -> list[str]:
    said = " | ".join(lines)[:400]
    if run.code != 2:
        return [f"{command}: exit {run.code}, expected a refusal (exit 2); stderr: {said or '(none)'}"]
    found = []
    if len(lines) != 1:
        found.append(f"{command}: {len(lines)} stderr lines, expected one: {said}")
    line = lines[-1] if lines else ""
    if expect.names_file and not any(said_line.startswith(f"dqtool: {main.parent}/") for said_line in lines):
        found.append(f"{command}: the refusal does not name the file: {said}")
    if not re.search(expect.pattern, line):
        found.append(f"{command}: the refusal does not match {expect.pattern!r}: {said}")
    if run.outputs_on_refusal:
        found.append(f"{command}: wrote {run.outputs_on_refusal} although it refused")
    return found


def _repair_breaches(expect: Repair, command: str, run, out: Path) -> list[str]:
    lines = run.stderr.strip().splitlines()
    warnings = [line for line in lines if line.startswith("dqtool: warning")]
    if run.code != 0:
        return [f"{command}: exit {run.code}, expected a repair (exit 0): {' | '.join(lines)[:300]}"]
    found = []
    if len(warnings) != 1 or not re.search(expect.pattern, warnings[0]):
        found.append(f"{command}: expected one warning matching {expect.pattern!r}: {' | '.join(lines)[:300]}")
    found += [f"{command}: output {p.name}: {e}" for p in sorted(out.glob("*.gl*")) for e in validator_errors(p)]
    return found


def validator_errors(path: Path) -> list[str]:
    """The Khronos validator's errors for a glTF output (none when node or the validator is missing)."""
    import sys

    sys.path.insert(0, str(REPO))
    try:
        from tests.gltf_validator import errors, validate, validator_available
    finally:
        sys.path.pop(0)
    return errors(validate(path))[:3] if validator_available() else []


def run_case(case: Case, root: Path) -> list[str]:
    """Build and run every command of ``case`` in subprocesses; every breach of its expectation, one line each."""
    from .execute import Trial, run_subprocess

    main, commands = build_case(case, root)
    found = []
    for argv in commands:
        for stale in (root / "out").iterdir():
            shutil.rmtree(stale) if stale.is_dir() else stale.unlink()
        trial = Trial(name=case.name, root=str(root), argv=argv)
        found += breaches(case, main, argv, run_subprocess(trial, timeout=case.timeout), root / "out")
    return found


def main(argv: list[str] | None = None) -> int:
    """``python -m fuzz.corpus [NAME...]``: run the corpus (or the named cases), one line per case."""
    import argparse
    import tempfile

    parser = argparse.ArgumentParser(prog="python -m fuzz.corpus")
    parser.add_argument("names", nargs="*")
    args = parser.parse_args(argv)
    failed = 0
    for case in CASES:
        if args.names and case.name not in args.names:
            continue
        with tempfile.TemporaryDirectory(prefix=f"dqtool-corpus-{case.name}-") as scratch:
            found = run_case(case, Path(scratch))
        failed += bool(found)
        print(f"{'FAIL' if found else 'ok  '} {case.family:10} {case.name}", flush=True)
        for line in found:
            print(f"       {line.replace(scratch, 'ROOT')}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
