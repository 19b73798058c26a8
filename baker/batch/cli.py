"""`bake INPUT... --out-dir DIR` and `bake --manifest bake.toml`: the batch command line, a
thin layer over jobs / manifest and run_batch. baker.cli.main hands it every command line
with --out-dir or --manifest.

Exit codes: 0 every asset baked or was cached; 1 some failed (the others still finished;
the summary says which and why); 2 bad usage, found before anything baked.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from .. import __version__
from ..atomic import remove_stale_temporaries
from ..cli import _Parser, add_option_flags
from ..errors import OptionsError
from ..export import write_report
from ..options import BakeOptions, OutputOptions
from ..pipeline import check_output_paths
from .jobs import SETTINGS, jobs_from_inputs
from .local import default_jobs
from .manifest import jobs_from_manifest
from .run import BatchProgress, exit_code, run_batch


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="bake",
        allow_abbrev=False,  # --out (the one-asset form's) must not pass for --out-dir
        usage="bake INPUT... --out-dir DIR [options]\n       bake --manifest bake.toml [--out-dir DIR] [options]",
        description="Bake many assets: each into DIR/<stem>/ (lightmap.exr, <stem>.glb, report.json), "
        "skipping those whose inputs and settings did not change since their last bake.",
        epilog="exit codes: 0 every asset baked or was cached, 1 some failed (the others finished; see "
        "--summary), 2 bad usage (nothing baked)",
    )
    parser.add_argument("inputs", nargs="*", metavar="INPUT",
                        help="a .glb / .gltf file, a folder (searched, sub-folders too) or a glob")
    parser.add_argument("--out-dir", type=Path, metavar="DIR",
                        help="where each asset's folder DIR/<stem>/ goes (made if missing)")
    parser.add_argument("--manifest", type=Path, metavar="FILE",
                        help="a bake.toml listing the assets with their settings (README: Many assets)")
    parser.add_argument("--jobs", type=int, metavar="N",
                        help=f"assets baked at once, each in a worker process with its share of the cores "
                        f"(default: one per two cores, here {default_jobs()})")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="bake on a Dask cluster instead: its scheduler's address (tcp://host:8786) or "
                        "scheduler file; the workers must see the inputs and DIR at the same paths "
                        "(pip install 'baker[cluster]')")
    parser.add_argument("--split-texels", type=int, metavar="N", default=argparse.SUPPRESS,
                        help="with --scheduler: each asset's second bounce as N tasks over its texel tiles, "
                        "gathered into one lightmap (identical to a whole bake)")
    parser.add_argument("--force", action="store_true", help="bake every asset, cached or not")
    parser.add_argument("--summary", type=Path, metavar="FILE", help="write the batch's JSON summary here")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on stderr (failed assets and warnings still get one line each)")
    parser.add_argument("--lights", default=argparse.SUPPRESS, metavar="FILE",
                        help="JSON file of extra lights for every asset (see the one-asset form's --lights)")
    add_option_flags(parser, OutputOptions, explicit_only=True)
    add_option_flags(parser, BakeOptions, explicit_only=True)
    return parser


def run(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    settings = {key: getattr(args, key) for key in SETTINGS if hasattr(args, key)}
    if args.jobs is not None and args.jobs < 1:
        raise OptionsError(f"--jobs must be at least 1, got {args.jobs}")
    if args.jobs is not None and args.scheduler:
        raise OptionsError("--jobs is for local workers; on a cluster (--scheduler) its workers bake")
    if "split_texels" in settings and not args.scheduler:
        raise OptionsError("--split-texels splits bakes into cluster tasks: it needs --scheduler")
    if args.summary is not None:
        check_output_paths(args.summary)
    if args.manifest is not None:
        if args.inputs:
            raise OptionsError("give the inputs on the command line or in --manifest, not both")
        jobs = jobs_from_manifest(args.manifest, args.out_dir, settings)
    else:
        if args.out_dir is None:
            raise OptionsError("several inputs need --out-dir DIR")
        jobs = jobs_from_inputs(args.inputs, args.out_dir, settings)
    say = _Display(quiet=args.quiet)
    split = sum(job.split_texels > 1 for job in jobs)
    if split and not args.scheduler:
        say.line(f"warning: split_texels applies to cluster bakes (--scheduler): baking {split} asset(s) whole")
    started = time.perf_counter()
    with contextlib.ExitStack() as cluster:
        scheduler = None
        if args.scheduler is not None:
            from .cluster import connect

            scheduler = connect(args.scheduler)  # fails here, before anything bakes, if there is no cluster
            cluster.callback(scheduler.close)
        summaries = run_batch(jobs, workers=args.jobs, scheduler=scheduler, force=args.force, progress=say.progress)
    code = exit_code(summaries)
    counts = {status: sum(s["status"] == status for s in summaries) for status in ("baked", "cached", "failed")}
    seconds = time.perf_counter() - started
    if args.summary is not None:
        remove_stale_temporaries(args.summary)
        write_report(args.summary, {"assets": summaries, "counts": counts, "exit_code": code,
                                    "seconds": round(seconds, 3), "baker_version": __version__,
                                    "backend": f"dask {args.scheduler}" if args.scheduler else
                                    f"{args.jobs or default_jobs()} local worker(s)"})
    say.end(counts, seconds, args.summary)
    return code


class _Display:
    """Progress on stderr: a bar across the assets on a terminal, one line per finished asset
    otherwise (CI logs), nothing with --quiet but failures and warnings."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = not quiet and sys.stderr.isatty()
        self.drawn = False

    def progress(self, event: BatchProgress) -> None:
        entry = event.finished
        if entry is not None:
            name = entry["input"]
            if entry["status"] == "failed":
                self.line(f"error: {name}: {entry['error']}" if self.quiet or self.bar
                          else f"[{event.done}/{event.total}] {name}: failed: {entry['error']}")
            elif not self.quiet and not self.bar:
                self.line(f"[{event.done}/{event.total}] {name}: {_outcome(entry)}")
            for message in entry["warnings"] if entry["status"] == "baked" else ():
                self.line(f"warning: {name}: {message}")
        if self.bar:
            self._draw(event)

    def line(self, text: str) -> None:
        if self.drawn:
            print("\r\033[K", end="", file=sys.stderr)
        print(f"bake: {text}", file=sys.stderr, flush=True)
        self.drawn = False

    def end(self, counts: dict, seconds: float, summary: Path | None) -> None:
        if self.quiet:
            return
        if self.drawn:
            print(file=sys.stderr)
        where = f"; summary in {summary}" if summary else ""
        print(f"bake: {counts['baked']} baked, {counts['cached']} cached, {counts['failed']} failed in "
              f"{seconds:.1f} s{where}", file=sys.stderr, flush=True)

    def _draw(self, event: BatchProgress) -> None:
        width = 24
        filled = int(width * event.done / max(event.total, 1))
        counts = event.counts
        minutes, secs = divmod(int(event.elapsed), 60)
        running = f"  baking {', '.join(Path(name).stem for name in event.running)}" if event.running else ""
        print(f"\rbake: [{'#' * filled}{'.' * (width - filled)}] {event.done}/{event.total}  {counts['baked']} baked "
              f"{counts['cached']} cached {counts['failed']} failed  {minutes}:{secs:02d}{running}\033[K",
              end="", file=sys.stderr, flush=True)
        self.drawn = True


def _outcome(entry: dict) -> str:
    if entry["status"] == "cached":
        return "cached"
    methods = entry["methods"]
    how = ", ".join(str(methods[k]) for k in ("second_bounce", "indirect_visibility") if methods.get(k))
    return f"baked in {entry['seconds']:.2f} s ({how})"
