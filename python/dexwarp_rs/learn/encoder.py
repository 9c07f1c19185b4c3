"""The PointNet auto-encoder of object clouds, its pretraining (`dexwarp pretrain-encoder`) and its frozen use.

§4 of the method: the policy sees a fixed-index subsample of 512 points of the object cloud in the
object's local frame, embedded by a PointNet auto-encoder that was pretrained on object clouds and is
then frozen; only a linear projection of the embedding is trained (that projection lives in `policy`).
The paper reused the DexRep baseline's ShapeNet auto-encoder, whose weights are not public, so the
project pretrains its own here and records how (the JSON beside the weights).

Encoder: a shared per-point MLP (3 → 64 → 128 → 256, ReLU between layers) and a max-pool over points,
as PointNet (Qi et al. 2017) without the input/feature transform nets. Decoder: an MLP from the latent
to N × 3 points. Loss: the symmetric Chamfer distance with squared Euclidean point distances.

At use, the cloud is ``objects.point_cloud`` (the same fixed indices every call) scaled by the episode's
``obj_scale``: the network sees the object's size as well as its shape. ``EmbeddingCache`` computes that
embedding once per (object, trajectory) episode of a run's ``episodes.TrainingData``.

Files: ``pointnet_encoder.pt`` (format tag, architecture, encoder weights) and ``pointnet_encoder.json``
(identity, data, epochs, final loss, seed). The identity is a SHA-256 over the architecture and the
weights; checkpoints record it so a policy is never run with an encoder it was not trained with.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..core import paths
from ..core.config import ConfigError, EncoderConfig, PretrainConfig, load_config
from ..data import objects
from ..data.episodes import TrainingData

__all__ = [
    "ENCODER_FILE",
    "ENCODER_FORMAT",
    "PointNetEncoder",
    "PointDecoder",
    "PointNetAutoEncoder",
    "FrozenPointEncoder",
    "chamfer_distance",
    "encoder_identity",
    "save_encoder",
    "load_encoder",
    "EmbeddingCache",
    "pretrain",
    "register",
]

ENCODER_FILE = "pointnet_encoder.pt"
RECORD_FILE = "pointnet_encoder.json"
DECODER_FILE = "pointnet_decoder.pt"
ENCODER_FORMAT = "dexwarp-pointnet-encoder/1"


# ------------------------------------------------------------------------------------------------
# Model
# ------------------------------------------------------------------------------------------------
class PointNetEncoder(nn.Module):
    """(B, N, 3) points in metres → (B, latent) by a shared per-point MLP and a max-pool over points."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        cfg.validate()
        self.coordinate_scale = float(cfg.coordinate_scale)
        layers: list[nn.Module] = []
        width = 3
        for i, out in enumerate(cfg.point_mlp):
            layers.append(nn.Linear(width, out))
            if i + 1 < len(cfg.point_mlp):
                layers.append(nn.ReLU())
            width = out
        self.point_mlp = nn.Sequential(*layers)
        self.latent_dim = width

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
        features = self.point_mlp(points * self.coordinate_scale)  # (B, N, latent), same MLP for every point
        return features.max(dim=1).values  # symmetric in the points: the cloud's order does not matter


class PointDecoder(nn.Module):
    """(B, latent) → (B, N, 3) points in metres."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.num_points = cfg.num_points
        self.coordinate_scale = float(cfg.coordinate_scale)
        layers: list[nn.Module] = []
        width = cfg.latent_dim
        for out in cfg.decoder_hidden:
            layers += [nn.Linear(width, out), nn.ReLU()]
            width = out
        layers.append(nn.Linear(width, cfg.num_points * 3))
        self.mlp = nn.Sequential(*layers)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        out = self.mlp(latent).view(latent.shape[0], self.num_points, 3)
        return out / self.coordinate_scale


class PointNetAutoEncoder(nn.Module):
    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = PointNetEncoder(cfg)
        self.decoder = PointDecoder(cfg)

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        latent = self.encoder(points)
        return self.decoder(latent), latent


def chamfer_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric Chamfer distance per cloud, (B, N, 3) × (B, M, 3) → (B,).

    mean_i min_j ‖a_i − b_j‖² + mean_j min_i ‖a_i − b_j‖² (squared distances, as the PointNet
    auto-encoder literature uses).
    """
    if a.ndim != 3 or b.ndim != 3 or a.shape[-1] != 3 or b.shape[-1] != 3 or a.shape[0] != b.shape[0]:
        raise ValueError(
            f"chamfer_distance: expected (B, N, 3) and (B, M, 3), got {tuple(a.shape)} and {tuple(b.shape)}"
        )
    # ‖a − b‖² by direct differences rather than the ‖a‖² − 2ab + ‖b‖² expansion, which cancels badly
    # for near-identical clouds (the regime the loss ends in).
    d2 = (a[:, :, None, :] - b[:, None, :, :]).pow(2).sum(-1)  # (B, N, M)
    return d2.min(dim=2).values.mean(dim=1) + d2.min(dim=1).values.mean(dim=1)


# ------------------------------------------------------------------------------------------------
# Identity, files
# ------------------------------------------------------------------------------------------------
def encoder_identity(cfg: EncoderConfig, state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the architecture and the weights (names, dtypes, shapes, bytes), hex."""
    h = hashlib.sha256()
    h.update(ENCODER_FORMAT.encode())
    h.update(json.dumps(dataclasses.asdict(cfg), sort_keys=True).encode())
    for key in sorted(state_dict):
        t = state_dict[key].detach().cpu().contiguous()
        h.update(key.encode())
        h.update(str(t.dtype).encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


class FrozenPointEncoder:
    """A loaded encoder, frozen (no gradients, eval mode), with its identity and source file."""

    def __init__(self, cfg: EncoderConfig, encoder: PointNetEncoder, source: str):
        self.cfg = cfg
        self.module = encoder.requires_grad_(False).eval()
        self.identity = encoder_identity(cfg, encoder.state_dict())
        self.source = source

    @property
    def latent_dim(self) -> int:
        return self.module.latent_dim

    @property
    def num_points(self) -> int:
        return self.cfg.num_points

    @torch.no_grad()
    def embed(self, clouds: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, num_points, 3) object-frame clouds in metres → (B, latent) embeddings (default dtype)."""
        x = torch.as_tensor(clouds, dtype=torch.get_default_dtype())
        if x.ndim != 3 or x.shape[1] != self.cfg.num_points or x.shape[2] != 3:
            raise ValueError(f"clouds: expected shape (B, {self.cfg.num_points}, 3), got {tuple(x.shape)}")
        if not torch.isfinite(x).all():
            raise ValueError("clouds: contains non-finite values")
        module = self.module.to(x.dtype)
        return module(x)


def save_encoder(
    out_dir: str | Path, model: PointNetAutoEncoder, record: dict[str, Any], keep_decoder: bool = False
) -> Path:
    """Write the encoder weights and its JSON record into out_dir (atomically); returns the weight path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().float() for k, v in model.encoder.state_dict().items()}
    payload = {"format": ENCODER_FORMAT, "config": dataclasses.asdict(model.cfg), "state_dict": state}
    identity = encoder_identity(model.cfg, state)
    record = dict(record, identity=identity, weights=ENCODER_FILE)
    path = out_dir / ENCODER_FILE
    _atomic_torch_save(payload, path)
    if keep_decoder:
        dec = {k: v.detach().cpu().float() for k, v in model.decoder.state_dict().items()}
        _atomic_torch_save(
            {"format": ENCODER_FORMAT + "+decoder", "identity": identity, "state_dict": dec}, out_dir / DECODER_FILE
        )
    tmp = out_dir / (RECORD_FILE + ".tmp")
    tmp.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, out_dir / RECORD_FILE)
    return path


def load_encoder(path: str | Path) -> FrozenPointEncoder:
    """Load encoder weights (a ``.pt`` file or a directory holding ``pointnet_encoder.pt``), frozen."""
    path = Path(path)
    if path.is_dir():
        path = path / ENCODER_FILE
    if not path.is_file():
        raise FileNotFoundError(f"encoder weights {path} do not exist (run `dexwarp pretrain-encoder`)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a corrupt or foreign file
        raise ValueError(f"{path}: not a readable encoder file: {e}") from None
    if not isinstance(payload, dict) or payload.get("format") != ENCODER_FORMAT:
        raise ValueError(
            f"{path}: not a dexwarp encoder file (format tag {payload.get('format') if isinstance(payload, dict) else None!r}, expected {ENCODER_FORMAT!r})"
        )
    try:
        raw = payload["config"]
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()}
        cfg = EncoderConfig(**fields)
        cfg.validate()
    except (TypeError, ConfigError) as e:
        raise ValueError(f"{path}: invalid encoder config: {e}") from None
    encoder = PointNetEncoder(cfg)
    try:
        encoder.load_state_dict(payload["state_dict"])
    except RuntimeError as e:
        raise ValueError(f"{path}: weights do not match the recorded architecture: {e}") from None
    return FrozenPointEncoder(cfg, encoder, str(path))


def _atomic_torch_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


class EmbeddingCache:
    """The frozen embedding of each (object, trajectory) cloud at the trajectory's scale, computed once."""

    def __init__(self, encoder: FrozenPointEncoder, data: TrainingData):
        self.encoder = encoder
        self.data = data
        self._cache: dict[tuple[str, int], torch.Tensor] = {}

    def __call__(self, episodes: list[tuple[str, int]]) -> torch.Tensor:
        missing = [e for e in dict.fromkeys(episodes) if e not in self._cache]
        if missing:
            clouds = np.stack(
                [
                    self.data.objects.point_cloud(
                        name, n=self.encoder.num_points, scale=float(self.data.scale[name][t])
                    )
                    for name, t in missing
                ]
            )
            for key, row in zip(missing, self.encoder.embed(clouds)):
                self._cache[key] = row
        return torch.stack([self._cache[e] for e in episodes])


# ------------------------------------------------------------------------------------------------
# Pretraining
# ------------------------------------------------------------------------------------------------
def _random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """n uniformly random rotation matrices (from normalised Gaussian quaternions)."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def pretrain(
    clouds: Sequence[np.ndarray],
    enc_cfg: EncoderConfig,
    cfg: PretrainConfig,
    progress: bool = True,
) -> tuple[PointNetAutoEncoder, dict[str, Any]]:
    """Train the auto-encoder on unit-scale object clouds (each (M_i, 3), M_i ≥ num_points).

    Each sample: a random subset of num_points points of one cloud, scaled by s ~ U(scale_range) and,
    with cfg.rotate, rotated uniformly at random. Returns the model and {epochs, final_loss, losses}.
    """
    enc_cfg.validate()
    cfg.validate()
    if len(clouds) == 0:
        raise ValueError("clouds: no object clouds to pretrain on")
    clouds = [np.asarray(c, dtype=np.float64) for c in clouds]
    for i, c in enumerate(clouds):
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < enc_cfg.num_points or not np.all(np.isfinite(c)):
            raise ValueError(
                f"clouds[{i}]: expected a finite (M, 3) array with M >= {enc_cfg.num_points}, got shape {c.shape}"
            )
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    model = PointNetAutoEncoder(enc_cfg).float()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    n = enc_cfg.num_points
    losses: list[float] = []
    from tqdm import tqdm

    bar = tqdm(range(cfg.epochs), desc="pretrain-encoder", unit="epoch", disable=not progress)
    for _epoch in bar:
        order = rng.permutation(len(clouds))
        total, count = 0.0, 0
        for start in range(0, len(order), cfg.batch_size):
            ids = order[start : start + cfg.batch_size]
            batch = np.stack([clouds[i][rng.choice(clouds[i].shape[0], n, replace=False)] for i in ids])
            scale = rng.uniform(*cfg.scale_range, size=(len(ids), 1, 1))
            batch = batch * scale
            if cfg.rotate:
                batch = np.einsum("bij,bnj->bni", _random_rotations(len(ids), rng), batch)
            x = torch.as_tensor(batch, dtype=torch.float32)
            recon, _ = model(x)
            # Loss in the network's coordinates (metres × coordinate_scale) so its size does not depend
            # on the object size.
            loss = chamfer_distance(recon * enc_cfg.coordinate_scale, x * enc_cfg.coordinate_scale).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(ids)
            count += len(ids)
        losses.append(total / count)
        bar.set_postfix(chamfer=f"{losses[-1]:.4f}")
    return model, {"epochs": cfg.epochs, "final_loss": losses[-1], "losses": losses}


# ------------------------------------------------------------------------------------------------
# CLI: dexwarp pretrain-encoder
# ------------------------------------------------------------------------------------------------
def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "pretrain-encoder",
        help="pretrain the PointNet auto-encoder on object clouds",
        description="Pretrain the PointNet auto-encoder (method.md §4) on the clouds of the built-in objects "
        "and, with --meshdata, of an object set; writes pointnet_encoder.pt and a JSON record.",
    )
    p.add_argument(
        "--meshdata",
        action="append",
        default=[],
        metavar="DIR",
        help="a GraspM3-layout meshdata folder (<name>/coacd/); repeatable",
    )
    p.add_argument("--no-builtin", action="store_true", help="do not include the built-in objects")
    p.add_argument(
        "--out",
        default="runs/encoder",
        metavar="DIR",
        help="output directory (default: runs/encoder; the shipped weights are in assets/encoder)",
    )
    p.add_argument("--config", metavar="TOML", help="a run config; its [encoder] and [pretrain] tables are used")
    p.add_argument("--epochs", type=int, help="override pretrain.epochs")
    p.add_argument("--seed", type=int, help="override pretrain.seed")
    p.add_argument("--keep-decoder", action="store_true", help="also write the decoder weights")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_pretrain)


def _collect_clouds(meshdata: list[str], builtin: bool) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Unit-scale (normalised mesh frame) surface samples of the built-in objects and the given GraspM3-layout sets."""
    sets = []
    if builtin:
        sets.append(objects.builtin())
    for d in meshdata:
        sets.append(objects.from_graspm3(d))
    if not sets:
        raise ValueError("no objects to pretrain on: pass --meshdata DIR or drop --no-builtin")
    clouds: list[np.ndarray] = []
    data: dict[str, Any] = {"sources": []}
    for object_set in sets:
        clouds.extend(np.asarray(p, dtype=np.float64) for p in object_set.surface_points)
        # the record ships with the weights: name the folder so that it means the same on another machine
        data["sources"].append(
            {
                "source": paths.portable_label(object_set.source),
                "objects": len(object_set),
                "names": list(object_set.names),
            }
        )
    data["clouds"] = len(clouds)
    return clouds, data


def _run_pretrain(args: argparse.Namespace) -> int:
    run_cfg = load_config(args.config)
    pre = run_cfg.pretrain
    if args.epochs is not None:
        pre = dataclasses.replace(pre, epochs=args.epochs)
    if args.seed is not None:
        pre = dataclasses.replace(pre, seed=args.seed)
    pre.validate()
    clouds, data = _collect_clouds(args.meshdata, builtin=not args.no_builtin)
    started = time.time()
    model, result = pretrain(clouds, run_cfg.encoder, pre, progress=not args.quiet)
    record = {
        "data": data,
        "epochs": result["epochs"],
        "final_loss": result["final_loss"],
        "loss_curve_every_10_epochs": result["losses"][::10],
        "seed": pre.seed,
        "pretrain": _jsonable(dataclasses.asdict(pre)),
        "encoder": _jsonable(dataclasses.asdict(run_cfg.encoder)),
        "seconds": round(time.time() - started, 1),
        "torch": str(torch.__version__),
        "loss": "symmetric Chamfer, squared distances, coordinates × coordinate_scale",
    }
    path = save_encoder(args.out, model, record, keep_decoder=args.keep_decoder)
    print(f"wrote {path} (final Chamfer {result['final_loss']:.5f} over {data['clouds']} clouds, {pre.epochs} epochs)")
    return 0


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {
        k: list(v) if isinstance(v, tuple) else v
        for k, v in d.items()
        if not (isinstance(v, float) and not math.isfinite(v))
    }
