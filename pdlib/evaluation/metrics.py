"""Motion-quality metrics on point clouds: DTW, reference realignment, the Fig. 8 protocol.

The paper (Sec. 4, "Quantitative Evaluation") scores a policy by replaying it many times and
comparing each simulated trajectory with the ground-truth clip, retargeted to the character and
realigned to the rollout's start. A pose is the point cloud of :func:`pdlib.body.motion.point_cloud`:
the 8 corners of a cube on each of the 15 bodies, ``(T, P=120, 3)`` in metres. Three metrics:

* **DTW** (paper Fig. 6) -- :func:`dtw_distance`: dynamic time warping with the mean
  point-to-point distance as the frame cost, divided by the shorter length. The result is the
  average distance, in metres, of a cloud point from its ground-truth partner after warping.
* **FMD** (paper Fig. 7) -- :mod:`pdlib.evaluation.fmd`: Fréchet distance between latent distributions.
* **Fall rate** -- computed from the simulation (``pdlib.sim.env``); here it is an input.

:func:`pdlib.evaluation.evaluate.compare_policies` runs the protocol of paper Fig. 8 for one
test condition (the three metrics over rollouts for each policy kind); :func:`pdlib.figures.plots.metric_boxes`
draws them as in paper Fig. 11.

Everything takes arrays of point clouds, so simulated rollouts plug in directly.
"""

from __future__ import annotations

import numpy as np

from pdlib.body.rotations import heading, heading_from_matrix, quat_mul

####################################################################################################
# Input checks
####################################################################################################


def check_cloud(x, name: str = "point cloud", min_frames: int = 2) -> np.ndarray:
    """``x`` as a float64 array ``(T, P, 3)`` with ``T >= min_frames``, finite; else ValueError."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{name} must have shape (T, P, 3) -- frames, points, xyz in metres -- got {a.shape}")
    if a.shape[0] < min_frames:
        raise ValueError(f"{name} has {a.shape[0]} frames; at least {min_frames} are needed")
    if a.shape[1] < 1:
        raise ValueError(f"{name} has no points: shape {a.shape}")
    if not np.isfinite(a).all():
        bad = int((~np.isfinite(a)).any(axis=(1, 2)).sum())
        raise ValueError(f"{name} has NaN or infinite values in {bad} of {a.shape[0]} frames")
    return a


def _check_pair(sim, ref) -> tuple[np.ndarray, np.ndarray]:
    sim, ref = check_cloud(sim, "sim"), check_cloud(ref, "ref")
    if sim.shape[1] != ref.shape[1]:
        raise ValueError(f"sim has {sim.shape[1]} points per frame and ref {ref.shape[1]}: "
                         "the clouds must be built for the same bodies (motion.point_cloud)")  # fmt: skip
    return sim, ref


####################################################################################################
# DTW (paper Fig. 6)
####################################################################################################


def cost_matrix(sim, ref) -> np.ndarray:
    """(n, m) frame costs ``c(i, j) = mean_p ||sim[i, p] - ref[j, p]||`` in metres.

    # Eq. (d_cloud): d = 1/K sum_i ||p_i - q_i|| over corresponding points (paper Sec. 4)
    One ``scipy.spatial.distance.cdist`` per point (C, float64, direct differences: exact zeros
    for equal points, no ``|a|^2 + |b|^2 - 2ab`` cancellation): about 30 ms for 300 x 300 x 120.
    """
    from scipy.spatial.distance import cdist

    sim, ref = _check_pair(sim, ref)
    c = np.zeros((len(sim), len(ref)))  # (n, m)
    for p in range(sim.shape[1]):
        c += cdist(sim[:, p], ref[:, p])  # (n, m) distances of point p
    c /= sim.shape[1]
    return c


def _accumulate(cost: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """D[n_b, m_b] of the DTW recursion for a batch of cost matrices (B, n, m), by wavefront.

    # Eq. (DTW): D[0,0] = 0, D[i,0] = D[0,j] = inf, D[i,j] = c(i-1,j-1) + min(D[i-1,j], D[i,j-1], D[i-1,j-1])
    in (n+1) x (m+1) indexing. All cells on one anti-diagonal ``k = i + j`` depend only on the
    diagonals ``k-1`` and ``k-2``, so each diagonal is one vectorised numpy step over the batch
    and its cells (n + m - 1 steps instead of n * m Python iterations). Arrays are indexed by
    ``i``: ``Dk1[i] = D[i, k-1-i]``, ``Dk2[i] = D[i, k-2-i]``.

    ``lengths`` (B, 2) gives each item's true (n_b, m_b) inside a padded batch: cells beyond
    them never feed cells inside (D[i, j] reads only i' <= i, j' <= j), so D[n_b, m_b] is read
    off diagonal ``n_b + m_b`` untouched by the padding.
    """
    B, n, m = cost.shape
    if lengths is None:
        lengths = np.tile([n, m], (B, 1))
    out = np.full(B, np.nan)
    stop = lengths.sum(1)  # (B,) diagonal holding D[n_b, m_b]
    rows = np.arange(B)
    Dk2 = np.full((B, n + 1), np.inf)  # diagonal k = 0: D[0, 0] = 0
    Dk2[:, 0] = 0.0
    Dk1 = np.full((B, n + 1), np.inf)  # diagonal k = 1: D[0, 1] = D[1, 0] = inf
    for k in range(2, n + m + 1):
        lo, hi = max(1, k - m), min(n, k - 1)  # valid i on this diagonal
        i = np.arange(lo, hi + 1)
        Dk = np.full((B, n + 1), np.inf)
        best = np.minimum(np.minimum(Dk1[:, lo - 1 : hi], Dk1[:, lo : hi + 1]), Dk2[:, lo - 1 : hi])
        Dk[:, lo : hi + 1] = cost[:, i - 1, k - i - 1] + best  # c(i-1, j-1) + min(...)
        done = stop == k
        if done.any():
            out[done] = Dk[rows[done], lengths[done, 0]]
        Dk2, Dk1 = Dk1, Dk
    return out


def dtw_from_cost(cost: np.ndarray) -> float:
    """The DTW score from a cost matrix (n, m): ``D[n, m] / min(n, m)`` (paper Fig. 6)."""
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2 or min(cost.shape) < 1:
        raise ValueError(f"cost must be a matrix (n, m), got shape {cost.shape}")
    # Eq. (DTW score): D[n, m] / min(n, m), "dividing by the shorter sequence's length" (paper Sec. 4)
    return float(_accumulate(cost[None])[0] / min(cost.shape))


def dtw_distance(sim, ref) -> float:
    """DTW score in metres between point clouds ``sim`` (n, P, 3) and ``ref`` (m, P, 3).

    The arrays are compared as given: the evaluation first retargets and realigns the
    reference (:func:`align_reference`, :func:`align_point_cloud`). About 35 ms for 300 x 300
    frames of 120 points on one core (see :func:`pdlib.evaluation.metrics.benchmark_dtw`).
    """
    return dtw_from_cost(cost_matrix(sim, ref))


def dtw_distance_batch(sims, ref, chunk: int = 32) -> np.ndarray:
    """(R,) DTW scores of many rollouts against one reference, or against one reference each.

    ``sims``: an array (R, n, P, 3) or a list of (n_r, P, 3) clouds (rollouts that fell early
    may be shorter). ``ref``: one cloud (m, P, 3) or a list of R clouds (a reference realigned
    to each rollout's start). Cost matrices are built one pair at a time, then ``chunk`` of
    them share one wavefront (padded; see :func:`_accumulate`), which amortises numpy's
    per-call overhead: the recursion costs about 1 ms a pair, the cost matrix about 30 ms.
    """
    sims = [check_cloud(s, f"sims[{r}]") for r, s in enumerate(sims)]
    per_rollout = isinstance(ref, (list, tuple)) or np.ndim(ref) == 4
    refs = list(ref) if per_rollout else [ref] * len(sims)
    if len(refs) != len(sims):
        raise ValueError(f"got {len(sims)} rollouts and {len(refs)} references: give one reference or one per rollout")
    out = np.empty(len(sims))
    for s in range(0, len(sims), chunk):
        costs = [cost_matrix(a, b) for a, b in zip(sims[s : s + chunk], refs[s : s + chunk])]
        lengths = np.array([c.shape for c in costs])  # (b, 2)
        n, m = lengths.max(0)
        padded = np.full((len(costs), n, m), np.inf)  # (b, n, m)
        for b, c in enumerate(costs):
            padded[b, : c.shape[0], : c.shape[1]] = c
        out[s : s + len(costs)] = _accumulate(padded, lengths) / lengths.min(1)
    return out


def dtw_path(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The full accumulated matrix D (n+1, m+1) and the optimal warping path (L, 2) of (i, j) frames.

    A plain O(n m) loop -- for figures and teaching, not for scoring many rollouts.
    """
    cost = np.asarray(cost, dtype=np.float64)
    n, m = cost.shape
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            D[i, j] = cost[i - 1, j - 1] + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    path, i, j = [(n - 1, m - 1)], n, m
    while (i, j) != (1, 1):
        steps = ((i - 1, j - 1), (i - 1, j), (i, j - 1))
        i, j = min(steps, key=lambda s: D[s])
        path.append((i - 1, j - 1))
    return D, np.array(path[::-1])


def frame_distance(sim, ref) -> float:
    """Mean frame-by-frame cloud distance in metres on the common length (no warping)."""
    sim, ref = _check_pair(sim, ref)
    n = min(len(sim), len(ref))
    return float(np.linalg.norm(sim[:n] - ref[:n], axis=-1).mean())


def benchmark_dtw(frames: int = 300, points: int = 120, batch: int = 32, repeats: int = 5, seed: int = 0) -> dict:
    """Median milliseconds of :func:`dtw_distance` (frames x frames) and per pair in a batch."""
    import time

    rng = np.random.default_rng(seed)
    ref = rng.normal(size=(frames, points, 3))
    sims = ref[None] + 0.01 * rng.normal(size=(batch, frames, points, 3))
    single = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        dtw_distance(sims[0], ref)
        single.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    dtw_distance_batch(sims, ref)
    per_pair = (time.perf_counter() - t0) / batch
    return {"frames": frames, "points": points, "single_ms": 1e3 * float(np.median(single)),
            "batch": batch, "batch_ms_per_pair": 1e3 * per_pair}  # fmt: skip


####################################################################################################
# Realigning the reference to a rollout's start (heading about z, horizontal position)
####################################################################################################


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def align_reference(ref_qpos: np.ndarray, start_qpos: np.ndarray) -> np.ndarray:
    """qpos (T, 35) of the reference moved so its first frame's root xy and heading are ``start_qpos``'s.

    A rotation about the vertical through the reference's first root position by the heading
    difference, then a horizontal translation onto the rollout's first root position; heights
    and joint angles are unchanged. ``start_qpos`` (35,) is the rollout's first state (or
    any qpos whose root defines the target frame). Compose with :func:`pdlib.body.motion.point_cloud`.
    """
    ref = np.array(ref_qpos, dtype=np.float64, ndmin=2)
    start = np.asarray(start_qpos, dtype=np.float64).reshape(-1)
    if ref.shape[1] < 7 or start.shape[0] != ref.shape[1]:
        raise ValueError(f"ref_qpos must be (T, nq) and start_qpos (nq,) with the root first; "
                         f"got {ref.shape} and {start.shape}")  # fmt: skip
    if not (np.isfinite(ref).all() and np.isfinite(start).all()):
        raise ValueError("ref_qpos and start_qpos must be finite")
    dyaw = heading(start[3:7]) - heading(ref[0, 3:7])
    R = _rot_z(dyaw)
    out = ref.copy()
    out[:, :2] = (ref[:, :3] - ref[0, :3]) @ R.T[:, :2] + start[:2]  # rotate about the first root, then move
    half = 0.5 * dyaw
    qz = np.array([np.cos(half), 0.0, 0.0, np.sin(half)])  # rotation dyaw about world z

    out[:, 3:7] = quat_mul(np.broadcast_to(qz, (len(ref), 4)), ref[:, 3:7])  # world-frame yaw: qz * q
    return out


ROOT_POINTS = slice(0, 8)  # the root (pelvis) cube: body 0 of character.BODY_NAMES, 8 corners


def root_frame(pc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root cube centre (T, 3) in metres and heading (T,) in radians from clouds (T, 120, 3).

    The cube's axes are differences of its corner means (corner ``k`` has signs
    ``(k >> 2, k >> 1, k) & 1`` along the body's x, y, z; see ``motion._CORNERS``), so the
    body's rotation is read off the cloud itself and simulated clouds need no extra state.
    """
    cube = pc[..., ROOT_POINTS, :]  # (T, 8, 3)
    centre = cube.mean(-2)
    ex = cube[..., 4:, :].mean(-2) - cube[..., :4, :].mean(-2)  # body x axis * 2 half
    ey = cube[..., [2, 3, 6, 7], :].mean(-2) - cube[..., [0, 1, 4, 5], :].mean(-2)
    R = np.stack([ex / np.linalg.norm(ex, axis=-1, keepdims=True),
                  ey / np.linalg.norm(ey, axis=-1, keepdims=True)], axis=-1)  # (T, 3, 2) columns x, y  # fmt: skip
    return centre, heading_from_matrix(R)


def align_point_cloud(ref_pc, start_pc) -> np.ndarray:
    """Reference clouds (T, P, 3) moved so frame 0's root cube xy and heading match ``start_pc``'s.

    ``start_pc`` is the rollout's cloud (its frame 0 is used) or one frame (P, 3). The same
    rigid motion as :func:`align_reference` when only clouds are at hand; pivot and target are
    the root cube centres rather than the root joints.
    """
    ref = check_cloud(ref_pc, "ref_pc", min_frames=1)
    start = np.asarray(start_pc, dtype=np.float64)
    start = check_cloud(start[None] if start.ndim == 2 else start, "start_pc", min_frames=1)[:1]
    if ref.shape[1] != start.shape[1] or ref.shape[1] < 8:
        raise ValueError(f"ref_pc and start_pc need the same number of points (>= 8, root cube first); "
                         f"got {ref.shape[1]} and {start.shape[1]}")  # fmt: skip
    c_ref, h_ref = (a[0] for a in root_frame(ref[:1]))  # (3,), ()
    c_sim, h_sim = (a[0] for a in root_frame(start))
    R = _rot_z(h_sim - h_ref)
    shift = np.array([c_sim[0] - c_ref[0], c_sim[1] - c_ref[1], 0.0])
    pivot = np.array([c_ref[0], c_ref[1], 0.0])
    return (ref - pivot) @ R.T + pivot + shift


def reference_point_cloud(clip, morph, times_s, start_qpos: np.ndarray | None = None) -> np.ndarray:
    """(T, 120, 3) ground-truth clouds for a rollout: retargeted, sampled at ``times_s``, realigned.

    ``clip``: a :class:`pdlib.body.motion.MotionClip` or a clip name; ``morph``: the rollout's
    character; ``times_s`` (T,): clip times in seconds (a rollout that starts at phase t0 and
    runs at 30 Hz: ``t0 + arange(T) / 30``); ``start_qpos``: the rollout's first qpos, to which
    the reference is realigned (None: not realigned).
    """
    from pdlib.body import character, motion

    clip = motion.load_clip(clip) if isinstance(clip, str) else clip
    morph = character.get_morphology(morph)
    qpos = motion.retarget(clip, morph).sample(times_s)  # (T, 35)
    if start_qpos is not None:
        qpos = align_reference(qpos, start_qpos)
    return motion.point_cloud(qpos, morph)
