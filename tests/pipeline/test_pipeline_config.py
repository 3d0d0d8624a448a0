"""Nested per-stage configs: config.json holds every stage's config, ``run --config`` takes TOML / YAML /
JSON overrides, and ``run --config <run>/config.json`` reproduces the run (same grasp, same handover)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_handover.errors import ConfigError
from llm_handover.pipeline import FLAT_ALIASES, PipelineConfig, load_config

STAGES = {"reasoning", "segmentation", "parts", "part_reasoning", "grasping", "selection", "handover", "simulation"}


def test_to_dict_holds_every_stage_and_round_trips():
    cfg = PipelineConfig(selector="heuristic", k_diverse=6, seed=4, clearance_target_m=0.03)
    d = json.loads(json.dumps(cfg.to_dict()))
    assert STAGES <= set(d) and d["selection"]["selector"] == "heuristic"
    assert d["grasping"]["refine"]["target_clear_m"] == 0.03 and "n_samples" in d["grasping"]["antipodal"]
    assert "min_jump" in d["parts"]["geometric"] and "plane_distance_m" in d["segmentation"]["depth"]
    back = PipelineConfig.from_dict(d)
    assert back.to_dict() == d and back.selection.selector == "heuristic" and back.k_diverse == 6
    assert isinstance(back.grasping.antipodal.tilts_deg, tuple)


def test_flat_aliases_read_and_write_the_nested_fields():
    cfg = PipelineConfig(part_reasoning=False, hold_model="", complete_back=True)
    assert not cfg.part_reasoning.enabled and cfg.grasping.hold_model == "" and cfg.segmentation.complete_back
    for flat, path in FLAT_ALIASES.items():
        v = cfg
        for part in path.split("."):
            v = getattr(v, part)
        assert getattr(cfg, flat) == v
    with pytest.raises(AttributeError):
        cfg.no_such_field  # noqa: B018


@pytest.mark.parametrize("suffix, text", [
    (".toml", 'seed = 3\n[selection]\nselector = "planner"\n[grasping.antipodal]\nn_samples = 32\n'),
    (".json", '{"seed": 3, "selection": {"selector": "planner"}, "grasping": {"antipodal": {"n_samples": 32}}}'),
    (".yaml", "seed: 3\nselection: {selector: planner}\ngrasping:\n  antipodal: {n_samples: 32}\n"),
])
def test_override_files(tmp_path, suffix, text):
    if suffix == ".yaml":
        pytest.importorskip("yaml")
    p = tmp_path / f"over{suffix}"
    p.write_text(text)
    cfg = load_config(p)
    assert cfg.seed == 3 and cfg.selection.selector == "planner" and cfg.grasping.antipodal.n_samples == 32
    assert cfg.selection.k_diverse == 10  # untouched: the default


@pytest.mark.parametrize("text, match", [
    ('[selection]\nselectr = "planner"\n', r"unknown key\(s\) \['selectr'\] in config section 'selection'"),
    ("[grasping.antipodal]\nn_samples = \"many\"\n", "grasping.antipodal.n_samples must be an integer"),
    ("[handover.pose]\nhandover_position = [0.1, 0.2]\n", "must have 3 items"),
])
def test_bad_override_files_name_the_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(p)


def test_run_config_json_reproduces_the_run(tmp_path, capsys):
    """A non-default run, then ``run --config <run>/config.json`` on the same scene and task: the same
    grasp and the same handover pose; its config.json is the first run's."""
    from llm_handover.cli.main import main
    from llm_handover.datasets import make_scene
    from llm_handover.io import save_scene

    scene_dir = tmp_path / "scene"
    save_scene(make_scene("spoon", instance=0, pose=1, seed=11).scene, scene_dir)
    over = tmp_path / "over.toml"
    over.write_text('seed = 2\n[selection]\nselector = "heuristic"\nk_diverse = 6\n[grasping.refine]\ntarget_clear_m = 0.03\n')
    task = "hand me the spoon, I want to stir"
    docs = []
    for run, cfg in (("run1", over), ("run2", tmp_path / "run1" / "config.json")):
        rc = main(["run", "--scene", str(scene_dir), "--task", task, "--config", str(cfg), "--out",
                   str(tmp_path / run), "--json"])
        assert rc == 0
        docs.append(json.loads(capsys.readouterr().out))
    a, b = docs
    assert a["grasp"]["selector"] == "heuristic" and a["grasp"]["n_candidates"] <= 6
    assert np.allclose(a["grasp"]["pose"], b["grasp"]["pose"]) and a["grasp"]["index"] == b["grasp"]["index"]
    assert a["handover_pose"] is not None and np.allclose(a["handover_pose"], b["handover_pose"])
    c1, c2 = (json.loads((tmp_path / r / "config.json").read_text())["config"] for r in ("run1", "run2"))
    assert c1 == c2 and c1["seed"] == 2 and c1["grasping"]["refine"]["target_clear_m"] == 0.03
    assert STAGES <= set(c1)
