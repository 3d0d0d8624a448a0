"""``llm-handover demo``: generate a scene, run the whole pipeline on the embedded defaults, print a summary."""

from __future__ import annotations

import argparse
from pathlib import Path

from llm_handover.cli.common import out_path

DEFAULT_OUT = Path("out/demo")


HELP = "generate a scene and run the whole pipeline on the embedded defaults"


def register(sub) -> None:
    from llm_handover.cli.common import SEED_HELP

    p = sub.add_parser("demo", help=HELP, description=(
        "Generate one synthetic RGB-D scene of a tool (with its meshes), run the whole pipeline on it with "
        "the embedded offline reasoner and print a summary; writes OUT/scene and OUT/run (overlay.png, "
        "scene3d.html, result.json, config.json, transcript.jsonl)."))
    p.add_argument("--object", dest="object_class", default="hammer", help="class to generate (default: hammer)")
    p.add_argument("--task", default=None, help="task text (default: a conventional task for the class)")
    p.add_argument("--out", type=out_path, default=DEFAULT_OUT,
                   help="output folder (default: out/demo; out/demo-2 ... when an earlier demo is there)")
    p.add_argument("--seed", type=int, default=0, help=SEED_HELP)
    p.add_argument("--simulate", action="store_true", help="also execute the handover in PyBullet")
    p.add_argument("--json", action="store_true", help="print the result JSON instead of the summary")
    p.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE.rrd",
                   help="also write a Rerun recording of the run (FILE defaults to OUT/run/run.rrd; open it with "
                        "`rerun FILE.rrd`); needs the [rerun] extra")
    p.set_defaults(func=cmd_demo)


_DEFAULT_TASKS = {
    "hammer": "Hand me the hammer, I want to hit a nail",
    "knife": "Hand me the knife, I need to cut bread",
    "mug": "Hand me the mug, I want to drink",
    "screwdriver": "Hand me the screwdriver, I need to tighten a screw",
    "pan": "Hand me the pan, I want to cook",
    "spoon": "Hand me the spoon, I want to stir my tea",
    "scissor": "Hand me the scissors, I need to cut paper",
    "plier": "Hand me the pliers, I need to pinch a wire",
    "stapler": "Hand me the stapler, I need to staple papers",
    "bottle": "Hand me the bottle, I want to pour water",
    "spraying bottle": "Hand me the spray bottle, I need to spray the plants",
    "toothbrush": "Hand me the toothbrush, I want to brush my teeth",
}


def cmd_demo(args: argparse.Namespace) -> int:
    from llm_handover.cli.common import print_json, print_lines
    from llm_handover.cli.run import rerun_target
    from llm_handover.datasets import make_scene, write_generated_scene
    from llm_handover.errors import InputError
    from llm_handover.io import load_scene
    from llm_handover.io.outputs import prepare_output_dir
    from llm_handover.pipeline import PipelineConfig, run_pipeline, simulate_result, summary_lines

    if args.object_class not in _DEFAULT_TASKS:
        raise InputError(f"demo --object must be one of {sorted(_DEFAULT_TASKS)}, got {args.object_class!r}")
    task = args.task or _DEFAULT_TASKS[args.object_class]
    if not 0 <= args.seed < 2**32:
        raise InputError(f"--seed {args.seed}: give an integer from 0 to 2**32 - 1")
    # an earlier demo's folder is never overwritten: the default gets a new one (out/demo-2 ...), a named
    # --out is refused
    out = prepare_output_dir(args.out, extra_names=("scene", "run"),
                             on_taken="new" if args.out == DEFAULT_OUT else "refuse").path
    # the demo's own scene and run folders inside it (claimed: nothing else writes there meanwhile)
    scene_out = prepare_output_dir(out / "scene")
    run_out = prepare_output_dir(out / "run", inputs=[scene_out.path])
    gen = make_scene(args.object_class, instance=0, pose=0, seed=args.seed)
    scene_dir = scene_out.path
    write_generated_scene(gen, scene_dir)  # with meshes/ and gt_points.npz, so --simulate has the object
    scene = load_scene(scene_dir)  # run on what is on disk, as a user would
    run_dir = run_out.path
    rerun_path = rerun_target(args, run_dir)
    result = run_pipeline(scene, task, args.object_class, PipelineConfig(seed=args.seed), run_dir=run_out)
    if args.simulate:
        result = simulate_result(result, scene, run_dir)
    if rerun_path is not None:
        from llm_handover.viz.rerun_log import write_rerun

        write_rerun(result, scene, rerun_path)
    if args.json:
        print_json(result.to_json())
        return 0
    print_lines([f"scene: {scene_dir}  (synthetic {args.object_class}, seed {args.seed})", *summary_lines(result)])
    return 0
