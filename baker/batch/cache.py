"""The batch's cache: an asset whose inputs and settings have not changed since its last bake
is not baked again.

Its key is a SHA-256 over the content of the glTF and of every file its buffers and images
name, the lights (the --lights file's content, or the inline entries), an environment sky
image's content, every BakeOptions and
OutputOptions field, and baker's version with a digest of its own source and the versions
of the libraries that shape the outputs. Content, not time stamps: a checkout or a copy
that only touches files keeps its cache, and a change of any byte bakes again.

The key is recorded in the asset's report.json (its `cache` entry), which is written last,
after every other output is in place, and removed before any output is replaced: a report
whose key matches and whose outputs are all there with the sizes it recorded is a finished
bake, whatever was killed when.
"""

from __future__ import annotations

import functools
import hashlib
import json
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote

from .. import __version__
from ..errors import SceneError
from ..gltf_document import parse_gltf_json
from ..options import SKIES
from .jobs import AssetJob

# The libraries whose version can change what a bake writes (the atlas, the kernels' code, the EXR).
LIBRARIES = ("numpy", "numba", "xatlas", "OpenImageIO", "embreex")


def cache_record(job: AssetJob) -> dict:
    """What the key of `job` is made of, and the key: a plain dict for report.json."""
    record = {
        "inputs": {name: _file_digest(path) for name, path in input_files(job.source).items()},
        "lights": _lights_digest(job),
        "sky": _sky_digest(job),
        "options_digest": job.options.digest(),
        "output_options": job.outputs.as_dict(),
        **toolchain(),
    }
    key = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()
    return {"key": key, **record}


def cached_report(job: AssetJob, key: str) -> dict | None:
    """The report of the finished bake of `job` under `key`, or None if there is none (no
    report, another key, or an output missing or of another size than it was written)."""
    try:
        report = json.loads(job.report.read_text(encoding="utf-8"))
        cache = report["cache"]
        if cache["key"] != key:
            return None
        for name, size in cache["outputs"].items():
            if (job.folder / name).stat().st_size != size:
                return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return report


def output_sizes(paths) -> dict[str, int]:
    """{file name: size in bytes} of written outputs, for the report's cache entry."""
    return {Path(p).name: Path(p).stat().st_size for p in paths}


def input_files(source: Path) -> dict[str, Path]:
    """{name relative to the asset's folder: path} of the glTF and every external file its
    buffers and images name (data URIs and the GLB's own chunk are inside it). A file that
    cannot be parsed is keyed by itself alone: its bake fails, and a failure is not cached."""
    files = {source.name: source}
    try:
        gltf = parse_gltf_json(source.read_bytes(), source)
    except (OSError, SceneError):
        return files
    for item in [*gltf.get("buffers", []), *gltf.get("images", [])]:
        uri = item.get("uri") if isinstance(item, dict) else None
        if isinstance(uri, str) and not uri.startswith("data:"):
            files[unquote(uri)] = source.parent / unquote(uri)
    return files


@functools.cache
def toolchain() -> dict:
    """baker's version, a digest of its source (a changed baker bakes again, released or not)
    and the versions of LIBRARIES."""
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return {"baker_version": __version__, "baker_source": digest.hexdigest()[:16],
            "libraries": {name: _version(name) for name in LIBRARIES}}


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _file_digest(path: Path) -> str:
    try:
        with open(path, "rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return "missing"


def _sky_digest(job: AssetJob) -> str | None:
    """An environment image's content (the options name its path alone)."""
    sky = job.options.sky
    return None if sky is None or sky in SKIES else _file_digest(Path(sky))


def _lights_digest(job: AssetJob) -> str | None:
    if job.lights_file is not None:
        return _file_digest(job.lights_file)
    if job.extra_lights:
        return hashlib.sha256(json.dumps(list(job.extra_lights), sort_keys=True).encode()).hexdigest()
    return None
