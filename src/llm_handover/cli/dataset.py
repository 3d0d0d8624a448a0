"""``llm-handover dataset {generate,show}`` — the synthetic RGB-D dataset (docs/dataset.md).

``generate --out DIR [--classes a,b] [--instances N] [--poses N] [--seed S] [--workers W]`` writes
``classes x instances x poses`` scenes (default 12 x 5 x 3 = 180) and ``index.json``. With
``--mesh PATH --object CLASS [--parts-from submeshes|face-labels:FILE]`` it renders a user mesh with
per-part sub-meshes (or a mesh plus per-face part labels) the same way; with ``--real-scans DIR`` it
renders the part-labelled real scans of ``DIR`` (``../shared/ext``). With ``--clutter [--scenes N]
[--objects 2-6]`` it writes cluttered scenes (target + distractors, ``instances.png``;
:mod:`llm_handover.datasets.clutter`).

``show DIR --out sheet.png [--max N] [--cols C] [--full] [--alpha A] [--classes a,b]`` draws a contact
sheet of the scenes with their ground-truth part masks overlaid; ``stats DIR [--json]`` prints scenes per
class, object image area and part visibility rates.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from llm_handover.cli.common import out_path


def _classes(text: str | None) -> list[str] | None:
    if text is None:
        return None
    return [c.strip().replace("_", " ") for c in text.split(",") if c.strip()]


def _check_counts(args: argparse.Namespace) -> None:
    """The counts and scale in range before anything is rendered, or InputError naming the flag."""
    import math

    from llm_handover.errors import InputError

    for flag, value, lo, hi in (("--seed", args.seed, 0, 2**32 - 1), ("--instances", args.instances, 1, 10000),
                                ("--poses", args.poses, 1, 1000), ("--workers", args.workers, 1, 256)):
        if value is not None and not lo <= value <= hi:
            raise InputError(f"{flag} {value}: give an integer from {lo} to {hi}")
    scale = getattr(args, "scale", 1.0)
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"--scale {scale}: give a positive factor (mesh units to metres)")


def run_generate(args: argparse.Namespace) -> int:
    from llm_handover.datasets import generate_dataset

    _check_counts(args)

    if getattr(args, "real_scans", None):
        from llm_handover.datasets.real_scans import generate_real_scans

        names = [n.strip() for n in args.classes.split(",") if n.strip()] if args.classes else None
        dirs = generate_real_scans(args.real_scans, args.out, names=names, poses=args.poses,
                                   seed=args.seed, workers=args.workers)
    elif getattr(args, "clutter", False):
        from llm_handover.datasets.clutter import ClutterConfig, generate_clutter_dataset

        from llm_handover.errors import InputError

        lo, _, hi = str(args.objects).partition("-")
        if not lo.isdigit() or not (hi or lo).isdigit():
            raise InputError(f"--objects must be MIN-MAX (e.g. 2-6), got {args.objects!r}")
        dirs = generate_clutter_dataset(args.out, args.scenes, classes=_classes(args.classes), seed=args.seed,
                                        workers=args.workers, config=ClutterConfig(n_objects=(int(lo), int(hi or lo))),
                                        alone=args.alone)
    elif getattr(args, "mesh", None):
        from llm_handover.datasets.importer import generate_from_mesh

        dirs = generate_from_mesh(args.mesh, args.object, args.out, parts_from=args.parts_from, poses=args.poses,
                                  seed=args.seed, scale=args.scale)
    else:
        dirs = generate_dataset(args.out, classes=_classes(args.classes), instances=args.instances, poses=args.poses,
                                seed=args.seed, workers=args.workers)
    sys.stdout.write(f"wrote {len(dirs)} scenes and {Path(args.out) / 'index.json'}\n")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from llm_handover.datasets.sheet import contact_sheet

    out = contact_sheet(args.data, args.out, max_scenes=args.max, cols=args.cols, crop=not args.full,
                        alpha=args.alpha, classes=_classes(args.classes))
    sys.stdout.write(f"{out}\n")
    return 0


def run_stats(args: argparse.Namespace) -> int:
    from llm_handover.cli.common import print_json
    from llm_handover.datasets.stats import dataset_stats, stats_markdown

    st = dataset_stats(args.data)
    if args.json:
        print_json(st)
    else:
        sys.stdout.write(stats_markdown(st))
    return 0


HELP = "generate or inspect the synthetic RGB-D part dataset"


def register(sub) -> None:
    from llm_handover.cli.common import SEED_HELP

    p = sub.add_parser("dataset", help=HELP, description=(
        "The synthetic RGB-D dataset of part-labelled tools (docs/dataset.md): generate it, draw a contact "
        "sheet of it, or count what it holds."))
    dsub = p.add_subparsers(dest="dataset_cmd", metavar="ACTION", required=True)
    g = dsub.add_parser("generate", help="render scenes + ground truth into --out (default 180 scenes)",
                        description="Render classes x instances x poses scenes (colour, depth, intrinsics, "
                                    "object and part masks, meshes) and index.json into --out; or a user mesh "
                                    "(--mesh), or the part-labelled real scans (--real-scans).")
    g.add_argument("--out", type=out_path, required=True, help="dataset folder to write")
    g.add_argument("--classes", default=None,
                   help="comma-separated classes (default: all 12), e.g. hammer,mug; with --real-scans: scan names")
    g.add_argument("--instances", type=int, default=5, help="instances per class (default 5)")
    g.add_argument("--poses", type=int, default=3, help="resting poses per instance (default 3)")
    g.add_argument("--seed", type=int, default=0, help=SEED_HELP)
    g.add_argument("--workers", type=int, default=None, help="worker processes (default: min(2, cores))")
    g.add_argument("--mesh", type=Path, default=None, help="render this user mesh instead (.obj/.ply/.glb/.stl)")
    g.add_argument("--object", default=None, help="class of --mesh (catalog spelling, e.g. 'spraying bottle')")
    g.add_argument("--parts-from", default="submeshes",
                   help="how --mesh names its parts: 'submeshes' (sub-mesh/group names = part names) or "
                        "'face-labels:FILE' (one part name or index per face; .txt/.json/.npy)")
    g.add_argument("--scale", type=float, default=1.0, help="multiply --mesh coordinates by this to get metres")
    g.add_argument("--real-scans", type=Path, default=None,
                   help="render the part-labelled real scans found in this folder (../shared/ext)")
    g.add_argument("--clutter", action="store_true",
                   help="cluttered scenes: the target (a class of --classes) plus distractors, with instances.png")
    g.add_argument("--scenes", type=int, default=60, help="with --clutter: number of scenes (default 60)")
    g.add_argument("--alone", action="store_true",
                   help="with --clutter: the same scenes with the target only (the single-object counterparts)")
    g.add_argument("--objects", default="2-6", help="with --clutter: objects per scene, MIN-MAX (default 2-6)")
    g.set_defaults(func=run_generate)
    s = dsub.add_parser("show", help="contact sheet of a dataset with part masks overlaid",
                        description="Draw thumbnails of a dataset's scenes with their ground-truth part masks "
                                    "overlaid into one PNG.")
    s.add_argument("data", type=Path, help="dataset folder (with index.json)")
    s.add_argument("--out", type=Path, required=True, help="PNG to write")
    s.add_argument("--max", type=int, default=180, help="at most this many scenes (default 180)")
    s.add_argument("--cols", type=int, default=12, help="thumbnails per row (default 12)")
    s.add_argument("--full", action="store_true", help="show full frames instead of crops around the object")
    s.add_argument("--alpha", type=float, default=0.35, help="opacity of the part colours (0 = plain images)")
    s.add_argument("--classes", default=None, help="only these classes (comma-separated)")
    s.set_defaults(func=run_show)
    t = dsub.add_parser("stats", help="scenes per class, object image area, part visibility rates",
                        description="Print scenes per class, object image area and part visibility rates "
                                    "of a dataset (Markdown, or JSON with --json).")
    t.add_argument("data", type=Path, help="dataset folder (with index.json)")
    t.add_argument("--json", action="store_true", help="print JSON instead of a Markdown table")
    t.set_defaults(func=run_stats)
