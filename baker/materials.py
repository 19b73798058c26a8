"""The glTF materials a bake reads: the diffuse colour, how much light a surface lets through,
and which sides of it reflect.

Per surface point (DESIGN.md, "Alpha"):
- albedo = baseColorFactor.rgb x baseColorTexture.rgb (sRGB-decoded) x COLOR_0.rgb;
- alpha = baseColorFactor.a x baseColorTexture.a x COLOR_0.a, read by `alphaMode`: OPAQUE
  ignores it (coverage 1), MASK makes coverage 1 where alpha >= alphaCutoff (0.5) and 0
  elsewhere, BLEND makes coverage = alpha;
- KHR_materials_transmission: transmission = transmissionFactor x transmissionTexture.r;
- opacity = coverage x (1 - transmission): the share of the light a surface stops (and
  reflects, times its albedo); 1 - opacity passes through it;
- emitted radiance L_e = emissiveFactor x emissiveTexture.rgb (sRGB-decoded) x
  KHR_materials_emissive_strength's emissiveStrength, in W/m²/sr: read as radiometric, as
  DESIGN.md reads the lights' candela as W/sr.
Every texture is read through KHR_texture_transform (offset, rotation, scale, texCoord) where
its textureInfo has one.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field

import numpy as np

from .errors import SceneError

WRAP_REPEAT = 10497
OPAQUE, MASK, BLEND = "OPAQUE", "MASK", "BLEND"
ALPHA_MODES = (OPAQUE, MASK, BLEND)
IDENTITY_UV = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_TRANSMISSION = "KHR_materials_transmission"
_EMISSIVE_STRENGTH = "KHR_materials_emissive_strength"
_TEXTURE_TRANSFORM = "KHR_texture_transform"


@dataclass(frozen=True)
class TextureRef:
    """One texture a material reads, as its textureInfo says to read it."""

    image: np.ndarray  # (H, W, 4) uint8 RGBA as stored (baseColor's RGB is sRGB-encoded; A and data linear)
    texcoord: int  # the TEXCOORD_n it reads (KHR_texture_transform's texCoord where given)
    uv_transform: np.ndarray  # (2, 3) float64: uv' = M[:, :2] @ uv + M[:, 2] (KHR_texture_transform)
    wrap: tuple[int, int]  # glTF sampler wrapS, wrapT

    def transformed(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) uv of its TEXCOORD set -> the uv at which the image is sampled."""
        return uv @ self.uv_transform[:, :2].T + self.uv_transform[:, 2]


@dataclass(frozen=True)
class Material:
    name: str
    base_color_factor: np.ndarray  # (4,) float64, linear RGBA
    base_color_texture: TextureRef | None
    double_sided: bool
    alpha_mode: str = OPAQUE  # OPAQUE | MASK | BLEND
    alpha_cutoff: float = 0.5  # MASK only
    transmission_factor: float = 0.0  # KHR_materials_transmission
    transmission_texture: TextureRef | None = None  # its R channel scales the factor
    extensions: tuple[str, ...] = ()  # the material's glTF extensions, for the bake's warnings
    emissive_factor: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) float64 linear RGB, x strength
    emissive_texture: TextureRef | None = None  # its sRGB-decoded RGB scales the factor

    @property
    def see_through(self) -> bool:
        """Whether some light may pass through it anywhere (its opacity is not 1 everywhere)."""
        return self.alpha_mode != OPAQUE or self.transmission_factor > 0

    @property
    def emissive(self) -> bool:
        """Whether it emits light anywhere (a non-zero emissiveFactor x strength)."""
        return bool(np.any(self.emissive_factor > 0))


DEFAULT_MATERIAL = Material(name="default", base_color_factor=np.ones(4), base_color_texture=None,
                            double_sided=False)


def read_material(doc, index: int) -> Material:
    """Material `index` of the glTF document `doc` (gltf_document.GltfDocument)."""
    spec = doc.get("materials")[index]
    where = f"{doc.path.name}: material {index}"
    pbr = spec.get("pbrMetallicRoughness", {})
    factor = np.asarray(pbr.get("baseColorFactor", [1, 1, 1, 1]), dtype=np.float64)
    if factor.shape != (4,) or not np.all(np.isfinite(factor)):
        raise SceneError(f"{where} has a bad baseColorFactor")
    base = _texture_ref(doc, pbr.get("baseColorTexture"), where)
    mode = spec.get("alphaMode", OPAQUE)
    if mode not in ALPHA_MODES:
        raise SceneError(f"{where}: alphaMode {mode!r} is not one of {', '.join(ALPHA_MODES)}")
    cutoff = spec.get("alphaCutoff", 0.5)
    if isinstance(cutoff, bool) or not isinstance(cutoff, (int, float)) or not 0 <= cutoff < math.inf:
        raise SceneError(f"{where}: alphaCutoff must be a number of 0 or more, got {cutoff!r}")
    extensions = spec.get("extensions", {})
    transmission = extensions.get(_TRANSMISSION, {})
    transmission_factor = float(np.clip(transmission.get("transmissionFactor", 0.0), 0.0, 1.0))
    transmission_texture = _texture_ref(doc, transmission.get("transmissionTexture"), where)
    if transmission_factor == 0:
        transmission_texture = None  # factor x texture is 0 whatever the texture
    emissive_factor, emissive_texture = _emission(doc, spec, extensions, where)
    return Material(
        name=spec.get("name") or f"material{index}",
        base_color_factor=np.clip(factor, 0.0, 1.0),
        base_color_texture=base,
        double_sided=bool(spec.get("doubleSided", False)),
        alpha_mode=mode,
        alpha_cutoff=float(cutoff),
        transmission_factor=transmission_factor,
        transmission_texture=transmission_texture,
        extensions=tuple(sorted(extensions)),
        emissive_factor=emissive_factor,
        emissive_texture=emissive_texture,
    )


def _emission(doc, spec: dict, extensions: dict, where: str) -> tuple[np.ndarray, TextureRef | None]:
    """(emissiveFactor x emissiveStrength (3,), emissiveTexture or None) of a material. glTF's
    emissiveFactor defaults to black, so a texture without a factor emits nothing."""
    factor = np.asarray(spec.get("emissiveFactor", [0.0, 0.0, 0.0]), dtype=np.float64)
    if factor.shape != (3,) or not np.all(np.isfinite(factor)) or np.any(factor < 0):
        raise SceneError(f"{where} has a bad emissiveFactor (three numbers of 0 or more)")
    strength = extensions.get(_EMISSIVE_STRENGTH, {}).get("emissiveStrength", 1.0)
    if isinstance(strength, bool) or not isinstance(strength, (int, float)) or not 0 <= strength < math.inf:
        raise SceneError(f"{where}: {_EMISSIVE_STRENGTH} emissiveStrength must be a number of 0 or more, "
                         f"got {strength!r}")
    factor = np.minimum(factor, 1.0) * float(strength)  # glTF bounds the factor to [0, 1]; strength lifts it
    texture = _texture_ref(doc, spec.get("emissiveTexture"), where) if np.any(factor > 0) else None
    return factor, texture


def uv_transform(info: dict, where: str) -> tuple[np.ndarray, int | None]:
    """KHR_texture_transform of a textureInfo as a (2, 3) affine matrix, and its texCoord
    override (None where it has none).

    The extension's matrix is translation x rotation x scale (scale first), its rotation
    counter-clockwise in uv (as three.js and the Khronos sample viewer turn it):
    u' = sx (u cos r) + sy (v sin r) + ox, v' = -sx (u sin r) + sy (v cos r) + oy."""
    ext = info.get("extensions", {}).get(_TEXTURE_TRANSFORM)
    if ext is None:
        return IDENTITY_UV, None
    try:
        ox, oy = (float(x) for x in ext.get("offset", (0.0, 0.0)))
        sx, sy = (float(x) for x in ext.get("scale", (1.0, 1.0)))
        rotation = float(ext.get("rotation", 0.0))
    except (TypeError, ValueError):
        raise SceneError(f"{where}: KHR_texture_transform has a bad offset, scale or rotation") from None
    if not all(math.isfinite(x) for x in (ox, oy, sx, sy, rotation)):
        raise SceneError(f"{where}: KHR_texture_transform holds NaN or Inf")
    c, s = math.cos(rotation), math.sin(rotation)
    matrix = np.array([[c * sx, s * sy, ox], [-s * sx, c * sy, oy]])
    texcoord = ext.get("texCoord")
    return matrix, (int(texcoord) if texcoord is not None else None)


# Texture extensions whose image baker decodes (Pillow), by the Pillow feature each needs.
# Any other (KHR_texture_basisu: KTX2) is passed over for the texture's plain `source`.
_DECODABLE_TEXTURE_EXTENSIONS = {"EXT_texture_webp": "webp", "EXT_texture_avif": "avif"}


def _texture_ref(doc, info, where: str) -> TextureRef | None:
    if info is None:
        return None
    from PIL import Image, UnidentifiedImageError

    tex_index = info.get("index")
    textures = doc.get("textures")
    if not isinstance(tex_index, int) or not 0 <= tex_index < len(textures):
        raise SceneError(f"{where}: names missing texture {tex_index}")
    tex = textures[tex_index]
    source = _texture_source(doc, tex, f"{where}: texture {tex_index}")
    try:
        image = Image.open(io.BytesIO(doc.image_bytes(source)))
        pixels = np.asarray(image.convert("RGBA"), dtype=np.uint8)
    except (UnidentifiedImageError, OSError) as exc:
        raise SceneError(f"{where}: image {source} does not decode ({exc})") from None
    sampler = {}
    if "sampler" in tex and 0 <= tex["sampler"] < len(doc.get("samplers")):
        sampler = doc.get("samplers")[tex["sampler"]]
    wrap = (int(sampler.get("wrapS", WRAP_REPEAT)), int(sampler.get("wrapT", WRAP_REPEAT)))
    matrix, override = uv_transform(info, f"{where}: texture {tex_index}")
    texcoord = override if override is not None else int(info.get("texCoord", 0))
    return TextureRef(image=pixels, texcoord=texcoord, uv_transform=matrix, wrap=wrap)


def _texture_source(doc, tex: dict, where: str) -> int:
    """The image a texture reads: the first extension's source that baker decodes, else the
    plain `source` (the fallback the extensions' specifications ask assets to carry)."""
    from PIL import features

    images = len(doc.get("images"))
    undecodable = []
    for name, ext in tex.get("extensions", {}).items():
        if not isinstance(ext, dict) or "source" not in ext:
            continue
        feature = _DECODABLE_TEXTURE_EXTENSIONS.get(name)
        if feature is not None and features.check(feature) and isinstance(ext["source"], int) \
                and 0 <= ext["source"] < images:
            return ext["source"]
        undecodable.append(name)
    source = tex.get("source")
    if isinstance(source, int) and 0 <= source < images:
        return source
    if undecodable:
        raise SceneError(f"{where}: its image is only given through {', '.join(undecodable)}, which baker "
                         "cannot decode, and it has no plain source to fall back to")
    raise SceneError(f"{where}: has no image")
