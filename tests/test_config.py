"""Learning configs: defaults from the method, TOML round trip, unknown keys and bad values named."""

import dataclasses
import math
import re
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dexwarp_rs
from dexwarp_rs.core import paths
from dexwarp_rs.core.config import PATH_FIELDS, ConfigError, PPOConfig, RunConfig, load_config


def test_defaults_are_the_methods_constants():
    cfg = RunConfig().validate()
    # method.md §4–5
    assert cfg.policy.hidden_sizes == (1024, 1024, 512, 512)
    assert cfg.policy.activation == "elu"
    assert cfg.policy.projection_dim == 128
    assert cfg.policy.init_sigma == 0.8
    assert cfg.encoder.num_points == 512
    assert cfg.ppo.clip_eps == 0.2 and cfg.ppo.value_coef == 2.0 and cfg.ppo.max_grad_norm == 1.0
    assert cfg.ppo.kl_target == 0.016 and cfg.ppo.lr_factor == 1.5
    assert (cfg.ppo.lr_min, cfg.ppo.lr_max, cfg.ppo.lr_init) == (1e-5, 1e-2, 3e-4)
    assert cfg.train.reward == "success_and_held"
    # method.md §6: the easy track is the engine's object defaults (one source: TaskConfig), unless overridden
    assert cfg.evaluate.easy_mass is None and cfg.evaluate.easy_friction is None
    assert cfg.train.mass is None and cfg.train.friction is None
    obj = dexwarp_rs.default_task_config()["object"]
    assert obj["default_mass"] == 0.02 and obj["default_friction"] == 20.0
    assert cfg.evaluate.hard_mass_range == (0.02, 0.2) and cfg.evaluate.hard_friction_range == (1.0, 20.0)
    assert math.isclose(cfg.policy.hidden_gain, math.sqrt(2))


def test_toml_round_trip(tmp_path):
    cfg = RunConfig()
    cfg.ppo.epochs = 3
    cfg.ppo.kl_estimator = "k3"
    cfg.policy.hidden_sizes = (64, 32)
    cfg.train.objects = ("a", 'quote"d', "back\\slash")
    cfg.train.held_out = ("b",)
    cfg.train.reward = "held"
    cfg.evaluate.hard_mass_range = (0.03, 0.1)
    cfg.pretrain.lr = 1.2345678901234567e-4
    cfg.train.friction = 5.0  # an optional override set; train.mass stays unset (no key in the file)
    cfg.train.meshes = ("meshes/a.obj", "b.stl")
    cfg.evaluate.mesh_scale = 0.001
    cfg.evaluate.mesh_up = "+z"
    path = tmp_path / "run.toml"
    path.write_text(cfg.to_toml())
    assert "\nmass = " not in cfg.to_toml() and "\nfriction = 5.0\n" in cfg.to_toml()
    back = load_config(path)
    assert back == cfg
    assert back.to_toml() == cfg.to_toml()
    assert back.train.mass is None and back.train.friction == 5.0 and isinstance(back.train.friction, float)
    assert RunConfig.from_dict(cfg.to_dict()) == cfg  # what a checkpoint stores: None as None


def test_recorded_config_names_the_data_folder_by_reference(tmp_path, monkeypatch):
    """A run on the shared data records its file fields as `$DEXWARP_DATA/...` (as typed, relative or absolute),
    another machine's data folder resolves them, a user's own paths stay as typed."""
    machine_a, machine_b = tmp_path / "a", tmp_path / "b"
    (machine_a / "data" / "graspm3").mkdir(parents=True)
    monkeypatch.setenv("DEXWARP_DATA", str(machine_a / "data"))
    monkeypatch.chdir(machine_a)
    cfg = RunConfig()
    cfg.train.meshdata = "data/graspm3/meshdata"  # relative to the working directory, as typed
    cfg.train.trajectories = str(machine_a / "data" / "graspm3" / "trajectories")
    cfg.train.demo = "mine/demo.json"  # the user's own file
    cfg.train.task_config = str(tmp_path / "physics.json")
    cfg.train.meshes = ("data/meshes/cup.obj", "mine/mug.obj")
    cfg.evaluate.meshes = (str(machine_a / "data" / "meshes" / "bowl.stl"),)
    rec = cfg.recorded()
    assert rec.train.meshdata == "$DEXWARP_DATA/graspm3/meshdata"
    assert rec.train.trajectories == "$DEXWARP_DATA/graspm3/trajectories"
    assert rec.train.demo == "mine/demo.json" and rec.train.task_config == str(tmp_path / "physics.json")
    assert rec.train.meshes == ("$DEXWARP_DATA/meshes/cup.obj", "mine/mug.obj")
    assert rec.evaluate.meshes == ("$DEXWARP_DATA/meshes/bowl.stl",)
    assert rec.train.encoder == rec.train.hand == ""  # "" (the built-in default) stays ""
    assert str(machine_a) not in rec.to_toml() and 'meshdata = "$DEXWARP_DATA/graspm3/meshdata"' in rec.to_toml()
    assert cfg.train.meshdata == "data/graspm3/meshdata"  # recorded() copies, the run's config is unchanged

    # on machine B the references name B's data folder
    (tmp_path / "run.toml").write_text(rec.to_toml())
    shutil.copytree(machine_a / "data", machine_b / "data")
    monkeypatch.setenv("DEXWARP_DATA", str(machine_b / "data"))
    monkeypatch.chdir(machine_b)
    data_b = (machine_b / "data").resolve()
    for back in (load_config(tmp_path / "run.toml"), RunConfig.from_dict(rec.to_dict())):
        assert back.train.meshdata == str(data_b / "graspm3" / "meshdata")
        assert back.train.meshes == (str(data_b / "meshes" / "cup.obj"), "mine/mug.obj")
        assert back.evaluate.meshes == (str(data_b / "meshes" / "bowl.stl"),)
        assert back.train.demo == "mine/demo.json"
        assert back.recorded() == rec  # and record back to the same references

    # with no data folder a reference stays as written, and the folder's reader names it
    monkeypatch.delenv("DEXWARP_DATA")
    monkeypatch.setattr(paths, "repo_root", lambda: tmp_path / "clone")
    bare = RunConfig.from_dict(rec.to_dict())
    assert bare.train.meshdata == "$DEXWARP_DATA/graspm3/meshdata"
    from dexwarp_rs.data.episodes import load_training_data

    with pytest.raises(FileNotFoundError, match=re.escape("$DEXWARP_DATA/graspm3")):
        load_training_data(bare.train.meshdata, bare.train.trajectories)


def test_path_fields_are_the_configs_string_path_fields():
    # every field PATH_FIELDS names exists and holds a path or paths (a renamed field must not drop out)
    cfg = RunConfig()
    for section, key in PATH_FIELDS:
        value = getattr(getattr(cfg, section), key)
        assert value in ("", ()), (section, key, value)
    assert {k for _, k in PATH_FIELDS} >= {"meshdata", "trajectories", "demo", "encoder", "hand", "meshes"}


_SEGMENT = st.text(alphabet="abcxyz_-.0123456789", min_size=1, max_size=8).filter(lambda s: s not in (".", ".."))


@settings(max_examples=60, deadline=None)
@given(st.lists(_SEGMENT, min_size=1, max_size=4))
def test_data_references_round_trip(tmp_path_factory, segments):
    data = tmp_path_factory.mktemp("data")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEXWARP_DATA", str(data))
        inside = data.joinpath(*segments)
        ref = paths.data_ref(str(inside))
        assert ref == "$DEXWARP_DATA/" + "/".join(segments)
        assert Path(paths.resolve_data_ref(ref)) == inside.resolve()
        outside = str(data.parent / "elsewhere" / Path(*segments))
        assert paths.data_ref(outside) == outside and paths.resolve_data_ref(outside) == outside


def test_partial_file_keeps_defaults_and_int_is_accepted_as_float(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("[ppo]\nvalue_coef = 3\n[train]\niterations = 7\n")
    cfg = load_config(path)
    assert cfg.ppo.value_coef == 3.0 and isinstance(cfg.ppo.value_coef, float)
    assert cfg.train.iterations == 7
    assert cfg.ppo.clip_eps == 0.2


@pytest.mark.parametrize(
    "text, needle",
    [
        ("[ppo]\nclipp_eps = 0.1\n", "unknown key 'ppo.clipp_eps'"),
        ("[ppoo]\nclip_eps = 0.1\n", "unknown section 'ppoo'"),
        ("[ppo]\nepochs = 1.5\n", "ppo.epochs must be an integer"),
        ("[ppo]\nepochs = 0\n", "ppo.epochs must be a positive integer"),
        ("[ppo]\nadaptive_lr = 1\n", "ppo.adaptive_lr must be true or false"),
        ("[ppo]\nlr_init = 0.5\n", "ppo.lr_init"),
        ("[ppo]\nkl_estimator = 'exact'\n", "ppo.kl_estimator"),
        ("[train]\nreward = 'lift'\n", "train.reward"),
        ("[train]\nsplit_seed = -2\n", "train.split_seed"),
        ("[train]\nnum_threads = -1\n", "train.num_threads"),
        ("[train]\nobjects = ['a']\nheld_out = ['a']\n", "share ['a']"),
        ("[policy]\nhidden_sizes = [64, -1]\n", "policy.hidden_sizes"),
        ("[policy]\nactivation = 'gelu'\n", "policy.activation"),
        ("[evaluate]\nhard_mass_range = [0.2, 0.02]\n", "evaluate.hard_mass_range"),
        ("[evaluate]\nhard_mass_range = [0.2]\n", "evaluate.hard_mass_range must have 2 elements"),
        ("[evaluate]\neasy_mass = 0\n", "evaluate.easy_mass must be a positive finite number"),
        ("[train]\nmass = 'heavy'\n", "train.mass must be a number"),
        ("[train]\nmeshes = 'a.obj'\n", "train.meshes must be an array"),
        ("[train]\nmesh_scale = -1\n", "train.mesh_scale"),
        ("[evaluate]\nmesh_up = 'sideways'\n", "evaluate.mesh_up"),
        ("ppo = 3\n", "[ppo] must be a table"),
        ("[ppo\n", "not valid TOML"),
    ],
)
def test_bad_files_name_the_field_and_file(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert needle in str(e.value)
    assert str(path) in str(e.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="does not exist"):
        load_config("/nonexistent/run.toml")


def test_direct_validation_names_the_field():
    with pytest.raises(ConfigError, match="ppo.lr_min"):
        PPOConfig(lr_min=1e-2, lr_max=1e-3).validate()
    with pytest.raises(ConfigError, match="ppo.clip_eps"):
        PPOConfig(clip_eps=float("nan")).validate()


def test_shipped_run_configs_load():
    folder = Path(__file__).resolve().parents[1] / "configs"
    assert len([load_config(p) for p in sorted(folder.glob("*.toml"))]) >= 2
    cfg = load_config(folder / "graspm3-sample.toml")
    assert cfg.train.held_out_count >= 10 and cfg.train.split_seed >= 0  # the seeded ≥ 10 held-out split
    assert load_config(folder / "small-batch.toml").policy.init_sigma < RunConfig().policy.init_sigma
    # the challenge run is the sample's recipe in another profile (issue 14 §2): only where and how long it runs
    challenge = load_config(folder / "graspm3-challenge.toml")
    assert challenge.train.profile == "challenge" and challenge.policy == cfg.policy and challenge.ppo == cfg.ppo
    assert challenge.train.iterations >= cfg.train.iterations
    where = dict(
        profile=cfg.train.profile,
        out_dir=cfg.train.out_dir,
        num_threads=cfg.train.num_threads,
        iterations=cfg.train.iterations,
    )
    assert dataclasses.replace(challenge.train, **where) == cfg.train
