"""VN-EdgeGrasp: strict loading of the published parameters, the fast layers against the message form,
SE(3) equivariance, the gripper-frame conversion, the analytic shapes and the missing-parameter errors."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from llm_handover import grasping
from llm_handover.errors import BackendUnavailableError

torch = pytest.importorskip("torch")

from llm_handover.grasping import vn_edgegrasp as V
from llm_handover.grasping import vn_edgegrasp_net as NN
from llm_handover.grasping.analytic import box_scene, cylinder_scene, hammer_scene
from llm_handover.grasping.gripper import PANDA, hand_collides, hand_min_height, to_grasp_frame

WEIGHTS = Path(os.environ.get("LLM_HANDOVER_SHARED_EXT", Path(__file__).resolve().parents[2].parent / "shared" / "ext")
               ) / "weights" / "vn_edge_grasp"
needs_weights = pytest.mark.skipif(not (WEIGHTS / "checkpoints").is_dir(),
                                   reason=f"VN-EdgeGrasp parameters not at {WEIGHTS}")


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _motion(rng) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = _rotation(rng)
    M[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return M


@pytest.fixture(scope="module")
def net():
    if not (WEIGHTS / "checkpoints").is_dir():
        pytest.skip(f"VN-EdgeGrasp parameters not at {WEIGHTS}")
    return V.load_network(WEIGHTS)


# ------------------------------------------------------------------ reference: upstream's message form
def _ref_lin(W, x):  # x (..., C, 3), W (out, in)
    return torch.einsum("oc,...cv->...ov", W, x)


def _ref_relu(p, d):
    dot = (p * d).sum(-1, keepdim=True)
    return torch.where(dot >= 0, p, p - dot / ((d * d).sum(-1, keepdim=True) + NN.EPS) * d)


def _ref_conv(conv, x, pos, nbr):
    """One message per graph edge j -> i, ``[x_j, p_j - p_i]``, max per centre over its edges."""
    M, k = nbr.shape
    src, dst = nbr.reshape(-1), torch.arange(M).repeat_interleave(k)
    msg = torch.cat((x[src], pos[src] - pos[dst]), dim=1)
    msg = _ref_lin(conv.vn_linear_1.map_to_feat.weight, msg)
    msg = _ref_relu(msg, _ref_lin(conv.relu_1.map_to_dir.weight, msg))
    msg = _ref_lin(conv.vn_linear_2.map_to_feat.weight, msg)
    dot = (msg * _ref_lin(conv.map_to_dir.map_to_feat.weight, msg)).sum(-1)  # (E, C)
    out = torch.empty(M, msg.shape[1], 3)
    for i in range(M):
        e = torch.nonzero(dst == i).reshape(-1)
        best = e[dot[e].argmax(0)]  # (C,)
        out[i] = msg[best, torch.arange(msg.shape[1])]
    return out


def _ref_forward(net, rel, nrm, ball, nbr, edges, approaches):
    loc = net.local_emd_model
    pos = rel[:, None, :]
    h = torch.cat((pos, nrm[:, None, :]), dim=1)
    hs = []
    for conv, relu in ((loc.conv1, loc.relu1), (loc.conv2, loc.relu2), (loc.conv3, loc.relu3)):
        h = _ref_conv(conv, h, pos, nbr)
        h = _ref_relu(h, _ref_lin(relu.map_to_dir.weight, h))
        hs.append(h)
    feats = torch.cat(hs, dim=1)
    g = net.global_emd_model

    def vnlr(layer, x):
        return _ref_relu(_ref_lin(layer.map_to_feat.weight, x), _ref_lin(layer.map_to_dir.weight, x))

    def pool(x, W):
        dot = (x * _ref_lin(W, x)).sum(-1)
        out = []
        for b in range(int(ball.max()) + 1):
            e = torch.nonzero(ball == b).reshape(-1)
            out.append(x[e[dot[e].argmax(0)], torch.arange(x.shape[1])])
        return torch.stack(out)

    x = _ref_lin(g.vn3.map_to_feat.weight, vnlr(g.vn2, vnlr(g.vn1, feats)))
    x = pool(x, g.map_to_dir_1.map_to_feat.weight)
    x = _ref_relu(x, _ref_lin(g.relu3.map_to_dir.weight, x))
    x = torch.cat((feats, x[ball]), dim=1)
    x = _ref_lin(g.vn5.map_to_feat.weight, vnlr(g.vn4, x))
    x = pool(x, g.map_to_dir_2.map_to_feat.weight)
    glob = _ref_relu(x, _ref_lin(g.relu5.map_to_dir.weight, x))
    e = torch.cat((approaches[:, None], rel[edges][:, None], nrm[edges][:, None], hs[2][edges], glob[ball[edges]]), 1)
    s = net.std
    z0 = torch.einsum("oc,ecv->eov", s.vn_lin.weight, vnlr(s.vn2, vnlr(s.vn1, e)))
    std = torch.einsum("eij,ejk->eik", e, z0.transpose(1, 2))
    return net.classifier(std.flatten(1))


def _small_batch(n_samples=3, seed=0):
    sc = hammer_scene()
    from llm_handover.core.geometry import voxel_mean
    from llm_handover.grasping.antipodal import farthest_point_indices

    P, N = voxel_mean(sc.points_cam, 0.0045, sc.normals_cam)
    cfg = V.VNEdgeGraspConfig(max_edges=200)
    sample = farthest_point_indices(P, n_samples)
    return sc, V.build_edges(P, N, sample, sc.table_cam.normal, cfg, np.random.default_rng(seed))


def _tensors(b):
    f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)
    rel = f(b.pos[b.member] - b.pos[b.sample[b.ball]])
    return rel, f(b.normals[b.member]), torch.as_tensor(b.ball), torch.as_tensor(b.nbr), \
        torch.as_tensor(b.edges), f(b.approaches)


# ------------------------------------------------------------------ tests without the parameters
def test_fast_layers_match_upstreams_message_form():
    torch.manual_seed(0)
    net = NN.VNEdgeGraspNet().eval()
    for p in net.parameters():  # default init is small; spread the weights so every branch is exercised
        p.data.normal_(0, 0.3)
    _, b = _small_batch()
    rel, nrm, ball, nbr, edges, app = _tensors(b)
    counts = np.bincount(b.ball)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    valid = np.arange(counts.max())[None] < counts[:, None]
    rows = np.where(valid, starts[:, None] + np.arange(counts.max())[None], 0)
    with torch.no_grad():
        fast = net(rel, nrm, ball, nbr, torch.as_tensor(rows), torch.as_tensor(valid), edges, app)
        ref = _ref_forward(net, rel, nrm, ball, nbr, edges, app).squeeze(-1)
    assert fast.shape == (len(b.edges),)
    assert torch.allclose(fast, ref, rtol=1e-3, atol=1e-3 * float(ref.abs().max())), float((fast - ref).abs().max())


def test_vn_layers_are_rotation_equivariant_and_the_std_feature_invariant():
    torch.manual_seed(1)
    x = torch.randn(5, 3, 12)
    R = torch.as_tensor(_rotation(np.random.default_rng(2)), dtype=torch.float32)
    layer = NN.VNLinearLeakyReLU(12, 8)
    assert torch.allclose(layer(R @ x), R @ layer(x), atol=1e-5)
    std = NN.StdFeature(12)
    assert torch.allclose(std(R @ x), std(x), atol=1e-4)


def test_missing_parameters_say_what_is_missing(monkeypatch, tmp_path):
    sc = box_scene()
    monkeypatch.delenv(V.ENV_DIR, raising=False)
    with pytest.raises(BackendUnavailableError, match="LLM_HANDOVER_EDGEGRASP_DIR"):
        grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, backend="vn-edgegrasp")
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "std-ckpt-105.pt").write_bytes(b"")
    monkeypatch.setenv(V.ENV_DIR, str(tmp_path))
    with pytest.raises(BackendUnavailableError, match="lacks local_emd_model-ckpt-105.pt"):
        grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, backend="vn-edgegrasp")


def test_without_torch_the_error_names_the_extra(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_torch(name, *a, **k):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("No module named 'torch'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_torch)
    monkeypatch.setattr(V.importlib, "import_module", lambda n: no_torch(n))
    with pytest.raises(BackendUnavailableError, match=r"pip install '\.\[edgegrasp\]'"):
        V._torch()


def test_upstream_pose_converts_to_the_gripper_frame():
    # an edge on a 4 cm wide block seen from above: p_a on the top face, p_c on the side 2 cm lower
    p_a = np.array([0.0, 0.0, 0.10])
    p_c = np.array([0.0, 0.02, 0.08])
    n_c = np.array([0.0, 1.0, 0.0])
    T, depth = V.grasp_from_edge(p_a, p_c, n_c)
    assert depth == pytest.approx(0.02)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)  # +z: the approach, toward the object
    np.testing.assert_allclose(abs(T[:3, 1] @ n_c), 1.0)  # +y: the closing line along n_c
    np.testing.assert_allclose(np.cross(T[:3, 1], T[:3, 2]), T[:3, 0], atol=1e-12)  # x = y x z
    # the contact sits 7 mm behind upstream's fingertips (z_U = 0.072); our pad centre 9.4 mm behind them
    local = to_grasp_frame(T, p_c[None])[0]
    assert local[2] == pytest.approx(PANDA.pad_half_z - V.UPSTREAM_CONTACT_BACKOFF_M, abs=1e-12)
    assert local[1] == pytest.approx(0.02 * np.sign(T[:3, 1] @ n_c))  # half the width off the centre line
    np.testing.assert_allclose(to_grasp_frame(T, p_a[None])[0][:2], [0, 0], atol=1e-12)  # p_a on the centre line
    U = V.upstream_pose(p_a[None], V.edge_approaches((p_c - p_a)[None], n_c[None])[0], n_c[None], np.array([depth]))[0]
    np.testing.assert_allclose(U[:3, 3], p_a - (0.072 - 0.007 - depth) * T[:3, 2])  # orthognal_grasps' origin
    np.testing.assert_allclose(np.linalg.inv(U) @ T, np.array([[1, 0, 0, 0], [0, 1, 0, 0],
                                                               [0, 0, 1, 0.072 - PANDA.pad_half_z], [0, 0, 0, 1]]),
                               atol=1e-12)


# ------------------------------------------------------------------ with the published parameters
@needs_weights
def test_published_parameters_load_strictly(net, tmp_path):
    counts = {a: sum(p.numel() for p in getattr(net, a).parameters()) for a in NN.PARAMETER_FILES.values()}
    assert counts == {"local_emd_model": 96544, "global_emd_model": 842971, "std": 328064, "classifier": 434689}
    for stem, attr in NN.PARAMETER_FILES.items():
        state = torch.load(WEIGHTS / "checkpoints" / f"{stem}-ckpt-105.pt", map_location="cpu")
        assert set(state) == set(getattr(net, attr).state_dict())
    # a wrong shape names the file, the tensor and the expected shape
    for stem in NN.PARAMETER_FILES:
        state = torch.load(WEIGHTS / "checkpoints" / f"{stem}-ckpt-105.pt", map_location="cpu")
        if stem == "std":
            state["vn_lin.weight"] = torch.zeros(2, 128)
        torch.save(state, tmp_path / f"{stem}-ckpt-105.pt")
    with pytest.raises(BackendUnavailableError, match=r"std-ckpt-105.pt: vn_lin.weight has shape \(2, 128\), expected \(3, 128\)"):
        V.load_network(tmp_path)


@needs_weights
def test_scores_are_invariant_and_poses_move_with_the_cloud(net):
    """Random rigid motions of the cloud (same sampled points): in float64 every edge score agrees within
    1e-6. In float32 (how it runs) the median within 1e-5 and all within 0.05: VN max pooling may pick the
    other of two nearly tied vectors after rounding, and one flip in a ball's global pooling moves all
    of that ball's scores (seen: 18 % of the edges by up to 0.015 under one of three motions). Every
    grasp pose is the moved pose within 1e-5 (m, rotation entries)."""
    sc, b = _small_batch(n_samples=4)
    cfg = V.VNEdgeGraspConfig(max_edges=200)
    p0 = V.score_edges(net, b, double=True)
    p0_32 = V.score_edges(net, b)
    p_a = b.pos[b.sample[b.ball[b.edges]]]
    T0 = V.grasp_from_upstream(V.upstream_pose(p_a, b.approaches, b.normals[b.member[b.edges]], b.depth))
    rng = np.random.default_rng(7)
    for _ in range(3):
        M = _motion(rng)
        P1 = b.pos @ M[:3, :3].T + M[:3, 3]
        N1 = b.normals @ M[:3, :3].T
        b1 = V.build_edges(P1, N1, b.sample, M[:3, :3] @ sc.table_cam.normal, cfg, np.random.default_rng(0))
        np.testing.assert_array_equal(b1.edges, b.edges)
        p1 = V.score_edges(net, b1, double=True)
        assert np.max(np.abs(p1 - p0)) < 1e-6
        d32 = np.abs(V.score_edges(net, b1) - p0_32)
        assert np.median(d32) < 1e-5 and d32.max() < 0.05
        T1 = V.grasp_from_upstream(V.upstream_pose(P1[b1.sample[b1.ball[b1.edges]]], b1.approaches,
                                                   N1[b1.member[b1.edges]], b1.depth))
        np.testing.assert_allclose(T1, M @ T0, atol=1e-5)
    assert p0.std() > 0.05  # the scores say something (not a constant)


@needs_weights
@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_best_grasps_on_analytic_shapes_are_antipodal_and_collision_free(net, shape):
    """The three best grasps, checked against the true shape (world frame): the closing line along the
    normals of two opposite faces (box: across its 5 cm side; cylinder: across the axis, through it),
    the centre inside the object, the jaws wide enough for it, no cloud point in the hand swept 10 cm
    back, and the hand above the table. The box is seen from the side so that a side face, where the
    fingers touch, is in view (EdgeGrasp's contacts are observed points)."""
    if shape == "box":
        sc = box_scene(eye=(0.3, -0.3, 0.45))  # 5 x 12 x 6 cm, centred on the world origin, on the table
    else:
        sc = cylinder_scene()  # radius 2 cm, 16 cm along world x, lying on the table
    gs = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, backend="vn-edgegrasp", seed=0,
                                  checkpoint=str(WEIGHTS), n_samples=32)
    assert gs.backend == "vn-edgegrasp" and len(gs) >= 3
    assert [g.score for g in gs] == sorted((g.score for g in gs), reverse=True)
    for g in gs.grasps[:3]:
        assert g.score >= 0.5
        assert hand_collides(g.pose, min(g.width + 0.02, 0.08), sc.points_cam, 0.10) == 0
        assert hand_min_height(g.pose, min(g.width + 0.02, 0.08), sc.table_cam, 0.10) > 0.0
        T = sc.cam2world @ g.pose
        c, y = T[:3, 3], T[:3, 1]
        if shape == "box":
            assert abs(y[0]) > 0.95  # closing along the box's x faces' normals
            assert abs(c[0]) < 0.01 and abs(c[1]) < 0.06 and 0.0 < c[2] < 0.06
            assert g.width >= 0.05
        else:
            assert abs(y[0]) < 0.3  # across the axis
            closest = c - (c - np.array([c[0], 0.0, 0.02])) @ y * y  # the closing line's point nearest the axis
            assert np.hypot(closest[1], closest[2] - 0.02) < 0.01 and abs(c[0]) < 0.08
            assert g.width >= 0.04


# ------------------------------------------------------------------ the CLI
@pytest.fixture(scope="module")
def hammer_dir(tmp_path_factory):
    from llm_handover.datasets import make_scene
    from llm_handover.io import save_scene

    d = tmp_path_factory.mktemp("scene") / "hammer"
    save_scene(make_scene("hammer", instance=1, pose=0, seed=3).scene, d)
    return d


def test_cli_without_parameters_fails_with_one_line_before_perception(hammer_dir, tmp_path, capsys, monkeypatch):
    from llm_handover.cli.main import main

    monkeypatch.delenv(V.ENV_DIR, raising=False)
    rc = main(["run", "--scene", str(hammer_dir), "--task", "hand me the hammer", "--grasp-backend", "vn-edgegrasp",
               "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and len(err) == 1 and err[0].startswith("error: ") and V.ENV_DIR in err[0]
    assert not (tmp_path / "run").exists()  # it stopped before the first stage


@needs_weights
def test_cli_run_with_vn_edgegrasp(hammer_dir, tmp_path, monkeypatch, capsys):
    import json

    from llm_handover.cli.main import main

    monkeypatch.setenv(V.ENV_DIR, str(WEIGHTS))
    rc = main(["run", "--scene", str(hammer_dir), "--task", "hand me the hammer, I want to hit a nail",
               "--grasp-backend", "vn-edgegrasp", "--out", str(tmp_path / "run"), "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out)
    g = doc["grasp"]
    assert np.asarray(g["pose"]).shape == (4, 4) and 0.0 < g["width"] <= 0.08 and 0.5 <= g["score"] <= 1.0
