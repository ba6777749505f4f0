"""glTF materials as UsdPreviewSurface materials with their textures, for a ``.usdz`` package.

A glTF input written as ``.usdz`` (``convert``, or a ``bake`` point cache) keeps its look: every glTF material a
written mesh uses becomes a ``Material`` under ``/Root/Materials`` with a ``UsdPreviewSurface`` and one
``UsdUVTexture`` per texture (base colour, metallic-roughness, normal, occlusion, emissive), reading the primvar
the texture's ``texCoord`` names (``st``, ``st1``..), and the image goes into the package under ``textures/``.
What maps: the factors (base colour and alpha, metallic, roughness, emissive, occlusion strength: the textures'
scale and bias), alphaMode (MASK: the cutoff as opacityThreshold), doubleSided, the samplers' wrap modes; a normal
texture's scale (UsdPreviewSurface reads normal maps at one scale; said in a warning), ``KHR_texture_transform``
and other extensions do not.
PNG and JPEG images are kept (what a package may hold); another image type, or an image whose file is missing, is
left out with a warning.

Only packages get materials: a ``.usda``/``.usdc`` has nowhere to keep the images beside it.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any
from urllib.parse import unquote

from .values import identifier, unique_names

MATERIALS_SCOPE = "Materials"
_WRAP = MappingProxyType({33071: "clamp", 33648: "mirror", 10497: "repeat"})
_MAGIC = MappingProxyType({b"\x89PNG\r\n\x1a\n": ".png", b"\xff\xd8\xff": ".jpg"})


@dataclass
class Looks:
    """The glTF document parts a material needs, taken from an asset's passthrough (picklable, plain data).

    Attributes:
        materials, textures, images, samplers: the glTF arrays as JSON values.
        image_bytes: ``{image index: bytes}`` of the images stored in the file.
        image_files: ``{image index: path}`` of the images the reader found beside the file.
    """

    materials: list[dict[str, Any]] = field(default_factory=list)
    textures: list[dict[str, Any]] = field(default_factory=list)
    images: list[dict[str, Any]] = field(default_factory=list)
    samplers: list[dict[str, Any]] = field(default_factory=list)
    image_bytes: dict[int, bytes] = field(default_factory=dict)
    image_files: dict[int, str] = field(default_factory=dict)

    @classmethod
    def of(cls, asset) -> Looks | None:
        """The looks of a glTF ``asset``, or None (another format, or no material)."""
        parts = asset.passthrough.get("gltf", {}) if asset.source_format == "gltf" else {}
        if not parts.get("materials"):
            return None
        folder = asset.passthrough.get("gltf_folder")
        referenced = {str(Path(p).absolute()) for p in asset.passthrough.get("referenced_files", [])}
        files = {}
        for i, image in enumerate(parts.get("images", [])):
            uri = image.get("uri")
            if isinstance(uri, str) and folder and not uri.startswith("data:"):
                file = str((Path(folder) / unquote(uri)).absolute())
                if file in referenced:  # the reader checked it: inside the folder, a regular file
                    files[i] = file
        return cls(
            materials=list(parts.get("materials", [])),
            textures=list(parts.get("textures", [])),
            images=list(parts.get("images", [])),
            samplers=list(parts.get("samplers", [])),
            image_bytes=dict(asset.passthrough.get("gltf_image_bytes", {})),
            image_files=files,
        )


class MaterialWriter:
    """Materials authored on first use, and the texture files the package must hold (``files``)."""

    def __init__(self, stage, root: str, looks: Looks, warnings: list[str]):
        self.stage, self.scope, self.looks, self.warnings = stage, f"{root}/{MATERIALS_SCOPE}", looks, warnings
        self.files: dict[str, bytes] = {}
        self._materials: dict[int, Any] = {}
        self._images: dict[int, str | None] = {}
        self._names: set[str] = set()

    def bind(self, prim, material_index: int | None) -> None:
        """Bind glTF material ``material_index`` (authored on first use) to the mesh ``prim``; None binds nothing."""
        from pxr import UsdGeom, UsdShade

        if material_index is None or not 0 <= material_index < len(self.looks.materials):
            return
        if material_index not in self._materials:
            self._materials[material_index] = self._material(material_index)
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(self._materials[material_index])
        if self.looks.materials[material_index].get("doubleSided"):
            UsdGeom.Mesh(prim).CreateDoubleSidedAttr(True)

    def _material(self, index: int):
        from pxr import Sdf, UsdShade

        spec = self.looks.materials[index]
        (name,) = unique_names([identifier(spec.get("name") or f"material{index}", "material")], self._names)
        self._names.add(name)
        material = UsdShade.Material.Define(self.stage, f"{self.scope}/{name}")
        surface = UsdShade.Shader.Define(self.stage, f"{material.GetPath()}/PreviewSurface")
        surface.CreateIdAttr("UsdPreviewSurface")
        material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
        pbr = spec.get("pbrMetallicRoughness", {})
        base = [float(v) for v in pbr.get("baseColorFactor", (1, 1, 1, 1))]
        alpha_mode = spec.get("alphaMode", "OPAQUE")
        self._input(surface, "diffuseColor", Sdf.ValueTypeNames.Color3f, base[:3])
        self._input(surface, "metallic", Sdf.ValueTypeNames.Float, float(pbr.get("metallicFactor", 1.0)))
        self._input(surface, "roughness", Sdf.ValueTypeNames.Float, float(pbr.get("roughnessFactor", 1.0)))
        self._input(surface, "emissiveColor", Sdf.ValueTypeNames.Color3f, spec.get("emissiveFactor", (0, 0, 0)))
        if alpha_mode != "OPAQUE":
            self._input(surface, "opacity", Sdf.ValueTypeNames.Float, base[3])
        if alpha_mode == "MASK":
            self._input(surface, "opacityThreshold", Sdf.ValueTypeNames.Float, float(spec.get("alphaCutoff", 0.5)))
        material_path = str(material.GetPath())
        metallic, roughness = float(pbr.get("metallicFactor", 1.0)), float(pbr.get("roughnessFactor", 1.0))
        occlusion = float(spec.get("occlusionTexture", {}).get("strength", 1.0))
        slots = [  # (slot, the object holding it, colour space, (scale, bias) of the texture, its outputs)
            ("baseColorTexture", pbr, "sRGB", ((*base[:3], base[3]), None), {"rgb": "diffuseColor"}),
            (
                "metallicRoughnessTexture",
                pbr,
                "raw",
                ((1, roughness, metallic, 1), None),
                {"b": "metallic", "g": "roughness"},
            ),
            ("normalTexture", spec, "raw", ((2, 2, 2, 1), (-1, -1, -1, 0)), {"rgb": "normal"}),
            (
                "occlusionTexture",
                spec,
                "raw",
                ((occlusion,) * 3 + (1,), (1 - occlusion,) * 3 + (0,)),
                {"r": "occlusion"},
            ),
            (
                "emissiveTexture",
                spec,
                "sRGB",
                ((*spec.get("emissiveFactor", (1, 1, 1)), 1), None),
                {"rgb": "emissiveColor"},
            ),
        ]
        if float(spec.get("normalTexture", {}).get("scale", 1.0)) != 1.0:
            self.warnings.append(
                f"material {index} {spec.get('name')!r}: normalTexture scale {spec['normalTexture']['scale']:g} not "
                "kept (UsdPreviewSurface reads a normal map at scale 1)"
            )
        for slot, owner, color_space, scale, outputs in slots:
            if alpha_mode != "OPAQUE" and slot == "baseColorTexture":
                outputs = {**outputs, "a": "opacity"}
            if isinstance(owner.get(slot), dict):
                self._texture(material_path, surface, slot, owner[slot], color_space, scale, outputs)
        return material

    @staticmethod
    def _input(shader, name: str, kind, value) -> None:
        from pxr import Gf

        shader.CreateInput(name, kind).Set(Gf.Vec3f(*map(float, value)) if kind.type.typeName == "GfVec3f" else value)

    def _texture(self, material_path, surface, slot, info, color_space, scale, outputs) -> None:
        from pxr import Gf, Sdf, UsdShade

        file = self._image_file(info.get("index"))
        if file is None:
            return
        texture = UsdShade.Shader.Define(self.stage, f"{material_path}/{slot[0].upper()}{slot[1:]}")
        texture.CreateIdAttr("UsdUVTexture")
        texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file))
        texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(color_space)
        sampler = self._sampler(info.get("index"))
        for axis, key in (("wrapS", "wrapS"), ("wrapT", "wrapT")):
            texture.CreateInput(axis, Sdf.ValueTypeNames.Token).Set(_WRAP.get(sampler.get(key, 10497), "repeat"))
        factor, bias = scale  # the glTF factors: the texture's value times scale, plus bias
        texture.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*map(float, factor)))
        if bias is not None:
            texture.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*map(float, bias)))
        reader = self._st_reader(material_path, int(info.get("texCoord", 0)))
        texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
        for output, target in outputs.items():
            kind = Sdf.ValueTypeNames.Float3 if output == "rgb" else Sdf.ValueTypeNames.Float
            texture.CreateOutput(output, kind)
            kind = Sdf.ValueTypeNames.Normal3f if target == "normal" else kind
            kind = Sdf.ValueTypeNames.Color3f if target in ("diffuseColor", "emissiveColor") else kind
            surface.CreateInput(target, kind).ConnectToSource(texture.ConnectableAPI(), output)

    def _st_reader(self, material_path: str, texcoord: int):
        from pxr import Sdf, UsdShade

        path = f"{material_path}/TexCoord{texcoord}"
        reader = UsdShade.Shader.Get(self.stage, path)
        if not reader:
            reader = UsdShade.Shader.Define(self.stage, path)
            reader.CreateIdAttr("UsdPrimvarReader_float2")
            reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set(f"st{texcoord}" if texcoord else "st")
            reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
        return reader

    def _sampler(self, texture_index) -> dict[str, Any]:
        texture = self._gltf_texture(texture_index) or {}
        index = texture.get("sampler")
        samplers = self.looks.samplers
        return samplers[index] if isinstance(index, int) and 0 <= index < len(samplers) else {}

    def _gltf_texture(self, index) -> dict[str, Any] | None:
        textures = self.looks.textures
        return textures[index] if isinstance(index, int) and 0 <= index < len(textures) else None

    def _image_file(self, texture_index) -> str | None:
        """The package path of the texture's image (its bytes added to ``files`` once), or None with a warning."""
        source = (self._gltf_texture(texture_index) or {}).get("source")
        if not isinstance(source, int) or not 0 <= source < len(self.looks.images):
            return None
        if source not in self._images:
            self._images[source] = self._add_image(source)
        return self._images[source]

    def _add_image(self, index: int) -> str | None:
        data = self._image_bytes(index)
        if data is None:
            self.warnings.append(f"image {index}: its file is not there; the package goes without it")
            return None
        suffix = next((s for magic, s in _MAGIC.items() if data.startswith(magic)), None)
        if suffix is None:
            self.warnings.append(f"image {index}: neither PNG nor JPEG, which a package cannot hold; left out")
            return None
        name = f"textures/image{index}{suffix}"
        self.files[name] = data
        return name

    def _image_bytes(self, index: int) -> bytes | None:
        if index in self.looks.image_bytes:
            return self.looks.image_bytes[index]
        uri = self.looks.images[index].get("uri")
        if isinstance(uri, str) and uri.startswith("data:") and ";base64," in uri:
            return base64.b64decode(uri.split(";base64,", 1)[1])
        file = self.looks.image_files.get(index)
        return Path(file).read_bytes() if file and Path(file).is_file() else None
