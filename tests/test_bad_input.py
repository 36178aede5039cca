"""Bad input reaches Python as a phirl_gym error with a message that names the culprit, never a panic.

Every case asserts the exception class (which also pins the builtin base: ShapeError / InvalidValueError /
ConfigError are ValueErrors, ModelFileError is an OSError) and a key word of the message. A pyo3
``PanicException`` derives from ``BaseException`` and so fails every ``pytest.raises`` here.
"""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from phirl_gym import (
    AnnotatedDemo,
    ConfigError,
    InvalidValueError,
    ModelFileError,
    PhirlError,
    RewardNet,
    ShapeError,
    Trainer,
    TrainerConfig,
    Transitions,
)
from phirl_gym._core import Trainer as CoreTrainer

DIM = 5
HIDDEN = (8, 4)


def obs(n: int = 6, dim: int = DIM, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, dim)).astype(np.float32)


def transitions_args(n: int = 6, dim: int = DIM) -> dict[str, np.ndarray]:
    return {
        "obs": obs(n, dim, 1),
        "next_obs": obs(n, dim, 2),
        "terminated": np.zeros(n, dtype=bool),
        "log_pi": np.full(n, -1.0, dtype=np.float32),
    }


def demo_args(length: int = 12, dim: int = DIM) -> dict[str, np.ndarray]:
    return {
        "states": obs(length + 1, dim, 3),
        "boundaries": np.array([0, 4, 8, length]),
        "progress": np.array([0.0, 30.0, 60.0, 95.0], dtype=np.float32),
    }


@pytest.fixture
def net() -> RewardNet:
    return RewardNet(DIM, HIDDEN, seed=0)


@pytest.fixture
def trainer() -> Trainer:
    return Trainer(DIM, TrainerConfig(hidden=HIDDEN))


def raises(cls: type[PhirlError], *words: str):
    """``pytest.raises(cls)`` whose message must contain every word (case-insensitive)."""
    pattern = "".join(f"(?=.*{re.escape(w)})" for w in words)
    return pytest.raises(cls, match=re.compile(pattern, re.IGNORECASE | re.DOTALL))


def test_error_hierarchy():
    for cls in (ShapeError, InvalidValueError, ConfigError):
        assert issubclass(cls, ValueError) and issubclass(cls, PhirlError)
    assert issubclass(ModelFileError, OSError) and issubclass(ModelFileError, PhirlError)
    assert not issubclass(ModelFileError, ValueError)


# ----------------------------------------------------------------------------------- Transitions


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("obs", np.zeros(DIM, dtype=np.float32)),  # 1-D
        ("obs", np.zeros((6, DIM, 1), dtype=np.float32)),  # 3-D
        ("next_obs", np.zeros((6,), dtype=np.float32)),
        ("next_obs", np.zeros((6, DIM + 1), dtype=np.float32)),  # width differs from obs
        ("next_obs", np.zeros((5, DIM), dtype=np.float32)),  # batch differs
        ("terminated", np.zeros(5, dtype=bool)),
        ("terminated", np.zeros((6, 2), dtype=bool)),
        ("log_pi", np.zeros(7, dtype=np.float32)),
        ("log_pi", np.zeros((6, 3), dtype=np.float32)),
    ],
)
def test_transitions_shapes(field, value):
    args = transitions_args()
    args[field] = value
    with raises(ShapeError, field):
        Transitions(**args)


@pytest.mark.parametrize("field", ["obs", "next_obs", "log_pi"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_transitions_non_finite(field, bad):
    args = transitions_args()
    args[field] = args[field].copy()
    args[field].flat[3] = bad
    with raises(InvalidValueError, field):
        Transitions(**args)


def test_transitions_bad_terminated_value():
    args = transitions_args()
    args["terminated"] = np.array([0, 1, 0.5, 0, 0, 0], dtype=np.float32)
    with raises(InvalidValueError, "terminated"):
        Transitions(**args)


def test_transitions_empty():
    with raises(InvalidValueError, "empty"):
        Transitions(**transitions_args(n=0))


def test_transitions_wrong_width_for_trainer(trainer):
    good = Transitions(**transitions_args())
    wide = Transitions(**transitions_args(dim=DIM + 2))
    with raises(ShapeError, "width", str(DIM)):
        trainer.discriminator_step(good, wide)
    with raises(ShapeError, "width", str(DIM)):
        trainer.discriminator_gradients(wide, good)
    with raises(ShapeError, "width"):
        trainer.train_round(wide, good)


# --------------------------------------------------------------------------------- net methods


@pytest.mark.parametrize("method", ["reward", "potential"])
def test_net_obs_shape(net, trainer, method):
    for owner in (net, trainer):
        with raises(ShapeError, "obs"):
            getattr(owner, method)(np.zeros(DIM, dtype=np.float32))
        with raises(ShapeError, "obs", str(DIM)):
            getattr(owner, method)(np.zeros((3, DIM + 1), dtype=np.float32))


def test_shaped_mismatches(net):
    o, n = obs(4), obs(4, seed=9)
    with raises(ShapeError, "next_obs"):
        net.shaped(o, n[:3], np.zeros(4))
    with raises(ShapeError, "next_obs"):
        net.shaped(o, obs(4, DIM + 1), np.zeros(4))
    with raises(ShapeError, "terminated"):
        net.shaped(o, n, np.zeros(5))
    with raises(InvalidValueError, "obs"):
        net.shaped(np.full((4, DIM), np.nan, dtype=np.float32), n, np.zeros(4))


@pytest.mark.parametrize(
    "variant", ["float64", "float16", "fortran", "row-slice", "column-slice", "reversed"]
)
def test_any_dtype_and_layout_is_accepted(net, variant):
    rng = np.random.default_rng(4)
    base = rng.normal(size=(20, 3 * DIM)).astype(np.float32)
    if variant == "float16":
        base = base.astype(np.float16).astype(np.float32)  # exactly representable in both
    contiguous = np.ascontiguousarray(base[::2, DIM : 2 * DIM])
    # (an odd view of some data, the same data as a contiguous float32 array)
    view, same = {
        "float64": lambda: (contiguous.astype(np.float64), contiguous),
        "float16": lambda: (contiguous.astype(np.float16), contiguous),
        "fortran": lambda: (np.asfortranarray(contiguous), contiguous),
        "row-slice": lambda: (np.repeat(contiguous, 2, axis=0)[::2], contiguous),
        "column-slice": lambda: (base[::2, DIM : 2 * DIM], contiguous),
        "reversed": lambda: (contiguous[::-1, ::-1], np.ascontiguousarray(contiguous[::-1, ::-1])),
    }[variant]()
    assert variant in ("float64", "float16") or not view.flags.c_contiguous
    np.testing.assert_array_equal(net.reward(view), net.reward(same))
    np.testing.assert_array_equal(net.potential(view), net.potential(same))
    flags = np.arange(10) % 2 == 0
    np.testing.assert_array_equal(
        net.shaped(view, view[::-1], flags[::-1]),
        net.shaped(same, np.ascontiguousarray(same[::-1]), np.ascontiguousarray(flags[::-1])),
    )


def test_terminated_as_bool_float_or_int(net):
    o, n = obs(6), obs(6, seed=7)
    flags = np.array([True, False, True, False, False, True])
    out = net.shaped(o, n, flags)
    np.testing.assert_array_equal(net.shaped(o, n, flags.astype(np.float64)), out)
    np.testing.assert_array_equal(net.shaped(o, n, flags.astype(np.int32)), out)
    np.testing.assert_array_equal(net.shaped(o, n, flags.tolist()), out)


def test_transitions_layouts_give_the_same_gradients(trainer):
    args = transitions_args(n=9)
    policy = Transitions(**transitions_args(n=7))
    metrics, grads = trainer.discriminator_gradients(Transitions(**args), policy)
    wide = np.concatenate([args["obs"], args["obs"]], axis=1)
    odd = {
        "obs": wide[:, DIM:],  # non-contiguous slice
        "next_obs": np.asfortranarray(args["next_obs"].astype(np.float64)),
        "terminated": args["terminated"].astype(np.float32),
        "log_pi": np.repeat(args["log_pi"].astype(np.float64), 2)[::2],
    }
    metrics2, grads2 = trainer.discriminator_gradients(Transitions(**odd), policy)
    assert metrics2 == metrics
    for name, grad in grads.items():
        np.testing.assert_array_equal(grads2[name], grad, err_msg=name)


def test_non_numeric_input_is_not_a_panic(net):
    for bad in (["a", "b"], [[object()] * DIM], None):
        with pytest.raises((TypeError, PhirlError)):
            net.reward(bad)


# -------------------------------------------------------------------------------- AnnotatedDemo


@pytest.mark.parametrize(
    ("field", "value", "cls", "word"),
    [
        ("states", np.zeros(13, dtype=np.float32), ShapeError, "states"),
        ("states", np.zeros((13, DIM, 2), dtype=np.float32), ShapeError, "states"),
        ("boundaries", np.array([0, 4, 8]), ShapeError, "progress"),  # 3 boundaries, 4 progress values
        ("progress", np.array([0.0, 30.0, 95.0]), ShapeError, "progress"),
        ("boundaries", np.array([[0, 4, 8, 12]]), ShapeError, "boundaries"),
        ("boundaries", np.array([0, 4, 8, 13]), InvalidValueError, "boundaries"),  # b_K > T = 12
        ("boundaries", np.array([-1, 4, 8, 12]), InvalidValueError, "boundaries"),
        ("boundaries", np.array([0, 4, 4, 12]), InvalidValueError, "boundaries"),  # not strictly increasing
        ("boundaries", np.array([0, 8, 4, 12]), InvalidValueError, "boundaries"),
        ("boundaries", np.array([0.0, 4.5, 8.0, 12.0]), InvalidValueError, "boundaries"),  # not integers
        ("progress", np.array([0.0, 30.0, 60.0, 100.5]), InvalidValueError, "progress"),
        ("progress", np.array([-0.1, 30.0, 60.0, 95.0]), InvalidValueError, "progress"),
        ("progress", np.array([0.0, np.nan, 60.0, 95.0]), InvalidValueError, "progress"),
        ("progress", np.array([0.0, 30.0, np.inf, 95.0]), InvalidValueError, "progress"),
    ],
)
def test_demo_validation(field, value, cls, word):
    args = demo_args()
    args[field] = value
    with raises(cls, word):
        AnnotatedDemo(**args)


def test_demo_needs_one_segment():
    args = demo_args()
    args["boundaries"], args["progress"] = np.array([0]), np.array([50.0])
    with pytest.raises((ShapeError, InvalidValueError), match="boundaries"):
        AnnotatedDemo(**args)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_demo_non_finite_states(bad):
    args = demo_args()
    args["states"][5, 2] = bad
    with raises(InvalidValueError, "states"):
        AnnotatedDemo(**args)


def test_demo_accepts_inset_boundaries_and_layouts():
    args = demo_args()
    inset = AnnotatedDemo(args["states"], np.array([2, 5, 9, 11], dtype=np.int32), args["progress"])
    assert inset.n_segments == 3 and inset.n_states == 13
    assert inset.final_progress == pytest.approx(95.0)
    AnnotatedDemo(np.asfortranarray(args["states"].astype(np.float64)), [0, 4, 8, 12], [0, 30, 60, 95])


def test_demo_width_vs_trainer(trainer):
    with raises(ShapeError, "width", str(DIM)):
        trainer.add_annotated_demos([AnnotatedDemo(**demo_args(dim=DIM + 1))])
    assert trainer.n_annotated == 0  # nothing half-added


def test_shaping_without_demos(trainer):
    with raises(InvalidValueError, "annotated"):
        trainer.shaping_step()
    with raises(InvalidValueError, "annotated"):
        trainer.shaping_gradients([0])
    batch = Transitions(**transitions_args())
    with raises(InvalidValueError, "annotated"):
        trainer.train_round(batch, batch)  # shaping weights are non-zero by default


def test_airl_round_needs_no_demos():
    trainer = Trainer(DIM, TrainerConfig.airl(hidden=HIDDEN))
    batch = Transitions(**transitions_args())
    out = trainer.train_round(batch, batch)
    assert out["n_shape_steps"] == 0


def test_demo_indices_out_of_range(trainer):
    trainer.add_annotated_demos([AnnotatedDemo(**demo_args()), AnnotatedDemo(**demo_args())])
    with raises(InvalidValueError, "index", "2"):
        trainer.shaping_gradients([0, 2])
    with raises(InvalidValueError, "index", "7"):
        trainer.shaping_step(demo_indices=[7])
    # A negative index is out of range too (not a Python-side wrap-around, not an OverflowError).
    with pytest.raises(PhirlError, match=r"index|negative|-1"):
        trainer.shaping_step(demo_indices=[-1])
    with pytest.raises(InvalidValueError, match=r"demo|empty|index"):
        trainer.shaping_gradients([])


# ---------------------------------------------------------------------------------------- files


def saved(net: RewardNet, tmp_path, name: str = "net.safetensors"):
    path = tmp_path / name
    net.save(path)
    return path


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "model.safetensors"
    for load in (RewardNet.load, Trainer.load):
        with pytest.raises(ModelFileError) as info:
            load(path)
        assert isinstance(info.value, OSError)
        message = str(info.value)
        assert str(path) in message
        assert re.search(r"no such file|not found|does not exist", message, re.IGNORECASE), message


def test_truncated_file(net, tmp_path):
    path = saved(net, tmp_path)
    data = path.read_bytes()
    for cut in (len(data) - 7, len(data) // 2, 20, 0):
        path.write_bytes(data[:cut])
        with raises(ModelFileError, str(path)):
            RewardNet.load(path)


def test_random_bytes(tmp_path):
    path = tmp_path / "junk.safetensors"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with raises(ModelFileError, str(path)):
        RewardNet.load(path)
    with pytest.raises(ModelFileError):
        RewardNet.from_bytes(b"not a model at all")


def rewrite(path, tensors=None, metadata=None, drop=(), out_name="edited.safetensors"):
    """Re-save a model file with edited tensors / metadata (via the safetensors package)."""
    from safetensors import safe_open
    from safetensors.numpy import load_file, save_file

    with safe_open(str(path), framework="numpy") as f:
        meta = dict(f.metadata())
    content = load_file(str(path))
    content.update(tensors or {})
    for name in drop:
        content.pop(name)
    meta.update(metadata or {})
    out = path.parent / out_name
    save_file(content, str(out), metadata=meta)
    return out


@pytest.mark.parametrize("name", ["reward.2.bias", "potential.0.weight", "obs_var"])
def test_missing_tensor(net, tmp_path, name):
    edited = rewrite(saved(net, tmp_path), drop=[name])
    with raises(ModelFileError, name, str(edited)):
        RewardNet.load(edited)


@pytest.mark.parametrize(
    ("name", "shape"),
    [
        ("reward.0.weight", (DIM, 8)),
        ("potential.2.bias", (5,)),
        ("obs_mean", (DIM + 1,)),
        ("reward.4.weight", (4,)),
    ],
)
def test_wrongly_shaped_tensor(net, tmp_path, name, shape):
    edited = rewrite(saved(net, tmp_path), tensors={name: np.zeros(shape, dtype=np.float32)})
    with raises(ModelFileError, name, "shape"):
        RewardNet.load(edited)


def test_wrong_dtype_tensor(net, tmp_path):
    edited = rewrite(saved(net, tmp_path), tensors={"obs_var": np.ones(DIM, dtype=np.float64)})
    with raises(ModelFileError, "obs_var"):
        RewardNet.load(edited)


def test_non_finite_tensor(net, tmp_path):
    weight = net.state_dict()["reward.0.weight"].copy()
    weight[0, 0] = np.nan
    edited = rewrite(saved(net, tmp_path), tensors={"reward.0.weight": weight})
    with raises(ModelFileError, "reward.0.weight"):
        RewardNet.load(edited)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("format_version", "999"),
        ("format_version", "one"),
        ("format", "something.else"),
        ("hidden", "[8, oops"),
    ],
)
def test_bad_metadata(net, tmp_path, key, value):
    edited = rewrite(saved(net, tmp_path), metadata={key: value})
    with raises(ModelFileError, key):
        RewardNet.load(edited)


def test_metadata_disagreeing_with_tensors(net, tmp_path):
    edited = rewrite(saved(net, tmp_path), metadata={"hidden": json.dumps([8, 5])})
    with raises(ModelFileError, "shape"):
        RewardNet.load(edited)


def test_trainer_load_refuses_a_net_file(net, tmp_path):
    with raises(ModelFileError, "format"):
        Trainer.load(saved(net, tmp_path))


def test_trainer_file_missing_moments(tmp_path):
    trainer = Trainer(DIM, TrainerConfig(hidden=HIDDEN))
    path = tmp_path / "trainer.safetensors"
    trainer.save(path)
    edited = rewrite(path, drop=["shape_adam.v.reward.0.weight"])
    with raises(ModelFileError, "shape_adam.v.reward.0.weight"):
        Trainer.load(edited)
    # The net part is still usable as a reward model.
    assert RewardNet.load(edited).obs_dim == DIM


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda c: c.pop("rank_margin"), ("missing field", "rank_margin")),
        (lambda c: c.update(n_shape="two"), ("n_shape",)),
        (lambda c: c.update(backend="rust"), ("unknown field", "backend")),
    ],
)
def test_trainer_file_with_a_bad_config(tmp_path, edit, words):
    path = tmp_path / "trainer.safetensors"
    Trainer(DIM, TrainerConfig(hidden=HIDDEN)).save(path)
    from safetensors import safe_open

    with safe_open(str(path), framework="numpy") as f:
        stored = json.loads(f.metadata()["trainer_config"])
    edit(stored)
    edited = rewrite(path, metadata={"trainer_config": json.dumps(stored)})
    with raises(ModelFileError, str(edited), "trainer config", *words):
        Trainer.load(edited)


def test_save_to_missing_folder(net, tmp_path):
    path = tmp_path / "no" / "such" / "dir" / "net.safetensors"
    with pytest.raises(OSError, match=re.escape(str(path))):
        net.save(path)


# --------------------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("overrides", "word"),
    [
        ({"hidden": ()}, "hidden"),
        ({"hidden": (8, 0)}, "hidden"),
        ({"disc_lr": -1e-3}, "disc_lr"),
        ({"shape_lr": -1.0}, "shape_lr"),
        ({"disc_lr": float("nan")}, "disc_lr"),
        ({"gamma": 1.5}, "gamma"),
        ({"adam_betas": (1.0, 0.999)}, "adam_betas"),
        ({"adam_eps": -1e-8}, "adam_eps"),
        ({"weight_decay": -0.1}, "weight_decay"),
        ({"potential_decay": float("nan")}, "potential_decay"),
        ({"potential_scale": 0.0}, "potential_scale"),
        ({"level_weight": -0.1}, "level_weight"),
        ({"level_weight": float("nan")}, "level_weight"),
        ({"label_smoothing": 1.5}, "label_smoothing"),
        ({"grad_penalty": -1.0}, "grad_penalty"),
        ({"grad_penalty": float("inf")}, "grad_penalty"),
        ({"w_rr": -1.0}, "w_rr"),
        ({"progress_scale": -1.0}, "progress_scale"),
        ({"success_threshold": 150.0}, "success_threshold"),
        ({"demos_per_step": 0}, "demos_per_step"),
    ],
)
def test_bad_trainer_config(overrides, word):
    with raises(ConfigError, word):
        Trainer(DIM, TrainerConfig(**overrides))


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"obs_dim": 0}, "obs_dim"),
        ({"obs_dim": -3}, "obs_dim"),  # not an OverflowError from the int conversion
        ({"obs_dim": DIM, "hidden": (8, -4)}, "hidden"),
        ({"obs_dim": DIM, "hidden": ()}, "hidden"),
        ({"obs_dim": DIM, "level_weight": -1.0}, "level_weight"),
        ({"obs_dim": DIM, "hidden": (4, 0)}, "hidden"),
        ({"obs_dim": DIM, "gamma": -0.1}, "gamma"),
    ],
)
def test_bad_net_config(kwargs, word):
    with raises(ConfigError, word):
        RewardNet(**kwargs)


def test_trainer_obs_dim_zero():
    with raises(ConfigError, "obs_dim"):
        Trainer(0, TrainerConfig(hidden=HIDDEN))


def test_unknown_config_field():
    with raises(ConfigError, "bogus"):
        TrainerConfig.from_dict({"bogus": 1})


@pytest.mark.parametrize(
    ("overrides", "word"),
    [
        ({"disc_lr": "fast"}, "disc_lr"),
        ({"n_disc": 1.5}, "n_disc"),
        ({"seed": -1}, "seed"),
        ({"normalize_obs": "yes"}, "normalize_obs"),
        ({"hidden": (8, "x")}, "hidden[1]"),
        ({"adam_betas": (0.9,)}, "adam_betas"),
        ({"gamma": object()}, "gamma"),
        ({"w_r": float("inf")}, "w_r"),
    ],
)
def test_mistyped_trainer_config_field_is_named(overrides, word):
    # The Rust core reads the config with serde; its type errors name the field.
    with raises(ConfigError, word):
        Trainer(DIM, TrainerConfig(**{"hidden": HIDDEN, **overrides}))


def test_mistyped_config_from_json_is_named():
    data = json.loads(json.dumps(TrainerConfig(hidden=HIDDEN).to_dict()))
    with raises(ConfigError, "n_shape"):
        Trainer(DIM, TrainerConfig.from_dict({**data, "n_shape": "2"}))
    with raises(ConfigError, "hidden"):
        Trainer(DIM, TrainerConfig.from_dict({**data, "hidden": 8}))


def test_core_refuses_a_field_it_does_not_know():
    # A core field added in Python but not to the Rust struct is refused by name.
    extended = dataclasses.make_dataclass("Extended", [("surprise", int, 1)], bases=(TrainerConfig,))
    with raises(ConfigError, "unknown field", "surprise"):
        Trainer(DIM, extended(hidden=HIDDEN))


@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        ({"backend": "jax"}, ("backend", "'rust' or 'torch'", "jax")),
        ({"backend": None}, ("backend",)),
        ({"device": ""}, ("device",)),
        ({"device": "cuda"}, ("device", "torch")),
    ],
)
def test_bad_python_only_config_field(overrides, words):
    with raises(ConfigError, *words):
        TrainerConfig(**overrides)
    with raises(ConfigError, *words):
        TrainerConfig.from_dict(overrides)


def test_python_only_fields_stay_out_of_the_core_and_come_back_as_given(tmp_path):
    config = TrainerConfig(hidden=HIDDEN, backend="torch", device="cuda:1")
    assert set(json.loads(config.core_json())) == set(TrainerConfig.core_fields())
    assert {"backend", "device"}.isdisjoint(TrainerConfig.core_fields())
    trainer = CoreTrainer(DIM, config)  # the Rust class itself (the dispatcher would need a GPU here)
    assert trainer.config == config
    trainer.save(tmp_path / "t.safetensors")  # files keep the Python-only fields beside the core ones
    assert CoreTrainer.load(tmp_path / "t.safetensors").config == config


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", None])
def test_a_bad_run_directory_is_a_one_line_config_error(tmp_path, text):
    """evaluate, alignment and resume read a run's config.json the same way: a bad one is named."""
    from phirl_gym.alignment import run_alignment
    from phirl_gym.evaluate import evaluate_run
    from phirl_gym.settings import RunConfig
    from phirl_gym.train import train

    if text is not None:
        (tmp_path / "config.json").write_text(text)
    word = "config.json"
    calls = [
        lambda: evaluate_run(tmp_path),
        lambda: run_alignment(tmp_path, tmp_path / "d.hdf5", tmp_path / "a.json"),
        lambda: train(RunConfig.of(dataset="d.hdf5", method="airl"), tmp_path, resume=True),
    ]
    for call in calls:
        with pytest.raises(ConfigError, match=re.escape(word)) as err:
            call()
        assert "\n" not in str(err.value)


def test_a_runs_unknown_reward_kind_is_named_by_alignment(tmp_path):
    from phirl_gym.alignment import run_alignment

    (tmp_path / "config.json").write_text('{"reward": "best"}')
    with pytest.raises(ConfigError, match=r"config\.json: reward must be one of"):
        run_alignment(tmp_path, tmp_path / "d.hdf5", tmp_path / "a.json")
