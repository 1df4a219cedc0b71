"""The Diffusion Transformer: token encoders equal per-token Linears, sizes, tanh, clear errors."""

import pytest
import torch

from pdlib.diffusion.dit import SIZES, DiT, TokenDecoder, TokenEncoder, build_dit, dit_config, param_count
from pdlib.diffusion.tokens import LayerTokenizer
from pdlib.rl.policy import actor_layout, layout_size

COMPACT_LAYOUT = actor_layout()  # the compact actor at the 225 inputs of the shipped tracking policies
BASELINE_LAYOUT = actor_layout(223, "big")

torch.set_num_threads(1)  # small matmuls; more threads only oversubscribe a shared CPU

SMALL_LAYOUT = [("pi.0.weight", (16, 12)), ("pi.0.bias", (16,)), ("pi.2.weight", (8, 16)), ("pi.2.bias", (8,)),
                ("pi.4.weight", (4, 8)), ("pi.4.bias", (4,))]  # fmt: skip


def test_paper_size_has_about_1_5_billion_parameters():
    n = param_count("paper", cond_dim=10)
    assert 1.3e9 <= n <= 1.8e9
    assert dit_config("paper").width == 3040 and dit_config("paper").heads == 16 and dit_config("paper").depth == 12


def test_param_count_on_meta_equals_a_real_model():
    for name in ("tiny", "small"):
        real = build_dit(name, COMPACT_LAYOUT, cond_dim=10)
        assert param_count(name, cond_dim=10) == sum(p.numel() for p in real.parameters())
    assert param_count("tiny", 10) < param_count("small", 10) < param_count("paper", 10)


@pytest.mark.parametrize("chunk", [None, 5, 64])
def test_token_encoder_and_decoder_equal_one_linear_per_token(chunk):
    torch.manual_seed(0)
    tok = LayerTokenizer(SMALL_LAYOUT, chunk)
    enc, dec = TokenEncoder(tok, 8, bias=True), TokenDecoder(tok, 8, bias=True)
    for p in list(enc.parameters()) + list(dec.parameters()):
        torch.nn.init.normal_(p)
    # the reference: a plain list of nn.Linear, one per token, filled from the batched weights
    w_enc = [w[k] for w in enc.weights for k in range(w.shape[0])]
    b_enc = [b[k] for b in enc.biases for k in range(b.shape[0])]
    w_dec = [w[k] for w in dec.weights for k in range(w.shape[0])]
    b_dec = [b[k] for b in dec.biases for k in range(b.shape[0])]
    theta = torch.randn(3, tok.dim)
    ref_tokens = torch.stack([piece @ w + b for piece, w, b in zip(tok.split(theta), w_enc, b_enc)], dim=1)
    assert torch.allclose(enc(theta), ref_tokens, atol=1e-5)
    h = torch.randn(3, tok.num_tokens, 8)
    ref_theta = tok.join([h[:, i] @ w + b for i, (w, b) in enumerate(zip(w_dec, b_dec))])
    assert torch.allclose(dec(h), ref_theta, atol=1e-5)


def test_forward_shapes_sequence_and_tanh():
    torch.manual_seed(0)
    model = build_dit("tiny", SMALL_LAYOUT, cond_dim=3, init_std=1.0)  # large init: tanh must bound it
    assert model.seq_len == 3 + 1 + 6
    kinds = [r["kind"] for r in model.describe()]
    assert kinds == ["cond"] * 3 + ["time"] + ["layer"] * 6
    x = torch.randn(5, 3 + model.theta_dim)
    out = model(x, torch.randint(0, 300, (5,)))
    assert out.shape == (5, layout_size(SMALL_LAYOUT)) and out.abs().max() <= 1.0 and out.abs().max() > 0.99
    lin = build_dit("tiny", SMALL_LAYOUT, cond_dim=3, init_std=1.0, out_tanh=False)
    assert lin(x, torch.zeros(5, dtype=torch.long)).abs().max() > 1.0


def test_condition_and_timestep_change_the_output():
    torch.manual_seed(0)
    model = build_dit("tiny", SMALL_LAYOUT, cond_dim=2, init_std=0.2)
    x = torch.randn(1, 2 + model.theta_dim)
    t = torch.tensor([10])
    y0 = model(x, t)
    x2 = x.clone()
    x2[0, 0] += 1.0
    assert not torch.allclose(model(x2, t), y0)
    assert not torch.allclose(model(x, torch.tensor([200])), y0)


def test_chunked_baseline_layout_builds_on_meta():
    n = param_count("tiny", cond_dim=10, layout=BASELINE_LAYOUT, chunk_size=8192)
    with torch.device("meta"):
        m = build_dit("tiny", BASELINE_LAYOUT, 10, chunk_size=8192)
    assert max(r["size"] for r in m.describe() if r["kind"] == "layer") == 8192
    assert n > 2 * 64 * layout_size(BASELINE_LAYOUT)  # encoders + decoders alone


def test_bad_input_raises_clear_errors():
    with pytest.raises(ValueError, match="unknown DiT size"):
        dit_config("huge")
    with pytest.raises(ValueError, match="multiple of heads"):
        dit_config("tiny", width=30)
    model = build_dit("tiny", SMALL_LAYOUT, cond_dim=3)
    with pytest.raises(ValueError, match=r"\[cond \| theta\]"):
        model(torch.zeros(2, model.theta_dim), torch.zeros(2, dtype=torch.long))
    assert set(SIZES) == {"tiny", "small", "paper"}
    assert isinstance(model, DiT)
