"""Which assets a batch bakes, where their outputs go and with which settings.

A job is one asset: its options, output options and lights, and its folder `DIR/<stem>/`.
Inputs are files (taken as they are), folders (searched, sub-folders too, for `.glb` and
`.gltf`, skipping hidden entries and the output folder) and globs (their `.glb` / `.gltf`
matches, and the folders they match searched as above). Everything that would stop a batch
is found here, before anything bakes: missing inputs, two assets of the same stem, settings
out of range.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import OptionsError
from ..lights import lights_from_entries, load_lights_file
from ..options import SKIES, BakeOptions, OutputOptions
from ..pipeline import error_image_paths

ASSET_SUFFIXES = (".glb", ".gltf")
LIGHTMAP, REPORT, PREVIEW = "lightmap.exr", "report.json", "preview.png"
MAX_SPLIT = 4096
# Settings an asset can be given besides BakeOptions' and OutputOptions' fields.
_JOB_FIELDS = {"lights", "split_texels"}
_BAKE_FIELDS = {f.name: f for f in dataclasses.fields(BakeOptions)}
_OUTPUT_FIELDS = {f.name: f for f in dataclasses.fields(OutputOptions)}
SETTINGS = (*_BAKE_FIELDS, *_OUTPUT_FIELDS, *sorted(_JOB_FIELDS))


@dataclass(frozen=True)
class AssetJob:
    """One asset of a batch. Paths are absolute (workers elsewhere read them as they are)
    except `input`, the asset as the command line or the manifest named it."""

    input: Path
    source: Path  # the .glb / .gltf
    folder: Path  # DIR/<stem>/, where every output of the asset goes
    options: BakeOptions
    outputs: OutputOptions = OutputOptions()
    lights_file: Path | None = None  # a --lights JSON file, added to the asset's lights
    extra_lights: tuple = ()  # lights file entries given inline (a manifest's), added too
    split_texels: int = 1  # on a cluster: the second bounce as this many tasks over texel tiles

    @property
    def stem(self) -> str:
        return self.source.stem

    @property
    def report(self) -> Path:
        return self.folder / REPORT

    def output_paths(self) -> dict[str, Path]:
        """The files a bake of this job writes besides report.json, by kind."""
        lightmap = self.folder / LIGHTMAP
        paths = {"lightmap": lightmap}
        if self.outputs.mesh:
            paths["mesh"] = self.folder / f"{self.stem}.glb"
        if self.outputs.preview:
            paths["preview"] = self.folder / PREVIEW
        if self.outputs.error_images:
            paths["bound"], paths["visibility"], paths["approximated"] = error_image_paths(lightmap)
        return paths

    def every_output(self) -> list[Path]:
        """Every file a bake of this asset may write, under any output options."""
        lightmap = self.folder / LIGHTMAP
        return [lightmap, self.folder / f"{self.stem}.glb", self.folder / PREVIEW, *error_image_paths(lightmap),
                self.report]


def jobs_from_inputs(inputs: list[str], out_dir: Path, settings: dict | None = None) -> list[AssetJob]:
    """The jobs of `bake INPUT... --out-dir DIR`: every asset the inputs name, with `settings`
    (option names to values, see `SETTINGS`; a lights file path relative to the working folder)."""
    if not inputs:
        raise OptionsError("no input: name .glb / .gltf files, folders or globs, or give --manifest")
    settings = check_settings(settings or {}, "the command line", Path.cwd())
    entries = [(source, shown, settings) for text in inputs for source, shown in expand_input(text, out_dir)]
    return make_jobs(entries, out_dir)


def expand_input(text: str, out_dir: Path, base: Path | None = None) -> list[tuple[Path, Path]]:
    """[(absolute path, path as shown)] of the assets one input names; `base` is the folder a
    relative input is read from (the working folder by default)."""
    shown = Path(text)
    path = shown if base is None or shown.is_absolute() else base / shown
    if any(c in text for c in "*?["):
        import glob

        found = []
        for match in sorted(glob.glob(str(path), recursive=True)):
            match = Path(match)
            if match.is_dir():
                found += _search(match, out_dir)
            elif match.suffix.lower() in ASSET_SUFFIXES and not _inside(match, out_dir):
                found.append(match)
        if not found:
            raise OptionsError(f"{text}: matches no .glb or .gltf file")
        return [(p.resolve(), p) for p in found]
    if path.is_dir():
        found = _search(path, out_dir)
        if not found:
            raise OptionsError(f"{text}: the folder holds no .glb or .gltf file")
        return [(p.resolve(), p) for p in found]
    if not path.exists():
        raise OptionsError(f"{text}: no such file or folder")
    return [(path.resolve(), path)]


def make_jobs(entries: list[tuple[Path, Path, dict]], out_dir: Path) -> list[AssetJob]:
    """Jobs from (absolute source, shown path, checked settings) entries, in order: a file
    named again is baked once, with the settings of the last entry that names it; two assets
    whose outputs would share a folder are an error, as is an output that would overwrite an
    input."""
    out_dir = out_dir.resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise OptionsError(f"--out-dir {out_dir} is a file, not a folder")
    jobs: dict[Path, AssetJob] = {}
    for source, shown, settings in entries:
        jobs[source] = _job(source, shown, out_dir, settings)
    by_folder: dict[str, list[AssetJob]] = {}
    for job in jobs.values():
        # Folders compared regardless of case: outputs often move to case-insensitive disks.
        by_folder.setdefault(job.stem.casefold(), []).append(job)
    for same in by_folder.values():
        if len(same) > 1:
            names = " and ".join(str(job.input) for job in same)
            raise OptionsError(f"{names} would all bake into {same[0].folder}{os.sep}: assets of one batch need "
                               "different file names (stems)")
    for job in jobs.values():
        if job.source in [p.resolve() for p in job.every_output()]:
            raise OptionsError(f"{job.input}: its baked outputs would overwrite it (it is inside --out-dir)")
    return list(jobs.values())


def check_settings(settings: dict, where: str, base: Path) -> dict:
    """`settings` with every key known and every value of its option's type; a lights file
    path made absolute against `base` and read, inline lights read (errors name `where`)."""
    checked = {}
    for key, value in settings.items():
        if key not in SETTINGS:
            close = difflib.get_close_matches(key.replace("-", "_"), SETTINGS, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise OptionsError(f"{where}: unknown setting '{key}'{hint}")
        checked[key] = _checked_value(key, value, where, base)
    return checked


def _checked_value(key, value, where, base):
    if key == "lights":
        if isinstance(value, (str, Path)):
            path = Path(value) if Path(value).is_absolute() else base / value
            load_lights_file(path)  # a bad lights file is bad usage: found before baking
            return path.resolve()
        if isinstance(value, list) and all(isinstance(entry, dict) for entry in value):
            lights_from_entries(value, f"{where}: lights")
            return tuple(value)
        raise OptionsError(f"{where}: lights must be a lights file's path or a list of lights, got {value!r}")
    if key == "sky":  # uniform, gradient, or an environment image: read from `base` like a lights file
        if not isinstance(value, str):
            raise OptionsError(f"{where}: sky must be uniform, gradient or an image's path, got {value!r}")
        if value in SKIES:
            return value
        path = Path(value) if Path(value).is_absolute() else base / value
        if not path.is_file():
            raise OptionsError(f"{where}: sky {value}: no such file")
        return str(path.resolve())
    if key == "split_texels":
        if not _is_int(value) or not 1 <= value <= MAX_SPLIT:
            raise OptionsError(f"{where}: split_texels must be an integer from 1 to {MAX_SPLIT}, got {value!r}")
        return value
    kind = _kind_of(key)
    if kind == "tuple":
        if not (isinstance(value, (list, tuple)) and len(value) == 3 and all(_is_int(c) or isinstance(c, float)
                                                                           for c in value)):
            raise OptionsError(f"{where}: {key} must be three numbers R G B, got {value!r}")
        return tuple(float(c) for c in value)
    ok = {"bool": isinstance(value, bool), "int": _is_int(value), "str": isinstance(value, str),
          "int | str": _is_int(value) or isinstance(value, str)}.get(
        kind, (_is_int(value) or isinstance(value, float)))  # float, float | None
    if not ok:
        wanted = {"bool": "true or false", "int": "an integer", "str": "a string",
                  "int | str": "an integer or a word"}.get(kind, "a number")
        raise OptionsError(f"{where}: {key} must be {wanted}, got {value!r}")
    return float(value) if kind.startswith("float") else value


def _kind_of(key: str) -> str:
    """The type of an option field, as its annotation names it ("int", "float | None", "tuple", ...)."""
    return (_BAKE_FIELDS.get(key) or _OUTPUT_FIELDS[key]).type


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _job(source: Path, shown: Path, out_dir: Path, settings: dict) -> AssetJob:
    where = str(shown)
    try:
        options = BakeOptions(**{k: v for k, v in settings.items() if k in _BAKE_FIELDS}).validated()
        outputs = OutputOptions(**{k: v for k, v in settings.items() if k in _OUTPUT_FIELDS}).validated(options)
    except OptionsError as exc:
        raise OptionsError(f"{where}: {exc}") from None
    lights = settings.get("lights")
    return AssetJob(input=shown, source=source, folder=out_dir / source.stem, options=options, outputs=outputs,
                    lights_file=lights if isinstance(lights, Path) else None,
                    extra_lights=lights if isinstance(lights, tuple) else (),
                    split_texels=settings.get("split_texels", 1))


def _search(folder: Path, out_dir: Path) -> list[Path]:
    """Every .glb / .gltf under `folder`, sorted, leaving out hidden entries (a killed write's
    temporary files among them) and whatever lies in the output folder."""
    found = []
    for root, dirs, files in os.walk(folder):
        root = Path(root)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not _inside(root / d, out_dir))
        found += [root / f for f in sorted(files)
                  if not f.startswith(".") and Path(f).suffix.lower() in ASSET_SUFFIXES]
    return found


def _inside(path: Path, folder: Path) -> bool:
    return path.resolve().is_relative_to(folder.resolve())
