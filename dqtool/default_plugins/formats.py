"""Built-in readers and writers: glTF (.gltf, .glb) and USD (.usda, .usdc, .usd, .usdz).

The format modules are imported when a file is read or written, so a glTF command never pays for usd-core.  The
readers take the read options and the diagnostics collector ``dqtool.io.files.load`` offers; the writers take
``diagnostics`` (and the USD writer ``read_options``, for the USD source it starts from) from
``dqtool.io.files.save``.
"""

from __future__ import annotations

from dqtool import hookimpl


def _read_gltf(path, options=None, diagnostics=None):
    from dqtool.io.gltf import read_gltf
    from dqtool.io.options import STRICT

    return read_gltf(path, options or STRICT, diagnostics)


def _write_gltf(asset, path, diagnostics=None, read_options=None, **options):
    from dqtool.animation import starting_at_zero
    from dqtool.io.gltf import write_gltf

    warn = diagnostics.warn if diagnostics is not None else None
    # a USD clip may start before 0 s, glTF's may not
    return write_gltf(starting_at_zero(asset, warn), path, diagnostics=diagnostics, **options)


def _read_usd(path, options=None, diagnostics=None):
    from dqtool.io.options import STRICT
    from dqtool.io.usd import read_usd

    return read_usd(path, options or STRICT, diagnostics)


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
