"""The real service on 127.0.0.1 (a subprocess on a free port) over real HTTP: every endpoint, every
bound (401, 413 by Content-Length and streamed, 422, 503 under a burst, 504 on a deadline both inside the
pipeline and with the worker killed), a malformed body, a crashed worker, concurrent requests each with
its own answer -- and the service still healthy after all of them.

Two services of one worker each start side by side (warm-up without the simulator): the main one warms
up as in production; the one whose worker the crash and kill test replaces twice starts without warm-up,
so that its replacements are ready in seconds. Every request loop is bounded in count and time.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from llm_handover.client import HandoverClient, ServiceRequestError, decode_mask
from llm_handover.service.models import HandoverResult

REPO = Path(__file__).resolve().parents[2]
TOKEN = "test-token-3f9a"  # a test value, not a secret
MAX_BODY = 3 * 1024 * 1024

TASKS = {"hammer": "Hand me the hammer, I want to hit a nail", "mug": "Hand me the mug, I want to drink"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> dict[str, Path]:
    from llm_handover.datasets import make_scene
    from llm_handover.io import save_scene
    from llm_handover.io.scene import Scene

    root = tmp_path_factory.mktemp("service_scenes")
    out = {}
    for cls, seed in (("hammer", 5), ("mug", 6)):
        sc = make_scene(cls, instance=1, pose=0, seed=seed).scene
        out[cls] = save_scene(Scene(frame=sc.frame), root / cls)
    return out


class _Service:
    """``llm-handover serve`` in a subprocess on a free port, started at once and waited for on first use."""

    def __init__(self, root: Path, name: str, service: dict):
        self.port = _free_port()
        cfg = root / f"{name}.json"
        cfg.write_text(json.dumps({"service": {"workers": 1, "max_queue": 1, "max_body_bytes": MAX_BODY,
                                               "warmup_simulate": False, "deadline_s": 60, **service}}))
        env = {**os.environ, "PYTHONPATH": str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
               "LLM_HANDOVER_API_TOKEN": TOKEN, "LLM_HANDOVER_SERVICE_TEST_CRASH": "1"}
        self.log = root / f"{name}.log"
        with open(self.log, "wb") as fh:
            self.proc = subprocess.Popen([sys.executable, "-m", "llm_handover.cli.main", "serve", "--port",
                                          str(self.port), "--config", str(cfg)], env=env, stdout=fh,
                                         stderr=subprocess.STDOUT)
        self.url = f"http://127.0.0.1:{self.port}"
        self.client = _StartingClient(self.url, token=TOKEN, timeout_s=60)
        self._ready = False

    def wait(self) -> dict:
        end = time.monotonic() + 180
        while not self._ready and not self.client.ready():
            if self.proc.poll() is not None or time.monotonic() > end:
                pytest.fail(f"the service did not start; its log:\n{self.log.read_text()[-3000:]}")
            time.sleep(0.25)
        self._ready = True
        return {"url": self.url, "client": self.client, "log": self.log, "proc": self.proc}

    def stop(self) -> None:
        self.client.close()
        self.proc.terminate()
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def services(tmp_path_factory):
    """Two services, starting side by side: the main one warms up at start (as in production); the one
    whose worker the crash / deadline test kills does not, so that its replacements are ready in seconds."""
    root = tmp_path_factory.mktemp("service")
    # the main service kills a worker only 30 s after a deadline: its in-pipeline 504 is the worker's own
    # answer even when a loaded machine makes one stage take seconds; the fragile one kills after 0.5 s
    out = {"main": _Service(root, "main", {"deadline_grace_s": 30}),
           "fragile": _Service(root, "fragile", {"warmup": False})}
    try:
        yield out
    finally:
        for svc in out.values():
            svc.stop()


@pytest.fixture(scope="module")
def server(services, scenes):  # the scenes are generated while the services start
    return services["main"].wait()


@pytest.fixture(scope="module")
def fragile_server(services, scenes):
    return services["fragile"].wait()


class _StartingClient(HandoverClient):
    def ready(self) -> bool:  # connection refused while the server process starts
        try:
            return super().ready()
        except httpx.TransportError:
            return False


def _form(scene: Path, task: str, **extra):
    files = {"color": ("color.png", (scene / "color.png").read_bytes(), "image/png"),
             "depth": ("depth.png", (scene / "depth.png").read_bytes(), "image/png")}
    data = {"intrinsics": (scene / "intrinsics.json").read_text(), "task": task,
            "camera_pose": (scene / "camera_pose.json").read_text(), **extra}
    return files, data


def _auth() -> dict[str, str]:
    return {"Authorization": f"Bearer {TOKEN}"}


def test_probes_info_and_openapi(server):
    assert httpx.get(server["url"] + "/healthz").json() == {"status": "ok"}  # probes need no token
    assert httpx.get(server["url"] + "/readyz").json()["status"] == "ready"
    info = server["client"].info()
    assert info.backends["reasoner"] == "offline" and info.prompt_hashes and info.model_hashes
    # the packaged networks and fitted samples are named, and the cluttered-table classifiers are warm
    assert {"data/part_net.npz", "perception/merge_pairs.json", "perception/class_priors.json"} <= set(info.model_hashes)
    assert "warmup_grounding" in info.warmup_ms
    assert info.limits["max_body_bytes"] == MAX_BODY and info.limits["auth"] is True
    spec = httpx.get(server["url"] + "/openapi.json").json()
    assert {"/v1/handover", "/v1/reason", "/v1/perceive", "/healthz", "/readyz", "/v1/info"} <= set(spec["paths"])
    assert "HandoverResult" in spec["components"]["schemas"]


def test_the_light_models_name_the_run_documents_fields():
    from llm_handover.pipeline.result import GeometryDoc, GraspDoc, ReasoningDoc, RunDocument, SimulationDoc
    from llm_handover.service import models as M

    for light, doc in ((M.HandoverResult, RunDocument), (M.GraspOut, GraspDoc), (M.Reasoning, ReasoningDoc),
                       (M.PartGeometryOut, GeometryDoc), (M.SimulationOut, SimulationDoc)):
        assert set(light.model_fields) <= set(doc.model_fields), (light.__name__, set(light.model_fields) - set(doc.model_fields))
    # fields the pipeline adds later pass through (extra="allow") and validate against RunDocument below


def test_good_handover_matches_the_run_json_model(server, scenes):
    from llm_handover.pipeline import RunDocument

    files, data = _form(scenes["hammer"], TASKS["hammer"], object="hammer")
    raw = httpx.post(server["url"] + "/v1/handover", files=files, data=data, headers=_auth(), timeout=60)
    assert raw.status_code == 200, raw.text
    RunDocument.model_validate(raw.json())  # the pipeline's own (strict) run --json model
    r = server["client"].handover_scene(scenes["hammer"], TASKS["hammer"], "hammer")
    assert isinstance(r, HandoverResult)
    pose = np.asarray(r.grasp.pose)
    assert pose.shape == (4, 4) and np.allclose(pose[3], [0, 0, 0, 1])
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6)
    assert r.handover_pose is not None and r.reasoning.human_grasp_part == "handle"
    assert r.artifacts == {}  # stateless: no run folder


def test_reason_and_perceive(server, scenes):
    c = server["client"]
    r = c.reason("screwdriver", "I want to hammer a nail with it")
    assert (r.human_grasp_part, r.robot_grasp_part) == ("shaft", "handle")
    s = scenes["mug"]
    p = c.perceive(s / "color.png", s / "depth.png", s / "intrinsics.json", "mug", camera_pose=s / "camera_pose.json")
    mask = decode_mask(p.masks.object)
    h, w = json.loads((s / "intrinsics.json").read_text())["height"], json.loads((s / "intrinsics.json").read_text())["width"]
    assert mask.shape == (h, w) and mask.sum() == p.object_segmentation["mask_pixels"] > 0
    assert p.masks.parts and all(decode_mask(m).shape == (h, w) for m in p.masks.parts.values())


def test_an_ambiguous_target_lists_pixels_to_point_with_and_a_pointed_pixel_answers(server, tmp_path):
    """Two hammers and "the hammer": 422 AmbiguousTargetError whose error lists the candidates with a pixel
    each (and says how to point in this service); the same request with ``target_pixel`` at the true
    target's candidate pixel is answered, grounded by that pixel, on the target."""
    from llm_handover.datasets.clutter import make_clutter_scene
    from llm_handover.io import save_scene
    from llm_handover.io.scene import Scene

    sc = make_clutter_scene(23, seed=8181).gs.scene
    d = save_scene(Scene(frame=sc.frame), tmp_path / "twins")
    c = server["client"]
    with pytest.raises(ServiceRequestError) as e:
        c.handover_scene(d, "Hand me the hammer, I need to hammer a nail.", "hammer")
    err = e.value
    assert err.status == 422 and err.type == "AmbiguousTargetError" and "target_pixel" in err.message
    assert len(err.candidates) >= 2 and all(len(k["pixel_uv"]) == 2 for k in err.candidates)
    on_target = [k for k in err.candidates if sc.object_mask.data[k["pixel_uv"][1], k["pixel_uv"][0]]]
    assert len(on_target) == 1  # the candidates' pixels lie on their objects: one on the target
    r = c.handover_scene(d, "Hand me the hammer, I need to hammer a nail.", "hammer",
                         target_pixel=tuple(on_target[0]["pixel_uv"]))
    assert r.grounding["method"] == "target-pixel"
    files, data = _form(d, "Hand me the hammer", target_pixel="12")
    bad = httpx.post(server["url"] + "/v1/handover", files=files, data=data, headers=_auth(), timeout=60)
    assert bad.status_code == 422 and "target_pixel must be two integers" in bad.json()["error"]["message"]


def test_401_without_or_with_a_wrong_token(server, scenes):
    files, data = _form(scenes["hammer"], TASKS["hammer"])
    for headers in ({}, {"Authorization": "Bearer wrong"}):
        r = httpx.post(server["url"] + "/v1/handover", files=files, data=data, headers=headers)
        assert r.status_code == 401 and r.json()["error"]["type"] == "Unauthorized"
    assert httpx.post(server["url"] + "/v1/reason", json={"object": "mug", "task": "drink"}).status_code == 401


def test_413_body_over_the_limit(server, scenes):
    files, data = _form(scenes["hammer"], TASKS["hammer"])
    files["color"] = ("color.png", os.urandom(MAX_BODY + 1024), "image/png")
    r = httpx.post(server["url"] + "/v1/handover", files=files, data=data, headers=_auth())
    assert r.status_code == 413 and r.json()["error"]["type"] == "PayloadTooLarge"
    assert str(MAX_BODY) in r.json()["error"]["message"]



def test_413_streamed_body_without_content_length(server, scenes):
    """A chunked upload (no Content-Length) is counted as it arrives and refused once over the limit."""
    boundary = "llmhandoverbnd"
    head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"intrinsics\"\r\n\r\n"
            f"{(scenes['hammer'] / 'intrinsics.json').read_text()}\r\n"
            f"--{boundary}\r\nContent-Disposition: form-data; name=\"task\"\r\n\r\n{TASKS['hammer']}\r\n"
            f"--{boundary}\r\nContent-Disposition: form-data; name=\"color\"; filename=\"color.png\"\r\n"
            "Content-Type: image/png\r\n\r\n").encode()
    sent = {"bytes": 0}

    def chunks():
        yield head
        chunk = os.urandom(64 * 1024)
        while sent["bytes"] < MAX_BODY + 512 * 1024:
            sent["bytes"] += len(chunk)
            yield chunk
        yield f"\r\n--{boundary}--\r\n".encode()

    req = httpx.Request("POST", server["url"] + "/v1/handover", content=chunks(),
                        headers={**_auth(), "Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert "content-length" not in req.headers and req.headers["transfer-encoding"] == "chunked"
    with httpx.Client(timeout=60) as http:
        r = http.send(req)
    assert r.status_code == 413 and r.json()["error"]["type"] == "PayloadTooLarge", r.text
    assert str(MAX_BODY) in r.json()["error"]["message"]
    assert httpx.get(server["url"] + "/healthz").json() == {"status": "ok"}

def test_422_image_size_and_bad_inputs_with_the_cli_message(server, scenes, tmp_path):
    from llm_handover.errors import HandoverError
    from llm_handover.io import load_frame

    s = scenes["hammer"]
    url, h = server["url"] + "/v1/handover", _auth()
    big = tmp_path / "big.png"
    Image.fromarray(np.zeros((8, 5000, 3), np.uint8)).save(big)
    files, data = _form(s, TASKS["hammer"])
    files["color"] = ("color.png", big.read_bytes(), "image/png")
    r = httpx.post(url, files=files, data=data, headers=h)
    assert r.status_code == 422 and r.json()["error"]["type"] == "ImageTooLarge" and "5000x8" in r.json()["error"]["message"]

    # depth sent as the colour image: the CLI's loader rejects it; the service says the same line
    files, data = _form(s, TASKS["hammer"])
    files["depth"] = ("depth.png", (s / "color.png").read_bytes(), "image/png")
    r = httpx.post(url, files=files, data=data, headers=h)
    with pytest.raises(HandoverError) as cli:
        load_frame(s / "color.png", s / "color.png", s / "intrinsics.json")
    cli_line = " ".join(str(cli.value).split())
    assert r.status_code == 422 and r.json()["error"]["type"] == "SceneIOError"
    assert cli_line.endswith(r.json()["error"]["message"].split("depth.png: ", 1)[1])

    cases = [  # (change to the form, expected error type, a word of the message)
        ({"intrinsics": "{not json"}, "SceneIOError", "JSON"),
        ({"intrinsics": json.dumps({"fx": 500})}, "SceneIOError", "missing keys"),
        ({"task": "do it now"}, "InputError", "--object"),  # the CLI's own hint: no object named
        ({"config": json.dumps({"no_such_setting": 1})}, "ConfigError", "unknown key"),
        ({"config": json.dumps({"reasoner": "openai:gpt-4o"})}, "ConfigError", "only be set by the server"),
        ({"config": json.dumps({"k_diverse": "ten"})}, "ConfigError", "k_diverse must be an integer"),
        ({"config": json.dumps({"grasping": {"vn_edgegrasp": {"checkpoint": "/etc"}}})}, "ConfigError", "server"),
        ({"simulate": "maybe"}, "InputError", "simulate"),
    ]
    for change, etype, word in cases:
        files, data = _form(s, TASKS["hammer"])
        data.update(change)
        r = httpx.post(url, files=files, data=data, headers=h)
        assert r.status_code == 422, (change, r.text)
        err = r.json()["error"]
        assert err["type"] == etype and word in err["message"] and "\n" not in err["message"], (change, err)
    files, data = _form(s, TASKS["hammer"])
    del files["depth"]
    r = httpx.post(url, files=files, data=data, headers=h)
    assert r.status_code == 422 and "depth" in r.json()["error"]["message"]


def test_malformed_multipart_body(server):
    r = httpx.post(server["url"] + "/v1/handover", content=b"--xyz\r\nnot a part at all",
                   headers={**_auth(), "Content-Type": "multipart/form-data; boundary=xyz"})
    assert r.status_code in (400, 422) and r.json()["error"]["type"] in ("MalformedRequest", "InputError")
    r = httpx.post(server["url"] + "/v1/reason", content=b"{oops", headers={**_auth(), "Content-Type": "application/json"})
    assert r.status_code == 422 and "error" in r.json()


def test_concurrent_requests_each_get_their_own_answer(server, scenes):
    c = server["client"]
    order = ["hammer", "mug"]

    def one(cls):
        return cls, c.handover_scene(scenes[cls], TASKS[cls], cls, request_id=f"req-{cls}")

    with cf.ThreadPoolExecutor(2) as ex:  # two at once: one running, one queued (max_queue 1)
        results = dict(f.result(timeout=120) for f in [ex.submit(one, k) for k in order])
    assert results["hammer"].object == "hammer" and results["mug"].object == "mug"
    assert results["mug"].reasoning.human_grasp_part == "handle"
    assert {p.name for p in results["mug"].parts} & {"body", "rim", "handle"}


def test_503_with_retry_after_under_a_burst(server):
    url, n = server["url"], 6

    def one(i):
        return httpx.post(url + "/v1/reason", json={"object": "knife", "task": "cut bread"}, headers=_auth(), timeout=60)

    with cf.ThreadPoolExecutor(n + 1) as ex:  # the one worker busy for 2 s, then a burst: one fits the queue
        running = ex.submit(httpx.post, url + "/v1/_sleep?seconds=2", headers=_auth(), timeout=60)
        time.sleep(0.5)
        rs = [f.result(timeout=120) for f in [ex.submit(one, i) for i in range(n)]]
        assert running.result(timeout=60).status_code == 200
    codes = sorted(r.status_code for r in rs)
    assert codes == [200] + [503] * (n - 1), codes
    busy = [r for r in rs if r.status_code == 503]
    assert all(int(r.headers["Retry-After"]) >= 1 and r.json()["error"]["type"] == "Overloaded" for r in busy)



def test_504_when_the_pipeline_passes_its_deadline_keeps_the_worker(server, scenes):
    """The request's deadline goes into the worker: the pipeline stops between stages and answers 504
    itself, so the worker is not killed (no restart, the next request is answered at once)."""
    before = httpx.get(server["url"] + "/readyz").json()["restarts"]
    messages = []
    # short enough to pass mid-pipeline, long enough to start it: a finer ladder, since a loaded machine
    # may spend the shortest ones before the pipeline starts
    for deadline_s in (0.12, 0.18, 0.25, 0.35, 0.5, 0.7):
        with pytest.raises(ServiceRequestError) as e:
            server["client"].handover_scene(scenes["mug"], TASKS["mug"], "mug", deadline_s=deadline_s)
        assert e.value.status == 504 and e.value.type == "DeadlineExceeded"
        messages.append(e.value.message)
        if "stopped after" in e.value.message:
            break
    assert "stopped after" in messages[-1], messages
    ready = httpx.get(server["url"] + "/readyz").json()
    assert ready["status"] == "ready" and ready["restarts"] == before
    assert server["client"].reason("mug", "drink").human_grasp_part == "handle"

def test_crash_and_504_deadline_then_still_healthy(fragile_server, scenes):
    server = fragile_server
    c, url = server["client"], server["url"]
    r = httpx.post(url + "/v1/_crash", headers=_auth(), timeout=60)  # the worker process dies
    assert r.status_code == 500 and r.json()["error"]["type"] == "WorkerCrashed"
    assert httpx.get(url + "/healthz").status_code == 200
    c.wait_ready(timeout_s=120)
    with cf.ThreadPoolExecutor(1) as ex:  # a handover with a tiny deadline while the worker is busy
        busy = ex.submit(httpx.post, url + "/v1/_sleep?seconds=1", headers=_auth(), timeout=60)
        time.sleep(0.3)
        with pytest.raises(ServiceRequestError) as e:
            c.handover_scene(scenes["hammer"], TASKS["hammer"], "hammer", deadline_s=0.2)
        assert e.value.status == 504 and e.value.type == "DeadlineExceeded"
        assert busy.result(timeout=60).status_code == 200
    t0 = time.monotonic()  # a worker busy past the deadline is stopped at the deadline, then replaced
    r = httpx.post(url + "/v1/_sleep?seconds=20", headers={**_auth(), "X-Deadline-S": "1"}, timeout=60)
    assert r.status_code == 504 and "stopped" in r.json()["error"]["message"] and time.monotonic() - t0 < 10
    c.wait_ready(timeout_s=120)
    ready = httpx.get(url + "/readyz").json()
    assert ready["status"] == "ready" and ready["restarts"] >= 2
    assert c.reason("mug", "drink").human_grasp_part == "handle"  # and the replacement answers
    assert server["proc"].poll() is None


def test_logs_are_one_json_line_per_request_without_secrets(server):
    lines = [ln for ln in server["log"].read_text().splitlines() if ln.startswith("{")]
    recs = [json.loads(ln) for ln in lines]
    assert recs and all({"request_id", "path", "status", "outcome", "timings_ms"} <= set(r) for r in recs)
    assert any(r["path"] == "/v1/handover" and r["status"] == 200 and "pipeline" in r["timings_ms"] for r in recs)
    assert TOKEN not in server["log"].read_text()
    assert any(r["request_id"] == "req-hammer" for r in recs)
