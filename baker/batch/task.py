"""One asset of a batch, baked into its folder: the work a worker process or a cluster task
does, returning a small summary (the BakeResult stays in the worker and is dropped).

The folder's outputs are replaced in an order a kill at any moment cannot make look done:
report.json is removed, every other output is written (each under a temporary name, all
renamed once all are written: pipeline.write_outputs), outputs this bake does not make are
removed, and report.json, with the cache key, is written last.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
import traceback
import warnings

from ..asset_warnings import warning, warning_line
from ..errors import BakeError, BakeWarning
from ..export import write_report
from ..pipeline import BakeResult, bake, write_outputs
from .cache import output_sizes
from .jobs import AssetJob

STATUSES = ("baked", "cached", "failed")


def bake_job(job: AssetJob, record: dict) -> dict:
    """Bake `job`, write its outputs with the cache `record` (cache.cache_record) in its
    report, and return its summary; a bad asset or a bug ends in a failed summary, not an
    exception."""
    started = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", BakeWarning)
            result = bake(job.source, job.options, lights_file=job.lights_file, extra_lights=job.extra_lights)
        messages = [str(w.message) for w in caught if issubclass(w.category, BakeWarning)]
        report = write_job(job, result, record, messages)
    except Exception as exc:  # noqa: BLE001 (one asset's failure, whatever it is, is its summary)
        return failed_summary(job, exc, time.perf_counter() - started)
    return asset_summary(job, "baked", time.perf_counter() - started, report)


def write_job(job: AssetJob, result: BakeResult, record: dict, messages: list[str]) -> dict:
    """Write the outputs of a finished bake of `job` (see the module for the order); return
    its report."""
    job.folder.mkdir(parents=True, exist_ok=True)
    job.report.unlink(missing_ok=True)  # from here until the new report, the folder is not a finished bake
    paths = job.output_paths()
    report = write_outputs(result, paths["lightmap"], out_mesh=paths.get("mesh"), preview=paths.get("preview"),
                           output=job.outputs)
    # An atlas of several pages writes lightmap.<page>.exr each instead of lightmap.exr.
    written = [Path(page["path"]) for page in report["outputs"]["lightmaps"]]
    written += [path for kind, path in paths.items() if kind != "lightmap"]
    earlier_pages = set(job.folder.glob(f"{paths['lightmap'].stem}.*{paths['lightmap'].suffix}"))
    for stale in (set(job.every_output()) | earlier_pages) - set(written) - {job.report}:
        stale.unlink(missing_ok=True)  # left by a bake with other output options (or another atlas)
    # The bake's own warnings are in its report; a caught message that is not one of them joins them.
    said = {warning_line(entry) for entry in report.get("warnings", [])}
    report["warnings"] = report.get("warnings", []) + [warning("other", m) for m in messages if m not in said]
    report["cache"] = dict(record, outputs=output_sizes(written))
    write_report(job.report, report)
    return report


def asset_summary(job: AssetJob, status: str, seconds: float, report: dict) -> dict:
    """The summary entry of an asset baked or found in the cache, from its report."""
    second = report.get("second_bounce", {})
    files = {kind: str(path) for kind, path in job.output_paths().items()}
    pages = report.get("outputs", {}).get("lightmaps", [])
    if len(pages) > 1:  # an atlas of several pages: a lightmap file each
        files["lightmap"] = pages[0]["path"]
        files["lightmaps"] = [page["path"] for page in pages]
    return {
        "input": str(job.input),
        "status": status,
        "seconds": round(seconds, 4),
        "outputs": {**files, "report": str(job.report)},
        "methods": {
            "second_bounce": second.get("method", "none") if "skipped" not in second else "none",
            "indirect_visibility": second.get("visibility", {}).get("mode", "none"),
            "direct_shadows": report.get("direct_light", {}).get("direct_shadows"),
            "uv_source": report.get("lightmap", {}).get("uv_source"),
            "lightmap_format": report.get("outputs", {}).get("lightmap_format"),
            "bounces": report.get("bounces", {}).get("done"),
        },
        "second_bounce_error": second.get("error"),  # certified bound and visibility estimate
        "bounces_error": report.get("bounces", {}).get("error"),  # the same, over every bounce
        "error": None,
        "warnings": [warning_line(w) if isinstance(w, dict) else w for w in report.get("warnings", [])],
        "lightmap": {k: report.get("lightmap", {}).get(k) for k in ("width", "height", "texels_covered")},
    }


def failed_summary(job: AssetJob, error: BaseException | str, seconds: float) -> dict:
    """The summary entry of an asset that did not bake: `error` in one line."""
    if isinstance(error, BakeError):
        message = str(error)
    elif isinstance(error, BaseException):
        message = f"internal error: {type(error).__name__}: {error} (a bug in baker: please report it)"
    else:
        message = error
    entry = {"input": str(job.input), "status": "failed", "seconds": round(seconds, 4), "outputs": {},
             "methods": {}, "second_bounce_error": None, "error": " ".join(message.split()), "warnings": []}
    if isinstance(error, BaseException) and not isinstance(error, BakeError) and os.environ.get("BAKER_DEBUG"):
        entry["traceback"] = "".join(traceback.format_exception(error))
    return entry
