"""Service settings files and the client's encoding of inputs (no server)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image

from llm_handover.client import _frame_parts, _image_bytes
from llm_handover.errors import ConfigError
from llm_handover.service.settings import check_pipeline_overrides, load_settings


def test_settings_file_service_table_and_pipeline_overrides(tmp_path):
    f = tmp_path / "serve.toml"
    f.write_text('k_diverse = 6\nselector = "heuristic"\n[service]\nworkers = 2\ndeadline_s = 5.5\n')
    s = load_settings(f, port=9001, workers=None)
    assert (s.workers, s.deadline_s, s.port) == (2, 5.5, 9001)
    assert s.pipeline == {"k_diverse": 6, "selector": "heuristic"}
    nested = tmp_path / "nested.toml"  # run --config's nested sections work the same
    nested.write_text("[selection]\nk_diverse = 4\n")
    assert load_settings(nested).pipeline == {"selection": {"k_diverse": 4}}
    run_cfg = tmp_path / "config.json"  # a run folder's config.json serves as it is
    run_cfg.write_text(json.dumps({"config": {"seed": 3}, "versions": {}, "task": "x"}))
    assert load_settings(run_cfg).pipeline == {"seed": 3}


@pytest.mark.parametrize("text, word", [
    ('{"no_such": 1}', "unknown key"),
    ('{"service": {"workers": 0}}', "workers"),
    ('{"service": {"bogus": 1}}', "bogus"),
    ("{not json", "not valid JSON"),
])
def test_bad_settings_files_say_what_is_wrong(tmp_path, text, word):
    f = tmp_path / "serve.json"
    f.write_text(text)
    with pytest.raises(ConfigError, match=word):
        load_settings(f)


def test_request_overrides_are_checked_by_name_type_and_owner():
    cfg = check_pipeline_overrides({"k_diverse": 4, "clearance_target_m": 0.0}, "config", request=True)
    assert cfg.selection.k_diverse == 4
    with pytest.raises(ConfigError, match="must be an integer"):
        check_pipeline_overrides({"k_diverse": True}, "config")
    with pytest.raises(ConfigError, match="only be set by the server"):
        check_pipeline_overrides({"reasoning": {"reasoner": "openai:gpt-4o"}}, "config", request=True)
    with pytest.raises(ConfigError, match="only be set by the server"):
        check_pipeline_overrides({"hold_model": "/etc/passwd"}, "config", request=True)


def test_client_encodes_arrays_as_the_scene_files_would_be():
    color = np.zeros((4, 5, 3), np.uint8)
    depth_mm = np.full((4, 5), 700, np.uint16)
    depth_m = np.full((4, 5), 0.7, np.float32)
    name, data, _ = _image_bytes(depth_mm, "depth")
    assert name == "depth.png" and np.array_equal(np.asarray(Image.open(io.BytesIO(data))), depth_mm)
    name, data, _ = _image_bytes(depth_m, "depth")
    assert name == "depth.npy" and np.array_equal(np.load(io.BytesIO(data)), depth_m)
    files, form = _frame_parts(color, depth_m, {"fx": 1, "fy": 1, "cx": 2, "cy": 2, "width": 5, "height": 4},
                               np.eye(4))
    assert set(files) == {"color", "depth"} and json.loads(form["camera_pose"]) == {"cam2world": np.eye(4).tolist()}
