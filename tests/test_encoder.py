"""PointNet auto-encoder: Chamfer vs brute force, symmetry, identity hash, files, freezing, pretraining."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dexwarp_rs.core.config import EncoderConfig, PretrainConfig
from dexwarp_rs.learn.encoder import (
    PointNetAutoEncoder,
    PointNetEncoder,
    chamfer_distance,
    encoder_identity,
    load_encoder,
    pretrain,
    save_encoder,
)

torch.set_num_threads(1)
SMALL = EncoderConfig(num_points=64, point_mlp=(16, 32), decoder_hidden=(32,))


def _brute_chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Nested loops over points: mean over a of the nearest squared distance in b, plus the reverse."""

    def one_way(x, y):
        total = 0.0
        for p in x:
            best = np.inf
            for q in y:
                d = float(np.sum((p - q) ** 2))
                best = min(best, d)
            total += best
        return total / len(x)

    return one_way(a, b) + one_way(b, a)


coords = st.floats(-2.0, 2.0, allow_nan=False, width=64)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 3).flatmap(
        lambda b: st.tuples(
            st.integers(1, 12).flatmap(lambda n: arrays(np.float64, (b, n, 3), elements=coords)),
            st.integers(1, 12).flatmap(lambda m: arrays(np.float64, (b, m, 3), elements=coords)),
        )
    )
)
def test_chamfer_matches_brute_force(clouds):
    a, b = clouds
    got = chamfer_distance(torch.from_numpy(a), torch.from_numpy(b)).numpy()
    want = np.array([_brute_chamfer(a[i], b[i]) for i in range(a.shape[0])])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_chamfer_properties():
    rng = np.random.default_rng(0)
    a = torch.from_numpy(rng.normal(size=(2, 30, 3)))
    perm = torch.from_numpy(rng.permutation(30))
    assert torch.allclose(chamfer_distance(a, a), torch.zeros(2, dtype=torch.float64))
    assert torch.allclose(chamfer_distance(a, a[:, perm]), torch.zeros(2, dtype=torch.float64))
    b = torch.from_numpy(rng.normal(size=(2, 17, 3)))
    assert torch.allclose(chamfer_distance(a, b), chamfer_distance(b, a))
    # a translated copy: every nearest neighbour is its own image when the shift is small
    shift = torch.tensor([1e-3, 0.0, 0.0], dtype=torch.float64)
    assert torch.allclose(chamfer_distance(a, a + shift), torch.full((2,), 2e-6, dtype=torch.float64))
    with pytest.raises(ValueError, match="chamfer_distance"):
        chamfer_distance(a, b[:1])


def test_encoder_is_symmetric_in_points_and_sees_size():
    torch.manual_seed(0)
    enc = PointNetEncoder(SMALL).double()
    x = torch.randn(3, 64, 3, dtype=torch.float64) * 0.05
    perm = torch.randperm(64)
    assert torch.allclose(enc(x), enc(x[:, perm]))
    assert enc(x).shape == (3, 32)
    assert not torch.allclose(enc(x), enc(2.0 * x))  # no unit-ball normalisation: size is information
    with pytest.raises(ValueError, match="points"):
        enc(x[0])


def test_identity_hash_tracks_weights_and_architecture():
    torch.manual_seed(1)
    model = PointNetAutoEncoder(SMALL)
    sd = model.encoder.state_dict()
    h = encoder_identity(SMALL, sd)
    assert h == encoder_identity(SMALL, {k: v.clone() for k, v in sd.items()})
    changed = {k: v.clone() for k, v in sd.items()}
    first = next(iter(changed))
    changed[first].view(-1)[0] += 1e-6
    assert encoder_identity(SMALL, changed) != h
    assert encoder_identity(EncoderConfig(num_points=64, point_mlp=(16, 32), coordinate_scale=5.0), sd) != h


def test_save_load_round_trip_is_frozen(tmp_path):
    torch.manual_seed(2)
    model = PointNetAutoEncoder(SMALL)
    path = save_encoder(tmp_path, model, {"seed": 2})
    frozen = load_encoder(tmp_path)
    assert frozen.identity == encoder_identity(SMALL, model.encoder.state_dict())
    assert not any(p.requires_grad for p in frozen.module.parameters()) and not frozen.module.training
    clouds = np.random.default_rng(3).normal(size=(4, 64, 3)) * 0.05
    with torch.no_grad():
        want = model.encoder(torch.as_tensor(clouds, dtype=torch.float32))
    torch.testing.assert_close(frozen.embed(clouds).float(), want)
    import json

    record = json.loads((tmp_path / "pointnet_encoder.json").read_text())
    assert record["identity"] == frozen.identity and record["seed"] == 2
    assert load_encoder(path).identity == frozen.identity
    with pytest.raises(ValueError, match=r"clouds: expected shape \(B, 64, 3\)"):
        frozen.embed(clouds[:, :10])


def test_bad_encoder_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="pretrain-encoder"):
        load_encoder(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="junk.pt"):
        load_encoder(junk)
    other = tmp_path / "other.pt"
    torch.save({"format": "something-else"}, other)
    with pytest.raises(ValueError, match="not a dexwarp encoder file"):
        load_encoder(other)


def _sphere(n, rng):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _box(n, rng, half=(1.0, 0.5, 0.25)):
    p = rng.uniform(-1, 1, size=(n, 3)) * half
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = np.sign(rng.uniform(-1, 1, n)) * np.asarray(half)[axis]
    return p


def test_pretraining_reduces_the_chamfer_loss():
    rng = np.random.default_rng(4)
    clouds = [_sphere(200, rng), _box(200, rng), _box(200, rng, (0.3, 0.3, 1.0)), 0.5 * _sphere(200, rng)]
    cfg = PretrainConfig(epochs=120, batch_size=4, lr=2e-3, seed=0)
    model, result = pretrain(clouds, SMALL, cfg, progress=False)
    losses = result["losses"]
    assert len(losses) == 120 and result["final_loss"] == losses[-1]
    assert losses[-1] < 0.3 * losses[0]
    # determinism: the same seed gives the same weights
    model2, _ = pretrain(clouds, SMALL, cfg, progress=False)
    assert encoder_identity(SMALL, model.encoder.state_dict()) == encoder_identity(SMALL, model2.encoder.state_dict())
    with pytest.raises(ValueError, match=r"clouds\[1\]"):
        pretrain([clouds[0], clouds[1][:10]], SMALL, cfg, progress=False)


def test_pretraining_record_names_its_objects_portably():
    # the record ships beside the weights: it must not name the folders of the machine that pretrained
    from dexwarp_rs.learn import encoder as encoder_mod

    clouds, data = encoder_mod._collect_clouds([], builtin=True)
    (source,) = data["sources"]
    assert source["source"] == "built-in shapes (assets/objects/meshdata)"
    assert data["clouds"] == len(clouds) == source["objects"] > 0
