"""baker: diffuse lightmaps for glTF assets (any number of bounces, emitting surfaces included).

    result = baker.bake("asset.glb", baker.BakeOptions(resolution=512))
    baker.write_outputs(result, "lightmap.exr", out_mesh="asset_baked.glb",
                        output=baker.OutputOptions(bake_into="lightmap"))
"""

__version__ = "0.1.0"

from .errors import BakeError, ExportError, OptionsError, SceneError, UnwrapError  # noqa: E402
from .options import BakeOptions, OutputOptions  # noqa: E402
from .pipeline import BakeResult, bake, write_outputs  # noqa: E402

__all__ = [
    "BakeError",
    "BakeOptions",
    "BakeResult",
    "ExportError",
    "OptionsError",
    "OutputOptions",
    "SceneError",
    "UnwrapError",
    "bake",
    "write_outputs",
]
