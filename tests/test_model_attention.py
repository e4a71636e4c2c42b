"""Overlap attention: GNN edge convolution, cross-attention and Eq. 7 against their definitions."""

import math

import torch
from torch.nn import functional as F

from predator_ros.model.attention import GNN, CrossAttention, EdgeConv, OverlapAttention


def knn_graph(points, k):
    return torch.cdist(points, points).topk(k, largest=False).indices


def test_edge_conv_equals_eq2_on_concatenated_edges():
    torch.manual_seed(0)
    x, points = torch.randn(50, 8), torch.randn(50, 3)
    knn = knn_graph(points, 6)
    conv = EdgeConv(8, slope=0.1)
    edges = torch.cat([x[:, None].expand(-1, 6, -1), x[knn] - x[:, None]], dim=2)  # cat[x_i, x_j - x_i]
    expected = F.leaky_relu(conv.norm(conv.linear(edges)), 0.1).amax(dim=1)
    assert torch.allclose(conv(x, knn), expected, atol=1e-5)


def test_gnn_handles_many_superpoints_without_quadratic_memory():
    torch.manual_seed(0)
    n, dim = 30000, 32  # a [N, N, C] tensor would need 115 GB
    gnn = GNN(dim, slope=0.1)
    x = torch.randn(n, dim)
    knn = torch.randint(0, n, (n, 10))
    with torch.inference_mode():
        out = gnn(x, knn)
    assert out.shape == (n, dim) and torch.isfinite(out).all()


def test_cross_attention_equals_multi_head_definition():
    torch.manual_seed(0)
    block = CrossAttention(16, heads=4)
    x, other = torch.randn(7, 16), torch.randn(11, 16)
    s, k, v = block.query(x), block.key(other), block.value(other)
    messages = []
    for h in range(4):
        part = slice(4 * h, 4 * h + 4)
        weights = torch.softmax(s[:, part] @ k[:, part].T / math.sqrt(4), dim=1)
        messages.append(weights @ v[:, part])
    expected = x + block.mlp(torch.cat([s, torch.cat(messages, dim=1)], dim=1))
    assert torch.allclose(block(x, other), expected, atol=1e-5)


def test_overlap_scores_and_cross_overlap_soft_assignment():
    torch.manual_seed(0)
    module = OverlapAttention(16, heads=4, slope=0.1, initial_temperature=0.1)
    x_p, x_q = torch.randn(40, 16), torch.randn(30, 16)
    knn_p, knn_q = knn_graph(torch.randn(40, 3), 10), knn_graph(torch.randn(30, 3), 10)
    (f_p, o_p, cross_p), (f_q, o_q, cross_q) = module(x_p, knn_p, x_q, knn_q)
    assert f_p.shape == (40, 16) and f_q.shape == (30, 16)
    for scores in (o_p, o_q, cross_p, cross_q):
        assert torch.all((scores >= 0) & (scores <= 1))
    # o~ is a convex combination of the other cloud's scores (Eq. 7).
    assert o_q.min() - 1e-6 <= cross_p.min() and cross_p.max() <= o_q.max() + 1e-6
    # t -> 0 turns the soft assignment into the nearest neighbour in feature space.
    with torch.no_grad():
        module.log_temperature.fill_(math.log(1e-4))
    (f_p, _, cross_p), (f_q, o_q, _) = module(x_p, knn_p, x_q, knn_q)
    nearest = (F.normalize(f_p, dim=1) @ F.normalize(f_q, dim=1).T).argmax(dim=1)
    assert torch.allclose(cross_p, o_q[nearest], atol=1e-4)
