"""Writes notebooks/03_dit_layer_tokens.ipynb (kept as code so the notebook is reviewable).

    python tools/make_nb03.py
"""
import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s.strip()))  # noqa: E731
code = lambda s, **meta: cells.append(nbf.v4.new_code_cell(s.strip(), metadata=meta))  # noqa: E731

md(r"""
# 03 · The Diffusion Transformer on layer tokens

Paper: *Policy-Space Diffusion for Physics-Based Character Animation* (Rocca et al., TOG 2025), §3.3 and Fig. 2.

**What you will learn**

* how a policy's flat parameter vector `theta` becomes a sequence of **layer tokens**, one per weight matrix and bias vector, and how the weights are min-max normalised to `[-1, 1]`;
* how the Diffusion Transformer (DiT) reads `[condition tokens | timestep token | layer tokens]`, and what *input-based conditioning* means: the condition is part of the generated content and is refreshed at every step;
* how DDPM training (300 steps, linear betas 1e-4 → 1e-2) and DDIM sampling work on policies, and how to check that samples are not copies of the training set.

**Time on a laptop CPU:** `quick` profile under a minute (tiny model, 8 policies); `full` profile about 4 minutes (the `small` model trained on 40 policies until the validation loss plateaus, about 1,500 steps).

> **Data.** Where the walk morphology set `walk_morph` has been built (`pdlib set build walk_morph`: walk policies fine-tuned from `base/walk` on the ten bodies A-J, `pdlib/data/policies/walk_morph/`), this notebook trains on its *train* split (the `quick` profile on 8 of its policies). Without it, it falls back to a clearly labelled **synthetic** set: a random base `theta` at default-init scale plus smooth nonlinear functions of the 10 body parameters. That exercises the machinery; it says nothing about motion quality.
""")
code(r"""
import os
import time

import matplotlib.pyplot as plt
import numpy as np
import torch
from ipywidgets import IntSlider

from pdlib.diffusion import dm, memorisation
from pdlib.figures import dm_figures, plots
from pdlib.config import get_profile
from pdlib.diffusion.dit import build_dit, param_count
from pdlib.policyset import dataset as policyset
from pdlib.diffusion.tokens import LayerTokenizer, MinMaxNormalizer
from pdlib.figures.widgets import interact_view  # ipywidgets.interact that also runs under nbmake

torch.manual_seed(0)
torch.set_num_threads(1)  # the notebook shares the CPU; 1 thread is also the fastest here for small batches
""")
code(r"""
PROFILE = os.environ.get("PDLIB_PROFILE", "full")
""", tags=['parameters'])
code(r"""
PROFILE = get_profile(PROFILE)
N_POLICIES = 8 if PROFILE == "quick" else 40
print("profile:", PROFILE)
""")
md(r"""
## 1 · The Policy-set

Each policy is the paper's compact actor, an MLP with 128 and 32 ReLU units: 225 inputs (AMP's 223 plus the clip's phase as sin and cos, which the tracking reward needs) → 128 → 32 → 28 PD targets, 33,980 numbers. A row of `theta` holds them in layer order, each weight matrix flattened row-major. The layout is read from the policy files themselves, never from a table.
""")
code(r"""
try:
    ps = policyset.load("walk_morph", split="train")  # the real policies, if the set is built
    if PROFILE == "quick":
        ps = ps.subset(np.arange(min(N_POLICIES, len(ps))))
except FileNotFoundError as e:
    print("no walk_morph set here:", e)
    ps = policyset.synthetic_policy_set(N_POLICIES, cond_kind="morph", seed=0)
print(ps.describe())
print("condition columns:", ps.cond_names)
print("layout:", ps.layout)
""")
md(r"""
## 2 · Layer tokens and min-max normalisation

One token per weight matrix and per bias vector (HyperDiffusion's `layer_by_layer`). The tokens are very unequal: the first weight matrix alone holds 85 % of the numbers. Each token gets its own linear encoder to the token width, so unequal sizes are no problem; for much bigger policies, `chunk_size` splits a layer into several tokens.
""")
code(r"""
tok = LayerTokenizer(ps.layout)
for s in tok.specs:
    print(f"{s.name:12s} offset {s.start:6d}  size {s.size:6d}")
theta = torch.from_numpy(ps.theta)
assert torch.equal(tok.join(tok.split(theta)), theta)  # exact round trip: pure indexing

norm = MinMaxNormalizer("global").fit(ps.theta, tok)
x0 = norm.normalize(theta.double())
print("normalised range:", x0.min().item(), x0.max().item())
assert np.array_equal(norm.denormalize(x0).float().numpy(), ps.theta)  # exactly invertible
""")
code(r"""
chunked = LayerTokenizer(ps.layout, chunk_size=4096)
print(f"with chunk_size=4096: {chunked.num_tokens} tokens, sizes {chunked.token_sizes}")
fig = dm_figures.plot_token_sizes(build_dit("small", ps.layout, cond_dim=ps.cond.shape[1]))
plt.show()
""")
md(r"""
## 3 · The Diffusion Transformer (paper Fig. 2)

The input is the generated content `x = [cond | theta_t]`. The condition is cut into one token per scalar, the timestep becomes one token through a sinusoidal encoding, and each layer is one token. After a learned position embedding, GPT-2 blocks mix the tokens; per-token decoders, ending in `tanh`, return the denoised `theta` in `[-1, 1]`. The diagram below is drawn from the real `small` model's shapes (it is the same in both profiles).
""")
code(r"""
from IPython.display import Image, display

from pdlib.figures import reproduce

paths = reproduce.make("fig02", PROFILE)  # the figure registry: the same code as `pdlib reproduce --only fig02`
print("saved", paths[0])
display(Image(filename=str(paths[0])))
for name in ("tiny", "small", "paper"):
    print(f"{name:6s} {param_count(name, cond_dim=10):>14,d} parameters")
""")
md(r"""
The `paper` size (token width 3040, 16 heads, 12 layers) comes to about 1.54e9 parameters, the paper's "1537M". It is counted on PyTorch's `meta` device, so nothing is allocated; it is for GPU users and is never trained here.

## 4 · DDPM training, and the validation loss

`pdlib.diffusion.dm.train` is one loop: a batch of policies, a random `t` per policy, `x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps`, the DiT predicts `x0` (the default, see below), MSE, AdamW, EMA. The network always sees the *clean* condition next to `x_t`, exactly what the sampler gives it. 10 % of the policies are held out (paper Table 1). The same command runs from a terminal: `pdlib dm train --profile quick`.
""")
code(r"""
cfg = dm.TrainConfig.for_profile(PROFILE)
t0 = time.time()
pd = dm.train(ps, cfg, progress=False)
print(f"trained {pd.step} steps in {time.time() - t0:.0f} s ({'synthetic' if ps.synthetic else 'real'} data)")
fig = dm_figures.plot_loss_curves(pd.history, title=f"{cfg.size} DiT, {len(pd.train_set)} training policies ({PROFILE})")
plt.show()
""")
md(r"""
The paper (§6.1) observes that *the validation loss falls together with the training loss*, which supports the idea that CNP-regularised policies lie on a structured manifold. On the synthetic set the validation curve follows the training curve until the model starts to fit the 36 training policies more closely than the smooth manifold allows; `full` stops at that plateau. On `walk_morph`, the held-out policies are other seeds and bodies of the same walk, all fine-tuned from one CNP.

**Why predict `x0` and not the noise?** The decoder of each layer token maps a `width`-dimensional vector to up to 28,800 numbers, a low-rank map. Predicting `x0` asks it for a smooth function of the condition; predicting `eps` asks it to copy 28,800 independent noise values through that bottleneck, which it cannot. Measured with the `small` DiT on 36 + 4 synthetic policies and the same budget (1100 steps), the validation `x0` error is 4.7e-4 with the `x0` target and 0.35 with the `eps` target, whose noise loss stays at 0.99: it learns to predict almost no noise (numbers in the docstring of `pdlib.diffusion.ddpm.DiffusionConfig.target`). The `x0` target also suits the paper's `tanh` output.

## 5 · DDIM sampling, step by step

DDIM with 50 steps: at each step the condition part of the content is overwritten with the given condition, the DiT predicts `x0`, and `x_t` moves to the next, less noisy step. Move the slider to watch one policy's layers being denoised (top: `x_t`, bottom: the predicted `x0`; colours are normalised weights).
""")
code(r"""
STEPS = 50
ref = pd.val_set if pd.val_set is not None else pd.train_set
xs, x0s, ts = [], [], []

def keep(i, t, x, x0_hat):
    xs.append(x[0, pd.cond_dim:].clone())
    x0s.append(x0_hat[0].clone())
    ts.append(t)

theta_gen = pd.sample(pd.cond_of(ref)[:1], ddim_steps=STEPS, callback=keep)
print(f"relative L2 to the held-out policy at the same condition: {dm.relative_l2(theta_gen, ref.theta[:1])[0]:.3f}")
""")
code(r"""
def show(step=STEPS - 1):
    dm_figures.plot_denoising_step(x0s, xs, pd.tokenizer, step, ts)
    plt.show()

interact_view(show, step=IntSlider(min=0, max=STEPS - 1, value=STEPS - 1))
""")
md(r"""
## 6 · Sampling speed

The paper samples "a batch of policies for different conditions in a matter of seconds". Here: 64 policies, 50 DDIM steps, on this CPU. (`pdlib bench sample --json` measures the same for the `small` model.)
""")
code(r"""
cond64 = pd.cond_of(ref.subset(np.arange(64) % len(ref)))
t0 = time.perf_counter()
theta64 = pd.sample(cond64, ddim_steps=50)
print(f"{len(theta64)} policies, 50 DDIM steps, {pd.cfg.size} model: {time.perf_counter() - t0:.2f} s")
""")
md(r"""
## 7 · Memorisation check

For each sample: the distance to its nearest training policy, against the distances among training policies. Samples far closer to a training policy than training policies are to each other would be copies. Sampled at *new* conditions (here: random morphologies inside the training range), the samples should not sit on top of training policies.
""")
code(r"""
rng = np.random.default_rng(1)
lo, hi = ps.cond.min(0), ps.cond.max(0)
novel = lo + rng.uniform(0, 1, (32, len(lo))) * (hi - lo)
theta_novel = pd.sample(pd.cond_from_raw(novel), ddim_steps=50)
rep = memorisation.memorisation_report(theta_novel, pd.train_set.theta)
print({k: round(v, 4) if isinstance(v, float) else v for k, v in rep.items() if k != "nearest_index"})
s_nn, _ = memorisation.nearest_training(theta_novel, pd.train_set.theta)
fig = dm_figures.plot_memorisation(s_nn, memorisation.training_nn_distances(pd.train_set.theta))
plt.show()
""")
md(r"""
## Summary

* A policy becomes 6 layer tokens (one per weight matrix and bias), exactly invertible; weights are min-max normalised over the whole training set to `[-1, 1]`, and the decoder ends in `tanh`.
* The DiT reads `[cond tokens | t token | layer tokens]`; with input-based conditioning the condition is part of the content and is refreshed at every DDIM step.
* DDPM training uses 300 steps with linear betas 1e-4 → 1e-2; note that `abar` after 300 steps is still 0.22, so the last step is not pure noise.
* Predicting `x0` suits per-token linear decoders far better than predicting `eps`.
* A memorisation check compares sample-to-training distances with training-to-training distances.

## Exercises

1. Train with `chunk_size=4096` (`pdlib dm train --chunk-size 4096`): how many tokens are there, how does the parameter count change, and does the validation loss improve?
2. Replace the clean condition by the *noised* condition `q_sample(cond, t)` in training and refresh it with the noised condition in the sampler (the "replacement" trick of inpainting). Does conditioning get better or worse?
3. Build the synthetic set with `cond_kind="motion"` and train with the PCA condition (`TrainConfig(cond="pca")`). Interpolate the PCA condition between two motions, as in Fig. 16, and plot the samples' first two principal components.
""")

nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3"}})
for i, c in enumerate(nb.cells):  # stable cell ids: regenerating an unchanged notebook changes nothing
    c.id = f"cell-{i:02d}"
nbf.write(nb, "notebooks/03_dit_layer_tokens.ipynb")
print("wrote notebooks/03_dit_layer_tokens.ipynb")
