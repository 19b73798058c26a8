"""The batch step: many assets baked into DIR/<stem>/ folders, cached, resumable, on local
worker processes or a Dask cluster. It sits beside the pipeline and calls its public API.

    jobs = baker.batch.jobs_from_inputs(["assets/"], Path("out"), {"resolution": 512})
    summaries = baker.batch.run_batch(jobs, workers=2)   # or scheduler="tcp://host:8786"

jobs.py (what to bake) and manifest.py (bake.toml), cache.py (what makes an asset done),
task.py (one asset into its folder), run.py (the batch), local.py (worker processes),
cluster.py (Dask, and second bounces split into texel-tile tasks), cli.py (the command line).
"""

from .jobs import AssetJob, jobs_from_inputs
from .manifest import jobs_from_manifest
from .run import BatchProgress, exit_code, run_batch

__all__ = ["AssetJob", "BatchProgress", "exit_code", "jobs_from_inputs", "jobs_from_manifest", "run_batch"]
