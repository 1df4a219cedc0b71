"""Policy parameters as layer tokens, and their min-max normalisation (paper Sec. 3.3).

The Diffusion Transformer does not see a policy as one long vector: following HyperDiffusion
(Erkoc et al. 2023), which follows G.pt (Peebles et al. 2022), *every weight matrix and every bias
vector is one token*. A layer too big for one token can be split into fixed-size chunks, each
chunk its own token (G.pt's ``chunk_within_layer``); the last chunk keeps the remainder, so no
padding is ever added and the round trip ``theta -> tokens -> theta`` is pure indexing: exact.

Vocabulary: ``theta`` is a flat parameter vector ``(N, D)`` in the layout's order (each weight
flattened row-major, as ``torch.Tensor.reshape(-1)`` does); a *layout* is the list
``[(name, shape), ...]`` that says how ``theta`` is cut; a token's *size* is how many numbers it
holds. After the per-token encoder of :mod:`pdlib.diffusion.dit` the tokens become ``(N, L, width)``.

The second idea here is :class:`MinMaxNormalizer`: weights are mapped to ``[-1, 1]`` with the
minimum and maximum over the whole training set (paper Sec. 3.3), which is why the decoder of the
DiT ends in ``tanh``. The statistics are stored with the model (:meth:`MinMaxNormalizer.state`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Sequence

import torch

from pdlib.rl.policy import Layout, check_layout

####################################################################################################
# Tokeniser
####################################################################################################


@dataclass(frozen=True)
class TokenSpec:
    """Where one token lives inside ``theta``."""

    name: str
    """Token name: the layer's name, with ``[k]`` appended for the k-th chunk of a split layer."""
    layer: str
    """Name of the weight matrix or bias vector the token comes from."""
    start: int
    """Offset of the token's first number in ``theta`` (numbers, 0-based)."""
    size: int
    """How many numbers the token holds (>= 1)."""


class LayerTokenizer:
    """Cuts ``theta (N, D)`` into one token per weight matrix and per bias vector.

    ``chunk_size`` (numbers, or None for no limit): a layer with more numbers is split into
    ``ceil(n / chunk_size)`` tokens of ``chunk_size`` numbers, the last holding the remainder.
    """

    def __init__(self, layout: Layout, chunk_size: int | None = None):
        self.layout = check_layout(layout)
        if chunk_size is not None and int(chunk_size) < 1:
            raise ValueError(f"chunk_size must be a positive number of values or None, got {chunk_size}")
        self.chunk_size = None if chunk_size is None else int(chunk_size)
        specs: list[TokenSpec] = []
        start = 0
        for name, shape in self.layout:
            n = math.prod(shape)
            step = n if self.chunk_size is None else self.chunk_size
            pieces = range(0, n, step)
            for k, off in enumerate(pieces):
                label = name if len(pieces) == 1 else f"{name}[{k}]"
                specs.append(TokenSpec(label, name, start + off, min(step, n - off)))
            start += n
        self.specs: list[TokenSpec] = specs
        self.dim: int = start

    # ---- sizes ------------------------------------------------------------------------------

    @property
    def num_tokens(self) -> int:
        """L, the number of layer tokens."""
        return len(self.specs)

    @property
    def token_sizes(self) -> list[int]:
        """Numbers in each token, in token order."""
        return [s.size for s in self.specs]

    @property
    def token_names(self) -> list[str]:
        return [s.name for s in self.specs]

    def runs(self) -> list[tuple[int, int, int]]:
        """Maximal runs of consecutive equal-size tokens, ``[(start, size, count), ...]`` in order.

        A run is contiguous in ``theta``, so ``theta[:, start : start + count * size]`` viewed as
        ``(N, count, size)`` holds its tokens without a copy: the chunks of one split layer form
        one run, every unsplit layer its own. Batched per-token encoders use this.
        """
        runs: list[list[int]] = []
        for s in self.specs:
            if runs and runs[-1][1] == s.size and runs[-1][0] + runs[-1][1] * runs[-1][2] == s.start:
                runs[-1][2] += 1
            else:
                runs.append([s.start, s.size, 1])
        return [tuple(r) for r in runs]

    # ---- theta <-> tokens ------------------------------------------------------------------

    def check_theta(self, theta) -> torch.Tensor:
        """``theta`` as a 2-D tensor ``(N, D)``; ValueError on a wrong length or non-finite values."""
        theta = torch.as_tensor(theta)
        if theta.ndim == 1:
            theta = theta[None]
        if theta.ndim != 2 or theta.shape[1] != self.dim:
            raise ValueError(
                f"theta has shape {tuple(theta.shape)} but this layout holds {self.dim} numbers per "
                f"policy: pass an (N, {self.dim}) array flattened in layout order "
                f"({', '.join(n for n, _ in self.layout)})"
            )
        if not torch.isfinite(theta).all():
            raise ValueError("theta contains NaN or inf: drop or repair those policies before tokenising")
        return theta

    def split(self, theta) -> list[torch.Tensor]:
        """``theta (N, D)`` -> list of L tokens, token i of shape ``(N, size_i)`` (views, no copy)."""
        theta = self.check_theta(theta)
        return [theta[:, s.start : s.start + s.size] for s in self.specs]

    def join(self, tokens: Sequence[torch.Tensor]) -> torch.Tensor:
        """Inverse of :meth:`split`: list of L tokens ``(N, size_i)`` -> ``theta (N, D)``."""
        if len(tokens) != self.num_tokens:
            raise ValueError(f"expected {self.num_tokens} tokens, got {len(tokens)}")
        for tok, s in zip(tokens, self.specs):
            if tok.ndim != 2 or tok.shape[1] != s.size:
                raise ValueError(f"token {s.name!r} must have shape (N, {s.size}), got {tuple(tok.shape)}")
        return torch.cat(list(tokens), dim=1)

    def layer_views(self, theta) -> dict[str, torch.Tensor]:
        """``theta (D,)`` or ``(N, D)`` -> ``{layer name: tensor of the layer's shape}`` (with N first)."""
        theta = self.check_theta(theta)
        out, start = {}, 0
        for name, shape in self.layout:
            n = math.prod(shape)
            out[name] = theta[:, start : start + n].reshape(theta.shape[0], *shape)
            start += n
        return out

    def __repr__(self) -> str:
        return f"LayerTokenizer(D={self.dim}, L={self.num_tokens}, chunk_size={self.chunk_size})"


####################################################################################################
# Min-max normalisation
####################################################################################################


class MinMaxNormalizer:
    """Maps ``theta`` to ``[-1, 1]`` with min/max fitted on a training set (paper Sec. 3.3).

    ``x_n = 2 (x - lo) / (hi - lo) - 1`` and back ``x = (x_n + 1) / 2 (hi - lo) + lo``, computed in
    float64. ``granularity="global"`` (the paper's reading: one min and one max over the whole
    training set), ``"token"`` (one pair per token, useful when layers differ in scale) or
    ``"param"`` (one pair per number: each weight's own range over the training policies). For a
    set fine-tuned from one CNP the policies differ by about 1 % of the global range (walk_morph:
    a variance of 5.7e-4 in global units), so under the global map the forward process buries
    what tells them apart in the first few noise levels; per number, that difference spans
    [-1, 1] (``docs/diffusion-notes.md``).

    Exactness: float32 ``theta`` normalised to float64 and back, then cast to float32, returns the
    very same bits (the float64 error is ~1e-16, far below a float32 ulp). The model itself runs in
    float32, where the round trip is exact to a few float32 ulps of ``hi - lo``.
    """

    def __init__(self, granularity: Literal["global", "token", "param"] = "global"):
        if granularity not in ("global", "token", "param"):
            raise ValueError(f"granularity must be 'global', 'token' or 'param', got {granularity!r}")
        self.granularity = granularity
        self.lo: torch.Tensor | None = None  # (D,) float64, broadcast per number
        self.hi: torch.Tensor | None = None  # (D,) float64

    def fit(self, theta, tokenizer: LayerTokenizer) -> "MinMaxNormalizer":
        theta = tokenizer.check_theta(theta).double()
        lo = torch.empty(tokenizer.dim, dtype=torch.float64)
        hi = torch.empty(tokenizer.dim, dtype=torch.float64)
        if self.granularity == "global":
            lo[:], hi[:] = theta.min(), theta.max()
        elif self.granularity == "param":
            lo[:], hi[:] = theta.min(0).values, theta.max(0).values
        else:
            for s in tokenizer.specs:
                part = theta[:, s.start : s.start + s.size]
                lo[s.start : s.start + s.size] = part.min()
                hi[s.start : s.start + s.size] = part.max()
        # A constant token or number (hi == lo) would divide by zero; give it unit half-range instead.
        hi = torch.where(hi > lo, hi, lo + 2.0)
        self.lo, self.hi = lo, hi
        return self

    def _check(self, x) -> torch.Tensor:
        if self.lo is None:
            raise ValueError("MinMaxNormalizer is not fitted: call fit(theta_train, tokenizer) first")
        x = torch.as_tensor(x)
        if x.shape[-1] != self.lo.shape[0]:
            raise ValueError(f"expected last dimension {self.lo.shape[0]}, got shape {tuple(x.shape)}")
        return x

    def normalize(self, theta) -> torch.Tensor:
        """``theta`` -> ``[-1, 1]`` on the training set; float64 in, float64 out, else float32."""
        x = self._check(theta)
        y = 2.0 * (x.double() - self.lo) / (self.hi - self.lo) - 1.0
        return y if x.dtype == torch.float64 else y.float()

    def denormalize(self, x_n) -> torch.Tensor:
        """Exact inverse of :meth:`normalize` (same dtype rule)."""
        x = self._check(x_n)
        y = (x.double() + 1.0) * 0.5 * (self.hi - self.lo) + self.lo
        return y if x.dtype == torch.float64 else y.float()

    def state(self) -> dict:
        """Plain tensors and strings, for a checkpoint (``torch.load(weights_only=True)`` safe)."""
        return {"granularity": self.granularity, "lo": self.lo, "hi": self.hi}

    @classmethod
    def from_state(cls, state: dict) -> "MinMaxNormalizer":
        n = cls(state["granularity"])
        n.lo, n.hi = state["lo"].double(), state["hi"].double()
        return n
