"""The Diffusion Transformer over layer tokens (paper Sec. 3.3, Fig. 2, bottom right).

The paper adapts HyperDiffusion's transformer (Erkoc et al. 2023, itself G.pt by Peebles et al.
2022, a minGPT without masking). The sequence the transformer sees is::

    [cond tokens | timestep token | layer tokens]           (N, C/cond_token_size + 1 + L, width)

* layer tokens: one per weight matrix and bias vector of the policy (:mod:`pdlib.diffusion.tokens`), each
  with its *own* linear encoder ``size_i -> width`` and its own linear decoder ``width -> size_i``;
  the decoder ends in ``tanh`` so the output lives in the ``[-1, 1]`` range of the normalised
  weights (Sec. 3.3);
* cond tokens: the condition is part of the input ``x = [cond | theta_t]`` (input-based
  conditioning), cut into tokens of ``cond_token_size`` scalars, each with its own linear encoder
  ("a simple normalized scalar appears to be sufficient", Sec. 3.3);
* timestep token: sinusoidal encoding of ``t`` followed by a linear encoder;
* a learned position embedding, then pre-LayerNorm GPT-2 blocks.

Sizes live in :data:`SIZES`; ``paper`` (width 3040, 16 heads, 12 layers) has about 1.54e9
parameters with the compact layout, which is the paper's "1537M". Count it without allocating
memory with :func:`param_count`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch
import torch.nn as nn
import torch.nn.functional as F

from pdlib.diffusion.tokens import LayerTokenizer
from pdlib.rl.policy import Layout, actor_layout

####################################################################################################
# Config and size registry
####################################################################################################


@dataclass
class DiTConfig:
    """Shape of the Diffusion Transformer. The ``paper`` size reproduces Sec. 3.3."""

    width: int = 128
    """Token width after the per-token linear encoders (paper: 3040; multiple of ``heads``)."""
    depth: int = 4
    """Number of transformer blocks (paper: 12)."""
    heads: int = 4
    """Attention heads per block (paper: 16)."""
    mlp_ratio: float = 4.0
    """Hidden width of each block's MLP, as a multiple of ``width`` (GPT-2: 4)."""
    chunk_size: int | None = None
    """Largest number of values in one layer token; None keeps one token per layer (paper)."""
    cond_token_size: int = 1
    """Condition scalars per condition token (1: one token per scalar, as G.pt does for scalars)."""
    time_freq_dim: int = 256
    """Length of the sinusoidal timestep encoding before its linear encoder (even, 64-512)."""
    out_tanh: bool = True
    """End each decoder in tanh (paper, for the x0 target); set False for an epsilon target."""
    dropout: float = 0.0
    """Dropout on attention and residual branches (0-0.1; 0 as in HyperDiffusion)."""
    init_std: float = 0.02
    """Std of the normal init of every linear weight (GPT-2 and G.pt: 0.02)."""

    def __post_init__(self):
        if self.width % self.heads:
            raise ValueError(f"width ({self.width}) must be a multiple of heads ({self.heads})")
        if self.time_freq_dim % 2:
            raise ValueError(f"time_freq_dim must be even, got {self.time_freq_dim}")


# name -> overrides of DiTConfig. tiny: CI and overfitting tests; small: the CPU default;
# paper: Sec. 3.3, for GPU users only (never trained in this repository).
SIZES: dict[str, dict] = {
    "tiny": dict(width=64, depth=2, heads=4),
    "small": dict(width=128, depth=4, heads=4),
    "paper": dict(width=3040, depth=12, heads=16),
}


def dit_config(size: str, **overrides) -> DiTConfig:
    """The registered config ``size`` with ``overrides`` applied; ValueError for unknown names."""
    if size not in SIZES:
        raise ValueError(f"unknown DiT size {size!r}: choose one of {sorted(SIZES)}")
    return replace(DiTConfig(**SIZES[size]), **overrides)


####################################################################################################
# Embedding layers
####################################################################################################


def timestep_encoding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal encoding of integer steps ``t (N,)`` -> ``(N, dim)`` (Vaswani et al. 2017)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]  # (N, half)
    return torch.cat([torch.cos(args), torch.sin(args)], dim=1)  # (N, dim)


class TokenEncoder(nn.Module):
    """One linear map per token, ``size_i -> width``, batched over runs of equal-size tokens.

    Same parameters as a list of ``nn.Linear(size_i, width)``, one per token. The chunks of a split
    layer form one run (:meth:`pdlib.diffusion.tokens.LayerTokenizer.runs`), a view of ``theta``, so L small
    matmuls become a few batched ones and nothing is gathered or copied.
    """

    def __init__(self, tokenizer: LayerTokenizer, width: int, bias: bool):
        super().__init__()
        self.runs = tokenizer.runs()
        self.weights = nn.ParameterList(nn.Parameter(torch.empty(n, size, width)) for _, size, n in self.runs)
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(n, width)) for _, _, n in self.runs) if bias else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = []
        for r, (start, size, n) in enumerate(self.runs):
            if n == 1:  # a plain matmul reads the strided slice without copying it
                y = (x[:, start : start + size] @ self.weights[r][0])[:, None]  # (N, 1, width)
            else:
                chunk = x[:, start : start + n * size].unflatten(1, (n, size))  # (N, n, size)
                y = torch.einsum("nks,ksd->nkd", chunk, self.weights[r])  # (N, n, width)
            out.append(y + self.biases[r] if self.biases is not None else y)
        return torch.cat(out, dim=1)  # (N, L, width)


class TokenDecoder(nn.Module):
    """One linear map per token, ``width -> size_i``, concatenated back into ``theta`` order."""

    def __init__(self, tokenizer: LayerTokenizer, width: int, bias: bool):
        super().__init__()
        self.runs = tokenizer.runs()
        self.weights = nn.ParameterList(nn.Parameter(torch.empty(n, width, size)) for _, size, n in self.runs)
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(n, size)) for _, size, n in self.runs) if bias else None

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        out, tok = [], 0
        for r, (_, size, n) in enumerate(self.runs):
            if n == 1:
                y = (h[:, tok] @ self.weights[r][0])[:, None]  # (N, 1, size)
            else:
                y = torch.einsum("nkd,kds->nks", h[:, tok : tok + n], self.weights[r])  # (N, n, size)
            if self.biases is not None:
                y = y + self.biases[r]
            out.append(y.flatten(1))
            tok += n
        return torch.cat(out, dim=1)  # (N, D)


####################################################################################################
# Transformer blocks (GPT-2, pre-LayerNorm, no causal mask)
####################################################################################################


class Attention(nn.Module):
    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.dropout = dropout
        self.resid_drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, s, d = x.shape
        q, k, v = self.qkv(x).view(n, s, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)  # (N, H, S, d_h)
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        return self.resid_drop(self.proj(y.transpose(1, 2).reshape(n, s, d)))  # (N, S, width)


class Block(nn.Module):
    def __init__(self, width: int, heads: int, mlp_ratio: float, dropout: float):
        super().__init__()
        hidden = int(width * mlp_ratio)
        self.ln1 = nn.LayerNorm(width)
        self.attn = Attention(width, heads, dropout)
        self.ln2 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width), nn.Dropout(dropout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


####################################################################################################
# The Diffusion Transformer
####################################################################################################


class DiT(nn.Module):
    """``model(x, t)``: ``x = [cond | theta_t]`` ``(N, C + D)``, ``t (N,)`` -> prediction ``(N, D)``."""

    def __init__(self, cfg: DiTConfig, layout: Layout | None = None, cond_dim: int = 0):
        super().__init__()
        if cond_dim < 0:
            raise ValueError(f"cond_dim must be >= 0, got {cond_dim}")
        self.cfg = cfg
        layout = actor_layout() if layout is None else layout  # default: the shipped compact policies (225 inputs)
        self.layout = layout
        self.cond_dim = int(cond_dim)
        self.theta_tok = LayerTokenizer(layout, cfg.chunk_size)
        self.cond_tok = LayerTokenizer([("cond", (cond_dim,))], cfg.cond_token_size) if cond_dim else None
        self.num_cond_tokens = self.cond_tok.num_tokens if self.cond_tok else 0
        self.seq_len = self.num_cond_tokens + 1 + self.theta_tok.num_tokens
        w = cfg.width

        # Encoders: the layer tokens' are bias-free as in G.pt; the scalar ones need a bias so a
        # condition of 0 is not the zero vector.
        self.cond_enc = TokenEncoder(self.cond_tok, w, bias=True) if self.cond_tok else None
        self.time_enc = nn.Linear(cfg.time_freq_dim, w)
        self.theta_enc = TokenEncoder(self.theta_tok, w, bias=False)
        # LayerNorm on the encoded layer tokens and the timestep token (G.pt's ln_in) evens out
        # the very different token sizes (28 .. 28,544 numbers). Not on the condition tokens: the
        # norm of a scalar token c * w is what carries c.
        self.ln_in = nn.LayerNorm(w)
        # Zero-init position embedding (as G.pt): each token already has its own encoder, so the
        # model knows which token is which from the first step.
        self.pos_emb = nn.Parameter(torch.zeros(1, self.seq_len, w))
        self.blocks = nn.ModuleList(Block(w, cfg.heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.depth))
        self.ln_f = nn.LayerNorm(w)
        self.theta_dec = TokenDecoder(self.theta_tok, w, bias=False)
        self._init_weights()

    def _init_weights(self) -> None:
        std = self.cfg.init_std
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, 0.0, std)
                nn.init.zeros_(m.bias)
            elif isinstance(m, (TokenEncoder, TokenDecoder)):
                for p in m.weights:
                    nn.init.normal_(p, 0.0, std)

    @property
    def theta_dim(self) -> int:
        return self.theta_tok.dim

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        c = self.cond_dim
        if x.ndim != 2 or x.shape[1] != c + self.theta_dim:
            raise ValueError(
                f"DiT input must be [cond | theta] of shape (N, {c} + {self.theta_dim}), got {tuple(x.shape)}"
            )
        parts = []
        if self.cond_enc is not None:
            parts.append(self.cond_enc(x[:, :c]))  # (N, L_c, width)
        t_tok = self.time_enc(timestep_encoding(t, self.cfg.time_freq_dim))[:, None]  # (N, 1, width)
        theta_toks = self.theta_enc(x[:, c:])  # (N, L, width)
        parts.append(self.ln_in(torch.cat([t_tok, theta_toks], dim=1)))
        h = torch.cat(parts, dim=1) + self.pos_emb  # (N, S, width)
        for block in self.blocks:
            h = block(h)
        h = self.ln_f(h[:, self.num_cond_tokens + 1 :])  # (N, L, width): the layer tokens
        out = self.theta_dec(h)  # (N, D)
        return torch.tanh(out) if self.cfg.out_tanh else out  # tanh: output in [-1, 1] (Sec. 3.3)

    def describe(self) -> list[dict]:
        """One row per token, in sequence order: kind, name, numbers held, encoder shape."""
        rows = []
        if self.cond_tok:
            for s in self.cond_tok.specs:
                rows.append(dict(kind="cond", name=s.name, size=s.size))
        rows.append(dict(kind="time", name="t", size=self.cfg.time_freq_dim))
        for s in self.theta_tok.specs:
            rows.append(dict(kind="layer", name=s.name, size=s.size))
        for r in rows:
            r["encoder"] = (r["size"], self.cfg.width)
        return rows

    def config_state(self) -> dict:
        return {"dit": asdict(self.cfg), "layout": [[n, list(s)] for n, s in self.layout], "cond_dim": self.cond_dim}


def build_dit(size: str, layout: Layout | None = None, cond_dim: int = 0, **overrides) -> DiT:
    """A freshly initialised DiT of a registered size."""
    return DiT(dit_config(size, **overrides), layout, cond_dim)


def param_count(name: str, cond_dim: int, layout: Layout | None = None, **overrides) -> int:
    """Parameters of DiT size ``name``, counted on the meta device (no memory allocated)."""
    with torch.device("meta"):
        model = build_dit(name, layout, cond_dim, **overrides)
    return sum(p.numel() for p in model.parameters())
