"""Pretrained-policy folders: export, load, fine-tune and evaluate from them, and refuse damage."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from conftest import recipe

from mimicd import run
from mimicd.checkpoint import CheckpointError
from mimicd.config import EvaluateConfig, ExportConfig, RolloutConfig
from mimicd.policy import MultiAgentPolicy
from mimicd.pretrained import FILES, WEIGHTS


@pytest.fixture(scope="module")
def exported(trained, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("models") / "tiny"
    recipe("recipes/export.py")["main"](ExportConfig(run=trained.output_dir, out=str(out)))
    return out


def test_a_folder_holds_json_safetensors_and_a_card_and_loads_as_the_runs_ema(trained, exported):
    assert sorted(p.name for p in exported.iterdir()) == sorted(FILES)
    card = (exported / "README.md").read_text()
    assert f"`{trained.dataset}`" in card and "4 optimizer steps" in card
    assert f"--checkpoint {exported}" in card
    from_run, cfg = run.load_policy(trained.output_dir)  # the EMA weights
    from_folder, cfg2 = run.load_policy(exported)
    assert cfg2 == cfg
    want = from_run.state_dict()
    assert all(torch.equal(v, want[k]) for k, v in from_folder.state_dict().items())
    same = MultiAgentPolicy.from_pretrained(exported)
    assert all(torch.equal(v, want[k]) for k, v in same.state_dict().items())
    with pytest.raises(FileExistsError, match="overwrite"):
        recipe("recipes/export.py")["main"](ExportConfig(run=trained.output_dir, out=str(exported)))


def test_init_from_a_folder_starts_from_its_weights_with_a_fresh_optimizer(
    trained, exported, tmp_path
):
    cfg = dataclasses.replace(
        trained, output_dir=str(tmp_path / "ft"), init_from=str(exported), resume=False
    )
    cfg.train = dataclasses.replace(cfg.train, steps=2)
    data = run.make_dataset(cfg)
    policy = run.make_policy(cfg.policy, data.spec, data.stats, data.frames, seed=5)
    trainer = run.make_trainer(cfg, policy, data, run.prepare_output(cfg), echo=lambda _: None)
    want = run.load_policy(exported)[0].state_dict()
    for module in (trainer.policy, trainer.ema.module):
        assert all(torch.equal(v, want[k]) for k, v in module.state_dict().items())
    assert trainer.step == 0 and not trainer.optimizer.state
    trainer.train()


def test_evaluate_accepts_a_folder(exported, tmp_path):
    cfg = EvaluateConfig(
        checkpoint=str(exported),
        env="swap",  # the tiny dataset's scene is a toy one
        seeds="0",
        reference="none",
        out=str(tmp_path / "eval"),
        rollout=RolloutConfig(n_episodes=2, compile="false", progress=False),
    )
    recipe("recipes/evaluate.py")["main"](cfg)
    record = json.loads((tmp_path / "eval/metrics.json").read_text())
    assert record["env"] == "swap" and [r["seed"] for r in record["results"]["mimicd"]] == [0]


def test_a_damaged_folder_is_refused_by_name(exported, tmp_path):
    import shutil

    folder = shutil.copytree(exported, tmp_path / "bad")
    data = (folder / WEIGHTS).read_bytes()
    (folder / WEIGHTS).write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=f"{folder / WEIGHTS} is truncated or corrupt"):
        run.load_policy(folder)
    shutil.copy(exported / WEIGHTS, folder / WEIGHTS)
    (folder / "dataset.json").write_text("{not json")
    with pytest.raises(CheckpointError, match=r"dataset\.json is corrupt"):
        run.load_policy(folder)


def test_a_folder_never_reads_anything_but_its_own_files(exported, tmp_path):
    import pickle
    import shutil

    from test_hostile import Payload

    folder = shutil.copytree(exported, tmp_path / "evil")
    marker = tmp_path / "payload_ran"
    (folder / "pytorch_model.bin").write_bytes(pickle.dumps(Payload(marker)))
    (folder / "optimizer.pt").write_bytes(pickle.dumps(Payload(marker)))
    run.load_policy(folder)
    MultiAgentPolicy.from_pretrained(folder)
    assert not marker.exists()


def test_weights_of_another_dtype_are_refused(exported, tmp_path):
    import shutil

    from safetensors.torch import load_file, save_file

    folder = shutil.copytree(exported, tmp_path / "retyped")
    state = load_file(folder / WEIGHTS)
    key = next(k for k, v in state.items() if v.is_floating_point() and v.dim() == 2)
    state[key] = state[key].view(torch.int32)  # the same bytes, read as integers
    save_file(state, folder / WEIGHTS)
    with pytest.raises(CheckpointError, match=f"do not fit this policy.*{key}"):
        run.load_policy(folder)


def test_an_unknown_repo_id_offline_is_one_clear_error():
    with pytest.raises(CheckpointError, match="neither a local folder nor a policy"):
        MultiAgentPolicy.from_pretrained("nobody/no-such-mimicd-policy")
