"""Quiet logs: no TensorFlow registration noise, no progress-bar updates in non-TTY output."""

from __future__ import annotations

import subprocess
import sys

CODE = r"""
import os
import numpy as np
import moderl_ocp
from moderl_ocp._quiet import filtered_stderr
with filtered_stderr():
    os.write(2, b"E0000 cuda_dnn.cc] Unable to register cuDNN factory: already registered\n")
    os.write(2, b"a real error line\n")
from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, train
from moderl_ocp.envs import Transitions
rng = np.random.default_rng(0)
s = rng.uniform(-1, 1, (40, 2)); a = rng.uniform(-1, 1, (40, 2))
data = Transitions(s, a, s + 0.1 * a, np.zeros(40, dtype=int))
m = MixtureOfSVGPExperts.from_transitions(data, num_inducing_experts=5, num_inducing_gating=5)
train(m, data, TrainingSettings(max_epochs=3, patience=100, progress_bar=True))
print("trained")
"""


def test_tensorflow_noise_and_progress_bars_are_quiet_in_a_pipe():
    res = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "trained"
    assert "Unable to register" not in res.stderr
    assert "absl::InitializeLog" not in res.stderr
    assert "a real error line" in res.stderr  # other stderr output is kept
    assert "\r" not in res.stderr and "train:" not in res.stderr  # no tqdm bar in a pipe
