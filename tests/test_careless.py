"""What a careless user or a crafted file hands mimicd: each gets one clear error naming the file
and what is wrong in it, before anything is allocated, downloaded or scored."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import make_spec, recipe, write_dataset

from mimicd import run
from mimicd.checkpoint import CheckpointError
from mimicd.config import EvaluateConfig
from mimicd.data import DatasetError, read_info
from mimicd.navigation_evaluation import score
from mimicd.pretrained import DATASET, WEIGHTS
from mimicd.tables import table


@pytest.fixture(scope="module")
def folder(trained, tmp_path_factory) -> Path:
    """A pretrained folder of the tiny run."""
    out = tmp_path_factory.mktemp("careless") / "tiny"
    policy, _ = run.load_policy(trained.output_dir)
    return policy.save_pretrained(out)


def edited(folder: Path, tmp_path: Path, name: str, edit) -> Path:
    """A copy of ``folder`` whose JSON file ``name`` went through ``edit(dict)``."""
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    data = json.loads((copy / name).read_text())
    edit(data)
    (copy / name).write_text(json.dumps(data))
    return copy


def _set(path: str, value):
    def edit(d):
        *head, last = path.split(".")
        for k in head:
            d = d[k]
        d[last] = value

    return edit


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("agents.action.std", float("nan"), r"'agents\.action\.std' holds NaN"),
        ("agents.action.mean", float("inf"), r"'agents\.action\.mean' holds NaN or infinite"),
        ("agents.action.std", -1.0, r"'agents\.action\.std' holds a negative deviation"),
        ("agents.action.min", [[1.0]], r"'agents\.action\.min': shape \[1, 1\]"),
        ("agents.action.max", "abc", r"'agents\.action\.max': not a rectangular array"),
    ],
)
def test_bad_statistics_are_refused_at_load_naming_file_and_key(
    folder, tmp_path, key, value, message
):
    def edit(d):
        stats = d["stats"]
        old = np.asarray(stats[key])
        stats[key] = np.full_like(old, value).tolist() if isinstance(value, float) else value

    copy = edited(folder, tmp_path, DATASET, edit)
    with pytest.raises(CheckpointError, match=message) as e:
        run.load_policy(copy)
    assert str(copy / DATASET) in str(e.value)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["spec"].pop("agents"), "the dataset spec is malformed"),
        (_set("spec.agents", "agent_0"), "the dataset spec is malformed"),
        (lambda d: d["stats"].pop("agents.action.mean"), "do not fit its agents and features"),
    ],
    ids=["no agents", "agents a string", "a statistic missing"],
)
def test_a_malformed_dataset_json_is_one_error(folder, tmp_path, edit, message):
    copy = edited(folder, tmp_path, DATASET, edit)
    with pytest.raises(CheckpointError, match=message):
        run.load_policy(copy)


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("run.policy.diffusion.network.width", "abc", "width: expected an integer, got 'abc'"),
        ("run.policy.diffusion.horizon", [8], r"horizon: expected an integer, got \[8\]"),
        ("run.train.ema_decay", "0.9", "ema_decay: expected a number, got '0.9'"),
        ("run.policy.diffusion.network.width", 2**21, r"width must be in \[1, 16384\]"),
        ("run.train", "fast", "run.train: expected a mapping"),
    ],
)
def test_a_crafted_config_json_is_one_error_before_anything_is_built(
    folder, tmp_path, path, value, message
):
    copy = edited(folder, tmp_path, "config.json", _set(path, value))
    with pytest.raises(CheckpointError, match=message) as e:
        run.load_policy(copy)
    assert str(copy / "config.json") in str(e.value) and "\n" not in str(e.value)


def test_non_finite_weights_are_refused_naming_the_tensor(folder, tmp_path):
    from safetensors.torch import load_file, save_file

    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    weights = load_file(copy / WEIGHTS)
    name = next(k for k, v in weights.items() if v.is_floating_point() and v.numel() > 1)
    weights[name][0] = float("nan")
    save_file(weights, copy / WEIGHTS)
    with pytest.raises(CheckpointError, match=f"weight '{name}' holds NaN"):
        run.load_policy(copy)


def test_a_fifo_in_place_of_a_json_file_is_refused_not_read(folder, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    (copy / DATASET).unlink()
    os.mkfifo(copy / DATASET)  # reading it would block forever
    with pytest.raises(CheckpointError, match="is not a regular file"):
        run.load_policy(copy)
    ds = tmp_path / "ds"
    write_dataset(ds, make_spec(2), [10, 12])
    (ds / "meta/info.json").rename(ds / "info.json.bak")
    os.mkfifo(ds / "meta/info.json")
    with pytest.raises(DatasetError, match="is not a regular file"):
        read_info(ds)


@pytest.mark.parametrize(
    ("template", "message"),
    [
        ("data/{chunk_index.__class__.__mro__}.parquet", "only {chunk_index} and {file_index}"),
        ("data/{0}.parquet", "only {chunk_index} and {file_index}"),
        ("../../{chunk_index:03d}/file-{file_index:03d}.parquet", "leads outside"),
    ],
)
def test_the_data_path_template_names_only_its_fields_inside_the_folder(
    tmp_path, template, message
):
    from conftest import unseal

    ds = tmp_path / "ds"
    write_dataset(ds, make_spec(2), [10, 12])
    unseal(ds)
    info = json.loads((ds / "meta/info.json").read_text())
    info["data_path"] = template
    (ds / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=message):
        read_info(ds)


def _evaluate(*args):
    import draccus

    cfg = draccus.parse(EvaluateConfig, args=[str(a) for a in args])
    return recipe("recipes/evaluate.py")["main"](cfg)


def test_evaluate_refuses_an_env_the_policy_was_not_trained_in(folder, tmp_path):
    copy = edited(folder, tmp_path, DATASET, _set("spec.scene.env", "swap"))
    with pytest.raises(ValueError, match="trained in the swap scene; evaluate it with --env swap"):
        _evaluate("--checkpoint", copy, "--env", "lift")


def test_a_local_folder_naming_a_hub_dataset_never_reaches_the_network(
    folder, tmp_path, monkeypatch
):
    import huggingface_hub

    def no_network(*a, **k):
        raise AssertionError("a Hub request")

    monkeypatch.setattr(huggingface_hub, "snapshot_download", no_network)
    copy = edited(folder, tmp_path, "config.json", _set("run.dataset", "hf:someone/x"))
    with pytest.raises(ValueError, match="on the Hub; pass --env"):
        _evaluate("--checkpoint", copy)
    out = _evaluate(
        "--checkpoint", copy, "--env", "swap", "--rollout.n_episodes", 2,
        "--rollout.compile", "false", "--rollout.progress", "false", "--out", tmp_path / "ev",
    )  # fmt: skip
    assert (out / "metrics.json").exists()


def test_a_huge_episode_count_is_refused_with_an_estimate_before_allocating(folder, tmp_path):
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ValueError, match=r"would need about [\d.]+ GiB"):
        _evaluate(
            "--checkpoint", folder, "--env", "swap", "--rollout.n_episodes", 1_000_000_000,
            "--rollout.compile", "false", "--out", tmp_path / "ev",
        )  # fmt: skip
    grew = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before  # KiB
    assert grew < 512 * 1024


def test_an_episode_that_became_nan_is_a_failure_of_its_own_never_collision_free():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 20, 100)
    paths = np.stack([np.stack([x, np.full(100, 6.0)], -1), np.stack([x[::-1], -6 + 0 * x], -1)])
    trajs = np.repeat(paths[None], 10, axis=0) + rng.normal(0, 0.01, (10, 2, 100, 2))
    trajs[3, 0, 40:] = np.nan  # one episode's state became NaN
    r = score(trajs, "swap")
    assert r["collisions"]["non_finite"] == 1 and r["collisions"]["total"] == 1
    assert r["collisions"]["agent"] == 0 and r["left_scene"] == 1
    assert sum(r["modes"]) == pytest.approx(0.9)  # the NaN path is in no mode
    text = table({"m": [r | {"seed": 0}]}, "swap")
    assert "non-finite |" in text.splitlines()[2] and "| m | 1 | 0.0 | 0.0 | 1.0 | 1.0 |" in text
    clean = score(np.nan_to_num(trajs, nan=10.0), "swap")["collisions"]
    assert "non_finite" not in clean  # results of finite runs keep their old fields


def test_merge_refuses_other_scenes_and_a_source_named_twice(tmp_path):
    import dataclasses

    from mimicd.data import Scene
    from mimicd.data.merge import merge_datasets

    spec = make_spec(2)
    write_dataset(tmp_path / "a", spec, [10, 12])
    write_dataset(tmp_path / "b", dataclasses.replace(spec, scene=Scene("road")), [11])
    with pytest.raises(DatasetError, match="its scene differ"):
        merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "out")
    with pytest.raises(DatasetError, match="named twice"):
        merge_datasets([tmp_path / "a", tmp_path / "b" / ".." / "a"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_crafted_scene_json_is_one_error(tmp_path):
    from conftest import unseal

    ds = tmp_path / "ds"
    write_dataset(ds, make_spec(2), [10, 12])
    unseal(ds)
    (ds / "meta/scene.json").write_text(json.dumps({"env": "swap", "obstacles": [{"cx": "a"}]}))
    with pytest.raises(DatasetError, match=r"scene.json is malformed"):
        read_info(ds)


def test_the_shipped_model_evaluates_on_a_fresh_clone_without_flags(tmp_path, monkeypatch):
    """No official data: the EMD reference falls back to the shipped demos, said so."""
    from mimicd.navigation_evaluation import expert_set

    monkeypatch.setenv("MIMICD_REFERENCE", str(tmp_path / "nowhere"))
    ref, name = expert_set("auto", "swap", ["official:swap"])
    assert ref is not None and ref.shape[1:] == (2, 100, 2) and "datasets/swap_expert" in name
    ref, name = expert_set("auto", "lift_like", [])
    assert ref is None and name.startswith("none: EMD skipped")
    assert torch.get_num_threads() >= 1
