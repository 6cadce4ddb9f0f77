"""moderl_ocp: mode-constrained model-based RL and GP-based optimal control.

Importing the package registers the Gymnasium environment
``moderl_ocp/QuadcopterNavigation-v0`` and prepares the TensorFlow environment
(``TF_USE_LEGACY_KERAS=1``) so that :mod:`moderl_ocp.dynamics` gets the Keras 2
optimisers GPflow needs. TensorFlow itself is *not* imported here: it loads only
when :mod:`moderl_ocp.dynamics` is used.
"""

from __future__ import annotations

import os as _os

# GPflow 2.11 needs Keras 2 optimisers (tf-keras); this must be set before
# TensorFlow is first imported, so it lives at the very top of the package.
_os.environ.setdefault("TF_USE_LEGACY_KERAS", "1")
_os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # TF C++ start-up chatter (CUDA probing)

from moderl_ocp import _quiet  # noqa: E402

_quiet.install()  # drops TF's "Unable to register cuDNN/cuBLAS factory" lines on import

from moderl_ocp.envs.registration import register_environments as _register  # noqa: E402

__version__ = "0.1.0"

_register()

__all__ = ["__version__"]
