"""Training of :mod:`llm_handover.perception.part_net` with torch (CPU; an optional extra, never imported at
run time). ``scripts/train_part_segmenter.py`` is the command; this module holds the torch model, the
data sampling / augmentation and the export to the numpy format.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from llm_handover.core.catalog import CLASSES
from llm_handover.perception import part_net as PN

log = logging.getLogger(__name__)


class Block(nn.Module):
    """Linear + BatchNorm (over the last dimension) + ReLU."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.lin = nn.Linear(cin, cout)
        self.bn = nn.BatchNorm1d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x.shape
        y = self.bn(self.lin(x).reshape(-1, self.lin.out_features))
        return torch.relu(y).reshape(*s[:-1], self.lin.out_features)

    def folded(self) -> tuple[np.ndarray, np.ndarray]:
        W = self.lin.weight.detach().double().numpy()
        b = self.lin.bias.detach().double().numpy()
        bn = self.bn
        s = (bn.weight.detach().double() / torch.sqrt(bn.running_var.double() + bn.eps)).numpy()
        return (W * s[:, None]).astype(np.float32), ((b - bn.running_mean.double().numpy()) * s + bn.bias.detach().double().numpy()).astype(np.float32)


class TorchPartNet(nn.Module):
    def __init__(self, arch: str = "pointnet", k: int = 10, edge_width: int = 32):
        super().__init__()
        self.arch, self.k = arch, k
        fin = PN.N_FEATURES
        if arch == "edge":
            self.edge = Block(PN.N_FEATURES + 6, edge_width)
            fin += edge_width
        self.p1 = Block(fin, 64)
        self.p2 = Block(64, 128)
        self.g = Block(128, 256)
        self.c1 = Block(256, 128)
        self.drop = nn.Dropout(0.3)
        self.c2 = nn.Linear(128, len(CLASSES))
        # the part head's first layer on [f1, f2, global, one-hot], split into its per-point and its
        # per-object halves (the same linear map; the per-object half is computed once per object)
        self.s1 = Block(64 + 128, 128)
        self.s1g = nn.Linear(256 + len(CLASSES), 128, bias=False)
        self.s2 = Block(128, 64)
        self.s3 = nn.Linear(64, PN.MAX_PARTS)

    def forward(self, F: torch.Tensor, onehot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B, n, _ = F.shape
        x = F
        if self.arch == "edge":
            xyz = F[..., :3]
            d = torch.cdist(xyz, xyz)
            nb = d.topk(self.k, dim=-1, largest=False).indices  # (B, n, k)
            g6 = torch.gather(F[..., :6].unsqueeze(1).expand(B, n, n, 6), 2, nb.unsqueeze(-1).expand(B, n, self.k, 6))
            diff = g6 - F[..., None, :6]
            e = torch.cat([F[:, :, None, :].expand(B, n, self.k, F.shape[-1]), diff], dim=-1)
            x = torch.cat([F, self.edge(e).max(dim=2).values], dim=-1)
        f1 = self.p1(x)
        f2 = self.p2(f1)
        g = self.g(f2).max(dim=1).values
        cls = self.c2(self.drop(self.c1(g)))
        sg = self.s1g(torch.cat([g, onehot], -1))  # (B, 128)
        h = self.s1.lin(torch.cat([f1, f2], -1)) + sg[:, None, :]
        h = torch.relu(self.s1.bn(h.reshape(-1, 128))).reshape(B, n, 128)
        return self.s3(self.s2(h)), cls

    @classmethod
    def from_exported(cls, net: PN.PartNet) -> TorchPartNet:
        """A torch model that computes what the exported (BN-folded) ``net`` computes: every linear layer takes
        the folded weights and every batch norm is the identity (mean 0, variance 1 - eps, affine 1 / 0).
        Fine-tune it with :func:`freeze_batchnorm` (batch statistics would undo the folding)."""
        model = cls(net.arch, k=int(net.config.get("k", 10)))
        with torch.no_grad():
            for name in ("p1", "p2", "g", "c1", "s1", "s2") + (("edge",) if net.arch == "edge" else ()):
                blk = getattr(model, name)
                W, b = net.layers[name]
                blk.lin.weight.copy_(torch.from_numpy(np.asarray(W, np.float32)))
                blk.lin.bias.copy_(torch.from_numpy(np.asarray(b, np.float32)))
                blk.bn.running_mean.zero_()
                blk.bn.running_var.fill_(1.0 - blk.bn.eps)
                blk.bn.weight.fill_(1.0)
                blk.bn.bias.zero_()
            model.s1g.weight.copy_(torch.from_numpy(np.asarray(net.layers["s1g"][0], np.float32)))
            for name in ("c2", "s3"):
                W, b = net.layers[name]
                getattr(model, name).weight.copy_(torch.from_numpy(np.asarray(W, np.float32)))
                getattr(model, name).bias.copy_(torch.from_numpy(np.asarray(b, np.float32)))
        return model

    def export(self, config: dict) -> PN.PartNet:
        layers = {n: getattr(self, n).folded() for n in ("p1", "p2", "g", "c1", "s1", "s2")}
        if self.arch == "edge":
            layers["edge"] = self.edge.folded()
        s = self.s1.bn
        scale = (s.weight.detach().double() / torch.sqrt(s.running_var.double() + s.eps)).numpy()
        layers["s1g"] = ((self.s1g.weight.detach().double().numpy() * scale[:, None]).astype(np.float32),
                         np.zeros(128, np.float32))
        for n in ("c2", "s3"):
            lin = getattr(self, n)
            layers[n] = (lin.weight.detach().numpy().astype(np.float32), lin.bias.detach().numpy().astype(np.float32))
        return PN.PartNet(layers, dict(config, arch=self.arch, k=self.k))


def freeze_batchnorm(model: nn.Module) -> None:
    """Batch norms in eval mode (running statistics used and kept; their affine parameters still train)."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm1d):
            m.eval()


# ------------------------------------------------------------------------------------------------ data
@dataclass
class ViewSet:
    """Views from :func:`llm_handover.datasets.training.load_shards` with their 3 mm voxel samples."""

    points: list[np.ndarray]
    normals: list[np.ndarray]
    labels: list[np.ndarray]
    reps: list[np.ndarray]
    table: np.ndarray
    cls: np.ndarray
    family: np.ndarray

    @classmethod
    def from_shards(cls, d: dict, min_points: int = 40) -> ViewSet:
        from llm_handover.perception.cloud import voxel_downsample

        P, N, L, Rp, keep = [], [], [], [], []
        off = d["offsets"]
        for i in range(len(off) - 1):
            a, b = int(off[i]), int(off[i + 1])
            if b - a < min_points:
                continue
            p = d["points"][a:b].astype(np.float64)
            P.append(p)
            N.append(d["normals"][a:b].astype(np.float64))
            L.append(d["labels"][a:b].astype(np.int64))
            Rp.append(voxel_downsample(p, 0.003)[0])
            keep.append(i)
        keep = np.array(keep)
        return cls(P, N, L, Rp, d["table"][keep], d["cls"][keep].astype(np.int64), d["family"][keep])

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: np.ndarray) -> ViewSet:
        keep = np.asarray(keep)
        if keep.dtype == bool:
            keep = np.flatnonzero(keep)
        return ViewSet([self.points[i] for i in keep], [self.normals[i] for i in keep], [self.labels[i] for i in keep],
                       [self.reps[i] for i in keep], self.table[keep], self.cls[keep], self.family[keep])

    @staticmethod
    def concat(sets: list[ViewSet]) -> ViewSet:
        return ViewSet([p for v in sets for p in v.points], [n for v in sets for n in v.normals],
                       [lab for v in sets for lab in v.labels], [r for v in sets for r in v.reps],
                       np.concatenate([v.table for v in sets]), np.concatenate([v.cls for v in sets]),
                       np.concatenate([v.family for v in sets]))


def make_batch(vs: ViewSet, idx: np.ndarray, n_points: int, rng: np.random.Generator, augment: bool,
               weight_power: float = 0.5):
    """(features (B, n, 12), labels (B, n), class (B,), onehot (B, 12), point weights (B, n)). A point's
    loss weight is its part's share of the view's sample to the power ``-weight_power`` (0.5: 1/sqrt(share);
    1: 1/share, every part of a view weighs the same), normalised to mean 1 per view."""
    B = len(idx)
    F = np.empty((B, n_points, PN.N_FEATURES), np.float32)
    Y = np.empty((B, n_points), np.int64)
    W = np.empty((B, n_points), np.float32)
    for bi, i in enumerate(idx):
        rep = vs.reps[i]
        sel = rng.choice(rep, n_points, replace=len(rep) < n_points)
        pts = vs.points[i][sel]
        nrm = vs.normals[i][sel]
        if augment:
            pts = pts + rng.normal(0, 0.0008, pts.shape)
        support = PN.support_height(vs.points[i], vs.table[i, :3], float(vs.table[i, 3]))  # all points, as predict_parts
        P, N, view = PN.to_canonical(pts, nrm, vs.table[i, :3], float(vs.table[i, 3]), support_m=support)
        if augment:
            a = rng.uniform(-0.2, 0.2)
            c, s = np.cos(a), np.sin(a)
            Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            flip = np.diag([rng.choice([-1.0, 1.0]), rng.choice([-1.0, 1.0]), 1.0])
            M = flip @ Rz
            P, N, view = P @ M.T, N @ M.T, view @ M.T
            P = P * rng.uniform(0.9, 1.1)
        F[bi] = PN.features_from_canonical(P, N, view)
        y = vs.labels[i][sel]
        Y[bi] = y
        cnt = np.bincount(y, minlength=PN.MAX_PARTS).astype(np.float64)
        w = np.maximum(cnt[y] / len(y), 1e-3) ** -weight_power
        W[bi] = w / w.mean()
    onehot = np.zeros((B, len(CLASSES)), np.float32)
    onehot[np.arange(B), vs.cls[idx]] = 1.0
    return F, Y, vs.cls[idx], onehot, W


SLOT_MASK = torch.tensor(np.stack([PN.slot_mask(c) for c in CLASSES]))


def train(train_vs: ViewSet, val_vs: ViewSet | None, arch: str, n_points: int = 512, batch: int = 32,
          budget_s: float = 1200.0, max_epochs: int = 60, lr: float = 2e-3, seed: int = 0, threads: int = 2,
          log_every_s: float = 60.0, init: PN.PartNet | None = None, weight_power: float = 0.5) -> tuple[TorchPartNet, dict]:
    """Train one architecture for at most ``budget_s`` seconds (or ``max_epochs``); cosine learning rate
    over the planned epochs (estimated after the first epoch). Returns the model and a history.
    ``init``: fine-tune this exported network instead (its architecture; batch norms frozen).
    ``weight_power``: the part loss weights of :func:`make_batch`."""
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    model = TorchPartNet.from_exported(init) if init is not None else TorchPartNet(arch)
    arch = model.arch
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    t0 = time.time()
    hist: dict = {"arch": arch, "epochs": [], "points": n_points, "batch": batch, "fine_tuned": init is not None,
                  "weight_power": weight_power}
    planned = max_epochs
    epoch = 0
    lr_now = lr
    last_log = t0
    while epoch < planned:
        model.train()
        if init is not None:
            freeze_batchnorm(model)
        order = rng.permutation(len(train_vs))
        tl, nb = 0.0, 0
        for bstart in range(0, len(order) - batch + 1, batch):
            idx = order[bstart : bstart + batch]
            F, Y, C, OH, W = make_batch(train_vs, idx, n_points, rng, augment=True, weight_power=weight_power)
            F, Y, C, OH, W = map(torch.from_numpy, (F, Y, C, OH, W))
            logits, cls = model(F, OH)
            logits = logits.masked_fill(~SLOT_MASK[C][:, None, :], -1e4)
            seg = (nn.functional.cross_entropy(logits.reshape(-1, PN.MAX_PARTS), Y.reshape(-1), reduction="none") * W.reshape(-1)).mean()
            loss = seg + 0.5 * nn.functional.cross_entropy(cls, C)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tl += float(loss.detach())
            nb += 1
            if time.time() - last_log > log_every_s:
                log.info("%s epoch %d batch %d loss %.3f (%.0f s)", arch, epoch, nb, tl / nb, time.time() - t0)
                last_log = time.time()
        epoch += 1
        el = time.time() - t0
        if epoch == 1:
            planned = int(max(1, min(max_epochs, budget_s // max(el, 1e-6))))
            log.info("%s: first epoch %.0f s -> %d epochs in the %.0f s budget", arch, el, planned, budget_s)
        lr_now = lr * 0.5 * (1 + np.cos(np.pi * min(epoch / planned, 1.0)))
        for gr in opt.param_groups:
            gr["lr"] = max(lr_now, lr * 0.02)
        rec = {"epoch": epoch, "loss": round(tl / max(nb, 1), 4), "seconds": round(el, 1)}
        if val_vs is not None and (epoch % 3 == 0 or epoch == planned):
            rec.update(evaluate(model, val_vs, n_points))
        hist["epochs"].append(rec)
        log.info("%s %s", arch, rec)
    hist["train_seconds"] = round(time.time() - t0, 1)
    hist["n_epochs"] = epoch
    return model, hist


@torch.no_grad()
def evaluate(model: TorchPartNet, vs: ViewSet, n_points: int, seed: int = 123) -> dict:
    """Point accuracy, mean part IoU (over views and their parts), the mean IoU of small parts (under 10 %
    of a view's points) and class accuracy on ``vs``."""
    model.eval()
    rng = np.random.default_rng(seed)
    acc, ious, small, cacc = [], [], [], []
    for b in range(0, len(vs), 64):
        idx = np.arange(b, min(b + 64, len(vs)))
        F, Y, C, OH, _ = make_batch(vs, idx, n_points, rng, augment=False)
        logits, cls = model(torch.from_numpy(F), torch.from_numpy(OH))
        logits = logits.masked_fill(~SLOT_MASK[torch.from_numpy(C)][:, None, :], -1e4)
        pred = logits.argmax(-1).numpy()
        acc.extend((pred == Y).mean(1))
        cacc.extend(cls.argmax(-1).numpy() == C)
        for i in range(len(idx)):
            for p in np.unique(Y[i]):
                inter = ((pred[i] == p) & (Y[i] == p)).sum()
                ious.append(inter / ((pred[i] == p) | (Y[i] == p)).sum())
                if (Y[i] == p).mean() < 0.1:
                    small.append(ious[-1])
    model.train()
    return {"val_point_acc": round(float(np.mean(acc)), 4), "val_part_iou": round(float(np.mean(ious)), 4),
            "val_small_part_iou": round(float(np.mean(small)), 4) if small else None,
            "val_class_acc": round(float(np.mean(cacc)), 4)}
