"""`bake asset.glb --out lightmap.exr`: the command line, a thin layer over baker.bake.

Exit codes: 0 the bake and every output succeeded; 2 bad input or options (one line on
stderr, no output file left behind); 1 an internal error (a bug in baker: please report it).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import warnings
from pathlib import Path

from .errors import BakeError, BakeWarning, OptionsError
from .options import BakeOptions, OutputOptions
from .pipeline import bake, check_output_paths, write_outputs

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2
ONE_ASSET_OUTPUT_FLAGS = ("float", "mesh", "preview", "error_images")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not usage + message
        raise OptionsError(f"{message} (bake --help lists the options)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="bake",
        description="Bake diffuse global illumination of a glTF asset into an HDR lightmap.",
        epilog="exit codes: 0 success, 2 bad input or options, 1 internal error. "
        "Many assets: bake INPUT... --out-dir DIR, or bake --manifest bake.toml "
        "(bake --out-dir DIR --help lists the batch options)",
    )
    parser.add_argument("asset", type=Path, help="the .glb or .gltf asset to bake")
    parser.add_argument("--out", type=Path, required=True, help="lightmap to write (.exr)")
    parser.add_argument("--out-mesh", type=Path,
                        help="baked asset to write (.glb); default: beside --out, named after it")
    parser.add_argument("--no-mesh", action="store_true", help="do not write the baked asset")
    parser.add_argument("--report", type=Path, help="write a JSON bake report here")
    parser.add_argument("--preview", type=Path, help="write a tone-mapped PNG of the lightmap here")
    parser.add_argument("--lights", type=Path,
                        help='JSON file of extra lights: {"lights": [KHR_lights_punctual light + '
                        '"translation", "direction" or "rotation"]}')
    parser.add_argument("--error-images", action="store_true",
                        help="also write <out>.bound.exr (each texel's certified bound of the tree's "
                        "approximation, relative to its unoccluded second bounce, with rays of the nodes not "
                        "pruned as blocked), <out>.visibility.exr (the "
                        "estimated visibility error, relative, where rays were cast) and <out>.approximated.png "
                        "(texels the tree gather approximated)")
    parser.add_argument("--compare-reference", action="store_true",
                        help="also run the Monte Carlo reference (baker.reference, Embree) and put the "
                        "lightmap's relative RMSE and 95th-percentile error against it, with its noise, "
                        "in the report")
    parser.add_argument("--reference-samples", type=int, default=4096,
                        help="most samples per texel the reference takes (default 4096; it stops early once "
                        "95%% of its texels have a standard error under 0.5%%)")
    parser.add_argument("--reference-texels", type=int, default=4096,
                        help="texels the reference estimates, drawn at random (default 4096; 0: all): "
                        "their error statistics estimate the whole lightmap's at a fraction of the cost")
    parser.add_argument("--float", action="store_true",
                        help="write 32-bit float instead of half float")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_option_flags(parser)
    # The outputs' switches that the one-asset form names by path or has flags of its own for
    # (--no-mesh, --preview PATH, --float, --error-images) are the batch's alone.
    add_option_flags(parser, OutputOptions, skip=ONE_ASSET_OUTPUT_FLAGS)
    return parser


def add_option_flags(parser: argparse.ArgumentParser, options_class=BakeOptions, explicit_only: bool = False,
                     skip: tuple[str, ...] = ()) -> None:
    """A flag for every field of `options_class` (BakeOptions, OutputOptions) that has a help
    text and is not in `skip`, named after the field: `--no-<name>` where its default is True.
    With explicit_only a flag not given sets nothing (its help still shows the default), so a
    caller can tell the options given from the defaults."""
    for f in dataclasses.fields(options_class):
        help_text = f.metadata.get("help")
        if help_text is None or f.name in skip:
            continue
        name = f.name.replace("_", "-")
        unset = {"default": argparse.SUPPRESS} if explicit_only else {}
        if isinstance(f.default, bool):
            parser.add_argument(f"--no-{name}" if f.default else f"--{name}", dest=f.name,
                                action="store_false" if f.default else "store_true", help=help_text, **unset)
        elif "nargs" in f.metadata:  # R G B
            default = " ".join(f"{v:g}" for v in f.default)
            parser.add_argument(f"--{name}", dest=f.name, type=float, nargs=f.metadata["nargs"],
                                metavar=("R", "G", "B"), help=f"{help_text} (default {default})",
                                **(unset or {"default": f.default}))
        else:
            kind = {"float": float, "float | None": float, "str": str, "str | None": str,
                    "int | str": _count_or_word}.get(f.type, int)
            default = "" if f.default is None else f" (default {f.default})"
            parser.add_argument(f"--{name}", dest=f.name, type=kind, help=help_text + default,
                                choices=f.metadata.get("choices"), **(unset or {"default": f.default}))


def _count_or_word(text: str) -> int | str:
    """An integer, or a word such as --bounces' auto (BakeOptions.validated checks which words)."""
    try:
        return int(text)
    except ValueError:
        return text


def main(argv: list[str] | None = None) -> int:
    """`bake`: one asset (`bake asset.glb --out lightmap.exr`), or a batch where --out-dir or
    --manifest is given (baker/batch/cli.py)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(arg.split("=")[0] in ("--out-dir", "--manifest") for arg in argv):
        from .batch.cli import run as run_batch

        return run_command(run_batch, argv)
    return run_command(_run, argv)


def run_command(run, argv: list[str]) -> int:
    """run(argv) -> exit code, with every failure turned into one line on stderr and its code."""
    try:
        return run(argv)
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except BakeError as exc:
        print(f"bake: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("bake: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, the traceback only on request
        if os.environ.get("BAKER_DEBUG"):
            raise
        print(f"bake: internal error: {type(exc).__name__}: {exc} (BAKER_DEBUG=1 shows where)", file=sys.stderr)
        return EXIT_INTERNAL


def _run(argv) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.asset.is_dir():
        raise OptionsError(f"{args.asset} is a folder: bake the assets in it with --out-dir DIR")
    options = BakeOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(BakeOptions)
                             if hasattr(args, f.name)}).validated()
    output = OutputOptions(float=args.float, mesh=not args.no_mesh, preview=args.preview is not None,
                           error_images=args.error_images,
                           **{f.name: getattr(args, f.name) for f in dataclasses.fields(OutputOptions)
                              if f.name not in ONE_ASSET_OUTPUT_FLAGS}).validated(options)
    if args.out.suffix.lower() != ".exr":
        raise OptionsError(f"--out must name an .exr file, got {args.out}")
    out_mesh = None if args.no_mesh else (args.out_mesh or args.out.with_suffix(".glb"))
    if out_mesh is not None and out_mesh.suffix.lower() != ".glb":
        raise OptionsError(f"--out-mesh must name a .glb file, got {out_mesh}")
    if args.preview is not None and args.preview.suffix.lower() != ".png":
        raise OptionsError(f"--preview must name a .png file, got {args.preview}")
    check_output_paths(args.out, out_mesh, args.report, args.preview)
    if args.compare_reference and options.falloff != "physical":
        raise OptionsError("--compare-reference compares physical light (--falloff physical)")
    if args.reference_samples < 2:
        raise OptionsError(f"--reference-samples must be at least 2, got {args.reference_samples}")
    if args.reference_texels < 0:
        raise OptionsError(f"--reference-texels must not be negative, got {args.reference_texels}")
    if out_mesh is not None and out_mesh.resolve() == args.asset.resolve():
        raise OptionsError(f"--out-mesh {out_mesh} would overwrite the input asset")

    progress = None
    if not args.quiet and sys.stderr.isatty():
        def progress(stage: str, fraction: float, message: str) -> None:
            # A terminal: the start of a stage is overwritten by its end, one line per stage.
            end = "\n" if message.startswith("done") else ""
            print(f"\rbake: [{fraction * 100:3.0f}%] {stage}: {message}\033[K", end=end, file=sys.stderr, flush=True)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BakeWarning)
        result = bake(args.asset, options, lights_file=args.lights, progress=progress)
    _print_warnings(caught)
    if args.compare_reference:
        result.report["reference"] = _compare_reference(result, args.reference_samples, args.reference_texels)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BakeWarning)
        report = write_outputs(result, args.out, out_mesh=out_mesh, report=args.report, preview=args.preview,
                               output=output)
    _print_warnings(caught)
    if progress:
        lm = report["lightmap"]
        print(f"bake: wrote {args.out} ({lm['width']}x{lm['height']}, {report['outputs']['lightmap_format']}, "
              f"{lm['texels_covered']} texels baked)" + (f" and {out_mesh}" if out_mesh else ""), file=sys.stderr)
    return EXIT_OK


def _print_warnings(caught) -> None:
    for warning in caught:  # one line each, even with --quiet: the bake differs from what was asked
        if issubclass(warning.category, BakeWarning):
            print(f"bake: warning: {warning.message}", file=sys.stderr)


def _compare_reference(result, samples: int, texels: int) -> dict:
    from .visibility import embree_missing

    missing = embree_missing()
    if missing:
        raise OptionsError(f"--compare-reference needs Embree, but {missing}")
    from .asset_warnings import warning, warning_line
    from .reference import compare, reference

    used = {inst.material for inst in result.scene.instances}
    special = [m.name for i, m in enumerate(result.scene.materials) if i in used and (m.see_through or m.double_sided)]
    if special:
        entry = warning("reference_opaque_one_sided", (
            f"--compare-reference treats every surface as opaque and one-sided, and material(s) "
            f"{', '.join(repr(n) for n in special[:4])} are not: the comparison is off where they matter"))
        result.report["warnings"] = result.report.get("warnings", []) + [entry]
        print(f"bake: warning: {warning_line(entry)}", file=sys.stderr)
    return compare(result, reference(result, noise=0.005, max_samples=samples, round_samples=min(16, samples),
                                     texels=texels or None))


if __name__ == "__main__":
    sys.exit(main())
