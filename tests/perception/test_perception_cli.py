"""`llm-handover perceive` and `llm-handover eval parts` end to end on small rendered scenes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_handover.cli.main import main
from llm_handover.io.scene import load_scene, save_scene, write_dataset_index


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, hammer_scene, mug_scene):
    d = tmp_path_factory.mktemp("ds")
    save_scene(hammer_scene, d / "hammer_0")
    save_scene(mug_scene, d / "mug_0")
    write_dataset_index(d, ["hammer_0", "mug_0"])
    return d


def test_perceive_writes_scene_layout_and_json(dataset, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["perceive", "--scene", str(dataset / "hammer_0"), "--object", "hammer", "--out", str(out), "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert {p["name"] for p in d["parts"]} == {"handle", "head"}
    assert d["object_geometry"]["frame"] == "world"
    sc = load_scene(out)
    gt = load_scene(dataset / "hammer_0")
    assert sc.object_mask.iou(gt.object_mask) > 0.95
    assert set(sc.part_masks) == {"handle", "head"}
    assert sc.part_masks["head"].iou(gt.part_masks["head"]) > 0.9
    from PIL import Image

    arr = np.array(Image.open(out / "object_mask.png"))
    assert arr.dtype == np.uint8 and set(np.unique(arr)) <= {0, 255}


def test_perceive_bad_input_is_one_error_line(tmp_path, capsys):
    rc = main(["perceive", "--scene", str(tmp_path / "nope"), "--object", "hammer", "--out", str(tmp_path / "o")])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


def test_perceive_gt_degraded_backend(dataset, tmp_path, capsys):
    rc = main(["perceive", "--scene", str(dataset / "mug_0"), "--object", "mug", "--out", str(tmp_path / "o"),
               "--segmenter", "gt", "--parts-backend", "gt-degraded", "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert all(p["source"].startswith("gt-degraded") for p in d["parts_stage_a"])


def test_eval_parts_writes_tables(dataset, tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(["eval", "parts", "--data", str(dataset), "--out", str(out), "--parts-backend", "geometric,gt"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| hammer |" in printed and "geometric DR" in printed
    res = json.loads((out / "parts.json").read_text())
    rows = {r["group"]: r for r in res["tables"]["gt"]}
    assert rows["all"]["detection_rate"] == 1.0 and rows["all"]["iou"] == 1.0
    geo = {r["group"]: r for r in res["tables"]["geometric"]}
    assert geo["hammer"]["detection_rate"] == 1.0
    assert res["object_iou"]["hammer"] > 0.95
    assert (out / "parts.md").exists() and (out / "parts.png").exists()


def test_evaluate_parts_post_step_hook(dataset):
    from llm_handover.evaluation.parts import evaluate_parts

    def drop_all(frame, objseg, parts, object_name, part_names):
        return []

    res = evaluate_parts(dataset, None, backends=["gt"], post_steps={"drop": drop_all})
    assert res["variants"] == ["gt", "gt+drop"]
    assert res["tables"]["gt+drop"][-1]["detection_rate"] == 0.0


@pytest.mark.parametrize(("cls", "min_parts"), [("hammer", 2), ("pan", 2), ("mug", 1)])
def test_generated_scene_end_to_end(cls, min_parts):
    datasets = pytest.importorskip("llm_handover.datasets")
    from llm_handover.perception.perceive import perceive

    gs = datasets.make_scene(cls, instance=0, pose=0, seed=0)
    sc = gs.scene
    res = perceive(sc.frame, cls, sc.meta.get("parts"))
    assert res.objseg.mask.iou(sc.object_mask) > 0.9
    assert len(res.parts) >= min_parts and any(p.name for p in res.parts)
    assert res.geometry["object"].frame == "world"
    assert set(res.timings_ms) >= {"object_segmentation", "part_segmentation", "geometry", "total"}


def test_eval_parts_takes_other_weights_and_names_missing_ones(dataset, tmp_path, capsys):
    """``--weights``: the learned backend scored with another exported model -- the shipped file named
    explicitly scores as the default does; a missing file is one error line that says how to get one."""
    from llm_handover.perception.part_net import DEFAULT_WEIGHTS

    scores = {}
    for name, extra in (("default", []), ("named", ["--weights", str(DEFAULT_WEIGHTS)])):
        out = tmp_path / name
        assert main(["eval", "parts", "--data", str(dataset), "--out", str(out), "--parts-backend", "learned", *extra]) == 0
        scores[name] = json.loads((out / "parts.json").read_text())["tables"]["learned"]
    capsys.readouterr()
    assert scores["named"] == scores["default"]
    rc = main(["eval", "parts", "--data", str(dataset), "--out", str(tmp_path / "x"), "--parts-backend", "learned",
               "--weights", str(tmp_path / "none.npz")])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "train_part_segmenter.py" in err[0]
