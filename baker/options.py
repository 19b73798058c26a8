"""Every option of a bake, with its default, checked once.

The command line builds its flags and help texts from `BakeOptions` fields, so a default
lives here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

from .errors import OptionsError

GATHERS = ("naive", "exact", "intensity", "distance", "tree", "auto")
VISIBILITIES = ("none", "embree", "auto")
SHADOWS = ("auto", "shadowmap", "embree")
LIGHTMAP_CONTENTS = ("all", "indirect")
TOLERANCES_OF = ("lightmap", "gather")
BAKE_INTO = ("lightmap", "basecolor")
ATLAS_LAYOUTS = ("auto", "shared", "per-mesh")
EMISSIVE = ("on", "off")
MAX_BOUNCES = 100
SKIES = ("uniform", "gradient")  # or an environment image's path
SKY_IMAGE_SUFFIXES = (".hdr", ".exr")
MAX_SKY_VIEWS = 4096


@dataclass(frozen=True)
class BakeOptions:
    resolution: int = field(
        default=1024,
        metadata={"help": "lightmap width and height in texels (square atlas)"},
    )
    texel_density: float | None = field(
        default=None,
        metadata={
            "help": "texels per scene unit; the atlas size follows from it "
            "(overrides --resolution)"
        },
    )
    padding: int = field(
        default=2, metadata={"help": "texels of padding around every chart"}
    )
    atlas: str = field(
        default="auto",
        metadata={"help": "lightmap layout: shared (one atlas for every mesh, in pages where --texel-density "
                  "needs more than --max-resolution), per-mesh (a lightmap of its own for every placed mesh, "
                  "named after it), or auto: per-mesh where the asset's own TEXCOORD_1 overlaps across meshes "
                  "but not within one, shared otherwise", "choices": ATLAS_LAYOUTS},
    )
    unwrap: bool = field(
        default=False,
        metadata={"help": "make new lightmap UVs even where the asset has TEXCOORD_1"},
    )
    light_resolution: int = field(
        default=512,
        metadata={"help": "width and height of every light image (each cube face)"},
    )
    pcf_radius: int = field(
        default=1,
        metadata={
            "help": "shadow filter radius in light pixels (0: one bilinear tap; "
            "1: 3x3 taps, softens the shadow-map aliasing the report shows)"
        },
    )
    shadow_normal_offset: float = field(
        default=1.0,
        metadata={
            "help": "receivers are pushed this many light-pixel footprints along "
            "their normal before the depth test (scale-free acne guard)"
        },
    )
    shadow_bias: float = field(
        default=0.5,
        metadata={"help": "depth tolerance of the shadow test, in light-pixel footprints"},
    )
    bounces: int | str = field(
        default=2,
        metadata={"help": "1: direct light only; 2: plus the second bounce (the light images' VPLs gathered); N up "
                  f"to {MAX_BOUNCES}: each texel's reflected light gathered again, N - 2 more times; auto: until a "
                  "bounce adds less than --tolerance of the lightmap's total light (and the bounces after it would "
                  "too)"},
    )
    emissive: str = field(
        default="on",
        metadata={"help": "on: emitting materials (emissiveFactor x emissiveTexture x KHR_materials_emissive_strength, "
                  "read as W/m^2/sr) light the scene as emitter VPLs, and their light bounces like any other; off: "
                  "their emission is left out (a warning says so)", "choices": EMISSIVE},
    )
    gather: str = field(
        default="auto",
        metadata={"help": "second-bounce method: naive (the plain double loop, the reference), exact "
                  "(precomputed, culled VPLs), intensity / distance (the report's quad-tree discards, "
                  "lossless), tree (all discards, texel tiles and approximation within --tolerance), "
                  "auto (tree or exact, whichever a sample says is cheaper)", "choices": GATHERS},
    )
    tolerance: float = field(
        default=0.01,
        metadata={"help": "tree: a node of the light tree stands for its VPLs when its certified error "
                  "bound is below this fraction of the texels' running estimate"},
    )
    tolerance_floor: float = field(
        default=1e-3,
        metadata={"help": "tree: texels darker than this fraction of the scene's indirect scale (all "
                  "reflected flux seen from one scene diagonal away) are held to --tolerance of that "
                  "floor, absolutely, instead of to --tolerance of their own (near-zero) value"},
    )
    tolerance_of: str = field(
        default="lightmap",
        metadata={"help": "tree: what --tolerance is a fraction of. lightmap: the light each texel stores, the "
                  "gather's own and what the lightmap holds besides it that is known before it (the direct "
                  "light and the bounces gathered before, as --lightmap-content keeps them), so that a bounce "
                  "under a sun is not refined for light the lightmap does not show; gather: the gather's own "
                  "light alone (stricter where direct light dominates)", "choices": TOLERANCES_OF},
    )
    leaf_pixels: int = field(
        default=0,
        metadata={"help": "intensity / distance / tree: a light-tree leaf holds the VPLs of this many "
                  "pixels squared of a light image; 0 picks 4"},
    )
    tile_texels: int = field(
        default=0,
        metadata={"help": "intensity / distance / tree: texels per tile, the receivers that share one "
                  "traversal of the light trees (and, with embree, one set of probe rays); 0 picks 128"},
    )
    sparse_levels: int | str = field(
        default="auto",
        metadata={"help": "tree: gather the second bounce (and later ones) at every "
                  "2^N-th texel of each row and column first, then grid by grid in between only where "
                  "neighbouring texels' light differs by more than --interpolation-threshold or the surface "
                  "bends or ends; the others are interpolated (receivers.py); 0 gathers every texel; auto: "
                  "2 where visibility rays make the gather costly and the charts are wide enough to "
                  "interpolate across, else 0 (the report's second_bounce.receivers says why)"},
    )
    interpolation_threshold: float = field(
        default=0.05,
        metadata={"help": "with --sparse-levels: a texel takes its grid neighbours' mean where their light "
                  "differs by at most this fraction of it; the report measures the error this gives on a "
                  "sample of the interpolated texels"},
    )
    discard_threshold: float = field(
        default=1e-7,
        metadata={"help": "distance: what the discarded nodes may add up to at most, relative to a "
                  "texel's indirect irradiance"},
    )
    indirect_visibility: str = field(
        default="auto",
        metadata={"help": "second bounce: embree casts an occlusion ray per texel tile and node of the "
                  "tree's cut, so light stops at walls; none lets it pass, as in the report; auto "
                  "turns embree on where sampled paths are blocked", "choices": VISIBILITIES},
    )
    visibility_samples: int = field(
        default=4,
        metadata={"help": "second bounce with embree: where a tile's probe rays disagree about a cut "
                  "node, rays per texel to the node's VPLs at its weight quantiles; the share that "
                  "arrives scales the node's light, so a node half behind a wall counts half"},
    )
    visibility_angle: float = field(
        default=0.4,
        metadata={"help": "second bounce with embree: a tile's probes ask first of each cut node's highest "
                  "ancestor it sees under at most this angular radius (radians), once for all the cut nodes "
                  "under it, and of the nodes themselves only where their answers disagree; the nodes "
                  "--prune-blocked prunes are such ancestors; 0 probes every cut node (and prunes none)"},
    )
    own_probes_share: float = field(
        default=0.001,
        metadata={"help": "second bounce with embree: a cut node whose coarse ancestor's probes agree takes "
                  "their answer where one of them went to one of its own VPLs; where none did, it is probed "
                  "itself if it carries at least this share of its tile's light, and a lighter one takes the "
                  "answer all the same (0: probed itself always)"},
    )
    prune_blocked: bool = field(
        default=True,
        metadata={"help": "second bounce with embree: a node a tile sees under --visibility-angle whose probes all "
                  "find it blocked (or that lights none of them) is not refined for that tile: taken as blocked, "
                  "its light counts in the visibility estimate alone, and the tree's tolerance and bound are of "
                  "the light the tile sees; its parts are not probed, whatever --own-probes-share says; "
                  "--no-prune-blocked refines it as any other and probes its parts"},
    )
    texel_rays_share: float = field(
        default=0.001,
        metadata={"help": "second bounce with embree: a node its tile's probes disagree on gets "
                  "--visibility-samples rays per texel where it carries at least this share of the tile's "
                  "light; a lighter one one ray per texel (0: --visibility-samples always)"},
    )
    shared_ray_angle: float = field(
        default=0.4,
        metadata={"help": "second bounce with embree: the nodes lighter than --texel-rays-share that a tile's "
                  "probes disagree on, under one ancestor the tile sees under at most this angular radius "
                  "(radians), share each texel's one ray: to the median VPL of the one of them with the most "
                  "VPLs; 0: a ray per node"},
    )
    shared_ray_group_share: float = field(
        default=1.0,
        metadata={"help": "second bounce with embree: the light nodes under one ancestor share their texels' ray "
                  "(--shared-ray-angle) only while together they carry at most this share of the tile's light; "
                  "where they carry more, each casts its own (1: always shared). With --texel-rays-share 0.003, "
                  "0.01 brought the Cornell box at 128² back to the defaults' error against the Monte Carlo "
                  "reference (2.58%% against 2.64%%, 3.01%% always shared), and cast 1.2-2.3x fewer rays than "
                  "the defaults at 1024²"},
    )
    direct_shadows: str = field(
        default="auto",
        metadata={"help": "direct light's visibility: embree (one exact ray per texel and light), "
                  "shadowmap (the light images with PCF, the report's method), or auto: embree where "
                  "embreex imports (on the Cornell box at the defaults shadow maps err by 0.027 RMSE, "
                  "at shadow edges), shadow maps otherwise", "choices": SHADOWS},
    )
    falloff: str = field(
        default="physical",
        metadata={"help": "physical (DESIGN.md's radiometry) or seed (the report's equations 1.1 and "
                  "1.2: falloff 1 / (1 + d^exp), normalization nc)", "choices": ("physical", "seed")},
    )
    exp: float = field(
        default=2.0,
        metadata={"help": "seed mode: the falloff exponent of 1 / (1 + d^exp)"},
    )
    nc: float | None = field(
        default=None,
        metadata={"help": "seed mode: the normalization constant; default 200 / |Pc|, |Pc| the "
                  "pixels of a light's images that become VPLs"},
    )
    max_resolution: int = field(
        default=8192,
        metadata={"help": "largest lightmap page side: at --texel-density, charts that need more go on "
                  "several pages of this size"},
    )
    lightmap_content: str = field(
        default="all",
        metadata={"help": "all: direct + indirect light (the baked asset then drops the lights it baked, "
                  "unless --keep-lights); indirect: the second bounce alone, for engines that draw "
                  "direct light and shadows in real time (the lights stay)", "choices": LIGHTMAP_CONTENTS},
    )

    sky: str | None = field(
        default=None,
        metadata={"help": "light the asset by a sky too, added to its own lights and --lights: uniform "
                  "(--sky-radiance), gradient (--sky-zenith, --sky-horizon, --sky-ground) or an equirectangular "
                  ".hdr / .exr environment (radiance in W/m^2/sr, +Y up); baked as --sky-views directional "
                  "light views"},
    )
    sky_radiance: tuple = field(
        default=(1.0, 1.0, 1.0),
        metadata={"help": "--sky uniform (and the default sky): radiance R G B, W/m^2/sr; an open plane "
                  "under it gets E = pi x this", "nargs": 3},
    )
    sky_zenith: tuple = field(
        default=(0.3, 0.5, 1.0),
        metadata={"help": "--sky gradient: radiance R G B straight up, W/m^2/sr", "nargs": 3},
    )
    sky_horizon: tuple = field(
        default=(1.0, 1.0, 1.0),
        metadata={"help": "--sky gradient: radiance R G B at the horizon (linear in the sine of the elevation "
                  "up to the zenith's)", "nargs": 3},
    )
    sky_ground: tuple = field(
        default=(0.0, 0.0, 0.0),
        metadata={"help": "--sky gradient: radiance R G B from below the horizon; black (the default) leaves "
                  "the lower hemisphere out of the bake (an outdoor level has its own ground)", "nargs": 3},
    )
    sky_rotation: float = field(
        default=0.0,
        metadata={"help": "turn the sky by this many degrees about +Y (right-handed: at 90 what an "
                  "environment shows at +X arrives from -Z)"},
    )
    sky_views: int = field(
        default=64,
        metadata={"help": "directional light views the sky is split into (even: half of them a hemisphere, "
                  "cells of equal solid angle; an environment's bright patches, a sun, get one more each); "
                  "more views, less error in sky shadows and in light on tilted surfaces, more time (README, "
                  "The sky: the error-against-time curve the default comes from)"},
    )
    default_sky: bool = field(
        default=True,
        metadata={"help": "fail on an asset with no light (no KHR_lights_punctual light, no --lights, no --sky) "
                  "instead of baking it under the default sky, --sky uniform"},
    )

    def __post_init__(self):
        for name in ("sky_radiance", "sky_zenith", "sky_horizon", "sky_ground"):  # lists (argparse, TOML) to tuples
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))

    def validated(self) -> "BakeOptions":
        """Return self when every option is in range; raise OptionsError naming the first that is not."""
        _require(self.resolution >= 1, f"--resolution must be at least 1, got {self.resolution}")
        _require(
            self.resolution <= self.max_resolution or self.texel_density is not None,
            f"--resolution {self.resolution} is above the limit of {self.max_resolution}",
        )
        if self.texel_density is not None:
            _require(
                self.texel_density > 0 and self.texel_density < float("inf"),
                f"--texel-density must be a positive number, got {self.texel_density}",
            )
        _require(self.padding >= 0, f"--padding must be 0 or more, got {self.padding}")
        _require(self.atlas in ATLAS_LAYOUTS, f"--atlas must be one of {', '.join(ATLAS_LAYOUTS)}, got {self.atlas!r}")
        _require(
            self.light_resolution >= 32,
            f"--light-resolution must be at least 32, got {self.light_resolution}",
        )
        _require(
            self.light_resolution <= 8192,
            f"--light-resolution {self.light_resolution} is above the limit of 8192",
        )
        _require(
            0 <= self.pcf_radius <= 8, f"--pcf-radius must be 0 to 8, got {self.pcf_radius}"
        )
        _require(
            0 <= self.shadow_normal_offset <= 16,
            f"--shadow-normal-offset must be 0 to 16, got {self.shadow_normal_offset}",
        )
        _require(
            0 <= self.shadow_bias <= 16, f"--shadow-bias must be 0 to 16, got {self.shadow_bias}"
        )
        _require(self.bounces == "auto" or (isinstance(self.bounces, int) and not isinstance(self.bounces, bool)
                                            and 1 <= self.bounces <= MAX_BOUNCES),
                 f"--bounces must be an integer from 1 to {MAX_BOUNCES} or auto, got {self.bounces!r}")
        _require(self.emissive in EMISSIVE, f"--emissive must be on or off, got {self.emissive!r}")
        _require(self.falloff == "physical" or self.bounces in (1, 2),
                 f"--bounces {self.bounces} sends the texels' reflected light on, in watts: it needs --falloff "
                 "physical (seed mode has no radiometry)")
        _require(self.gather in GATHERS, f"--gather must be one of {', '.join(GATHERS)}, got {self.gather!r}")
        _require(0 <= self.tolerance <= 1, f"--tolerance must be 0 to 1, got {self.tolerance}")
        _require(0 <= self.tolerance_floor <= 1, f"--tolerance-floor must be 0 to 1, got {self.tolerance_floor}")
        _require(0 <= self.discard_threshold <= 1, f"--discard-threshold must be 0 to 1, got {self.discard_threshold}")
        _require(self.indirect_visibility in VISIBILITIES,
                 f"--indirect-visibility must be one of {', '.join(VISIBILITIES)}, got {self.indirect_visibility!r}")
        _require(self.direct_shadows in SHADOWS,
                 f"--direct-shadows must be one of {', '.join(SHADOWS)}, got {self.direct_shadows!r}")
        _require(isinstance(self.leaf_pixels, int) and 0 <= self.leaf_pixels <= 1024,
                 f"--leaf-pixels must be an integer from 0 (automatic) to 1024, got {self.leaf_pixels!r}")
        _require(isinstance(self.tile_texels, int) and 0 <= self.tile_texels <= 65536,
                 f"--tile-texels must be an integer from 0 (automatic) to 65536, got {self.tile_texels!r}")
        _require(self.sparse_levels == "auto" or (isinstance(self.sparse_levels, int) and not isinstance(
                 self.sparse_levels, bool) and 0 <= self.sparse_levels <= 6),
                 f"--sparse-levels must be an integer from 0 to 6 or auto, got {self.sparse_levels!r}")
        _require(0 <= self.interpolation_threshold <= 1,
                 f"--interpolation-threshold must be 0 to 1, got {self.interpolation_threshold}")
        _require(0 <= self.visibility_angle < 1.5, f"--visibility-angle must be 0 to 1.5 radians, got {self.visibility_angle}")
        _require(0 <= self.shared_ray_angle < 1.5,
                 f"--shared-ray-angle must be 0 to 1.5 radians, got {self.shared_ray_angle}")
        _require(0 <= self.texel_rays_share <= 1, f"--texel-rays-share must be 0 to 1, got {self.texel_rays_share}")
        _require(self.tolerance_of in TOLERANCES_OF,
                 f"--tolerance-of must be lightmap or gather, got {self.tolerance_of!r}")
        _require(0 <= self.own_probes_share <= 1, f"--own-probes-share must be 0 to 1, got {self.own_probes_share}")
        _require(0 <= self.shared_ray_group_share <= 1,
                 f"--shared-ray-group-share must be 0 to 1, got {self.shared_ray_group_share}")
        _require(isinstance(self.visibility_samples, int) and 1 <= self.visibility_samples <= 64,
                 f"--visibility-samples must be an integer from 1 to 64, got {self.visibility_samples!r}")
        _require(self.indirect_visibility != "embree" or self.gather in ("tree", "auto"),
                 f"--indirect-visibility embree casts rays along the tree's cut: it needs --gather tree or "
                 f"auto, not {self.gather}")
        _require(self.falloff in ("physical", "seed"), f"--falloff must be physical or seed, got {self.falloff!r}")
        _require(0 < self.exp <= 16, f"--exp must be above 0 and at most 16, got {self.exp}")
        if self.nc is not None:
            _require(0 < self.nc < float("inf"), f"--nc must be a positive number, got {self.nc}")
        _require(self.lightmap_content in LIGHTMAP_CONTENTS,
                 f"--lightmap-content must be all or indirect, got {self.lightmap_content!r}")
        _require(self.lightmap_content == "all" or self.bounces != 1,
                 "--lightmap-content indirect is the light beyond the lights' direct light: it needs --bounces 2 "
                 "or more")
        if self.sky is not None:
            _require(isinstance(self.sky, str) and (self.sky in SKIES or self.sky.lower().endswith(SKY_IMAGE_SUFFIXES)),
                     f"--sky must be uniform, gradient or an .hdr / .exr image, got {self.sky!r}")
        for name in ("sky_radiance", "sky_zenith", "sky_horizon", "sky_ground"):
            value = getattr(self, name)
            _require(isinstance(value, (tuple, list)) and len(value) == 3 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and 0 <= c < float("inf") for c in value),
                f"--{name.replace('_', '-')} must be three non-negative numbers R G B, got {value!r}")
        _require(isinstance(self.sky_rotation, (int, float)) and abs(self.sky_rotation) < float("inf"),
                 f"--sky-rotation must be a finite number of degrees, got {self.sky_rotation!r}")
        _require(isinstance(self.sky_views, int) and 2 <= self.sky_views <= MAX_SKY_VIEWS and self.sky_views % 2 == 0,
                 f"--sky-views must be an even integer from 2 to {MAX_SKY_VIEWS}, got {self.sky_views!r}")
        return self

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """A short hash of every option, to key caches and name a bake in reports."""
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class OutputOptions:
    """What a bake writes besides the lightmap, and how the baked asset carries the light. They
    change no texel of the lightmap EXR, but they change the files a bake leaves, so the batch
    step's cache keys on them as on BakeOptions. A field whose default is True is turned off by
    `--no-<name>`; the one-asset command names the first four by flags of its own (--float,
    --no-mesh, --preview PATH, --error-images)."""

    float: bool = field(default=False, metadata={"help": "write 32-bit float EXRs instead of half float"})
    mesh: bool = field(default=True, metadata={"help": "do not write the baked asset <stem>.glb"})
    preview: bool = field(default=False, metadata={"help": "also write preview.png, the lightmap tone-mapped"})
    error_images: bool = field(
        default=False,
        metadata={"help": "also write lightmap.bound.exr, lightmap.visibility.exr and lightmap.approximated.png "
                  "(see the one-asset form's --error-images)"},
    )
    bake_into: str = field(
        default="lightmap",
        metadata={"help": "lightmap: the baked asset's materials keep their PBR look and read the "
                  "lightmap through MOZ_lightmap (an RGBE8 PNG on TEXCOORD_1); basecolor: for viewers "
                  "with no lightmap support, each material becomes unlit (KHR_materials_unlit) with a "
                  "baseColor texture on TEXCOORD_1 of albedo x E / pi, times --exposure, sRGB",
                  "choices": BAKE_INTO},
    )
    exposure: float | None = field(
        default=None,
        metadata={"help": "multiplier of the outgoing radiance albedo x E / pi before it is clipped to "
                  "[0, 1] and sRGB-encoded (three.js's linear tone mapping): for --bake-into basecolor, "
                  "and the viewer's starting exposure; default: the brightest hundredth of the lit "
                  "texels reach white"},
    )
    keep_lights: bool = field(
        default=False,
        metadata={"help": "with --lightmap-content all, keep the baked lights in the baked asset "
                  "(a viewer then lights those surfaces twice: in the lightmap and in real time)"},
    )

    def validated(self, options: BakeOptions) -> "OutputOptions":
        """Return self when every option is in range and fits the bake `options`; raise
        OptionsError naming the first that is not."""
        _require(not self.error_images or options.bounces != 1,
                 "--error-images needs the second bounce (--bounces 2 or more)")
        _require(self.bake_into in BAKE_INTO, f"--bake-into must be lightmap or basecolor, got {self.bake_into!r}")
        if self.exposure is not None:
            _require(0 < self.exposure < float("inf"), f"--exposure must be a positive number, got {self.exposure}")
        _require(self.bake_into != "basecolor" or options.lightmap_content == "all",
                 "--bake-into basecolor needs --lightmap-content all: an unlit material shows no "
                 "real-time light")
        return self

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise OptionsError(message)
