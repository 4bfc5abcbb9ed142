"""MoT layer (paper eqs. 4-7) against a dense encoder layer, and modality routing by slicing."""
import torch

from vitacbullet.algorithms.vitacmotor.mot import DenseLayer, FusionEncoder, MoTLayer

D, HEADS, FFN = 16, 4, 32
SEGMENTS = [(0, 3), (3, 7), (7, 10)]


def _tie(mot: MoTLayer, dense: DenseLayer):
    """Copy the dense layer's weights into every modality of the MoT layer."""
    with torch.no_grad():
        for m in range(len(mot.in_proj)):
            mot.in_proj[m].weight.copy_(dense.attn.in_proj_weight)
            mot.in_proj[m].bias.copy_(dense.attn.in_proj_bias)
            mot.out_proj[m].weight.copy_(dense.attn.out_proj.weight)
            mot.out_proj[m].bias.copy_(dense.attn.out_proj.bias)
            mot.ffn[m].load_state_dict(dense.ffn.state_dict())
            mot.norm_attn[m].load_state_dict(dense.norm1.state_dict())
            mot.norm_ffn[m].load_state_dict(dense.norm2.state_dict())


def _randomize_norms(*mods):
    with torch.no_grad():
        for mod in mods:
            for n in mod.modules():
                if isinstance(n, torch.nn.LayerNorm):
                    n.weight.uniform_(0.5, 1.5)
                    n.bias.uniform_(-0.5, 0.5)


def test_tied_mot_equals_dense_layer():
    torch.manual_seed(0)
    dense = DenseLayer(D, HEADS, FFN, dropout=0.0, form="paper").eval()
    mot = MoTLayer(D, HEADS, FFN, n_modalities=3, dropout=0.0, form="paper").eval()
    _randomize_norms(dense)
    _tie(mot, dense)
    x, pos = torch.randn(2, 10, D), torch.randn(1, 10, D)
    torch.testing.assert_close(mot(x, pos, SEGMENTS), dense(x, pos), atol=1e-5, rtol=1e-5)
    pad = torch.zeros(2, 10, dtype=torch.bool)
    pad[1, 8:] = True  # key padding must be honoured the same way
    torch.testing.assert_close(mot(x, pos, SEGMENTS, pad), dense(x, pos, key_padding_mask=pad), atol=1e-5, rtol=1e-5)


def test_mot_routes_each_segment_to_its_own_weights():
    torch.manual_seed(1)
    mot = MoTLayer(D, HEADS, FFN, n_modalities=3, dropout=0.0).eval()
    x, pos = torch.randn(2, 10, D), torch.randn(1, 10, D)
    y0 = mot(x, pos, SEGMENTS)
    with torch.no_grad():  # the FFN of modality 1 only touches modality-1 tokens
        mot.ffn[1][0].weight.add_(torch.randn_like(mot.ffn[1][0].weight))
    y1 = mot(x, pos, SEGMENTS)
    assert torch.equal(y0[:, :3], y1[:, :3]) and torch.equal(y0[:, 7:], y1[:, 7:])
    assert not torch.allclose(y0[:, 3:7], y1[:, 3:7])
    with torch.no_grad():  # modality 2's keys/values reach every token through the shared attention
        mot.in_proj[2].weight.add_(torch.randn_like(mot.in_proj[2].weight))
    y2 = mot(x, pos, SEGMENTS)
    assert not torch.allclose(y1[:, :3], y2[:, :3])


def test_paper_residual_form_differs_from_post_norm():
    torch.manual_seed(2)
    paper = DenseLayer(D, HEADS, FFN, 0.0, form="paper").eval()
    post = DenseLayer(D, HEADS, FFN, 0.0, form="post_norm").eval()
    post.load_state_dict(paper.state_dict())
    x, pos = torch.randn(1, 5, D) * 3, torch.zeros(1, 5, D)
    y_post = post(x, pos)
    # post-norm output is LayerNorm'd per token; the paper form keeps the residual stream's scale
    torch.testing.assert_close(y_post.mean(-1), torch.zeros(1, 5), atol=1e-5, rtol=0)
    assert paper(x, pos).std(-1).mean() > 1.5


def test_fusion_encoders_keep_shape_and_cross_attention_mixes_streams():
    torch.manual_seed(3)
    x, pos = torch.randn(2, 10, D), torch.randn(1, 10, D)
    for kind, segs in (("mot", SEGMENTS), ("concat", None), ("detr", None), ("cross_attn", [(0, 4), (4, 10)])):
        enc = FusionEncoder(kind, 2, D, HEADS, FFN, 0.0, n_modalities=3).eval()
        assert enc(x, pos, segs).shape == x.shape
    enc = FusionEncoder("cross_attn", 1, D, HEADS, FFN, 0.0).eval()
    x2 = x.clone()
    x2[:, 4:] += 1.0  # change only the tactile stream: the vision stream must see it via cross-attention
    assert not torch.allclose(enc(x, pos, [(0, 4), (4, 10)])[:, :4], enc(x2, pos, [(0, 4), (4, 10)])[:, :4])
