"""Property-based tests (hypothesis) of the loaders and the JSON answer parsers: on any input they return
a valid value or raise their typed error -- never anything else."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fuzzkit import tally

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

SETTINGS = settings(max_examples=120, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

json_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True),
                         st.text(max_size=20))
json_values = st.recursive(json_scalars, lambda kids: st.one_of(st.lists(kids, max_size=5),
                                                                st.dictionaries(st.text(max_size=8), kids, max_size=5)),
                           max_leaves=25)
number_like = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6), json_values)


def _write(tmp: Path, name: str, obj) -> Path:
    p = tmp / name
    p.write_text(json.dumps(obj, allow_nan=True))
    return p


@pytest.fixture(scope="module")
def tmp_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("props")


@SETTINGS
@given(st.fixed_dictionaries({k: number_like for k in ("fx", "fy", "cx", "cy", "width", "height")},
                             optional={"depth_scale": number_like, "extra": json_values}))
def test_read_intrinsics_returns_intrinsics_or_scene_error(tmp_dir, d):
    from llm_handover.core.types import CameraIntrinsics
    from llm_handover.errors import SceneIOError
    from llm_handover.io.scene import read_intrinsics

    tally("property:intrinsics", "property_example")
    try:
        intr = read_intrinsics(_write(tmp_dir, "intrinsics.json", d))
    except SceneIOError as e:
        assert "\n" not in str(e)
        return
    assert isinstance(intr, CameraIntrinsics)
    assert all(math.isfinite(v) for v in (intr.fx, intr.fy, intr.cx, intr.cy, intr.depth_scale))
    assert 0 < intr.width <= 16384 and 0 < intr.height <= 16384
    assert 0.1 * max(intr.width, intr.height) <= intr.fx <= 20 * max(intr.width, intr.height)


@SETTINGS
@given(st.one_of(json_values, st.fixed_dictionaries({"cam2world": json_values}),
                 st.fixed_dictionaries({"cam2world": st.lists(st.lists(number_like, min_size=4, max_size=4),
                                                              min_size=4, max_size=4)})))
def test_read_cam2world_returns_a_rigid_pose_or_scene_error(tmp_dir, d):
    from llm_handover.errors import SceneIOError
    from llm_handover.io.scene import read_cam2world

    tally("property:camera_pose", "property_example")
    try:
        m = read_cam2world(_write(tmp_dir, "camera_pose.json", d))
    except SceneIOError:
        return
    assert m.shape == (4, 4) and np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-4)


@SETTINGS
@given(st.one_of(json_values, st.dictionaries(st.sampled_from(["object", "parts", "instance", "pose", "id", "x"]),
                                              json_values, max_size=6)))
def test_read_meta_returns_a_dict_or_scene_error(tmp_dir, d):
    from llm_handover.errors import SceneIOError
    from llm_handover.io.scene import read_meta

    tally("property:meta", "property_example")
    try:
        m = read_meta(_write(tmp_dir, "meta.json", d))
    except SceneIOError:
        return
    assert isinstance(m, dict)
    assert m.get("object") is None or (isinstance(m["object"], str) and len(m["object"]) <= 64)


@SETTINGS
@given(st.binary(max_size=2000), st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), st.booleans())
def test_read_image_returns_pixels_or_scene_error(tmp_dir, tail, w, h, png_head):
    from fuzz_corpus import png_with_header

    from llm_handover.errors import SceneIOError
    from llm_handover.io.safe_read import MAX_IMAGE_PIXELS, read_image

    tally("property:image", "property_example")
    p = tmp_dir / "img.png"
    p.write_bytes((png_with_header(max(w, 1), max(h, 1), idat=tail[:64] or b"x") if png_head else b"") + tail)
    try:
        arr = read_image(p)
    except SceneIOError:
        return
    assert isinstance(arr, np.ndarray) and arr.size <= MAX_IMAGE_PIXELS * 4


@SETTINGS
@given(st.one_of(st.text(max_size=300), json_values.map(json.dumps),
                 st.tuples(st.text(max_size=30), json_values.map(json.dumps), st.text(max_size=30)).map("".join)))
def test_extract_json_object_returns_a_dict_or_model_retry(text):
    from llm_handover.llm.query import ModelRetry, extract_json_object

    tally("property:json_answer", "property_example")
    try:
        obj = extract_json_object(text)
    except ModelRetry as e:
        assert e.reason
        return
    assert isinstance(obj, dict)


def _task_query():
    from llm_handover.llm.queries.task_reasoning import TaskReasoningQuery

    return TaskReasoningQuery(object_name="knife", task="cut bread", parts=["handle", "blade"])


def _grasp_query():
    from fuzzkit import _grasp_inputs

    from llm_handover.selection.features import candidate_features
    from llm_handover.selection.selectors import build_query

    cands, parts, points, obj = _grasp_inputs()
    return build_query(candidate_features(cands, parts, points), parts, obj, "handle", "knife", "cut bread")


@SETTINGS
@given(st.one_of(json_values, st.fixed_dictionaries(
    {"post_handover_task": json_values, "object_parts": json_values, "human_grasp_part": json_values,
     "robot_grasp_part": json_values, "reasoning": json_values, "index": number_like})))
def test_answer_parsers_return_a_valid_answer_or_model_retry(obj):
    from llm_handover.llm.query import ModelRetry

    tally("property:answer_parser", "property_example")
    for q in (_task_query(), _grasp_query()):
        try:
            ans = q.parse(json.dumps(obj, allow_nan=True))
        except ModelRetry as e:
            assert e.reason
            continue
        if q.kind == "grasp_selection":
            assert type(ans.index) is int and 0 <= ans.index < len(q.input.candidates)
        else:
            assert ans.human_grasp_part in ("handle", "blade") and ans.human_grasp_part != ans.robot_grasp_part


@SETTINGS
@given(st.one_of(st.binary(max_size=500), json_values.map(lambda v: json.dumps(v).encode()),
                 st.fixed_dictionaries({"choices": json_values, "usage": json_values, "model": json_values}).map(
                     lambda v: json.dumps(v).encode())))
def test_completion_body_parser_returns_a_response_or_reasoning_error(body):
    from llm_handover.errors import ReasoningError
    from llm_handover.llm.chat import ChatResponse, parse_completion_body

    tally("property:completion_body", "property_example")
    try:
        r = parse_completion_body(body, "fake")
    except ReasoningError:
        return
    assert isinstance(r, ChatResponse) and isinstance(r.text, str) and isinstance(r.usage, dict)


@SETTINGS
@given(st.text(max_size=200))
def test_printable_and_safe_filename(text):
    from llm_handover.core.text import printable, safe_filename
    from llm_handover.errors import InputError

    tally("property:text", "property_example")
    out = printable(text)
    assert "\x1b" not in out and not any(ord(c) < 32 or 0x7F <= ord(c) < 0xA0 for c in out)
    try:
        name = safe_filename(text)
    except InputError:
        return
    assert "/" not in name and "\\" not in name and ".." not in name and not name.startswith(".") and name.strip()
    assert Path("/base", name).resolve().parent == Path("/base")
