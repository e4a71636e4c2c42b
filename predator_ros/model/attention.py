"""The overlap-attention module of the bottleneck (Sec. 3.3, Eqs. 2-7).

GNN (Eqs. 2-3): edge convolutions over a k-NN graph of the superpoints, built from index gathers
([N', k, C] edge tensors), never from dense [N', N'] feature differences.
Cross-attention (Eqs. 4-6): multi-head attention from every superpoint of one cloud to all
superpoints of the other; the [heads, N', M'] score matrix is the only quadratic tensor.
Overlap scores: a linear head on the conditioned features, and the cross-overlap score of Eq. 7
by soft assignment with a learnable temperature.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from predator_ros.model.blocks import InstanceNorm, Unary


class EdgeConv(nn.Module):
    """Eq. 2: x_i <- max_j h(cat[x_i, x_j - x_i]), h = linear + instance norm + LeakyReLU.

    The linear layer of the concatenation splits into W_a x_i + W_b (x_j - x_i), so it runs on
    the N' node features and only the sum is gathered per edge.
    """

    def __init__(self, dim: int, slope: float):
        super().__init__()
        self.linear = nn.Linear(2 * dim, dim, bias=False)
        self.norm = InstanceNorm(dim)  # statistics over all N' * k edges
        self.slope = slope

    def forward(self, x: torch.Tensor, knn: torch.Tensor) -> torch.Tensor:
        w_centre, w_edge = self.linear.weight.chunk(2, dim=1)
        centre = x @ (w_centre - w_edge).T
        edge = x @ w_edge.T
        messages = centre[:, None, :] + edge[knn]  # [N', k, C]
        return F.leaky_relu(self.norm(messages), self.slope).amax(dim=1)


class GNN(nn.Module):
    """Two edge-convolution updates with separate weights, then h(cat[x0, x1, x2]) (Eq. 3)."""

    def __init__(self, dim: int, slope: float):
        super().__init__()
        self.updates = nn.ModuleList([EdgeConv(dim, slope), EdgeConv(dim, slope)])
        self.merge = Unary(3 * dim, dim, slope)

    def forward(self, x: torch.Tensor, knn: torch.Tensor) -> torch.Tensor:
        states = [x]
        for update in self.updates:
            states.append(update(states[-1], knn))
        return self.merge(torch.cat(states, dim=1))


class CrossAttention(nn.Module):
    """Eqs. 4-6: x_i + MLP(cat[s_i, m_i]), m_i = sum_j softmax(s_i . k_j / sqrt(b)) v_j, 4 heads.

    The MLP has three layers with instance norm and ReLU after the first two. The same block
    (same weights) serves both directions.
    """

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.query, self.key, self.value = (nn.Linear(dim, dim) for _ in range(3))
        self.mlp = nn.Sequential(
            nn.Linear(2 * dim, 2 * dim),
            InstanceNorm(2 * dim),
            nn.ReLU(),
            nn.Linear(2 * dim, 2 * dim),
            InstanceNorm(2 * dim),
            nn.ReLU(),
            nn.Linear(2 * dim, dim),
        )
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, x: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
        n, dim = x.shape
        head_dim = dim // self.heads
        s = self.query(x)
        k = self.key(other).view(-1, self.heads, head_dim).transpose(0, 1)  # [h, M', d]
        v = self.value(other).view(-1, self.heads, head_dim).transpose(0, 1)
        q = s.view(n, self.heads, head_dim).transpose(0, 1)  # [h, N', d]
        attention = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(head_dim), dim=-1)  # [h, N', M']
        messages = (attention @ v).transpose(0, 1).reshape(n, dim)
        return x + self.mlp(torch.cat([s, messages], dim=1))


class OverlapAttention(nn.Module):
    """Cross-attention both ways, a second GNN, overlap scores and cross-overlap scores (Eq. 7).

    Takes the output of the first GNN (run per cloud in PredatorModel.encode, since it sees
    only one cloud) and returns, per cloud, the conditioned features F, the overlap score o and
    the cross-overlap score o~, all at superpoint level.
    """

    def __init__(self, dim: int, heads: int, slope: float, initial_temperature: float):
        super().__init__()
        self.cross = CrossAttention(dim, heads)
        self.gnn = GNN(dim, slope)
        self.score = nn.Linear(dim, 1)
        self.log_temperature = nn.Parameter(torch.tensor(math.log(initial_temperature)))

    def forward(self, x_p, knn_p, x_q, knn_q):
        f_p = self.gnn(self.cross(x_p, x_q), knn_p)
        f_q = self.gnn(self.cross(x_q, x_p), knn_q)
        o_p = torch.sigmoid(self.score(f_p)).squeeze(1)
        o_q = torch.sigmoid(self.score(f_q)).squeeze(1)
        # Inner products of unit vectors keep the logits bounded, so t alone sets the sharpness.
        similarity = F.normalize(f_p, dim=1) @ F.normalize(f_q, dim=1).T / self.log_temperature.exp()
        cross_p = torch.softmax(similarity, dim=1) @ o_q
        cross_q = torch.softmax(similarity.T, dim=1) @ o_p
        return (f_p, o_p, cross_p), (f_q, o_q, cross_q)
