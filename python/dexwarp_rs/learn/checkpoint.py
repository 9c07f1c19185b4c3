"""Checkpoint and model files of ``dexwarp train`` (``dexwarp-checkpoint/1``, ``dexwarp-model/1``).

A checkpoint (``checkpoint.pt``, written atomically by the trainer) holds the weights, optimiser, learning rate,
RNG states, iteration, config, the demo (``demo_record``: identity, file and content), the encoder identity, the
train / held-out split, and the demo, encoder, hand and data files as ``paths.portable`` references, so it holds
no absolute path of this machine. ``export_model`` writes a model to ship: the same record without optimiser
and RNG states, which ``dexwarp eval`` and the Gymnasium environments read like a checkpoint
(``load_checkpoint(..., allow_model=True)``) but ``dexwarp train --resume`` refuses.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path
from typing import Any

import torch

from ..core import paths
from ..core.config import RunConfig
from ..data import demo as demo_mod
from ..data.demo import Demo

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_FILE",
    "MODEL_FORMAT",
    "MODEL_FILE",
    "demo_record",
    "demo_from_record",
    "atomic_torch_save",
    "atomic_write_text",
    "checkpoint_file",
    "load_checkpoint",
    "recorded_file",
    "export_model",
]

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "dexwarp-checkpoint/1"
CHECKPOINT_FILE = "checkpoint.pt"
MODEL_FORMAT = "dexwarp-model/1"
MODEL_FILE = "model.pt"


DEMO_RECORD_FIELDS = ("identity", "path", "content")


def demo_record(demo: Demo, path: str | os.PathLike[str]) -> dict:
    """What a checkpoint keeps of its demo: identity, file and the whole content (to rebuild it if moved).
    The file is recorded as a `paths.portable` reference: checkpoints are shipped to other machines."""
    return {"identity": demo.identity(), "path": paths.portable(path), "content": demo.to_json()}


def demo_from_record(record: dict) -> Demo:
    """The checkpoint's demo: its file when that still holds the same demo, else the stored copy.
    `path` is a `paths.portable` reference, or an absolute path in checkpoints written before references."""
    if not isinstance(record, dict):
        raise ValueError(f"checkpoint: demo record must be a dict, got {type(record).__name__}")
    missing = [k for k in DEMO_RECORD_FIELDS if k not in record]
    if missing:
        raise ValueError(f"checkpoint: demo record lacks field(s) {missing}")
    path = paths.resolve_ref(record["path"])  # None: a $DEXWARP_DATA reference on a machine without the data
    if path is not None and path.is_file():
        try:
            d = demo_mod.load(path)
        except (OSError, ValueError):
            d = None
        if d is not None and d.identity() == record["identity"]:
            return d
        log.warning("demo %s changed or is unreadable; using the copy stored in the checkpoint", path)
    content = dict(record["content"])
    content.pop("format", None)
    d = demo_mod.Demo(**content)
    if d.identity() != record["identity"]:
        raise ValueError(f"checkpoint: the stored demo does not match its identity {record['identity'][:12]}")
    return d


def atomic_torch_save(obj: Any, path: Path) -> None:
    """Write through a temporary file and `os.replace`, so a crash never leaves a truncated checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def atomic_write_text(path: Path, text: str) -> None:
    """A text file written through a temporary file and `os.replace`, as `atomic_torch_save` writes."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def checkpoint_file(path: str | os.PathLike[str]) -> Path:
    """The file to read for `path`: the file itself, or in a folder its `MODEL_FILE` (an exported model, e.g.
    `models/graspm3-sample/`), else its `CHECKPOINT_FILE` (a run folder)."""
    path = Path(path)
    if not path.is_dir():
        return path
    for name in (MODEL_FILE, CHECKPOINT_FILE):
        if (path / name).is_file():
            return path / name
    raise FileNotFoundError(f"{path}: a folder without {MODEL_FILE} or {CHECKPOINT_FILE}")


def load_checkpoint(path: str | os.PathLike[str], allow_model: bool = False) -> dict:
    """A training checkpoint; with `allow_model`, also an exported model (`export_model`: the same record
    without optimiser and RNG states, enough to evaluate but not to resume)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # several torch/pickle error types for a foreign or corrupt file
        raise ValueError(f"{path}: not a readable checkpoint: {e}") from None
    fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
    if fmt == MODEL_FORMAT and not allow_model:
        raise ValueError(
            f"{path}: an exported model (no optimiser or RNG state) cannot be resumed; resume from the run's {CHECKPOINT_FILE}"
        )
    if fmt not in (CHECKPOINT_FORMAT, MODEL_FORMAT):
        raise ValueError(f"{path}: not a dexwarp checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    return ckpt


def recorded_file(ref: str | os.PathLike[str] | None) -> Path | None:
    """The file or folder a checkpoint records (`encoder.path`, `hand_path`, `data.*`, `demo.path`: a
    `paths.portable` reference, or an absolute path in checkpoints written before references) on this
    machine, when it exists there; else None."""
    if not ref:
        return None
    path = paths.resolve_ref(ref)
    return path if path is not None and path.exists() else None


# What an exported model keeps of a checkpoint: everything evaluation reads, no optimiser or RNG state.
MODEL_KEYS = (
    "iteration",
    "policy",
    "lr",
    "config",
    "demo",
    "encoder",
    "split",
    "data",
    "task_config",
    "hand",
    "hand_path",
    "profile",
    "world_size",
    "versions",
)
# The run's files shipped next to an exported model (its config.toml is written from the checkpoint's config).
RUN_FILES = ("metrics.csv", "success.png", "train.log")


def export_model(checkpoint: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> Path:
    """Write `out_dir/model.pt` (the checkpoint's weights and records without optimiser and RNG states: a
    third of the size) and `config.toml`, and copy the run's metrics, curve and log beside it. The config is
    written as recorded configs are (`RunConfig.recorded`: data paths as `$DEXWARP_DATA` references), also
    for a checkpoint whose config still holds the data folder's absolute path."""
    ckpt = load_checkpoint(checkpoint)
    model = {k: ckpt[k] for k in MODEL_KEYS if k in ckpt}
    cfg = RunConfig.from_dict(ckpt["config"], source=f"checkpoint {checkpoint}").recorded()
    model["config"] = cfg.to_dict()
    model["format"] = MODEL_FORMAT
    model["exported_from"] = {"checkpoint": Path(checkpoint).name, "iteration": int(ckpt["iteration"])}
    out = Path(out_dir)
    path = out / MODEL_FILE
    atomic_torch_save(model, path)
    atomic_write_text(out / "config.toml", cfg.to_toml())
    run_dir = Path(checkpoint).resolve().parent
    for name in RUN_FILES:
        if (run_dir / name).is_file():
            shutil.copyfile(run_dir / name, out / name)
    return path
