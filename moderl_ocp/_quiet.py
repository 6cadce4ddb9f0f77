"""Silence TensorFlow's start-up registration noise on stderr.

TensorFlow 2.18 prints "Unable to register cuDNN/cuFFT/cuBLAS factory" lines (and an absl
banner) from C++ while ``import tensorflow`` runs, before ``TF_CPP_MIN_LOG_LEVEL`` can take
effect. :func:`install` adds a one-shot import hook: while the top-level ``tensorflow``
package executes, file descriptor 2 is captured, and afterwards every captured line except
those known start-up lines is written back to stderr. Set ``MODERL_OCP_TF_STDERR=raw`` to
turn the filter off.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.util
import os
import re
import sys
import tempfile
from collections.abc import Iterator

__all__ = ["NOISE", "filtered_stderr", "install"]

#: start-up lines of TensorFlow's C++ runtime that carry no information on a CPU machine
NOISE = re.compile(
    r"Unable to register cu(DNN|FFT|BLAS) factory"
    r"|All log messages before absl::InitializeLog\(\) is called are written to STDERR"
    r"|computation placer already registered"
)


@contextlib.contextmanager
def filtered_stderr(pattern: re.Pattern[str] = NOISE) -> Iterator[None]:
    """Capture fd 2 inside the block; then re-emit every line that does not match ``pattern``."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", errors="replace")
            kept = "".join(line for line in text.splitlines(True) if not pattern.search(line))
            if kept:
                os.write(2, kept.encode("utf-8"))


class _QuietTensorFlow(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):  # noqa: D102 (importlib protocol)
        if fullname != "tensorflow":
            return None
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(self)  # one shot; find the real spec without this hook
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        real_exec = spec.loader.exec_module

        def exec_module(module):
            with filtered_stderr():
                real_exec(module)

        spec.loader.exec_module = exec_module
        return spec


def install() -> None:
    """Install the one-shot hook unless TensorFlow is loaded already or the user opted out."""
    if "tensorflow" in sys.modules or os.environ.get("MODERL_OCP_TF_STDERR") == "raw":
        return
    if not any(isinstance(f, _QuietTensorFlow) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietTensorFlow())
