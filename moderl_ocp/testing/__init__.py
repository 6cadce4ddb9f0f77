"""Synthetic models, data and independent references for tests, benchmarks and docs.

Import the module you need (nothing is imported here, so that this package never pulls
in TensorFlow by itself):

* :mod:`.models` — closed-form CasADi models and snapshots without TensorFlow: a
  linear-Gaussian model with a half-plane mode boundary, a snapshot fitted in closed form
  on the paper's D0 (``synthetic_snapshot``), and the point mass with a hidden high-drag
  disc (``point_mass_*``) for the scaling benchmarks;
* :mod:`.sparse_gps` — random sparse-GP and model snapshots (export tests and benchmarks);
* :mod:`.data` — a 1-D two-mode regression data set with a known boundary;
* :mod:`.timing` — the benchmarks' timer (median wall time of repeated calls);
* :mod:`.gating_reference` — GPflow probit classifiers fitted to the true mode labels, the
  best any gating with the same prior can do (needs TensorFlow).
"""
