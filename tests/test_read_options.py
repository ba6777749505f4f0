"""Reading and writing take their policy as values (``dqtool.io.options``), not module globals: no module under
dqtool/io holds mutable state, two reads in one process can have two policies, and warnings travel in a
:class:`~dqtool.io.options.Diagnostics` collector rather than in the asset."""

from __future__ import annotations

import dataclasses
import importlib
import json
import pickle
import pkgutil
import re
import shutil
import types
from pathlib import Path

import numpy as np
import pytest

import dqtool.io
from dqtool.errors import InputError
from dqtool.io import files
from dqtool.io.options import STRICT, Diagnostics, ReadOptions

IMMUTABLE_VALUES = (
    int,
    float,
    complex,
    str,
    bytes,
    bool,
    type(None),
    tuple,
    frozenset,
    range,
    re.Pattern,
    types.GenericAlias,
)
NAMESPACES = (types.ModuleType, type, types.FunctionType, types.BuiltinFunctionType, types.MappingProxyType)


def is_frozen_dataclass(value) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type) and value.__dataclass_params__.frozen


def is_cached_function(value) -> bool:
    """A ``functools.cache`` wrapper: a function (its cache memoises a pure function, it is no setting)."""
    return callable(value) and isinstance(getattr(value, "__wrapped__", None), types.FunctionType)


def mutable_globals(module: types.ModuleType) -> list[str]:
    """Module-level names holding mutable state: anything but an immutable value (numbers, strings, tuples,
    frozensets, compiled patterns), a module, class or function, a read-only mapping or a frozen dataclass
    instance; a tuple or frozenset must hold only such values too."""

    def mutable(value) -> bool:
        if isinstance(value, tuple | frozenset):
            return any(mutable(item) for item in value)
        if isinstance(value, types.MappingProxyType):
            return any(mutable(item) for item in value.values())
        if isinstance(value, np.dtype):
            return False  # numpy dtypes are immutable descriptors
        return not (
            isinstance(value, IMMUTABLE_VALUES + NAMESPACES) or is_frozen_dataclass(value) or is_cached_function(value)
        )

    return [
        f"{module.__name__}.{name} ({type(value).__name__})"
        for name, value in vars(module).items()
        if not name.startswith("__") and name != "annotations" and mutable(value)
    ]


def io_modules() -> list[types.ModuleType]:
    names = [info.name for info in pkgutil.walk_packages(dqtool.io.__path__, "dqtool.io.")]
    return [dqtool.io] + [importlib.import_module(name) for name in names]


def test_no_module_under_dqtool_io_holds_mutable_state():
    modules = io_modules()
    assert {"dqtool.io.options", "dqtool.io.gltf.reader", "dqtool.io.usd.reader"} <= {m.__name__ for m in modules}
    found = [entry for module in modules for entry in mutable_globals(module)]
    assert found == []


def test_the_module_walk_would_see_a_mutable_global():
    module = types.ModuleType("probe")
    module.SETTINGS = {"allow": False}
    module.NAMES = ("a", ["b"])
    module.KINDS = frozenset({"a"})
    module.LIMIT = ReadOptions()
    assert mutable_globals(module) == ["probe.SETTINGS (dict)", "probe.NAMES (tuple)"]


# ------------------------------------------------------------------------------------------ two policies at once


@pytest.fixture
def outside_buffer(tmp_path) -> Path:
    """``asset/rig.gltf`` whose buffer is ``../outside/rig.bin``."""
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    (tmp_path / "asset").mkdir()
    (tmp_path / "outside").mkdir()
    gltf = tmp_path / "asset" / "rig.gltf"
    write_gltf(bent_cylinder(rings=4, segments=6, frames=3), gltf)
    shutil.move(tmp_path / "asset" / "rig.bin", tmp_path / "outside" / "rig.bin")
    doc = json.loads(gltf.read_text())
    doc["buffers"][0]["uri"] = "../outside/rig.bin"
    gltf.write_text(json.dumps(doc))
    return gltf


def test_two_reads_in_one_process_follow_their_own_paths_policy(outside_buffer):
    from dqtool.io.gltf import read_gltf

    allowed = files.load(outside_buffer, ReadOptions(allow_external_paths=True))
    with pytest.raises(InputError, match="resolves outside the asset's folder"):
        files.load(outside_buffer, STRICT)
    again = read_gltf(outside_buffer, ReadOptions(allow_external_paths=True))  # the refusal changed nothing
    assert len(allowed.meshes[0].primitives[0].positions) == len(again.meshes[0].primitives[0].positions) > 0
    with pytest.raises(InputError, match="resolves outside"):
        read_gltf(outside_buffer)  # the public call keeps its default: the asset's folder only


def test_two_reads_in_one_process_follow_their_own_memory_ceiling(outside_buffer):
    size = outside_buffer.stat().st_size
    with pytest.raises(InputError, match="above the ceiling of 1 KiB"):
        files.load(outside_buffer, ReadOptions(allow_external_paths=True, max_memory=1024))
    asset = files.load(outside_buffer, ReadOptions(allow_external_paths=True, max_memory=size * 1000))
    assert asset.skins


def test_the_default_ceiling_is_half_the_physical_memory():
    import os

    assert ReadOptions().memory_ceiling == os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    assert ReadOptions(max_memory=5000).memory_ceiling == 5000


def test_read_options_are_a_picklable_value_for_batch_workers():
    options = ReadOptions(allow_external_paths=True, max_memory=1 << 20, lenient=True)
    assert pickle.loads(pickle.dumps(options)) == options
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.max_memory = 1  # type: ignore[misc]


# ----------------------------------------------------------------------------------------- warnings, collected


def test_reader_warnings_reach_the_collector_and_the_asset_keeps_an_immutable_record(tmp_path):
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    gltf = tmp_path / "rig.gltf"
    write_gltf(bent_cylinder(rings=4, segments=6, frames=3), gltf)
    doc = json.loads(gltf.read_text())
    doc["nodes"][0]["rotation"] = [0.0, 0.0, 0.0, 2.0]
    gltf.write_text(json.dumps(doc))
    diagnostics = Diagnostics()
    asset = files.load(gltf, diagnostics=diagnostics)
    assert len(diagnostics.warnings) == 1 and "normalised" in diagnostics.warnings[0]
    assert asset.passthrough["warnings"] == tuple(diagnostics.warnings)


def test_a_plugin_reader_taking_only_a_path_still_works(tmp_path):
    from conftest import registered_plugin

    from dqtool import hookimpl
    from fixtures.rigs import bent_cylinder

    class OnlyPath:
        @staticmethod
        @hookimpl
        def register_readers(register):
            def read(path):
                asset = bent_cylinder(rings=4, segments=6, frames=3)
                asset.passthrough["warnings"] = ["said by the plugin"]
                return asset

            register((".onlypath",), read, name="onlypath")

    source = tmp_path / "rig.onlypath"
    source.write_text("anything")
    with registered_plugin(OnlyPath, "only-path"):
        diagnostics = Diagnostics()
        asset = files.load(source, ReadOptions(allow_external_paths=True), diagnostics)
    assert asset.skins and diagnostics.warnings == ["said by the plugin"]


def test_starting_at_zero_leaves_its_input_as_it_is():
    from dqtool.animation import starting_at_zero
    from fixtures.rigs import bent_cylinder

    asset = bent_cylinder(rings=4, segments=6, frames=3)
    channels = [dataclasses.replace(c, times=c.times - 1.0) for c in asset.animations[0].channels]
    asset = dataclasses.replace(asset, animations=[dataclasses.replace(asset.animations[0], channels=channels)])
    before = dict(asset.passthrough)
    said: list[str] = []
    shifted = starting_at_zero(asset, said.append)
    assert asset.passthrough == before and asset.animations[0].start == pytest.approx(-1.0)
    assert shifted.animations[0].start == pytest.approx(0.0)
    assert len(said) == 1 and "shifted by 1 s" in said[0]
