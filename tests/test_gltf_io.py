"""Tests for dqtool.io.gltf: every shared asset, read-write-read round trips checked by the Khronos validator,
hand-made documents (built with pygltflib) for each encoding the reader must decode, and the refusals."""

from __future__ import annotations

import base64
import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from conftest import GLTF_ASSETS, asset_id
from gltf_validator import ValidatorFailed, errors, validate, validate_many, validator_available

from dqtool.errors import InputError
from dqtool.io.gltf import encode_sparse_if_smaller, read_gltf, write_gltf
from dqtool.io.gltf.accessors import read_accessor
from dqtool.mathx import quat

needs_validator = pytest.mark.skipif(not validator_available(), reason="node or gltf-validator not installed")

F32, U8, U16, I8, I16, U32 = 5126, 5121, 5123, 5120, 5122, 5125
ARRAY, ELEMENT = 34962, 34963


# ------------------------------------------------------------------------------------------ comparison helpers


def assert_same_asset(a, b, quantized=False):
    """Everything the model holds is equal (morph deltas to int16 precision when ``quantized``)."""
    assert a.nodes.names == b.nodes.names
    for field in ("parents", "translation", "rotation", "scale", "has_matrix"):
        np.testing.assert_array_equal(getattr(a.nodes, field), getattr(b.nodes, field), err_msg=field)
    assert (a.nodes.matrix is None) == (b.nodes.matrix is None)
    if a.nodes.matrix is not None:
        np.testing.assert_array_equal(a.nodes.matrix[a.nodes.has_matrix], b.nodes.matrix[b.nodes.has_matrix])
    assert a.nodes.extras == b.nodes.extras
    assert [(s.name, s.skeleton, s.extras) for s in a.skins] == [(s.name, s.skeleton, s.extras) for s in b.skins]
    for sa, sb in zip(a.skins, b.skins, strict=True):
        np.testing.assert_array_equal(sa.joints, sb.joints)
        np.testing.assert_array_equal(sa.inverse_bind, sb.inverse_bind)
    assert [(i.node, i.mesh, i.skin) for i in a.instances] == [(i.node, i.mesh, i.skin) for i in b.instances]
    for ma, mb in zip(a.meshes, b.meshes, strict=True):
        assert (ma.name, ma.target_names, ma.extras) == (mb.name, mb.target_names, mb.extras)
        np.testing.assert_array_equal(ma.weights, mb.weights)
        for pa, pb in zip(ma.primitives, mb.primitives, strict=True):
            assert_same_primitive(pa, pb, quantized)
    for aa, ab in zip(a.animations, b.animations, strict=True):
        assert (aa.name, aa.extras, len(aa.channels)) == (ab.name, ab.extras, len(ab.channels))
        for ca, cb in zip(aa.channels, ab.channels):
            assert (ca.node, ca.path, ca.interpolation) == (cb.node, cb.path, cb.interpolation)
            np.testing.assert_array_equal(ca.times, cb.times)
            np.testing.assert_array_equal(ca.values, cb.values)
    assert a.scene_roots == b.scene_roots


def assert_same_primitive(pa, pb, quantized):
    for field in ("positions", "normals", "tangents", "joints", "weights", "indices"):
        va, vb = getattr(pa, field), getattr(pb, field)
        assert (va is None) == (vb is None), field
        if va is not None:
            np.testing.assert_array_equal(va, vb, err_msg=field)
    for group in ("texcoords", "colors"):
        for va, vb in zip(getattr(pa, group), getattr(pb, group), strict=True):
            np.testing.assert_array_equal(va, vb)
    assert (pa.mode, pa.material, pa.extras) == (pb.mode, pb.material, pb.extras)
    assert sorted(pa.attributes) == sorted(pb.attributes)
    for name in pa.attributes:
        np.testing.assert_array_equal(pa.attributes[name], pb.attributes[name])
    assert [sorted(t) for t in pa.targets] == [sorted(t) for t in pb.targets]
    for ta, tb in zip(pa.targets, pb.targets):
        for name in ta:
            np.testing.assert_allclose(ta[name], tb[name], rtol=0, atol=1 / 32767 if quantized else 0)


def assert_same_passthrough(a, b):
    """Equal passthrough, apart from the generator and a default ``scene: 0`` the writer adds."""
    parts_a = {"scene": 0, **{k: v for k, v in a.passthrough["gltf"].items() if k != "asset"}}
    parts_b = {"scene": 0, **{k: v for k, v in b.passthrough["gltf"].items() if k != "asset"}}
    assert parts_a == parts_b
    assert a.passthrough["gltf_image_bytes"] == b.passthrough["gltf_image_bytes"]


def error_keys(report):
    return {(m["code"], m.get("pointer")) for m in report["issues"]["messages"] if m["severity"] == 0}


# -------------------------------------------------------------------------------------------- shared assets


@pytest.fixture(scope="module")
def round_trips(tmp_path_factory):
    """For every asset: (original Asset, {suffix: (path written, Asset read back)})."""
    folder = tmp_path_factory.mktemp("round_trips")
    out = {}
    for source in GLTF_ASSETS:
        original = read_gltf(source)
        written = {}
        for suffix in (".glb", ".gltf"):
            target = folder / f"{source.stem}{suffix}"
            write_gltf(original, target)
            written[suffix] = (target, read_gltf(target))
        out[source] = (original, written)
    return out


@pytest.mark.parametrize("source", GLTF_ASSETS, ids=asset_id)
def test_asset_counts_match_the_json(source, round_trips):
    asset, _ = round_trips[source]
    gltf = pygltflib.GLTF2().load(str(source))
    assert len(asset.nodes) == len(gltf.nodes)
    assert [len(s.joints) for s in asset.skins] == [len(s.joints) for s in gltf.skins]
    assert [[p.vertex_count for p in m.primitives] for m in asset.meshes] == [
        [gltf.accessors[p.attributes.POSITION].count for p in m.primitives] for m in gltf.meshes
    ]
    assert [len(a.channels) for a in asset.animations] == [len(a.channels) for a in gltf.animations]
    for mesh, gltf_mesh in zip(asset.meshes, gltf.meshes):
        for primitive, gltf_primitive in zip(mesh.primitives, gltf_mesh.primitives):
            if gltf_primitive.indices is not None:
                assert len(primitive.indices) == gltf.accessors[gltf_primitive.indices].count
            if gltf_primitive.attributes.JOINTS_0 is not None:
                assert primitive.joints.shape == (primitive.vertex_count, 4)
                assert primitive.weights.dtype == np.float32
    for instance in asset.instances:
        assert gltf.nodes[instance.node].mesh == instance.mesh
        assert gltf.nodes[instance.node].skin == instance.skin
    assert len(asset.passthrough["gltf"].get("materials", [])) == len(gltf.materials)


@pytest.mark.parametrize("source", GLTF_ASSETS, ids=asset_id)
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_asset_round_trip_is_exact(source, suffix, round_trips):
    original, written = round_trips[source]
    path, again = written[suffix]
    assert_same_asset(original, again)
    assert_same_passthrough(original, again)
    if suffix == ".gltf":
        assert path.with_suffix(".bin").is_file()
        assert json.loads(path.read_text())["buffers"][0]["uri"] == f"{path.stem}.bin"


def test_embedded_image_bytes_survive(round_trips):
    cesium = next(p for p in GLTF_ASSETS if p.stem == "CesiumMan")
    original, written = round_trips[cesium]
    png = original.passthrough["gltf_image_bytes"][0]
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    for _, again in written.values():
        assert again.passthrough["gltf_image_bytes"][0] == png
    assert original.passthrough["gltf"]["materials"] and original.passthrough["gltf"]["textures"]


def test_matrix_nodes_are_written_as_matrices(round_trips):
    rigged = next(p for p in GLTF_ASSETS if p.stem == "RiggedSimple")
    original, written = round_trips[rigged]
    assert original.nodes.has_matrix.sum() == 3
    document = json.loads(written[".gltf"][0].read_text())
    assert sum("matrix" in node for node in document["nodes"]) == 3
    recomposed = quat.compose(original.nodes.translation, original.nodes.rotation, original.nodes.scale)
    np.testing.assert_allclose(
        recomposed[original.nodes.has_matrix], original.nodes.matrix[original.nodes.has_matrix], atol=1e-6
    )


def check_layout(document):
    """The writer's layout rules: aligned views, targets only on vertex/index data, strides only where needed."""
    views, accessors = document.get("bufferViews", []), document.get("accessors", [])
    assert all(view["byteOffset"] % 4 == 0 for view in views)
    vertex, index = set(), set()
    for mesh in document.get("meshes", []):
        for primitive in mesh["primitives"]:
            vertex |= set(primitive["attributes"].values())
            vertex |= {a for target in primitive.get("targets", []) for a in target.values()}
            index |= {primitive["indices"]} if "indices" in primitive else set()
            assert "min" in accessors[primitive["attributes"]["POSITION"]]
            assert all("min" in accessors[t["POSITION"]] for t in primitive.get("targets", []) if "POSITION" in t)
            for name, a in primitive["attributes"].items():
                if name.startswith("JOINTS_"):
                    assert accessors[a]["componentType"] in (U8, U16)
                if name.startswith("WEIGHTS_"):
                    assert accessors[a]["componentType"] == F32
    for i, accessor in enumerate(accessors):
        assert "byteOffset" not in accessor
        if "bufferView" not in accessor:
            continue
        view = views[accessor["bufferView"]]
        expected_target = ARRAY if i in vertex else ELEMENT if i in index else None
        assert view.get("target") == expected_target, (i, view)
        if i in index:
            assert accessor["componentType"] in (U16, U32)
        element = {F32: 4, U32: 4, U16: 2, I16: 2, U8: 1, I8: 1}[accessor["componentType"]] * {
            "SCALAR": 1,
            "VEC2": 2,
            "VEC3": 3,
            "VEC4": 4,
            "MAT4": 16,
        }[accessor["type"]]
        assert ("byteStride" in view) == (i in vertex and element % 4 != 0), (i, view)
    for accessor in accessors:
        if "sparse" in accessor:
            for part in ("indices", "values"):
                assert "target" not in views[accessor["sparse"][part]["bufferView"]]


def test_written_layout_rules(round_trips):
    for _, written in round_trips.values():
        check_layout(json.loads(written[".gltf"][0].read_text()))


@needs_validator
def test_written_assets_pass_the_validator(round_trips):
    sources = list(round_trips)
    paths = [round_trips[s][1][suffix][0] for s in sources for suffix in (".glb", ".gltf")]
    reports = validate_many(sources + paths)
    baseline = dict(zip(sources, reports[: len(sources)]))
    for path, report in zip(paths, reports[len(sources) :]):
        source = next(s for s in sources if s.stem == path.stem)
        # The Kenney asset references a texture file that is not shipped; that IO_ERROR is the only one allowed.
        assert error_keys(report) <= error_keys(baseline[source]), (path.name, errors(report))
        assert all(code == "IO_ERROR" for code, _ in error_keys(report))


@needs_validator
def test_the_validator_oracle_has_teeth(tmp_path):
    """A wrong POSITION max is an error; bytes that are no glTF make the helper raise."""
    good = next(p for p in GLTF_ASSETS if p.stem == "RiggedSimple")
    asset = read_gltf(good)
    path = tmp_path / "wrong_max.gltf"
    write_gltf(asset, path)
    document = json.loads(path.read_text())
    document["accessors"][0]["max"] = [v + 1.0 for v in document["accessors"][0]["max"]]
    path.write_text(json.dumps(document))
    garbage = tmp_path / "garbage.glb"
    garbage.write_bytes(b"not a gltf")
    assert any(code == "ACCESSOR_MAX_MISMATCH" for code, _ in error_keys(validate(path)))
    with pytest.raises(ValidatorFailed, match="could not detect glTF format"):
        validate(garbage)


# ---------------------------------------------------------------------------------------- hand-made documents


POSITIONS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
NORMALS = np.tile(np.float32([0, 0, 1]), (4, 1))
JOINTS = np.array([[0, 1, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], np.uint8)
WEIGHTS = np.array([[1, 0, 0, 0], [0.5, 0.5, 0, 0], [0.75, 0.25, 0, 0], [1, 0, 0, 0]], np.float32)
INDICES = np.array([0, 1, 2, 0, 2, 3], np.uint16)


class Doc:
    """A small skinned glTF built with pygltflib: root(0) -> hip(1) -> knee(2), mesh node 3 skinned to [1, 2].

    Tests add accessors and a primitive, then save it with the buffer in a GLB, a data URI or an external file.
    """

    def __init__(self):
        self.blob = bytearray()
        self.gltf = pygltflib.GLTF2(
            asset=pygltflib.Asset(version="2.0"),
            scene=0,
            scenes=[pygltflib.Scene(nodes=[0])],
            nodes=[
                pygltflib.Node(name="root", children=[1, 3]),
                pygltflib.Node(name="hip", translation=[0.0, 1.0, 0.0], children=[2]),
                pygltflib.Node(name="knee", translation=[0.0, 0.5, 0.0], rotation=[0.0, 0.0, 0.6, 0.8]),
                pygltflib.Node(name="body", mesh=0, skin=0),
            ],
        )
        ibm = np.tile(np.eye(4, dtype=np.float32), (2, 1, 1))
        ibm[0, 3, 1], ibm[1, 3, 1] = -1.0, -1.5  # column-major: the translation sits in the last row here
        ibm_accessor = self.accessor(ibm.reshape(2, 16), F32, "MAT4")
        self.gltf.skins = [pygltflib.Skin(joints=[1, 2], inverseBindMatrices=ibm_accessor)]
        self.gltf.meshes = [pygltflib.Mesh(primitives=[])]

    def view(self, data: bytes, stride=None, target=None) -> int:
        self.blob += b"\0" * (-len(self.blob) % 4)
        self.gltf.bufferViews.append(
            pygltflib.BufferView(
                buffer=0, byteOffset=len(self.blob), byteLength=len(data), byteStride=stride, target=target
            )
        )
        self.blob += data
        return len(self.gltf.bufferViews) - 1

    def accessor(
        self,
        array,
        component_type,
        kind,
        *,
        normalized=False,
        view=None,
        offset=0,
        count=None,
        target=None,
        sparse=None,
        min_max=False,
    ) -> int:
        if view is None and array is not None:
            view = self.view(np.ascontiguousarray(array).tobytes(), target=target)
        extra = {}
        if min_max:
            flat = np.asarray(array).reshape(len(array), -1)
            extra = {"min": flat.min(axis=0).tolist(), "max": flat.max(axis=0).tolist()}
        self.gltf.accessors.append(
            pygltflib.Accessor(
                bufferView=view,
                byteOffset=offset,
                componentType=component_type,
                normalized=normalized,
                count=len(array) if count is None else count,
                type=kind,
                sparse=sparse,
                **extra,
            )
        )
        return len(self.gltf.accessors) - 1

    def sparse(self, indices: np.ndarray, values: np.ndarray) -> pygltflib.Sparse:
        return pygltflib.Sparse(
            count=len(indices),
            indices=pygltflib.AccessorSparseIndices(
                bufferView=self.view(indices.tobytes()), componentType={1: U8, 2: U16, 4: U32}[indices.itemsize]
            ),
            values=pygltflib.AccessorSparseValues(bufferView=self.view(np.ascontiguousarray(values).tobytes())),
        )

    def primitive(self, *, positions=None, joints=None, weights=None, targets=None, **attributes) -> None:
        """Append a primitive; attributes not given default to plain float/uint8 ones."""
        attrs = {
            "POSITION": positions if positions is not None else self.accessor(POSITIONS, F32, "VEC3", min_max=True),
            "JOINTS_0": joints if joints is not None else self.accessor(JOINTS, U8, "VEC4"),
            "WEIGHTS_0": weights if weights is not None else self.accessor(WEIGHTS, F32, "VEC4"),
            **attributes,
        }
        self.gltf.meshes[0].primitives.append(
            pygltflib.Primitive(
                attributes=pygltflib.Attributes(**attrs),
                indices=self.accessor(INDICES, U16, "SCALAR"),
                targets=targets or [],
            )
        )

    def save(self, path: Path, buffer: str = "glb") -> Path:
        """``buffer``: "glb", "data" (base64 data URI) or an external file name (percent-encoded in the URI)."""
        self.gltf.buffers = [pygltflib.Buffer(byteLength=len(self.blob))]
        if buffer == "glb":
            self.gltf.set_binary_blob(bytes(self.blob))
            self.gltf.save_binary(str(path))
        elif buffer == "data":
            encoded = base64.b64encode(bytes(self.blob)).decode()
            self.gltf.buffers[0].uri = f"data:application/octet-stream;base64,{encoded}"
            self.gltf.save_json(str(path))
        else:
            (path.parent / buffer).write_bytes(bytes(self.blob))
            self.gltf.buffers[0].uri = buffer.replace(" ", "%20")
            self.gltf.save_json(str(path))
        return path


def tiny_png() -> bytes:
    """A valid 1x1 RGB PNG."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    pixels = zlib.compress(b"\0\xff\0\0")  # one row: filter byte, then red
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", pixels) + chunk(b"IEND", b"")


def channel(sampler: int, node: int, path: str) -> pygltflib.AnimationChannel:
    return pygltflib.AnimationChannel(sampler=sampler, target=pygltflib.AnimationChannelTarget(node=node, path=path))


def write_and_reread(asset, tmp_path, name="out.glb", **options):
    target = tmp_path / name
    write_gltf(asset, target, **options)
    return target, read_gltf(target)


@pytest.mark.parametrize("buffer", ["glb", "data", "my data.bin"])
def test_buffer_containers(tmp_path, buffer):
    doc = Doc()
    doc.primitive(NORMAL=doc.accessor(NORMALS, F32, "VEC3"))
    suffix = ".glb" if buffer == "glb" else ".gltf"
    asset = read_gltf(doc.save(tmp_path / f"in{suffix}", buffer))
    primitive = asset.meshes[0].primitives[0]
    np.testing.assert_array_equal(primitive.positions, POSITIONS)
    np.testing.assert_array_equal(primitive.normals, NORMALS)
    np.testing.assert_array_equal(primitive.joints, JOINTS)
    np.testing.assert_array_equal(primitive.indices, INDICES)
    assert asset.nodes.names == ["root", "hip", "knee", "body"]
    np.testing.assert_array_equal(asset.nodes.parents, [-1, 0, 1, 0])
    np.testing.assert_array_equal(asset.skins[0].inverse_bind[1][:3, 3], [0, -1.5, 0])
    assert asset.scene_roots == [0]


def test_byte_stride_interleaved(tmp_path):
    doc = Doc()
    interleaved = np.zeros((4, 7), np.float32)  # position, normal, one float of padding: stride 28
    interleaved[:, :3], interleaved[:, 3:6] = POSITIONS, NORMALS
    view = doc.view(interleaved.tobytes(), stride=28, target=ARRAY)
    position = doc.accessor(POSITIONS, F32, "VEC3", view=view, offset=0, min_max=True)
    normal = doc.accessor(NORMALS, F32, "VEC3", view=view, offset=12)
    joints16 = np.zeros((4, 6), np.uint16)  # uint16 VEC4 joints (8 bytes) in a 12-byte stride
    joints16[:, :4] = JOINTS
    joints = doc.accessor(JOINTS, U16, "VEC4", view=doc.view(joints16.tobytes(), stride=12, target=ARRAY))
    doc.primitive(positions=position, NORMAL=normal, joints=joints)
    primitive = read_gltf(doc.save(tmp_path / "in.glb")).meshes[0].primitives[0]
    np.testing.assert_array_equal(primitive.positions, POSITIONS)
    np.testing.assert_array_equal(primitive.normals, NORMALS)
    np.testing.assert_array_equal(primitive.joints, JOINTS)


def test_normalized_integer_weights(tmp_path):
    doc = Doc()
    w8 = np.array([[255, 0, 0, 0], [128, 127, 0, 0], [191, 64, 0, 0], [255, 0, 0, 0]], np.uint8)
    w16 = np.array([[65535, 0, 0, 0], [32768, 32767, 0, 0], [49151, 16384, 0, 0], [65535, 0, 0, 0]], np.uint16)
    doc.primitive(weights=doc.accessor(w8, U8, "VEC4", normalized=True))
    doc.primitive(weights=doc.accessor(w16, U16, "VEC4", normalized=True))
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    first, second = asset.meshes[0].primitives
    np.testing.assert_array_equal(first.weights, (w8 / 255.0).astype(np.float32))
    np.testing.assert_array_equal(second.weights, (w16 / 65535.0).astype(np.float32))
    assert first.weights.dtype == np.float32
    _, again = write_and_reread(asset, tmp_path)
    assert_same_asset(asset, again)


def test_sparse_accessors_with_and_without_buffer_view(tmp_path):
    doc = Doc()
    moved = POSITIONS.copy()
    moved[[1, 3]] += [0.0, 0.0, 2.0]
    sparse_base = doc.sparse(np.array([1, 3], np.uint8), moved[[1, 3]])
    positions = doc.accessor(POSITIONS, F32, "VEC3", sparse=sparse_base, min_max=False)
    delta = np.zeros((4, 3), np.float32)
    delta[2] = [0.25, 0.5, -0.5]
    target = doc.accessor(None, F32, "VEC3", count=4, sparse=doc.sparse(np.array([2], np.uint16), delta[[2]]))
    zeros = doc.accessor(None, F32, "VEC3", count=4)  # no bufferView, no sparse: all zeros
    doc.primitive(
        positions=positions,
        NORMAL=doc.accessor(NORMALS, F32, "VEC3"),
        targets=[pygltflib.Attributes(POSITION=target, NORMAL=zeros)],
    )
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    primitive = asset.meshes[0].primitives[0]
    np.testing.assert_array_equal(primitive.positions, moved)
    np.testing.assert_array_equal(primitive.targets[0]["POSITION"], delta)
    np.testing.assert_array_equal(primitive.targets[0]["NORMAL"], np.zeros((4, 3)))
    np.testing.assert_array_equal(asset.meshes[0].weights, [0.0])

    path, again = write_and_reread(asset, tmp_path, "out.gltf")
    assert_same_asset(asset, again)
    document = json.loads(path.read_text())
    target = document["meshes"][0]["primitives"][0]["targets"][0]
    zero_target = document["accessors"][target["NORMAL"]]
    assert "bufferView" not in zero_target and "byteOffset" not in zero_target and "sparse" not in zero_target
    # one non-zero row of four: dense (48 bytes) beats sparse once its JSON is counted
    assert "sparse" not in document["accessors"][target["POSITION"]]
    check_layout(document)
    if validator_available():
        assert errors(validate(path)) == []


def test_quantized_mesh(tmp_path):
    """KHR_mesh_quantization: int16 positions scaled by the node, int8 normals, uint16 texcoords, int16 targets."""
    doc = Doc()
    positions_i16 = (POSITIONS * 1000).astype(np.int16)
    normals_i8 = np.tile(np.int8([0, 0, 127]), (4, 1))
    normal_padded = np.zeros((4, 4), np.int8)
    normal_padded[:, :3] = normals_i8
    uv_u16 = np.array([[0, 0], [65535, 0], [65535, 65535], [0, 32768]], np.uint16)
    delta_i16 = np.array([[0, 0, 0], [0, 0, 16384], [0, 0, -32767], [0, 0, -32768]], np.int16)
    delta_padded = np.zeros((4, 4), np.int16)
    delta_padded[:, :3] = delta_i16
    doc.primitive(
        positions=doc.accessor(
            positions_i16,
            I16,
            "VEC3",
            min_max=True,
            view=doc.view(np.pad(positions_i16, ((0, 0), (0, 1))).tobytes(), stride=8),
        ),
        NORMAL=doc.accessor(normals_i8, I8, "VEC3", normalized=True, view=doc.view(normal_padded.tobytes(), stride=4)),
        TEXCOORD_0=doc.accessor(uv_u16, U16, "VEC2", normalized=True),
        targets=[
            pygltflib.Attributes(
                POSITION=doc.accessor(
                    delta_i16,
                    I16,
                    "VEC3",
                    normalized=True,
                    min_max=True,
                    view=doc.view(delta_padded.tobytes(), stride=8),
                )
            )
        ],
    )
    doc.gltf.nodes[3].scale = [0.001, 0.001, 0.001]
    doc.gltf.extensionsUsed = doc.gltf.extensionsRequired = ["KHR_mesh_quantization"]
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    primitive = asset.meshes[0].primitives[0]
    np.testing.assert_array_equal(primitive.positions, positions_i16.astype(np.float32))
    np.testing.assert_array_equal(primitive.normals, NORMALS)
    np.testing.assert_array_equal(primitive.texcoords[0], (uv_u16 / 65535.0).astype(np.float32))
    expected_delta = np.maximum(delta_i16 / 32767.0, -1.0).astype(np.float32)
    np.testing.assert_array_equal(primitive.targets[0]["POSITION"], expected_delta)
    np.testing.assert_array_equal(asset.nodes.scale[3], [0.001] * 3)

    path, again = write_and_reread(asset, tmp_path, "floats.gltf")
    assert_same_asset(asset, again)
    document = json.loads(path.read_text())
    assert "extensionsRequired" not in document and "extensionsUsed" not in document
    assert {a["componentType"] for a in document["accessors"]} <= {F32, U8, U16}
    if validator_available():
        assert errors(validate(path)) == []


def test_quantize_targets_option(tmp_path):
    doc = Doc()
    rng = np.random.default_rng(3)
    big, small = rng.uniform(-3, 3, (4, 3)).astype(np.float32), rng.uniform(-0.9, 0.9, (4, 3)).astype(np.float32)
    doc.primitive(
        NORMAL=doc.accessor(NORMALS, F32, "VEC3"),
        targets=[
            pygltflib.Attributes(
                POSITION=doc.accessor(big, F32, "VEC3", min_max=True), NORMAL=doc.accessor(small, F32, "VEC3")
            )
        ],
    )
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    path, again = write_and_reread(asset, tmp_path, "quantized.glb", quantize_targets=True)
    assert_same_asset(asset, again, quantized=True)
    target = again.meshes[0].primitives[0].targets[0]
    np.testing.assert_array_equal(target["POSITION"], big)  # outside [-1, 1]: kept as float
    assert not np.array_equal(target["NORMAL"], small)  # quantized, within 1/32767 (checked above)
    write_gltf(asset, tmp_path / "q.gltf", quantize_targets=True)
    document = json.loads((tmp_path / "q.gltf").read_text())
    assert document["extensionsUsed"] == document["extensionsRequired"] == ["KHR_mesh_quantization"]
    normal_accessor = document["accessors"][document["meshes"][0]["primitives"][0]["targets"][0]["NORMAL"]]
    assert (normal_accessor["componentType"], normal_accessor["normalized"]) == (I16, True)
    assert document["bufferViews"][normal_accessor["bufferView"]]["byteStride"] == 8  # 6-byte elements, padded
    check_layout(document)
    if validator_available():
        assert [errors(r) for r in validate_many([path, tmp_path / "q.gltf"])] == [[], []]


def test_two_joint_sets_and_custom_attribute(tmp_path):
    doc = Doc()
    doc.gltf.nodes += [pygltflib.Node(name=f"finger{i}") for i in range(4)]
    doc.gltf.nodes[2].children = [4, 5, 6, 7]
    doc.gltf.skins[0].joints = [1, 2, 4, 5, 6, 7]  # 6 joints: indices up to 5
    doc.gltf.skins[0].inverseBindMatrices = doc.accessor(
        np.tile(np.eye(4, dtype=np.float32).reshape(1, 16), (6, 1)), F32, "MAT4"
    )
    joints1 = np.array([[2, 3, 4, 5]] * 4, np.uint16)
    weights1 = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]], np.float32)
    radius = np.float32([0.1, 0.2, 0.3, 0.4])
    doc.primitive(
        JOINTS_1=doc.accessor(joints1, U16, "VEC4"),
        WEIGHTS_1=doc.accessor(weights1, F32, "VEC4"),
        _DQ_RADIUS=doc.accessor(radius, F32, "SCALAR"),
    )
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    primitive = asset.meshes[0].primitives[0]
    assert primitive.joints.shape == primitive.weights.shape == (4, 8)
    np.testing.assert_array_equal(primitive.joints, np.hstack([JOINTS, joints1]))
    np.testing.assert_array_equal(primitive.attributes["_DQ_RADIUS"], radius)
    path, again = write_and_reread(asset, tmp_path, "two.gltf")
    assert_same_asset(asset, again)
    attributes = json.loads(path.read_text())["meshes"][0]["primitives"][0]["attributes"]
    assert {"JOINTS_0", "JOINTS_1", "WEIGHTS_0", "WEIGHTS_1", "_DQ_RADIUS"} <= set(attributes)

    # Six influence columns are padded to two sets of four.
    primitive.joints, primitive.weights = primitive.joints[:, :6], primitive.weights[:, :6]
    _, padded = write_and_reread(asset, tmp_path, "six.glb")
    np.testing.assert_array_equal(padded.meshes[0].primitives[0].joints[:, :6], primitive.joints)
    np.testing.assert_array_equal(padded.meshes[0].primitives[0].weights[:, 6:], 0)
    if validator_available():
        assert errors(validate(path)) == []


def test_cubicspline_and_morph_weights_animation(tmp_path):
    doc = Doc()
    deltas = [np.full((4, 3), 0.1 * (t + 1), np.float32) for t in range(2)]
    doc.primitive(targets=[pygltflib.Attributes(POSITION=doc.accessor(d, F32, "VEC3", min_max=True)) for d in deltas])
    doc.gltf.meshes[0].weights = [0.25, 0.5]
    doc.gltf.meshes[0].extras = {"targetNames": ["smile", "frown"], "author": "test"}
    times = np.float32([0.0, 0.5, 1.0])
    translation = np.arange(27, dtype=np.float32).reshape(9, 3)  # (T * 3, 3): in-tangent, value, out-tangent
    weights = np.arange(18, dtype=np.float32) / 18  # (T * 3 * targets,)
    rotation = np.int16([[0, 0, 0, 32767], [0, 0, 23170, 23170], [0, 0, -32768, 0]])
    inputs = doc.accessor(times, F32, "SCALAR", min_max=True)
    outputs = [
        doc.accessor(translation, F32, "VEC3"),
        doc.accessor(weights, F32, "SCALAR"),
        doc.accessor(rotation, I16, "VEC4", normalized=True),
    ]
    doc.gltf.animations = [
        pygltflib.Animation(
            name="wave",
            samplers=[
                pygltflib.AnimationSampler(input=inputs, output=outputs[0], interpolation="CUBICSPLINE"),
                pygltflib.AnimationSampler(input=inputs, output=outputs[1], interpolation="CUBICSPLINE"),
                pygltflib.AnimationSampler(input=inputs, output=outputs[2], interpolation="STEP"),
            ],
            channels=[channel(0, 1, "translation"), channel(1, 3, "weights"), channel(2, 2, "rotation")],
        )
    ]
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    mesh = asset.meshes[0]
    assert mesh.target_names == ["smile", "frown"] and mesh.extras == {"extras": {"author": "test"}}
    np.testing.assert_array_equal(mesh.weights, [0.25, 0.5])
    move, morph, turn = asset.animations[0].channels
    assert move.values.shape == (3, 3, 3) and morph.values.shape == (3, 3, 2) and turn.values.shape == (3, 4)
    np.testing.assert_array_equal(move.key_values, translation.reshape(3, 3, 3)[:, 1])
    np.testing.assert_array_equal(morph.values, weights.reshape(3, 3, 2))
    np.testing.assert_array_equal(turn.values[2], [0, 0, -1, 0])  # -32768 clamps to -1
    np.testing.assert_allclose(turn.values[1], [0, 0, 23170 / 32767, 23170 / 32767])
    np.testing.assert_array_equal(move.times, times)

    path, again = write_and_reread(asset, tmp_path, "anim.gltf")
    assert_same_asset(asset, again)
    assert json.loads(path.read_text())["meshes"][0]["extras"] == {"author": "test", "targetNames": ["smile", "frown"]}
    if validator_available():
        assert errors(validate(path)) == []


def test_matrix_node_with_shear(tmp_path):
    doc = Doc()
    doc.primitive()
    sheared = np.eye(4)
    sheared[:3, :3] = [[1.0, 0.5, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]
    sheared[:3, 3] = [3.0, 2.0, 1.0]
    rigid = quat.compose([1.0, 2.0, 3.0], quat.normalize([0.1, 0.2, 0.3, 0.9]), [2.0, 2.0, 2.0])
    doc.gltf.nodes[0].matrix = sheared.T.reshape(-1).tolist()
    doc.gltf.nodes[1].translation = None
    doc.gltf.nodes[1].matrix = rigid.T.reshape(-1).tolist()
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    np.testing.assert_array_equal(asset.nodes.has_matrix, [True, True, False, False])
    np.testing.assert_array_equal(asset.nodes.matrix[0], sheared)
    np.testing.assert_allclose(
        quat.compose(asset.nodes.translation[1], asset.nodes.rotation[1], asset.nodes.scale[1]), rigid, atol=1e-12
    )
    np.testing.assert_array_equal(asset.nodes.translation[0], [3.0, 2.0, 1.0])
    path, again = write_and_reread(asset, tmp_path, "matrix.gltf")
    assert_same_asset(asset, again)
    nodes = json.loads(path.read_text())["nodes"]
    assert nodes[0]["matrix"] == sheared.T.reshape(-1).tolist()
    assert "translation" not in nodes[0] and "matrix" not in nodes[2]

    asset.nodes.translation[0] = [9.0, 9.0, 9.0]  # an edited TRS wins over the stale matrix
    path, edited = write_and_reread(asset, tmp_path, "edited.gltf")
    assert json.loads(path.read_text())["nodes"][0]["translation"] == [9.0, 9.0, 9.0]
    assert not edited.nodes.has_matrix[0]


def test_passthrough_of_materials_cameras_and_extras(tmp_path):
    doc = Doc()
    doc.primitive(TEXCOORD_0=doc.accessor(POSITIONS[:, :2].copy(), F32, "VEC2"))
    png = tiny_png()
    doc.gltf.images = [pygltflib.Image(bufferView=doc.view(png), mimeType="image/png", name="tex")]
    doc.gltf.textures = [pygltflib.Texture(source=0)]
    doc.gltf.materials = [
        pygltflib.Material(
            name="skin",
            pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(baseColorTexture=pygltflib.TextureInfo(index=0)),
        )
    ]
    doc.gltf.meshes[0].primitives[0].material = 0
    doc.gltf.meshes[0].primitives[0].extras = {"layer": 2}
    doc.gltf.cameras = [pygltflib.Camera(type="perspective", perspective=pygltflib.Perspective(yfov=0.8, znear=0.1))]
    doc.gltf.nodes[0].camera = 0
    doc.gltf.nodes[0].extras = {"id": "root-7"}
    doc.gltf.skins[0].extras = {"rig": "biped"}
    doc.gltf.extras = {"project": "dq"}
    asset = read_gltf(doc.save(tmp_path / "in.glb"))
    assert asset.nodes.extras[0] == {"camera": 0, "extras": {"id": "root-7"}}
    primitive = asset.meshes[0].primitives[0]
    assert primitive.extras == {"extras": {"layer": 2}} and primitive.material == 0
    assert asset.skins[0].extras == {"extras": {"rig": "biped"}}
    assert asset.passthrough["gltf_image_bytes"] == {0: png}
    for name in ("out.glb", "out.gltf"):
        path, again = write_and_reread(asset, tmp_path, name)
        assert_same_asset(asset, again)
        assert_same_passthrough(asset, again)
        if validator_available():
            assert errors(validate(path)) == []


def test_read_accessor_every_component_type_and_matrix_padding():
    values = {
        I8: np.int8([[-128, 127]]),
        U8: np.uint8([[0, 255]]),
        I16: np.int16([[-32768, 32767]]),
        U16: np.uint16([[0, 65535]]),
        U32: np.uint32([[0, 4294967295]]),
        F32: np.float32([[-1.5, 2.25]]),
    }
    blob = bytearray()
    doc = {"accessors": [], "bufferViews": [], "buffers": []}
    for component_type, array in values.items():
        doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes})
        doc["accessors"].append(
            {"bufferView": len(doc["bufferViews"]) - 1, "componentType": component_type, "count": 1, "type": "VEC2"}
        )
        blob += array.tobytes() + b"\0" * (-array.nbytes % 4)
    # MAT3 of int16 (columns padded from 6 to 8 bytes), read normalized; MAT2 of uint8 (columns padded to 4 bytes).
    mat3 = np.arange(1, 10, dtype=np.int16).reshape(3, 3)  # rows = columns as stored
    mat2 = np.uint8([[10, 20], [30, 40]])
    for array, component_type, kind in ((mat3, I16, "MAT3"), (mat2, U8, "MAT2")):
        padded = np.zeros((array.shape[0], 4), array.dtype)  # both pad each column to 4 components
        padded[:, : array.shape[1]] = array
        doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": padded.nbytes})
        doc["accessors"].append(
            {
                "bufferView": len(doc["bufferViews"]) - 1,
                "componentType": component_type,
                "count": 1,
                "type": kind,
                "normalized": kind == "MAT3",
            }
        )
        blob += padded.tobytes()
    buffers = [bytes(blob)]
    for index, array in enumerate(values.values()):
        decoded = read_accessor(doc, buffers, index, None)
        assert decoded.dtype == array.dtype and decoded.shape == (1, 2)
        np.testing.assert_array_equal(decoded, array)
    np.testing.assert_array_equal(read_accessor(doc, buffers, 6, None), (mat3.reshape(1, 9) / 32767).astype(np.float32))
    np.testing.assert_array_equal(read_accessor(doc, buffers, 7, None), mat2.reshape(1, 4))


def test_encode_sparse_if_smaller():
    mostly_zero = np.zeros((100, 3), np.float32)
    mostly_zero[[5, 50]] = 1.0
    encoding = encode_sparse_if_smaller(mostly_zero)
    np.testing.assert_array_equal(encoding.indices, [5, 50])
    assert encoding.indices.dtype == np.uint8 and encoding.count == 100
    np.testing.assert_array_equal(encoding.values, mostly_zero[[5, 50]])
    assert encode_sparse_if_smaller(np.ones((100, 3), np.float32)) is None
    assert len(encode_sparse_if_smaller(np.zeros((10, 3), np.float32)).indices) == 0
    assert encode_sparse_if_smaller(np.zeros((70000, 1), np.float32)).indices.dtype == np.uint32


# --------------------------------------------------------------------------------------------------- refusals


def test_missing_buffer_file(tmp_path):
    doc = Doc()
    doc.primitive()
    path = doc.save(tmp_path / "in.gltf", "data.bin")
    (tmp_path / "data.bin").unlink()
    with pytest.raises(InputError, match=r"buffer 0 uri 'data.bin': file 'data.bin' not found") as error:
        read_gltf(path)
    assert error.value.path == str(path)


def test_truncated_buffer_and_glb(tmp_path):
    doc = Doc()
    doc.primitive()
    path = doc.save(tmp_path / "in.gltf", "data.bin")
    (tmp_path / "data.bin").write_bytes(bytes(doc.blob[:-10]))
    with pytest.raises(InputError, match=r"buffer 0 .*truncated"):
        read_gltf(path)
    glb = doc.save(tmp_path / "in.glb")
    glb.write_bytes(glb.read_bytes()[:-100])
    with pytest.raises(InputError, match="truncated GLB"):
        read_gltf(glb)


def test_accessor_out_of_range(tmp_path):
    doc = Doc()
    doc.primitive()
    doc.gltf.accessors[1].count = 40  # POSITION claims 40 vertices in a 48-byte bufferView
    with pytest.raises(InputError, match=r"accessor 1: needs bytes 0\.\.480 .* 48 bytes"):
        read_gltf(doc.save(tmp_path / "in.glb"))


def test_joint_index_beyond_skin(tmp_path):
    doc = Doc()
    doc.primitive(joints=doc.accessor(JOINTS + np.uint8(1), U8, "VEC4"))
    with pytest.raises(InputError, match=r"mesh 0 primitive 0: JOINTS_0 accessor 1 holds joint index 2 .* 2 joints"):
        read_gltf(doc.save(tmp_path / "in.glb"))


def test_required_extensions(tmp_path):
    doc = Doc()
    doc.primitive()
    doc.gltf.meshes[0].primitives[0].extensions = {"KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {}}}
    doc.gltf.extensionsUsed = doc.gltf.extensionsRequired = ["KHR_draco_mesh_compression"]
    with pytest.raises(InputError, match="mesh 0 primitive 0: the Draco data cannot be decoded"):
        read_gltf(doc.save(tmp_path / "draco.glb"))  # decoded now (tests/test_compressed_gltf.py): not Draco data
    doc.gltf.meshes[0].primitives[0].extensions = {}
    doc.gltf.extensionsUsed = doc.gltf.extensionsRequired = ["EXT_unheard_of"]
    with pytest.raises(InputError, match="requires extension EXT_unheard_of"):
        read_gltf(doc.save(tmp_path / "other.glb"))


def test_optional_draco_falls_back_to_plain_data(tmp_path):
    doc = Doc()
    doc.primitive()
    doc.gltf.meshes[0].primitives[0].extensions = {"KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {}}}
    doc.gltf.extensionsUsed = ["KHR_draco_mesh_compression"]
    asset = read_gltf(doc.save(tmp_path / "fallback.glb"))
    np.testing.assert_array_equal(asset.meshes[0].primitives[0].positions, POSITIONS)
    path = tmp_path / "plain.gltf"
    write_gltf(asset, path)
    text = path.read_text()
    assert "draco" not in text


def test_invalid_json(tmp_path):
    path = tmp_path / "broken.gltf"
    path.write_text('{"asset": {"version": "2.0"}, "nodes": [')
    with pytest.raises(InputError, match="invalid JSON"):
        read_gltf(path)
    glb = tmp_path / "broken.glb"
    payload = b'{"asset": '
    glb.write_bytes(
        struct.pack("<4sII", b"glTF", 2, 20 + len(payload)) + struct.pack("<I4s", len(payload), b"JSON") + payload
    )
    with pytest.raises(InputError, match="invalid JSON"):
        read_gltf(glb)
