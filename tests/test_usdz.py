"""USDZ out of convert and bake: usd-core opens the package, UsdSkel bakes it as it bakes the .usdc conversion, its
validators (the usdz package rules among them) find no error, the textures travel inside, the bytes do not depend
on where or when the package was written.

Oracles: ``UsdSkel.BakeSkinning`` on both conversions, ``pxr.UsdValidation`` with every validator usd-core has
(``usdUtilsValidators:UsdzPackageValidator``, ``RootPackageValidator``, ``PackageEncapsulationValidator``,
``FileExtensionValidator``, the UsdShade ones), Python's zipfile for the package layout.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from conftest import SHARED_ASSETS
from pxr import Ar, Gf, Usd, UsdGeom, UsdShade, UsdSkel, UsdValidation

from dqtool.io.files import load
from dqtool.io.options import Diagnostics

CESIUM = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"
KENNEY = SHARED_ASSETS / "gltf" / "KenneyMiniCharacterFemaleA" / "character-female-a.glb"


def validation_errors(path) -> list[str]:
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    found = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(path)))
    return [e.GetMessage() for e in found if e.GetType() == UsdValidation.ValidationErrorType.Error]


def usdskel_baked_points(path) -> dict[str, np.ndarray]:
    """``{mesh path: (T, N, 3)}`` the points UsdSkel bakes for every skinned mesh, at every integer time code."""
    stage = Usd.Stage.Open(str(path))
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    assert UsdSkel.BakeSkinning(stage.Traverse(), Gf.Interval(start, end))
    out = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            attr = UsdGeom.Mesh(prim).GetPointsAttr()
            codes = np.arange(start, end + 1)
            out[str(prim.GetPath())] = np.array([np.array(attr.Get(c), np.float64) for c in codes])
    return out


@pytest.mark.parametrize("source", [CESIUM, KENNEY], ids=["CesiumMan", "KenneyFemaleA"])
def test_a_converted_package_bakes_as_the_crate_conversion(source, tmp_path, run_cli):
    package, crate = tmp_path / "rig.usdz", tmp_path / "rig.usdc"
    for output in (package, crate):
        code, _, err = run_cli("convert", source, output)
        assert code == 0, err
    assert zipfile.ZipFile(package).namelist()[0] == "rig.usdc"  # the root layer first, as the format requires
    want, got = usdskel_baked_points(crate), usdskel_baked_points(package)
    assert sorted(got) == sorted(want) and want
    for path in want:
        assert np.abs(got[path] - want[path]).max() == 0.0
    assert validation_errors(package) == []
    again = load(package)  # and dqtool reads its own package back
    assert len(again.skins) == len(load(source).skins)


def test_the_textures_travel_inside_the_package(tmp_path, run_cli):
    package = tmp_path / "cesium.usdz"
    code, _, err = run_cli("convert", CESIUM, package)
    assert code == 0, err
    stage = Usd.Stage.Open(str(package))
    (mesh,) = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    material, _ = UsdShade.MaterialBindingAPI(mesh).ComputeBoundMaterial()
    surface = material.ComputeSurfaceSource()[0]
    texture = surface.GetInput("diffuseColor").GetConnectedSources()[0][0].source
    file = texture.GetPrim().GetAttribute("inputs:file").Get()
    assert file.resolvedPath == f"{package}[textures/image0.png]"
    asset = load(CESIUM)
    inside = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(file.resolvedPath))
    assert bytes(inside.GetBuffer()) == asset.passthrough["gltf_image_bytes"][0]
    reader = UsdShade.Shader(texture.GetPrim()).GetInput("st").GetConnectedSources()[0][0].source
    assert reader.GetPrim().GetAttribute("inputs:varname").Get() == "st"
    assert UsdGeom.PrimvarsAPI(mesh).HasPrimvar("st")


def test_a_texture_that_is_not_there_is_said_and_the_package_is_valid(tmp_path, run_cli):
    package = tmp_path / "kenney.usdz"
    code, _, err = run_cli("convert", KENNEY, package)  # its Textures/colormap.png is not shipped beside it
    assert code == 0
    assert "image 0: its file is not there" in err
    assert zipfile.ZipFile(package).namelist() == ["kenney.usdc"]
    assert validation_errors(package) == []


@pytest.mark.parametrize("source", [CESIUM, KENNEY], ids=["CesiumMan", "KenneyFemaleA"])
def test_a_baked_point_cache_package_is_valid_and_plays(source, tmp_path, run_cli):
    package, crate = tmp_path / "baked.usdz", tmp_path / "baked.usdc"
    for output in (package, crate):
        code, _, err = run_cli("bake", source, "-o", output)
        assert code == 0, err
    assert validation_errors(package) == []
    a, b = Usd.Stage.Open(str(package)), Usd.Stage.Open(str(crate))
    meshes = [p for p in b.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert meshes
    for prim in meshes:
        want = UsdGeom.Mesh(prim).GetPointsAttr()
        got = UsdGeom.Mesh(a.GetPrimAtPath(prim.GetPath())).GetPointsAttr()
        assert got.GetTimeSamples() == want.GetTimeSamples()
        code = want.GetTimeSamples()[-1]
        assert np.array_equal(np.array(got.Get(code)), np.array(want.Get(code)))
        assert UsdShade.MaterialBindingAPI(a.GetPrimAtPath(prim.GetPath())).ComputeBoundMaterial()[0]


def test_a_package_does_not_depend_on_where_or_when_it_was_written(tmp_path, run_cli):
    outputs = [tmp_path / "a" / "man.usdz", tmp_path / "b" / "man.usdz"]
    for output in outputs:
        output.parent.mkdir()
        code, _, err = run_cli("convert", CESIUM, output)
        assert code == 0, err
    assert outputs[0].read_bytes() == outputs[1].read_bytes()
    entries = zipfile.ZipFile(outputs[0]).infolist()  # no time of writing in it
    assert {e.date_time for e in entries} == {(1980, 1, 1, 0, 0, 0)}
    assert all(e.compress_type == zipfile.ZIP_STORED for e in entries)


def test_a_package_written_from_a_package_takes_its_textures_along(tmp_path, run_cli):
    first, second = tmp_path / "first.usdz", tmp_path / "second.usdz"
    assert run_cli("convert", CESIUM, first)[0] == 0
    code, _, err = run_cli("convert", first, second)
    assert code == 0, err
    assert zipfile.ZipFile(second).namelist() == ["second.usdc", "textures/image0.png"]
    first.unlink()  # the second needs nothing of the first
    assert validation_errors(second) == []
    stage = Usd.Stage.Open(str(second))
    textures = [p for p in stage.Traverse() if p.GetAttribute("inputs:file")]
    assert [p.GetAttribute("inputs:file").Get().resolvedPath for p in textures] == [f"{second}[textures/image0.png]"]


def test_a_texture_outside_the_source_folder_is_not_packed(tmp_path, run_cli):
    outside = tmp_path / "secret.png"
    outside.write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 16)
    folder = tmp_path / "asset"
    folder.mkdir()
    rig = SHARED_ASSETS / "usd" / "usd__usdSkel__doxygen__skinnedArm.usda"
    text = rig.read_text().replace(
        'def SkelRoot "Model"',
        'def Shader "Tex"\n{\n    asset inputs:file = @../secret.png@\n}\n\ndef SkelRoot "Model"',
        1,
    )
    (folder / "arm.usda").write_text(text)
    out = tmp_path / "arm.usdz"
    code, _, err = run_cli("convert", folder / "arm.usda", out)
    assert code == 2 and "resolves outside the asset's folder" in err and err.count("\n") == 1
    assert not out.exists()
    code, _, err = run_cli("--allow-external-paths", "convert", folder / "arm.usda", out)
    assert code == 0, err
    assert zipfile.ZipFile(out).namelist() == ["arm.usdc", "textures/secret.png"]


def test_every_gltf_texture_slot_becomes_a_valid_preview_surface_input(tmp_path):
    from dqtool.io.files import save

    asset = load(CESIUM)
    material = asset.passthrough["gltf"]["materials"][0]
    material["pbrMetallicRoughness"].update(metallicRoughnessTexture={"index": 0}, roughnessFactor=0.5)
    material.update(
        normalTexture={"index": 0, "scale": 0.5},
        occlusionTexture={"index": 0, "strength": 0.7},
        emissiveTexture={"index": 0},
        alphaMode="BLEND",
    )
    package = tmp_path / "slots.usdz"
    diagnostics = Diagnostics()
    save(asset, package, diagnostics=diagnostics)
    assert validation_errors(package) == []  # the normal map's scale and bias as the UsdShade validator wants them
    assert any("normalTexture scale 0.5 not kept" in w for w in diagnostics.warnings)
    stage = Usd.Stage.Open(str(package))
    (material_prim,) = [p for p in stage.Traverse() if p.IsA(UsdShade.Material)]
    surface = UsdShade.Material(material_prim).ComputeSurfaceSource()[0]
    sources = {
        i.GetBaseName(): [(s.source.GetPrim().GetName(), s.sourceName) for s in i.GetConnectedSources()[0]]
        for i in surface.GetInputs()
    }
    assert sources["diffuseColor"] == [("BaseColorTexture", "rgb")]
    assert sources["opacity"] == [("BaseColorTexture", "a")]
    assert sources["metallic"] == [("MetallicRoughnessTexture", "b")]
    assert sources["roughness"] == [("MetallicRoughnessTexture", "g")]
    assert sources["normal"] == [("NormalTexture", "rgb")]
    assert sources["occlusion"] == [("OcclusionTexture", "r")]
    assert sources["emissiveColor"] == [("EmissiveTexture", "rgb")]
    shader = UsdShade.Shader(stage.GetPrimAtPath(f"{material_prim.GetPath()}/MetallicRoughnessTexture"))
    assert tuple(shader.GetInput("scale").Get()) == (1.0, 0.5, 0.0, 1.0)  # glTF's factors multiply the texture
    occlusion = UsdShade.Shader(stage.GetPrimAtPath(f"{material_prim.GetPath()}/OcclusionTexture"))
    assert np.allclose(tuple(occlusion.GetInput("bias").Get())[:3], 0.3)
