"""``llm-handover run``: the whole pipeline on one scene (or explicit colour/depth/intrinsics files)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from llm_handover.cli.common import add_llm_arguments, out_path, print_lines

HELP = "run the pipeline on one RGB-D image"


def add_pipeline_arguments(p: argparse.ArgumentParser) -> None:
    from llm_handover.cli.common import SEED_HELP

    p.add_argument("--task", required=True, help='task text, e.g. "hand me the hammer, I want to hit a nail"')
    p.add_argument("--object", dest="object_name", help="object name (default: read from the task text)")
    p.add_argument("--out", type=out_path, help="run folder (default: runs/<timestamp>)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML / YAML / JSON file of config overrides, or a run folder's config.json (reruns it); "
                        "the flags below override it (docs/architecture.md)")
    p.add_argument("--reasoner", help="reasoner backend (default: the embedded offline reasoner)")
    p.add_argument("--segmenter", default=None, help="object segmentation backend: depth | gt | langsam (default: depth)")
    p.add_argument("--parts-backend", default=None,
                   help="part segmentation: learned | geometric | gt | gt-degraded | vlpart (default: learned, which "
                        "falls back to geometric outside its 12 classes or when unsure)")
    p.add_argument("--no-part-reasoning", action="store_true", help="skip stage 3(b)")
    # defaults None: a flag given on the command line goes over --config; the defaults are the config's
    p.add_argument("--grasp-backend", default=None, help="antipodal | vn-edgegrasp (parameters from $LLM_HANDOVER_EDGEGRASP_DIR; default: antipodal)")
    p.add_argument("--selector", default=None,
                   help="llm | llm-nG | llm-nH | heuristic | planner | random (default: llm)")
    p.add_argument("--k", type=int, default=None, help="diverse candidates given to the selector (default: 10)")
    p.add_argument("--seed", type=int, default=None, help=SEED_HELP + " (default: 0)")
    p.add_argument("--no-constraints", action="store_true", help="paper's handover rule only (no task-aware constraints)")
    p.add_argument("--simulate", action="store_true", help="also execute the grasp and handover in PyBullet")
    add_llm_arguments(p)
    p.add_argument("--target-pixel", default=None, metavar="U,V",
                   help="pixel (column u, row v) on the object meant, when several objects are on the table")
    p.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE.rrd", type=str,
                   help="also write a Rerun recording of the run (RGB, depth, cloud, parts, grasps, handover "
                        "pose with their frames; open with `rerun FILE.rrd`); FILE defaults to <run folder>/run.rrd; "
                        "needs the [rerun] extra")
    p.add_argument("--complete-back", action="store_true",
                   help="grasp on the object's unseen back mirrored from its front (perception.completion; off by default)")


def register(sub) -> None:
    p = sub.add_parser("run", help=HELP, description=(
        "Run the whole pipeline on one RGB-D image: task reasoning, object and part segmentation, grasp "
        "candidates, task-aware selection and the handover pose (optionally simulated in PyBullet). Writes "
        "the run folder (overlay.png, scene3d.html, result.json, config.json) and prints a summary."))
    src = p.add_argument_group("input (either --scene or the three files)")
    src.add_argument("--scene", type=Path, help="scene directory (docs/conventions.md)")
    src.add_argument("--color", type=Path, help="colour image (.png/.jpg, RGB)")
    src.add_argument("--depth", type=Path, help="depth .png (uint16 mm) or .npy (float32 m)")
    src.add_argument("--intrinsics", type=Path, help="intrinsics.json (fx, fy, cx, cy, width, height)")
    src.add_argument("--camera-pose", type=Path, help="camera_pose.json with cam2world (optional)")
    add_pipeline_arguments(p)
    p.set_defaults(func=cmd_run)


def config_from_args(args: argparse.Namespace):
    """The run's config: ``--config`` (else the defaults) with the flags given on the command line over it."""
    from llm_handover.pipeline import PipelineConfig, load_config

    path = getattr(args, "config", None)
    base = load_config(path) if path is not None else PipelineConfig()
    flags = {"reasoner": args.reasoner, "segmenter": args.segmenter, "parts_backend": args.parts_backend,
             "grasp_backend": args.grasp_backend, "selector": args.selector, "k_diverse": args.k, "seed": args.seed}
    over: dict = {k: v for k, v in flags.items() if v is not None}
    if args.no_part_reasoning:
        over["part_reasoning"] = False
    if args.no_constraints:
        over["constraints"] = False
    if getattr(args, "complete_back", False):
        over["complete_back"] = True
    if getattr(args, "deadline", None) is not None:
        over["deadline_s"] = args.deadline
    if getattr(args, "llm_timeout", None) is not None:
        over["llm_timeout_s"] = args.llm_timeout
    if getattr(args, "target_pixel", None) is not None:
        from llm_handover.core.text import parse_target_pixel

        over["target_pixel"] = parse_target_pixel(args.target_pixel, "--target-pixel")
    return base.with_overrides(over) if over else base


def default_run_dir() -> Path:
    """``runs/<timestamp>``; two runs in the same second get ``-2``, ``-3`` ... (io.outputs)."""
    import time

    return Path("runs") / time.strftime("%Y%m%d-%H%M%S")


def _inputs(args: argparse.Namespace) -> list:
    return [getattr(args, k, None) for k in ("scene", "color", "depth", "intrinsics", "camera_pose")]


def execute(scene, args: argparse.Namespace) -> int:
    from llm_handover.io.outputs import prepare_output_dir
    from llm_handover.pipeline import run_pipeline, summary_lines

    if args.out is not None:  # a folder the user named: refused when taken
        out = prepare_output_dir(args.out, inputs=_inputs(args))
    else:  # the default runs/<timestamp>: a new numbered folder when taken (same second)
        out = prepare_output_dir(default_run_dir(), inputs=_inputs(args), on_taken="new")
    rerun_path = rerun_target(args, out.path)
    result = run_pipeline(scene, args.task, args.object_name, config_from_args(args), run_dir=out)
    if args.simulate:
        from llm_handover.pipeline import simulate_result

        result = simulate_result(result, scene, out.path)
    if rerun_path is not None:
        from llm_handover.viz.rerun_log import write_rerun

        write_rerun(result, scene, rerun_path)
    if args.json:
        from llm_handover.cli.common import print_json

        print_json(result.to_json())
    else:
        print_lines(summary_lines(result))
    return 0


def rerun_target(args: argparse.Namespace, run_dir: Path) -> Path | None:
    """Where ``--rerun`` writes (None without it); checks that rerun-sdk is installed before the run."""
    value = getattr(args, "rerun", None)
    if value is None:
        return None
    from llm_handover.viz.rerun_log import require_rerun

    require_rerun()
    return Path(value) if value else Path(run_dir) / "run.rrd"


def cmd_run(args: argparse.Namespace) -> int:
    from llm_handover.errors import InputError
    from llm_handover.io import load_frame, load_scene

    if args.scene is not None:
        if any(x is not None for x in (args.color, args.depth, args.intrinsics)):
            raise InputError("give either --scene or --color/--depth/--intrinsics, not both")
        scene = load_scene(args.scene)
    elif args.color and args.depth and args.intrinsics:
        scene = load_frame(args.color, args.depth, args.intrinsics, args.camera_pose)
    else:
        raise InputError("no input: pass --scene DIR, or --color, --depth and --intrinsics")
    return execute(scene, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(1)
