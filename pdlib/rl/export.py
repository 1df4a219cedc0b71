"""Policies as ONNX models, for game engines and thin clients (``pdlib export FILE --onnx OUT``).

Any policy file, trained or generated, becomes one ONNX graph of the actor's forward pass:
input ``obs`` ``(batch, obs_dim)`` float32, output ``action`` ``(batch, 28)`` float32, the
mean PD targets in radians (the deterministic action ``pdlib eval`` runs; add Gaussian noise of
``action_std`` for the stochastic one). The batch axis is dynamic. The big actor's running
input standardisation is part of its forward pass and so of the graph (its mean and variance
as constants). The observation layout is the kit's (:mod:`pdlib.sim.env`, 225 numbers with the
tracking reward's phase, 223 for AMP); the model's metadata (``metadata_props``) carries the
motion, body, terrain, sizes, action std, and the SHA-256 of the policy file it came from.

Exported with PyTorch's TorchScript-based exporter (``dynamo=False``: it needs no
``onnxscript``), opset 17. Needs the ``onnx`` package (``pip install -e ".[dev]"``).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

OPSET = 17
INPUT, OUTPUT = "obs", "action"


def export_onnx(pol, out, source_sha256: str | None = None, opset: int = OPSET) -> Path:
    """Write ``pol``'s actor (a :class:`~pdlib.rl.policy.Policy` or an ``MLPActor``) as an ONNX
    model at ``out`` (atomically); returns the path."""
    import copy

    import torch

    from pdlib.config import atomic_path

    try:
        import onnx
    except ImportError:
        raise ImportError('pdlib export needs the onnx package: pip install onnx (or pip install -e ".[dev]")') from None
    actor = getattr(pol, "actor", pol)
    meta = getattr(pol, "meta", {})
    actor = copy.deepcopy(actor).float().eval()
    out = Path(out)
    if out.suffix != ".onnx":
        raise ValueError(f"{out}: an ONNX model's name ends in .onnx")
    out.parent.mkdir(parents=True, exist_ok=True)
    example = torch.zeros(1, actor.obs_dim)
    with atomic_path(out) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        torch.onnx.export(actor, (example,), str(tmp), input_names=[INPUT], output_names=[OUTPUT],
                          dynamic_axes={INPUT: {0: "batch"}, OUTPUT: {0: "batch"}}, opset_version=opset,
                          dynamo=False, do_constant_folding=True)  # fmt: skip
        model = onnx.load(str(tmp))
        props = dict(pdlib_format="pdlib-onnx-1", obs_dim=actor.obs_dim, act_dim=actor.act_dim,
                     hidden=list(actor.hidden), action_std=actor.action_std, input_normalization=actor.norm is not None,
                     output="mean PD targets (radians) of the 28 hinges")  # fmt: skip
        for k in ("name", "motion", "morphology", "terrain", "reward", "substeps", "generated"):
            if k in meta:
                props[k] = meta[k]
        if source_sha256:
            props["policy_sha256"] = source_sha256
        for k, v in props.items():
            p = model.metadata_props.add()
            p.key, p.value = k, v if isinstance(v, str) else json.dumps(v, sort_keys=True)
        model.producer_name = "pdlib"
        onnx.checker.check_model(model)
        onnx.save(model, str(tmp))
    return out


def export_file(policy_file, out) -> Path:
    """``pdlib export FILE --onnx OUT``: a policy file (or a shipped name) to ONNX."""
    from pdlib.rl import policy as P

    path = P.resolve(policy_file)
    return export_onnx(P.load(path), out, source_sha256=P.file_sha256(path))


def onnx_actions(path, obs):
    """Actions ``(N, 28)`` float32 of an exported model for ``obs (N, obs_dim)``, by onnxruntime."""
    import numpy as np

    try:
        import onnxruntime as ort
    except ImportError:
        raise ImportError("running an ONNX model needs onnxruntime: pip install onnxruntime") from None
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return sess.run([OUTPUT], {INPUT: np.asarray(obs, np.float32)})[0]


def max_difference(pol, path, n: int = 64, seed: int = 0) -> float:
    """Largest ``|onnxruntime - torch|`` over the actions of ``n`` random observations (seeded),
    drawn at the scale of the kit's observations (standard normal, a few outliers)."""
    import numpy as np
    import torch

    actor = getattr(pol, "actor", pol).eval()
    obs = np.random.default_rng(seed).standard_normal((n, actor.obs_dim)).astype(np.float32) * 2.0
    with torch.no_grad():
        ref = actor(torch.from_numpy(obs)).numpy()
    return float(np.abs(onnx_actions(path, obs) - ref).max())
