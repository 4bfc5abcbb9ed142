"""Transformer encoder layers for visuo-tactile fusion: MoT (the paper's eqs. 4–7), dense and cross-attention.

Tokens arrive as one sequence ``x`` (B, S, d) whose modalities occupy fixed contiguous segments
``[(start, end), ...]``; modality-specific weights are applied by slicing (no masks, no scatter).
Positional embeddings ``pos`` are added to queries and keys at every layer, DETR/ACT style.

Residual forms: ``"paper"`` is the paper's h = e + LN(A W_O), y = h + LN(FFN(h)) (eqs. 6–7);
``"post_norm"`` is DETR/ACT's h = LN(e + A W_O), y = LN(h + FFN(h)).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vitacbullet.algorithms.common.fast import Dropout
from vitacbullet.algorithms.common.transformer import DenseLayer, LayerStack, ffn_block, identity, residual

__all__ = ["CrossAttentionLayer", "DenseLayer", "FusionEncoder", "MoTLayer"]


class MoTLayer(nn.Module):
    """Mixture-of-Transformers layer: per-modality Q/K/V/O, LayerNorms and FFN; one global attention.

    Per-token FLOPs equal a dense layer's; parameters grow with the number of modalities.
    """

    def __init__(self, d: int, heads: int, ffn: int, n_modalities: int, dropout: float, form: str = "paper"):
        super().__init__()
        self.d, self.heads, self.dropout, self.form = d, heads, dropout, form
        m = range(n_modalities)
        self.in_proj = nn.ModuleList(nn.Linear(d, 3 * d) for _ in m)  # rows [W_Q; W_K; W_V]
        self.out_proj = nn.ModuleList(nn.Linear(d, d) for _ in m)
        self.ffn = nn.ModuleList(ffn_block(d, ffn, dropout) for _ in m)
        self.norm_attn = nn.ModuleList(nn.LayerNorm(d) for _ in m)
        self.norm_ffn = nn.ModuleList(nn.LayerNorm(d) for _ in m)
        self.drop = Dropout(dropout)
        for proj in self.in_proj:  # the same init as nn.MultiheadAttention (the dense layer)
            nn.init.xavier_uniform_(proj.weight)
            nn.init.zeros_(proj.bias)
        for proj in self.out_proj:
            nn.init.zeros_(proj.bias)

    def forward(self, x, pos, segments, key_padding_mask=None):
        assert len(segments) == len(self.in_proj), "one (start, end) segment per modality"
        d = self.d
        qk_in = x + pos
        qs, ks, vs = [], [], []
        for proj, (a, b) in zip(self.in_proj, segments):
            w, bias = proj.weight, proj.bias
            q, k = F.linear(qk_in[:, a:b], w[:2 * d], bias[:2 * d]).split(d, -1)
            qs.append(q), ks.append(k), vs.append(F.linear(x[:, a:b], w[2 * d:], bias[2 * d:]))
        bsz, s = x.shape[:2]
        heads = lambda t: torch.cat(t, 1).view(bsz, s, self.heads, d // self.heads).transpose(1, 2)
        mask = None if key_padding_mask is None else ~key_padding_mask[:, None, None, :]
        att = F.scaled_dot_product_attention(heads(qs), heads(ks), heads(vs), attn_mask=mask,
                                             dropout_p=self.dropout if self.training else 0.0)
        att = att.transpose(1, 2).reshape(bsz, s, d)
        # per-modality linear maps on slices; elementwise ops (dropout, ReLU) once on the whole sequence
        cat = lambda mods, t: torch.cat([m(t[:, a:b]) for m, (a, b) in zip(mods, segments)], 1)
        o = self.drop(cat(self.out_proj, att))
        h = torch.cat([residual(x[:, a:b], o[:, a:b], n, identity, self.form)
                       for n, (a, b) in zip(self.norm_attn, segments)], 1)
        f = self.ffn[0][2](F.relu(cat([f[0] for f in self.ffn], h)))
        f = self.drop(cat([f[3] for f in self.ffn], f))
        return torch.cat([residual(h[:, a:b], f[:, a:b], n, identity, self.form)
                          for n, (a, b) in zip(self.norm_ffn, segments)], 1)


class CrossAttentionLayer(nn.Module):
    """Two streams (robot+vision | tactile): self-attention in each stream, then each attends to the other."""

    def __init__(self, d: int, heads: int, ffn: int, dropout: float, form: str = "paper"):
        super().__init__()
        mk = lambda: nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.self_attn = nn.ModuleList([mk(), mk()])
        self.cross_attn = nn.ModuleList([mk(), mk()])
        self.ffn = nn.ModuleList([ffn_block(d, ffn, dropout), ffn_block(d, ffn, dropout)])
        self.norms = nn.ModuleList(nn.LayerNorm(d) for _ in range(6))
        self.drop = Dropout(dropout)
        self.form = form

    def forward(self, x, pos, segments, key_padding_mask=None):
        split = segments[0][1]  # segments = [(0, split), (split, S)]
        xs, ps = [x[:, :split], x[:, split:]], [pos[:, :split], pos[:, split:]]
        for i in range(2):
            q = xs[i] + ps[i]
            a = self.self_attn[i](q, q, xs[i], need_weights=False)[0]
            xs[i] = residual(xs[i], a, self.norms[3 * i], self.drop, self.form)
        ys = []
        for i in range(2):
            o = 1 - i
            a = self.cross_attn[i](xs[i] + ps[i], xs[o] + ps[o], xs[o], need_weights=False)[0]
            h = residual(xs[i], a, self.norms[3 * i + 1], self.drop, self.form)
            ys.append(residual(h, self.ffn[i](h), self.norms[3 * i + 2], self.drop, self.form))
        return torch.cat(ys, 1)


class FusionEncoder(LayerStack):
    """A stack of encoder layers of one kind: "detr" (dense, post-norm: ACT), "concat" (dense, paper form),
    "mot" (per-modality weights), "cross_attn" (two streams)."""

    def __init__(self, kind: str, layers: int, d: int, heads: int, ffn: int, dropout: float, n_modalities: int = 1):
        if kind == "detr":
            mk = lambda: DenseLayer(d, heads, ffn, dropout, form="post_norm")
        elif kind == "concat":
            mk = lambda: DenseLayer(d, heads, ffn, dropout, form="paper")
        elif kind == "mot":
            mk = lambda: MoTLayer(d, heads, ffn, n_modalities, dropout, form="paper")
        elif kind == "cross_attn":
            mk = lambda: CrossAttentionLayer(d, heads, ffn, dropout, form="paper")
        else:
            raise ValueError(f"unknown encoder kind {kind!r}")
        # The paper form never normalizes the residual stream; a final LayerNorm (per modality for MoT,
        # per stream for cross-attention) bounds the memory the decoder attends to, as pre-norm
        # transformers do. Without it ViTacMotor plateaued on the overfit test (see README notes).
        n_final = {"detr": 0, "concat": 1, "mot": n_modalities, "cross_attn": 2}[kind]
        super().__init__(kind, mk, layers, d, n_final)
