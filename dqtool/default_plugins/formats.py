"""Built-in readers and writers: glTF (.gltf, .glb) and USD (.usda, .usdc, .usd, .usdz).

The format modules are imported when a file is read or written, so a glTF command never pays for usd-core.
"""

from __future__ import annotations

from dqtool import hookimpl


def _read_gltf(path):
    from dqtool.io.gltf import read_gltf

    return read_gltf(path)


def _write_gltf(asset, path, **options):
    from dqtool.animation import starting_at_zero
    from dqtool.io.gltf import write_gltf

    return write_gltf(starting_at_zero(asset), path, **options)  # a USD clip may start before 0 s, glTF's may not


def _read_usd(path):
    from dqtool.io.usd import read_usd

    return read_usd(path)


def _write_usd(asset, path, **options):
    from dqtool.io.usd import write_usd

    return write_usd(asset, path, **options)


@hookimpl
def register_readers(register):
    register((".gltf", ".glb"), _read_gltf, name="gltf")
    register((".usda", ".usdc", ".usd", ".usdz"), _read_usd, name="usd")


@hookimpl
def register_writers(register):
    register((".gltf", ".glb"), _write_gltf, name="gltf")
    register((".usda", ".usdc", ".usd", ".usdz"), _write_usd, name="usd")
