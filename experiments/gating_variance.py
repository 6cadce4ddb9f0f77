"""How far the gating variance σ²_h shrinks at the data, against an exact probit classifier.

The target: σ²_h far from data ≥ 5× its value at the data. This prints, on the
synthetic two-mode data set (``moderl_ocp.testing.data``) for several sizes N, the
"far / at data" ratio of the trained mixture (median over 1000 held-out points, for a few
model seeds) next to the same ratio of GPflow's probit GP classifier fitted to the *true*
labels with the same fixed gating kernel (the reference: the best a probit gating with
this prior can do)::

    .venv/bin/python experiments/gating_variance.py [--sizes 300 1000 2000] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys

import numpy as np

import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)
from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, train
from moderl_ocp.testing.data import SYNTHETIC_BOUNDARY, synthetic_two_mode
from moderl_ocp.testing.gating_reference import exact_probit_classifier_variance


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[300, 1000, 2000])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args(argv)
    held_out = synthetic_two_mode(1000, seed=1)
    near = np.abs(held_out.states[:, 0] - SYNTHETIC_BOUNDARY) < 0.5
    out = sys.stdout
    out.write(
        "σ²_h far from data / at held-out data (median); the prior variance far away is 1\n"
        f"{'N':>5} {'model (per seed)':>24} {'model median':>13} {'exact probit':>13} "
        f"{'near boundary':>14}\n"
    )
    for n in args.sizes:
        data = synthetic_two_mode(n, seed=0)
        ratios, near_ratios = [], []
        for seed in args.seeds:
            model = MixtureOfSVGPExperts.from_transitions(
                data, num_inducing_experts=20, num_inducing_gating=20, seed=seed,
                fix_undesired_noise=False,
            )  # fmt: skip
            batch = n if n <= 500 else 500
            train(model, data, TrainingSettings(batch_size=batch, learning_rate=0.02,
                                                progress_bar=False))  # fmt: skip
            _, var = model.predict_gating(held_out.states)
            ratios.append(1.0 / float(np.median(var)))
            near_ratios.append(1.0 / float(np.mean(var[near])))
        ref = exact_probit_classifier_variance(
            data, held_out.states, num_inducing=None if n <= 500 else 40
        )
        per_seed = " ".join(f"{r:.2f}" for r in ratios)
        out.write(
            f"{n:>5} {per_seed:>24} {statistics.median(ratios):>13.2f} "
            f"{1.0 / float(np.median(ref)):>13.2f} {statistics.median(near_ratios):>14.1f}\n"
        )
        out.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
