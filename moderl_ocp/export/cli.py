"""``moderl-ocp export MODEL_DIR --out DIR``: snapshot a model directory and export it."""

from __future__ import annotations

import sys
from pathlib import Path

from moderl_ocp.export.codegen import export_model
from moderl_ocp.export.io import SNAPSHOT_META, load_snapshot

__all__ = ["run_export"]


def run_export(model_dir: str, out_dir: str, force: bool = False) -> int:
    """Export ``model_dir`` into ``out_dir``, print where, and return 0.

    ``model_dir`` is either a snapshot/export directory (``snapshot.json`` present; no
    TensorFlow is loaded) or a dynamics save directory (``moderl_ocp.dynamics.save``; the
    model is loaded with GPflow and snapshotted). An existing, non-empty ``out_dir`` is
    refused unless ``force``, which replaces it wholly. The export is written into a new
    directory and swapped in, so a failure leaves ``out_dir`` as it was.

    Raises:
        ValueError: a missing model directory, an ``out_dir`` that may not be replaced, or
            a model that cannot be read or exported (``moderl-ocp export`` prints it as
            ``moderl-ocp export: error: …`` and exits with code 2).
    """
    src, out = Path(model_dir), Path(out_dir)
    if not src.is_dir():
        raise ValueError(f"model directory {src} does not exist")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ValueError(f"--out {out} already exists; pass --force to replace it")
    if out.is_dir() and force and _holds_more_than_an_export(out, src):
        raise ValueError(
            f"--out {out} holds a ModeRL run or the model being exported ({src}); --force "
            "replaces only a previous export: choose another --out"
        )
    try:
        if (src / SNAPSHOT_META).is_file():
            snap = load_snapshot(src)
        else:
            from moderl_ocp.dynamics import load
            from moderl_ocp.export.from_gpflow import snapshot

            snap = snapshot(load(src))
        out = export_model(snap, out, overwrite=force)
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"export of {src} failed: {exc}") from exc
    sys.stdout.write(f"exported {src} to {out}\n")
    return 0


def _holds_more_than_an_export(out: Path, src: Path) -> bool:
    """Whether replacing ``out`` would delete more than an earlier export: a run
    directory (``settings.json``, a checkpoint or ``metrics.jsonl``), the source itself or
    a directory that contains it."""
    if any((out / name).exists() for name in ("settings.json", "checkpoint", "metrics.jsonl")):
        return True
    out_r, src_r = out.resolve(), src.resolve()
    return out_r == src_r or out_r in src_r.parents
