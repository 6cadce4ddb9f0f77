"""``moderl-ocp export MODEL_DIR --out DIR``: snapshot a model directory and export it."""

from __future__ import annotations

import logging
from pathlib import Path

from moderl_ocp.export.codegen import export_model
from moderl_ocp.export.io import SNAPSHOT_META, load_snapshot

__all__ = ["run_export"]

logger = logging.getLogger(__name__)


def run_export(model_dir: str, out_dir: str, force: bool = False) -> int:
    """Export ``model_dir`` into ``out_dir``; returns a process exit code (0 on success).

    ``model_dir`` is either a snapshot/export directory (``snapshot.json`` present; no
    TensorFlow is loaded) or a dynamics save directory (``moderl_ocp.dynamics.save``; the
    model is loaded with GPflow and snapshotted). An existing, non-empty ``out_dir`` is
    refused (exit code 2) unless ``force``, which replaces it wholly. The export is written
    into a new directory and swapped in, so a failure leaves ``out_dir`` as it was.
    """
    src, out = Path(model_dir), Path(out_dir)
    if not src.is_dir():
        logger.error("model directory %s does not exist", src)
        return 2
    if out.exists() and not out.is_dir():
        logger.error("--out %s exists and is not a directory", out)
        return 2
    if out.is_dir() and any(out.iterdir()) and not force:
        logger.error("--out %s already exists; pass --force to replace it", out)
        return 2
    if out.is_dir() and force and _holds_more_than_an_export(out, src):
        logger.error(
            "--out %s holds a ModeRL run or the model being exported (%s); --force replaces "
            "only a previous export: choose another --out", out, src,
        )  # fmt: skip
        return 2
    try:
        if (src / SNAPSHOT_META).is_file():
            snap = load_snapshot(src)
        else:
            from moderl_ocp.dynamics import load
            from moderl_ocp.export.from_gpflow import snapshot

            snap = snapshot(load(src))
        out = export_model(snap, out, overwrite=force)
    except (OSError, ValueError, TypeError) as exc:
        logger.error("export of %s failed: %s", src, exc)
        return 1
    logger.info("exported %s to %s", src, out)
    return 0


def _holds_more_than_an_export(out: Path, src: Path) -> bool:
    """Whether replacing ``out`` would delete more than an earlier export: a run
    directory (``settings.json``, a checkpoint or ``metrics.jsonl``), the source itself or
    a directory that contains it."""
    if any((out / name).exists() for name in ("settings.json", "checkpoint", "metrics.jsonl")):
        return True
    out_r, src_r = out.resolve(), src.resolve()
    return out_r == src_r or out_r in src_r.parents
