"""``llm-handover perceive --scene DIR --object NAME --out DIR [--json]``: object and part segmentation."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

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
    p.add_argument("--out", type=Path, required=True, help="output folder (scene layout)")
    p.add_argument("--json", action="store_true", help="print object and part geometry as JSON")
    p.add_argument("--segmenter", default="depth", choices=sorted(OBJECT_SEGMENTERS), help="object segmenter")
    p.add_argument("--parts-backend", default="geometric", choices=sorted(PART_SEGMENTERS), help="stage-(a) part segmenter")
    p.add_argument("--seed", type=int, default=0, help=SEED_HELP)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from llm_handover.io.scene import load_scene
    from llm_handover.perception.perceive import perceive, write_perception

    needs_gt = args.segmenter == "gt" or args.parts_backend in ("gt", "gt-degraded")
    scene = load_scene(args.scene, load_ground_truth=needs_gt)
    names = [n for n in args.parts.split(",")] if args.parts else None
    res = perceive(
        scene.frame, args.object, names, segmenter=args.segmenter, parts_backend=args.parts_backend, scene=scene, seed=args.seed
    )
    paths = write_perception(res, scene.frame, args.out)
    if args.json:
        d = res.to_dict()
        d["artifacts"] = paths
        from llm_handover.cli.common import print_json

        print_json(d)
    else:
        log.info("wrote %s", ", ".join(paths.values()))
    return 0
