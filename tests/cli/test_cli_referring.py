"""``llm-handover run --task "hand me the hammer on the left, ..."`` on a table with two hammers: the
qualifier reaches grounding and picks the hammer it names."""

from __future__ import annotations

import json

import numpy as np

from llm_handover.cli.main import main


def test_run_with_a_referring_phrase_takes_the_named_one_of_two(tmp_path, capsys):
    from llm_handover.datasets.clutter import make_clutter_scene, write_clutter_scene

    cs = make_clutter_scene(23, seed=8181)  # two hammers; the target is the right-hand (red) one
    d = write_clutter_scene(cs, tmp_path / "scene")
    out = tmp_path / "run"
    code = main(["run", "--scene", str(d), "--task", "Hand me the hammer on the left, I need to hammer a nail",
                 "--out", str(out), "-q"])
    assert code == 0, capsys.readouterr().err
    res = json.loads((out / "result.json").read_text())
    g = res["grounding"]
    assert g["method"].startswith("referring:") and g["referring"] == {"kind": "side", "value": "left",
                                                                         "text": "hammer on the left"}
    # the grasp is on the left hammer, the distractor: the instance image around the grasp centre's pixel
    t = np.asarray(res["grasp"]["pose"])[:3, 3]
    K = cs.gs.scene.frame.intrinsics
    u, v = round(K.fx * t[0] / t[2] + K.cx), round(K.fy * t[1] / t[2] + K.cy)
    ids, counts = np.unique(cs.instance_image[v - 12:v + 13, u - 12:u + 13], return_counts=True)
    on = int(ids[ids > 0][np.argmax(counts[ids > 0])])
    assert on in cs.gs.scene.meta["referring"]["twins"], (on, u, v)
