"""The run folder: ``result.json``, ``config.json`` (the complete resolved config, versions, prompt
hashes), ``overlay.png``, ``scene3d.html`` and the reasoner's ``transcript.jsonl`` (DESIGN.md)."""

from __future__ import annotations

import json
import platform
from dataclasses import replace
from pathlib import Path

import numpy as np

from llm_handover import __version__
from llm_handover.core.transforms import transform_points
from llm_handover.core.types import RGBDFrame
from llm_handover.pipeline.config import PipelineConfig
from llm_handover.pipeline.result import PipelineResult


def prompt_hashes() -> dict[str, str]:
    """Hash of every packaged prompt (one per query kind), recorded with each run."""
    from llm_handover.errors import ConfigError
    from llm_handover.llm import prompt_hash, query_kinds

    out = {}
    for kind in query_kinds():
        try:
            out[kind] = prompt_hash(kind)
        except ConfigError:  # a kind registered at run time without a packaged prompt (e.g. by a test)
            continue
    return out


def versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"llm-handover": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "open3d-cpu", "open3d", "trimesh", "pydantic", "openai", "pybullet", "xllamacpp"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            continue
    return out


def write_config_json(run_dir: Path, config: PipelineConfig, object_name: str, task: str) -> Path:
    """``config.json``: every stage's config (``llm-handover run --config`` reads it back)."""
    cfg = {"config": config.to_dict(), "versions": versions(), "prompt_hashes": prompt_hashes(),
           "seed": config.seed, "object": object_name, "task": task}
    path = run_dir / "config.json"
    write_json_redacted(path, cfg)
    return path


def write_result_json(run_dir: Path, result: PipelineResult) -> Path:
    path = run_dir / "result.json"
    write_json_redacted(path, result.to_json())
    return path


def write_json_redacted(path: Path, obj: object) -> None:
    """``obj`` as JSON at ``path`` with every secret redacted (a model may echo a key into its answer)."""
    from llm_handover.llm.chat import redact, redact_obj

    path.write_text(redact(json.dumps(redact_obj(obj), indent=1, default=str)))


def write_run_folder(result: PipelineResult, frame: RGBDFrame, run_dir: Path, config: PipelineConfig) -> PipelineResult:
    """Write result.json, config.json, overlay.png and scene3d.html (the JSON files with secrets redacted)
    into ``run_dir``, which :func:`~llm_handover.pipeline.run_pipeline` claimed with
    :func:`llm_handover.io.outputs.prepare_output_dir` (so it is this run's); return the result with
    artifact paths."""
    from llm_handover.viz import draw_overlay, write_scene_html

    run_dir.mkdir(parents=True, exist_ok=True)
    human = result.human_part
    artifacts: dict[str, str] = {}
    masks = {p.name: p.mask for p in result.parts}
    title = f"{result.object_name}: {result.task}  |  human: {result.reasoning.human_grasp_part}  robot: {result.reasoning.robot_grasp_part}"
    objseg = result.object_segmentation
    part_points = dict(result.part_points_cam)
    hidden = result.hidden_part
    placed_label = f"{hidden.name} (not seen: placed)" if hidden else ""
    draw_overlay(frame.color, frame.intrinsics, result.object_mask, masks, result.candidates, result.grasp, human,
                 title, run_dir / "overlay.png", placed_points_cam=part_points.get(hidden.name) if hidden else None,
                 placed_label=placed_label)
    artifacts["overlay_png"] = str(run_dir / "overlay.png")
    if frame.cam2world is not None:
        c2w = np.asarray(frame.cam2world)
        obj_pts = transform_points(c2w, objseg.points_cam)
        parts_pts = {n: transform_points(c2w, p) for n, p in part_points.items()}
        cands = [g.transformed(c2w, "world") for g in result.candidates]
        chosen = result.grasp.transformed(c2w, "world")
        fr = "world"
    else:
        obj_pts, parts_pts, cands, chosen, fr = objseg.points_cam, part_points, list(result.candidates), result.grasp, "cam"
    human3d = human
    if hidden and hidden.name in parts_pts:  # the placed part is drawn as what it is
        human3d = f"{hidden.name} (not seen: placed from its layout)"
        parts_pts = {(human3d if n == hidden.name else n): p for n, p in parts_pts.items()}
    write_scene_html(run_dir / "scene3d.html", obj_pts, parts_pts, cands, chosen, human3d, objseg.colors, title, fr)
    artifacts["scene3d_html"] = str(run_dir / "scene3d.html")
    transcript = run_dir / "transcript.jsonl"
    if transcript.exists():
        artifacts["transcript"] = str(transcript)
    artifacts["config"] = str(write_config_json(run_dir, config, result.object_name, result.task))
    artifacts["result_json"] = str(run_dir / "result.json")
    result = replace(result, artifacts=artifacts)
    write_result_json(run_dir, result)
    return result
