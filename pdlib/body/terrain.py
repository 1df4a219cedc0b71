"""Terrains of paper Sec. 5.2: flat ground, or a heightfield of uniformly random heights.

Two parameters:

* ``spatial_scale`` (metres, [0.25, 1.50]): the spacing of the random grid in x and y.
* ``depth`` ([0, 1]): shrinks the height range from the maximum allowed at that scale to 0.

The maximum height deviation is linear in the scale, 0.25 m at 0.25 m and 0.80 m at 1.50 m::

    max_dev(s) = 0.25 + (0.80 - 0.25) * (s - 0.25) / (1.50 - 0.25)      # metres (paper Sec. 5.2)
    h(node) ~ U(0, depth * max_dev(s))                                  # one draw per grid node

Between the nodes the surface blends the four nearest nodes with smoothstep weights
``3u^2 - 2u^3`` (value noise: smooth, and never outside the nodes' range, unlike a cubic
spline), sampled every ``resolution`` metres for MuJoCo to triangulate. Small scales give
rocky ground, large scales smooth hills.
The terrain is shifted so that the ground under the origin, where characters start, is at
z = 0. The same ``seed`` gives the same terrain.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

SCALE_RANGE = (0.25, 1.50)  # metres
DEV_RANGE = (0.25, 0.80)  # metres, max height deviation at the two ends of SCALE_RANGE


def max_deviation(spatial_scale: float) -> float:
    """Maximum height deviation in metres at ``spatial_scale`` (``depth = 1``)."""
    (s0, s1), (d0, d1) = SCALE_RANGE, DEV_RANGE
    return d0 + (d1 - d0) * (spatial_scale - s0) / (s1 - s0)


def _value_noise(nodes: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Heights (len(u), len(u)) at grid coordinates u (in node units) along y and x."""
    i = np.clip(np.floor(u).astype(int), 0, nodes.shape[0] - 2)
    t = u - i
    w = t * t * (3 - 2 * t)  # smoothstep: C1, zero slope at the nodes
    wy, wx = w[:, None], w[None, :]
    iy, ix = i[:, None], i[None, :]
    return ((1 - wy) * (1 - wx) * nodes[iy, ix] + (1 - wy) * wx * nodes[iy, ix + 1]
            + wy * (1 - wx) * nodes[iy + 1, ix] + wy * wx * nodes[iy + 1, ix + 1])  # fmt: skip


@dataclass(frozen=True)
class Terrain:
    """A terrain; ``Terrain(1.0, 0.0)`` (or :meth:`flat`) is flat ground."""

    spatial_scale: float = 1.0  # metres, grid spacing of the random heights, [0.25, 1.50]
    depth: float = 0.0  # fraction of max_deviation(spatial_scale), [0, 1]; 0 = flat
    seed: int = 0  # random seed of the heights
    extent: float = 32.0  # metres, side of the square heightfield centred on the origin
    resolution: float = 0.125  # metres, spacing of the heightfield samples MuJoCo sees

    def __post_init__(self):
        lo, hi = SCALE_RANGE
        if not (np.isfinite(self.spatial_scale) and lo <= self.spatial_scale <= hi):
            raise ValueError(f"Terrain.spatial_scale={self.spatial_scale} is out of range [{lo}, {hi}] (metres)")
        if not (np.isfinite(self.depth) and 0.0 <= self.depth <= 1.0):
            raise ValueError(f"Terrain.depth={self.depth} is out of range [0, 1] (0 = flat)")
        if not 4.0 <= self.extent <= 200.0:
            raise ValueError(f"Terrain.extent={self.extent} is out of range [4, 200] (metres)")
        if not 0.02 <= self.resolution <= self.spatial_scale:
            raise ValueError(
                f"Terrain.resolution={self.resolution} must be in [0.02, spatial_scale={self.spatial_scale}] (metres)"
            )

    @classmethod
    def flat(cls) -> "Terrain":
        return cls(1.0, 0.0)

    @classmethod
    def parse(cls, text: "str | Terrain | None") -> "Terrain":
        """``"flat"``, ``"SCALE,DEPTH"`` or ``"SCALE,DEPTH,SEED"`` (e.g. ``"0.5,0.8"``)."""
        if isinstance(text, Terrain):
            return text
        if text is None or str(text).strip().lower() in ("", "flat", "none"):
            return cls.flat()
        try:
            parts = [float(p) for p in str(text).replace(":", ",").split(",")]
        except ValueError:
            parts = []
        if len(parts) not in (2, 3):
            raise ValueError(f"terrain {text!r}: use 'flat' or 'SCALE,DEPTH[,SEED]', e.g. '0.5,0.8'")
        return cls(parts[0], parts[1], int(parts[2]) if len(parts) == 3 else 0)

    @property
    def is_flat(self) -> bool:
        return self.depth == 0.0

    @property
    def max_height(self) -> float:
        """Height range of the random nodes, metres (``depth * max_deviation``)."""
        return self.depth * max_deviation(self.spatial_scale)

    def to_dict(self) -> dict:
        return dict(spatial_scale=self.spatial_scale, depth=self.depth, seed=self.seed)

    def cond(self) -> np.ndarray:
        """The two scalars the diffusion model is conditioned on (paper Table 1: +2 scalars)."""
        return np.array([self.spatial_scale, self.depth], dtype=np.float64)

    # ----------------------------------------------------------------------------------------
    @functools.cached_property
    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(coords (n,), heights (n, n)): samples in metres, rows along y, columns along x."""
        n = int(round(self.extent / self.resolution)) + 1
        xs = np.linspace(-self.extent / 2, self.extent / 2, n)
        if self.is_flat:
            return xs, np.zeros((n, n))
        rng = np.random.default_rng(self.seed)
        m = int(np.ceil(self.extent / self.spatial_scale)) + 2
        origin = -(m - 1) / 2 * self.spatial_scale  # node 0's coordinate, metres
        h_nodes = rng.uniform(0.0, self.max_height, size=(m, m))  # (m_y, m_x) -- paper Sec. 5.2
        h = _value_noise(h_nodes, (xs - origin) / self.spatial_scale)  # (n_y, n_x)
        h0 = float(_value_noise(h_nodes, np.array([-origin / self.spatial_scale]))[0, 0])
        return xs, h - h0

    @property
    def heights(self) -> np.ndarray:
        """Heightfield samples in metres, shape ``(n, n)``, ``[row=y, col=x]``; 0 at the origin."""
        return self._grid[1]

    @property
    def coords(self) -> np.ndarray:
        """Sample coordinates along x (and y), metres."""
        return self._grid[0]

    def height_at(self, x, y) -> np.ndarray:
        """Ground height at (x, y) in metres (bilinear in the samples; 0 outside for flat)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if self.is_flat:
            return np.zeros(np.broadcast(x, y).shape)
        xs, h = self._grid
        r = self.resolution
        fx = np.clip((x - xs[0]) / r, 0, len(xs) - 1 - 1e-9)
        fy = np.clip((y - xs[0]) / r, 0, len(xs) - 1 - 1e-9)
        i, j = np.floor(fy).astype(int), np.floor(fx).astype(int)
        ty, tx = fy - i, fx - j
        return (h[i, j] * (1 - tx) * (1 - ty) + h[i, j + 1] * tx * (1 - ty)
                + h[i + 1, j] * (1 - tx) * ty + h[i + 1, j + 1] * tx * ty)  # fmt: skip

    # MJCF -----------------------------------------------------------------------------------
    def mjcf_asset(self) -> str:
        xs, h = self._grid
        lo, hi = float(h.min()), float(h.max())
        span = max(hi - lo, 1e-6)
        # MuJoCo's elevation is in [0, 1] (times size[2]), and its first row is at +y (checked
        # against mj_ray in tests/test_terrain.py): flip our rows, which run from -y to +y.
        elev = (h[::-1] - lo) / span
        data = " ".join(f"{v:.5f}" for v in elev.reshape(-1))
        half = self.extent / 2
        return (
            f'    <hfield name="terrain" nrow="{h.shape[0]}" ncol="{h.shape[1]}" '
            f'size="{half:.6g} {half:.6g} {span:.6g} 0.5" elevation="{data}"/>\n'
        )

    def mjcf_geom(self) -> str:
        lo = float(self.heights.min())
        return (
            f'    <geom name="floor" type="hfield" hfield="terrain" pos="0 0 {lo:.6g}" '
            'material="grid" contype="1" conaffinity="1"/>'
        )
