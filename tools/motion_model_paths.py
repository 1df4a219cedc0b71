"""Figs. 13-16 measured with a given motion-model checkpoint, e.g. one a probe trained
(`tools/motion_model_probe.py --out DIR` leaves DIR/checkpoint.pt): the same code as
`pdlib reproduce --only fig13_16` (`motion_model.make_fig13_16`) from its paths on: every pair of
`motion_model.PAIRS`, four DDIM seeds per condition path pooled, the direct paths, the report,
Figs. 13-14 and 16 and the Fig. 14 video. The model's own training set is what it is; the report
says which policies. Write the figures somewhere else than figures/ unless the model is the
motion model of the whole set. The set the model was trained on (read from its policies' metadata)
gives the direct paths' ends (its seed-0 policies) and Fig. 16's PCA:

    PDLIB_FIGURES=runs/fig13_probe python tools/motion_model_paths.py runs/probe_snr_motion/checkpoint.pt
    PDLIB_FIGURES=runs/fig13_fromwalk python tools/motion_model_paths.py runs/probe_fromwalk/checkpoint.pt
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="a motion model's checkpoint.pt")
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import torch

    torch.set_num_threads(1)  # beside a set build
    from pdlib.diffusion import generate
    from pdlib.figures import motion_model as MM

    pd = generate.load_model(args.checkpoint)
    print(f"{args.checkpoint}: step {pd.step}, {len(pd.train_set)} policies of {MM.trained_on(pd) or 'the motion set'} "
          f"({', '.join(pd.train_set.labels)}); "
          f"pca_by {pd.cfg.pca_by}, normalization {pd.cfg.normalization}, beta_end {pd.cfg.diffusion.beta_end}",
          flush=True)  # fmt: skip
    for p in MM.make_fig13_16("full", model=pd):
        print("wrote", p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
