"""Valid files to mutate: the project's procedural fixtures, written by dqtool's own writers, the compressed ones
gltfpack and glTF-Transform wrote of them (``tests/data/compressed``), and the small shared assets (copied into a
scratch folder when a case is made, never into the repository).

:func:`make_seeds` writes every seed once into ``folder`` and returns ``target name -> list of seed folders``; each
seed folder holds one main file (``main.*``) and whatever it references (``main.bin``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from .guard import REPO

SHARED = REPO.parent / "shared" / "assets"
SHARED_GLB = ("RiggedSimple/RiggedSimple.glb", "RiggedFigure/RiggedFigure.glb")
SHARED_GLTF = ("SimpleSkin/SimpleSkin.gltf",)
COMPRESSED = REPO / "tests" / "data" / "compressed"
COMPRESSED_GLB = ("simple_arm.packc.glb", "simple_arm.optimize.glb", "simple_arm.draco.glb")
"""meshopt (every mode, the QUATERNION and EXPONENTIAL filters) and Draco data for the mutators to break."""
SHARED_USDA = (
    "usd__usdSkel__doxygen__skinnedArm.usda",
    "usdImaging__usdImagingGL__testenv__testUsdImagingGLUsdSkel__arm.usda",
    "usd__usdSkel__testenv__testUsdSkelSkinningQuery__jointInfluences.usda",
)


def fixture_assets() -> dict:
    """Small procedural rigs: name -> dqtool.model.Asset (small so that a trial stays well under a second)."""
    from fixtures.rigs import bent_cylinder, random_rig, simple_arm

    return {
        "arm": simple_arm(),
        "random": random_rig(seed=3, joints=5, vertices=60, frames=3),
        "cylinder": bent_cylinder(rings=4, segments=6, frames=3),
    }


def _seed(folder: Path, name: str) -> Path:
    seed = folder / name
    seed.mkdir(parents=True, exist_ok=True)
    return seed


def make_seeds(folder: Path) -> dict[str, list[Path]]:
    """Write every target's seeds under ``folder`` (see the module docstring)."""
    from dqtool.io.files import save

    folder.mkdir(parents=True, exist_ok=True)
    seeds: dict[str, list[Path]] = {t: [] for t in ("gltf", "glb", "usda", "usdc", "measurements", "profile")}
    for name, asset in fixture_assets().items():
        for target, suffix in (("gltf", ".gltf"), ("glb", ".glb"), ("usda", ".usda"), ("usdc", ".usdc")):
            seed = _seed(folder, f"{target}-{name}")
            save(asset, seed / f"main{suffix}")
            seeds[target].append(seed)
    for target, names, base in (
        ("glb", SHARED_GLB, SHARED / "gltf"),
        ("gltf", SHARED_GLTF, SHARED / "gltf"),
        ("glb", COMPRESSED_GLB, COMPRESSED),
        ("usda", SHARED_USDA, SHARED / "usd"),
    ):
        for relative in names:
            source = base / relative
            if source.is_file():
                seed = _seed(folder, f"{target}-{Path(relative).stem}")
                shutil.copyfile(source, seed / f"main{source.suffix}")
                seeds[target].append(seed)
    template = _individualize_seeds(folder)
    seeds["measurements"].append(template)
    seeds["profile"].append(template)
    return seeds


def _individualize_seeds(folder: Path) -> Path:
    """``template.glb`` (dqtool's arm template), its measurements ``main.yaml`` and the arm profile
    ``profile.yaml``: the inputs of ``dqtool individualize`` and ``dqtool measure --profile``."""
    import subprocess
    import sys

    seed = _seed(folder, "individualize-arm")
    for argv in (["template", "arm", "-o", "template.glb"], ["measure", "template.glb", "-o", "main.yaml"]):
        subprocess.run([sys.executable, "-m", "dqtool", *argv], cwd=seed, check=True, capture_output=True)
    shutil.copyfile(REPO / "dqtool" / "individualize" / "profiles" / "arm.yaml", seed / "profile.yaml")
    return seed
