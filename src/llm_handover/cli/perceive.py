"""``llm-handover perceive --scene DIR --object NAME --out DIR [--json]``: object and part segmentation."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from llm_handover.cli.common import out_path

log = logging.getLogger(__name__)

HELP = "object and part segmentation of one scene, with 3D part geometry"


def register(sub) -> None:
    from llm_handover.cli.common import SEED_HELP
    from llm_handover.perception.object_segmentation import OBJECT_SEGMENTERS
    from llm_handover.perception.parts import PART_SEGMENTERS

    p = sub.add_parser("perceive", help=HELP, description=(
        "Object and part segmentation of one scene (with the part reasoning): writes object_mask.png and "
        "parts/<part>.png into --out in the scene layout; --json prints each part's 3D geometry."))
    p.add_argument("--scene", type=Path, required=True, help="scene folder (color.png, depth.png, intrinsics.json)")
    p.add_argument("--object", required=True, help="object name, e.g. hammer")
    p.add_argument("--parts", default=None, help="comma-separated part names (default: the class's parts)")
    p.add_argument("--out", type=out_path, required=True, help="output folder (scene layout)")
    p.add_argument("--json", action="store_true", help="print object and part geometry as JSON")
    p.add_argument("--segmenter", default="depth", choices=sorted(OBJECT_SEGMENTERS), help="object segmenter")
    p.add_argument("--parts-backend", default="learned", choices=sorted(PART_SEGMENTERS), help="stage-(a) part segmenter")
    p.add_argument("--seed", type=int, default=0, help=SEED_HELP)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from llm_handover.core.text import check_object_name, check_part_names
    from llm_handover.errors import InputError
    from llm_handover.io.outputs import prepare_output_dir
    from llm_handover.io.scene import load_scene
    from llm_handover.perception.perceive import perceive, write_perception

    obj = check_object_name(args.object)
    names = check_part_names(n.strip() for n in args.parts.split(",")) if args.parts else None
    if not 0 <= args.seed < 2**32:
        raise InputError(f"--seed {args.seed}: give an integer from 0 to 2**32 - 1")
    needs_gt = args.segmenter == "gt" or args.parts_backend in ("gt", "gt-degraded")
    scene = load_scene(args.scene, load_ground_truth=needs_gt)
    # never the scene folder (or another scene / an earlier output): io.outputs
    out = prepare_output_dir(args.out, inputs=[args.scene])
    res = perceive(
        scene.frame, obj, names, segmenter=args.segmenter, parts_backend=args.parts_backend, scene=scene, seed=args.seed
    )
    paths = write_perception(res, scene.frame, out)
    if args.json:
        d = res.to_dict()
        d["artifacts"] = paths
        from llm_handover.cli.common import print_json

        print_json(d)
    else:
        log.info("wrote %s", ", ".join(paths.values()))
    return 0
