"""The VN-EdgeGrasp network (Huang et al., "Edge Grasp Network", ICRA 2023, the vector-neuron variant) in
plain torch: no torch_geometric, torch_cluster or torch_scatter.

Written from the architecture of the authors' repository (HaojHuang/Edge-Grasp-Network,
``models/vn_edge_grasp_network.py`` and the VN layer definitions of its ``models/vn_pointnet*`` files);
the module and parameter names are chosen so that the four published ``state_dict`` files load strictly.
Every vector feature is a set of 3-vectors, one per channel; a VN layer mixes channels and never the three
spatial coordinates, so a rotation ``R`` of the input (``x -> x @ R.T``) rotates every feature the same
way, and the invariant layer turns them into rotation-invariant numbers for the classifier.

- :class:`VNLinear`: a bias-free linear map over channels.
- :class:`VNLeakyReLU`: a learned direction ``d`` per channel; the part of ``x`` pointing against ``d``
  is removed (slope 0 everywhere in this network).
- :class:`VNLinearLeakyReLU`: the two fused (the direction is computed from the layer's *input*).
- :class:`LocalEncoder` (``local_emd_model``, 96,544 parameters): three point convolutions on each ball's
  16-nearest-neighbour graph (self included), input per point its position relative to the ball's
  centre and its normal (2 vector channels); messages ``[x_j, p_j - p_i]`` -> linear -> VN-ReLU ->
  linear, pooled per centre by a VN max (per channel, the message with the largest component along a
  learned direction), then VN-ReLU. Outputs 32, 64 and 128 channels per point.
- :class:`GlobalEmbedding` (``global_emd_model``): per ball, the concatenated 224 channels -> two
  VN-linear-ReLU (128) -> linear -> VN max over the ball -> VN-ReLU; broadcast back, concatenated with the
  per-point 224 channels -> VN-linear-ReLU (381) -> linear -> VN max over the ball -> VN-ReLU: one
  (381, 3) embedding per ball.
- :class:`StdFeature` (``std``): per edge, 512 channels = [approach, p_c - p_a, n_c, the contact
  point's 128 local channels, its ball's 381 global channels]; two VN-linear-ReLU (256, 128) and a
  linear map to 3 vectors ``z0``; the invariant feature is every channel's dot product with the three,
  ``(512, 3)`` flattened to 1536.
- :class:`Classifier` (``classifier_model``): MLP 1536 -> 256 -> 128 -> 64 -> 1 (ReLU), a logit.
"""

from __future__ import annotations

import torch
from torch import nn

EPS = 1e-7
#: neighbours (self included) of each point in the local encoder's graph (upstream ``k=16``)
LOCAL_K = 16

# Internally a vector feature is stored as (..., 3, C) -- the spatial axis before the channels -- so a
# channel-mixing layer is a plain ``nn.Linear`` on the last axis (no transposes); the parameters are
# the same ``(C_out, C_in)`` matrices as upstream's, which applies them to (..., C, 3) transposed.


def _vn_relu(p: torch.Tensor, d: torch.Tensor, slope: float = 0.0) -> torch.Tensor:
    """Vector-neuron leaky ReLU of features ``p`` against directions ``d`` (both (..., 3, C))."""
    dot = (p * d).sum(-2, keepdim=True)
    dsq = (d * d).sum(-2, keepdim=True)
    clipped = torch.where(dot >= 0, p, p - (dot / (dsq + EPS)) * d)
    return clipped if slope == 0.0 else slope * p + (1.0 - slope) * clipped


class VNLinear(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.map_to_feat = nn.Linear(cin, cout, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.map_to_feat(x)


class VNLeakyReLU(nn.Module):
    def __init__(self, c: int, slope: float = 0.0):
        super().__init__()
        self.map_to_dir = nn.Linear(c, c, bias=False)
        self.slope = slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _vn_relu(x, self.map_to_dir(x), self.slope)


class VNLinearLeakyReLU(nn.Module):
    def __init__(self, cin: int, cout: int, slope: float = 0.0):
        super().__init__()
        self.map_to_feat = nn.Linear(cin, cout, bias=False)
        self.map_to_dir = nn.Linear(cin, cout, bias=False)
        self.slope = slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _vn_relu(self.map_to_feat(x), self.map_to_dir(x), self.slope)


def vn_max(x: torch.Tensor, d: torch.Tensor, dim: int, valid: torch.Tensor | None = None) -> torch.Tensor:
    """VN max pooling along ``dim`` of (..., 3, C) features: per channel, the vector of ``x`` with the
    largest component along the matching ``d``. ``valid`` (``x``'s shape without the last two axes)
    masks padding."""
    dot = (x * d).sum(-2)  # (..., C)
    if valid is not None:
        dot = dot.masked_fill(~valid.unsqueeze(-1), float("-inf"))
    idx = dot.argmax(dim=dim, keepdim=True).unsqueeze(-2)  # (.., 1, .., 1, C)
    idx = idx.expand(*idx.shape[:-2], 3, idx.shape[-1])
    return torch.gather(x, dim, idx).squeeze(dim)


class PointConv(nn.Module):
    """One VN point convolution on a fixed-k neighbour graph: message ``[x_j, p_j - p_i]`` ->
    linear -> VN-ReLU -> linear, VN max over the neighbours."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.vn_linear_1 = VNLinear(cin, cout)
        self.relu_1 = VNLeakyReLU(cout)
        self.vn_linear_2 = VNLinear(cout, cout)
        self.map_to_dir = VNLinear(cout, cout)

    def forward(self, x: torch.Tensor, pos: torch.Tensor, nbr: torch.Tensor, chunk: int = 1024) -> torch.Tensor:
        """``x`` (M, 3, C) point features, ``pos`` (M, 3, 1), ``nbr`` (M, k) neighbour rows of each centre."""
        W1 = self.vn_linear_1.map_to_feat.weight  # (cout, cin): columns [x channels..., relative position]
        Wr = self.relu_1.map_to_dir.weight
        W2 = self.vn_linear_2.map_to_feat.weight
        Wd = self.map_to_dir.map_to_feat.weight
        # linear_1([x_j, p_j - p_i]) = (Wx x_j + Wp p_j) - Wp p_i, and relu_1's direction is linear in it
        # too: mix once per point and gather, instead of once per message
        b = pos @ W1[:, -1:].T  # (M, 3, cout)
        a = x @ W1[:, :-1].T + b
        ar, br = a @ Wr.T, b @ Wr.T
        W2d = torch.cat((W2, Wd @ W2), dim=0)  # message and its pooling direction in one product
        cout = W2.shape[0]
        out = []
        for s in range(0, len(nbr), chunk):
            n = nbr[s : s + chunk]
            h = _vn_relu(a[n] - b[s : s + chunk, None], ar[n] - br[s : s + chunk, None])  # (B, k, 3, cout)
            md = h @ W2d.T
            out.append(vn_max(md[..., :cout], md[..., cout:], dim=1))
        return torch.cat(out, dim=0)


class LocalEncoder(nn.Module):
    """``local_emd_model``: per-point features inside each ball (channels 32, 64, 128)."""

    def __init__(self, channels=(32, 64, 128), in_vectors: int = 2):
        super().__init__()
        c1, c2, c3 = channels
        self.conv1 = PointConv(in_vectors + 1, c1)
        self.relu1 = VNLeakyReLU(c1)
        self.conv2 = PointConv(c1 + 1, c2)
        self.relu2 = VNLeakyReLU(c2)
        self.conv3 = PointConv(c2 + 1, c3)
        self.relu3 = VNLeakyReLU(c3)

    def forward(self, rel_pos: torch.Tensor, normals: torch.Tensor, nbr: torch.Tensor):
        """``rel_pos``, ``normals`` (M, 3): ball members relative to their ball's centre; ``nbr`` (M, k)."""
        pos = rel_pos.unsqueeze(-1)
        h = torch.cat((pos, normals.unsqueeze(-1)), dim=-1)
        h1 = self.relu1(self.conv1(h, pos, nbr))
        h2 = self.relu2(self.conv2(h1, pos, nbr))
        h3 = self.relu3(self.conv3(h2, pos, nbr))
        return h1, h2, h3


class GlobalEmbedding(nn.Module):
    """``global_emd_model``: one (3, out) embedding per ball from its members' local features."""

    def __init__(self, cin: int = 224, inter: int = 128, out: int = 381):
        super().__init__()
        self.vn1 = VNLinearLeakyReLU(cin, inter)
        self.vn2 = VNLinearLeakyReLU(inter, inter)
        self.vn3 = VNLinear(inter, inter)
        self.map_to_dir_1 = VNLinear(inter, inter)
        self.vn4 = VNLinearLeakyReLU(cin + inter, out)
        self.vn5 = VNLinear(out, out)
        self.map_to_dir_2 = VNLinear(out, out)
        self.relu3 = VNLeakyReLU(inter)
        self.relu5 = VNLeakyReLU(out)

    def forward(self, feats: torch.Tensor, ball: torch.Tensor, rows: torch.Tensor, valid: torch.Tensor):
        """``feats`` (M, 3, cin); ``ball`` (M,) ball index of each member; ``rows``/``valid`` (B, L): the
        member rows of each ball, padded (``valid`` False)."""
        g = self.vn3(self.vn2(self.vn1(feats)))
        g = self.relu3(vn_max(g[rows], self.map_to_dir_1(g)[rows], dim=1, valid=valid))
        g = torch.cat((feats, g[ball]), dim=-1)
        g = self.vn5(self.vn4(g))
        return self.relu5(vn_max(g[rows], self.map_to_dir_2(g)[rows], dim=1, valid=valid))


class StdFeature(nn.Module):
    """``std``: rotation-invariant (C, 3) numbers from (3, C) vector features."""

    def __init__(self, cin: int = 512):
        super().__init__()
        self.vn1 = VNLinearLeakyReLU(cin, cin // 2)
        self.vn2 = VNLinearLeakyReLU(cin // 2, cin // 4)
        self.vn_lin = nn.Linear(cin // 4, 3, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z0 = self.vn_lin(self.vn2(self.vn1(x)))  # (E, 3, 3): three equivariant vectors (columns)
        return torch.einsum("evi,evk->eik", x, z0)  # (E, C, 3): <x_i, z0_k>, upstream's order


class Classifier(nn.Module):
    """``classifier_model``: the grasp-success logit from the flattened invariant feature."""

    def __init__(self, cin: int = 1536, hidden=(256, 128, 64)):
        super().__init__()
        h1, h2, h3 = hidden
        self.head = nn.Sequential(nn.Linear(cin, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(),
                                  nn.Linear(h2, h3), nn.ReLU(), nn.Linear(h3, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(x).squeeze(-1)


#: the published files: file stem -> attribute of :class:`VNEdgeGraspNet`
PARAMETER_FILES = {
    "local_emd_model": "local_emd_model",
    "global_emd_model": "global_emd_model",
    "std": "std",
    "classifier_model": "classifier",
}


class VNEdgeGraspNet(nn.Module):
    """The four parts, and the scoring of edges given the balls around the sampled points."""

    def __init__(self):
        super().__init__()
        self.local_emd_model = LocalEncoder()
        self.global_emd_model = GlobalEmbedding()
        self.std = StdFeature()
        self.classifier = Classifier()

    def forward(self, rel_pos: torch.Tensor, normals: torch.Tensor, ball: torch.Tensor, nbr: torch.Tensor,
                rows: torch.Tensor, valid: torch.Tensor, edges: torch.Tensor, approaches: torch.Tensor) -> torch.Tensor:
        """Logits of the candidate edges.

        ``rel_pos``/``normals`` (M, 3): every ball member (its position relative to its ball's sampled
        point, its normal); ``ball`` (M,); ``nbr`` (M, k) each member's neighbours within its ball;
        ``rows``/``valid`` (B, L) the members of each ball (padded); ``edges`` (E,) member rows of the
        candidate edges (the contact points); ``approaches`` (E, 3) their approach vectors.
        """
        f1, f2, f3 = self.local_emd_model(rel_pos, normals, nbr)
        g = self.global_emd_model(torch.cat((f1, f2, f3), dim=-1), ball, rows, valid)
        x = torch.cat((approaches.unsqueeze(-1), rel_pos[edges].unsqueeze(-1), normals[edges].unsqueeze(-1),
                       f3[edges], g[ball[edges]]), dim=-1)
        return self.classifier(self.std(x).flatten(1))
