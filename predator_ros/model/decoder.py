"""Decoder and output heads (Sec. 3.4): nearest upsampling, skip connections, unary layers.

The input is cat[F, o, o~] at the superpoints. Each step copies the features of the nearest
coarser point to every finer point, concatenates the encoder's skip features of that level and
applies a unary layer; the last, plain linear layer gives a 32-d descriptor (L2-normalised) and
the logits of the overlap and matchability scores for every input point.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from predator_ros.model.blocks import Unary
from predator_ros.model.config import ModelConfig


class Decoder(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        in_dim = cfg.gnn_dim + 2
        skip_dims = cfg.level_dims[-2::-1]  # finest last
        self.unaries = nn.ModuleList()
        for out_dim, skip_dim in zip(cfg.decoder_dims, skip_dims):
            self.unaries.append(Unary(in_dim + skip_dim, out_dim, cfg.leaky_slope))
            in_dim = out_dim
        self.head = nn.Linear(in_dim + cfg.level_dims[0], cfg.final_dim + 2)
        self.final_dim = cfg.final_dim

    def forward(self, x: torch.Tensor, skips: list[torch.Tensor], upsamples: list[torch.Tensor]):
        """(descriptors [N, D], overlap logits [N], matchability logits [N]) at level 0.

        skips[l] are the encoder features of level l; upsamples[l] maps each level-l point to its
        nearest level-(l+1) point.
        """
        layers = [*self.unaries, self.head]
        for level, layer in zip(range(len(skips) - 1, -1, -1), layers):
            x = layer(torch.cat([x[upsamples[level]], skips[level]], dim=1))
        descriptors = F.normalize(x[:, : self.final_dim], dim=1)
        return descriptors, x[:, self.final_dim], x[:, self.final_dim + 1]
