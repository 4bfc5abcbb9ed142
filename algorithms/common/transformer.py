"""Dense transformer encoder layers shared by the ACT family (ACT's DETR encoder, ViTacMotor's fusion encoders).

Tokens arrive as one sequence ``x`` (B, S, d); positional embeddings ``pos`` are added to queries and
keys at every layer, DETR/ACT style. Residual forms: ``"paper"`` is the paper's h = e + LN(A W_O),
y = h + LN(FFN(h)) (eqs. 6–7); ``"post_norm"`` is DETR/ACT's h = LN(e + A W_O), y = LN(h + FFN(h)).
"""
from __future__ import annotations

import torch
from torch import nn

from vitacbullet.algorithms.common.fast import Dropout


def ffn_block(d: int, ffn: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d, ffn), nn.ReLU(), Dropout(dropout), nn.Linear(ffn, d))


def identity(x):
    return x


def residual(x, branch, norm, drop, form: str):
    return x + norm(drop(branch)) if form == "paper" else norm(x + drop(branch))


class DenseLayer(nn.Module):
    """One transformer encoder layer with shared weights for all tokens (nn.MultiheadAttention)."""

    def __init__(self, d: int, heads: int, ffn: int, dropout: float, form: str = "paper"):
        super().__init__()
        self.attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ffn = ffn_block(d, ffn, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop1, self.drop2 = Dropout(dropout), Dropout(dropout)
        self.form = form

    def forward(self, x, pos, segments=None, key_padding_mask=None):
        qk = x + pos
        a = self.attn(qk, qk, x, key_padding_mask=key_padding_mask, need_weights=False)[0]
        h = residual(x, a, self.norm1, self.drop1, self.form)
        return residual(h, self.ffn(h), self.norm2, self.drop2, self.form)


class LayerStack(nn.Module):
    """``layers`` layers from ``make_layer`` and ``n_final`` final LayerNorms (one for the whole sequence,
    or one per token segment)."""

    def __init__(self, kind: str, make_layer, layers: int, d: int, n_final: int = 0):
        super().__init__()
        self.kind = kind
        self.layers = nn.ModuleList(make_layer() for _ in range(layers))
        self.final_norm = nn.ModuleList(nn.LayerNorm(d) for _ in range(n_final))

    def forward(self, x, pos, segments=None, key_padding_mask=None):
        for layer in self.layers:
            x = layer(x, pos, segments, key_padding_mask)
        if len(self.final_norm) == 1:
            return self.final_norm[0](x)
        if len(self.final_norm) > 1:
            x = torch.cat([n(x[:, a:b]) for n, (a, b) in zip(self.final_norm, segments)], 1)
        return x


def detr_encoder(layers: int, d: int, heads: int, ffn: int, dropout: float) -> LayerStack:
    """ACT's encoder: dense post-norm layers, no final norm."""
    return LayerStack("detr", lambda: DenseLayer(d, heads, ffn, dropout, form="post_norm"), layers, d)
