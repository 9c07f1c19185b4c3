"""A `dexwarp train` killed with SIGKILL mid-run and resumed with `--resume` ends exactly where the run would
have ended uninterrupted: the same final checkpoint (weights, optimiser, RNG states, bitwise) and metrics log."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from _support import write_test_demo
from dexwarp_rs.core.config import EncoderConfig, PolicyConfig, PPOConfig, PretrainConfig, RunConfig
from dexwarp_rs.learn.checkpoint import CHECKPOINT_FILE, load_checkpoint
from dexwarp_rs.learn.encoder import pretrain, save_encoder
from dexwarp_rs.learn.train import CSV_FIELDS

torch.set_num_threads(1)

ITERATIONS = 4
TIMING = ("sim_seconds", "learn_seconds", "episodes_per_second")  # wall-clock columns: the only ones that differ
# Every child process computes on one thread, so both runs do their floating point in the same order.
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
TIMEOUT_S = 120


@pytest.fixture(scope="module")
def run_config(tmp_path_factory):
    """A tiny run of the built-in objects (2 objects × 2 envs, small networks), checkpointed every iteration."""
    from dexwarp_rs.data import objects

    root = tmp_path_factory.mktemp("kill")
    enc_cfg = EncoderConfig(num_points=64, point_mlp=(16, 32), decoder_hidden=(32,))
    clouds = list(objects.builtin(["ball_8", "box_cube_6"]).surface_points)
    model, _ = pretrain(clouds, enc_cfg, PretrainConfig(epochs=1, batch_size=2), progress=False)
    cfg = RunConfig()
    cfg.encoder = enc_cfg
    cfg.policy = PolicyConfig(hidden_sizes=(32, 32), projection_dim=8)
    cfg.ppo = PPOConfig(epochs=2, minibatches=2)
    cfg.train.objects, cfg.train.held_out = ("ball_8", "box_cube_6"), ("cyl_can_12",)
    cfg.train.envs_per_object, cfg.train.rotate_every = 2, 2
    cfg.train.iterations, cfg.train.checkpoint_every = ITERATIONS, 1
    cfg.train.num_threads = 1
    cfg.train.encoder = str(save_encoder(root / "encoder", model, {}))
    cfg.train.demo = str(write_test_demo(root / "demo.json"))
    return root, cfg.validate()


def _train(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dexwarp_rs.cli", "train", "--quiet", *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _finish(proc: subprocess.Popen) -> None:
    out, _ = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 0, out


def _config_file(root: Path, cfg: RunConfig, out: Path) -> Path:
    cfg.train.out_dir = str(out)
    path = root / f"{out.name}.toml"
    path.write_text(cfg.to_toml())
    return path


def _same(a, b, where: str = "checkpoint") -> None:
    """Equal records, tensors and arrays bitwise (dtype, shape and bytes)."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape, where
        assert a.detach().cpu().numpy().tobytes() == b.detach().cpu().numpy().tobytes(), where
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.tobytes() == b.tobytes(), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), f"{where}: keys {list(a)} vs {list(b)}"
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b), where
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _metrics(out: Path) -> list[dict[str, str]]:
    with (out / "metrics.csv").open(newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == CSV_FIELDS
        return [{k: v for k, v in row.items() if k not in TIMING} for row in reader]


def test_a_killed_run_resumes_to_the_uninterrupted_run(run_config):
    root, cfg = run_config
    full, killed = root / "full", root / "killed"
    uninterrupted = _train("--config", str(_config_file(root, cfg, full)))
    victim = _train("--config", str(_config_file(root, cfg, killed)))
    # SIGKILL the second run as soon as it has written a checkpoint (the poll is the only synchronisation).
    ckpt = killed / CHECKPOINT_FILE
    deadline = time.monotonic() + TIMEOUT_S
    while not ckpt.exists():
        assert victim.poll() is None, f"the run ended before its first checkpoint:\n{victim.communicate()[0]}"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.002)
    victim.send_signal(signal.SIGKILL)
    victim.communicate(timeout=TIMEOUT_S)
    assert victim.returncode == -signal.SIGKILL
    stopped_at = load_checkpoint(ckpt)["iteration"]
    assert 1 <= stopped_at < ITERATIONS  # killed mid-run
    _finish(uninterrupted)

    _finish(_train("--resume", str(ckpt)))
    a, b = load_checkpoint(full / CHECKPOINT_FILE), load_checkpoint(ckpt)
    assert a["iteration"] == b["iteration"] == ITERATIONS
    for record in (a, b):  # the runs differ in where they write, nothing else
        record["config"]["train"]["out_dir"] = ""
    _same(a, b)
    rows = _metrics(killed)
    assert [int(r["iteration"]) for r in rows] == list(range(1, ITERATIONS + 1))  # no row lost or repeated
    assert rows == _metrics(full)
    assert not [p for p in killed.iterdir() if ".tmp" in p.name]
