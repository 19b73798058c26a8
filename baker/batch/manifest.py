"""`bake --manifest bake.toml`: a batch's assets and their settings in one file (TOML, read
with the standard library's tomllib).

    out_dir = "baked"               # where DIR/<stem>/ go; --out-dir overrides it
    [defaults]                      # every asset's settings
    resolution = 512
    lights = "lights/sun.json"      # a --lights file, or lights inline (below)
    [[asset]]
    input = "props/crate.glb"       # a file, a folder or a glob
    resolution = 256                # this asset's own settings
    [[asset.lights]]                # inline lights: entries as a lights file lists them
    type = "point"
    intensity = 40
    translation = [0, 3, 0]

Paths are relative to the manifest's folder. A setting is a BakeOptions or OutputOptions
field by its name (`light_resolution`, `gather`, `float`, `mesh`, `preview`, ...), `lights`
or `split_texels`. Each asset's settings are, from the weakest: baker's defaults,
`[defaults]`, the options given on the command line, its own `[[asset]]` entry; an asset that
several entries name takes the last one's.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import OptionsError
from .jobs import AssetJob, check_settings, expand_input, make_jobs

_TOP_LEVEL = ("out_dir", "defaults", "asset")


def jobs_from_manifest(path: str | Path, out_dir: Path | None = None, settings: dict | None = None) -> list[AssetJob]:
    """The jobs a manifest lists. out_dir (the command line's) overrides the manifest's;
    `settings` are the options given on the command line (see the module for their order)."""
    path = Path(path)
    manifest = _read(path)
    base = path.parent
    unknown = sorted(set(manifest) - set(_TOP_LEVEL))
    if unknown:
        raise OptionsError(f"{path}: unknown key '{unknown[0]}' (a manifest has {', '.join(_TOP_LEVEL)})")
    if out_dir is None:
        if "out_dir" not in manifest:
            raise OptionsError(f"{path}: no out_dir, and no --out-dir on the command line")
        if not isinstance(manifest["out_dir"], str):
            raise OptionsError(f"{path}: out_dir must be a string (a folder)")
        out_dir = base / manifest["out_dir"]
    defaults = _table(manifest.get("defaults", {}), f"{path}: [defaults]")
    common = {**check_settings(defaults, f"{path}: [defaults]", base), **(settings or {})}
    assets = manifest.get("asset", [])
    if not isinstance(assets, list) or not assets:
        raise OptionsError(f"{path}: lists no asset (add [[asset]] tables with an input)")
    entries = []
    for number, asset in enumerate(assets, 1):
        asset = dict(_table(asset, f"{path}: asset {number}"))
        text = asset.pop("input", None)
        if not isinstance(text, str):
            raise OptionsError(f"{path}: asset {number} has no input (a file, folder or glob)")
        own = check_settings(asset, f"{path}: asset {number} ({text})", base)
        try:
            found = expand_input(text, out_dir, base)
        except OptionsError as exc:
            raise OptionsError(f"{path}: asset {number}: {exc}") from None
        entries += [(source, shown, {**common, **own}) for source, shown in found]
    return make_jobs(entries, out_dir)


def _read(path: Path) -> dict:
    if not path.is_file():
        raise OptionsError(f"--manifest {path}: no such file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise OptionsError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise OptionsError(f"{path}: not valid TOML ({exc})") from None


def _table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise OptionsError(f"{where} must be a table")
    return value
