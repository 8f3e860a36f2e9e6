"""Pretrained-policy folders: export, load, fine-tune and evaluate from them, and refuse damage."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
import torch
from conftest import make_spec, recipe, write_dataset

from mimicd import run
from mimicd.checkpoint import CheckpointError
from mimicd.config import (
    AgentObservationConfig,
    BCConfig,
    EnvRolloutConfig,
    EvaluateConfig,
    ExportConfig,
    GAILConfig,
    MultiAgentPolicyConfig,
    TrainConfig,
    TrainRunConfig,
)
from mimicd.hub import HubError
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


def test_an_unevaluated_card_gives_the_evaluation_command_of_its_scene(exported):
    from mimicd.cards import model_card

    config = json.loads((exported / "config.json").read_text())
    planar = model_card(config, exported, env="swap")
    assert "--seeds 0,10,20,30,40,50,60,70,80,90 --card true" in planar
    assert "--reference" in planar and "--env lift" not in planar
    lift = model_card(config, exported, env="lift")
    assert "--env lift --seeds 0,1,2 --lift.placements 20" in lift
    assert "--reference" not in lift and "0,10,20" not in lift


def test_export_can_name_where_the_runs_demos_now_are_and_refuses_other_demos(trained, tmp_path):
    export = recipe("recipes/export.py")["main"]
    moved = tmp_path / "datasets" / "shipped"
    shutil.copytree(trained.dataset, moved)
    out = export(ExportConfig(run=trained.output_dir, out=str(tmp_path / "m"), dataset=str(moved)))
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["dataset"] == str(moved)
    assert config["history"][-1]["dataset"] == str(moved)  # the run's own entry follows it
    assert f"`{moved}`" in (out / "README.md").read_text()
    plain, _ = run.load_policy(trained.output_dir)
    want = plain.state_dict()
    assert all(torch.equal(v, want[k]) for k, v in run.load_policy(out)[0].state_dict().items())
    other = tmp_path / "other"  # the same agents and features, other frames
    write_dataset(other, make_spec(2), [20, 25], seed=1)
    with pytest.raises(ValueError, match="normaliser statistics are not those"):
        export(ExportConfig(run=trained.output_dir, out=str(tmp_path / "m2"), dataset=str(other)))
    three = tmp_path / "three"
    write_dataset(three, make_spec(3), [20, 25])
    with pytest.raises(ValueError, match="dataset spec"):
        export(ExportConfig(run=trained.output_dir, out=str(tmp_path / "m3"), dataset=str(three)))
    with pytest.raises(ValueError, match="not a readable dataset"):
        export(
            ExportConfig(run=trained.output_dir, out=str(tmp_path / "m4"), dataset=str(tmp_path))
        )
    assert not any((tmp_path / m).exists() for m in ("m2", "m3", "m4"))


def test_export_checks_a_fine_tunes_moved_demos_against_its_own_not_its_inits(
    trained, exported, tmp_path
):
    from mimicd.export import moved_dataset

    export = recipe("recipes/export.py")["main"]
    demos = tmp_path / "outputs" / "other"  # the same agents and features, other frames
    write_dataset(demos, make_spec(2), [20, 25], seed=1)
    cfg, _ = _train(trained, tmp_path / "tune", init_from=str(exported), dataset=str(demos))
    moved = shutil.copytree(demos, tmp_path / "datasets" / "other")
    out = export(ExportConfig(run=cfg.output_dir, out=str(tmp_path / "m"), dataset=str(moved)))
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["dataset"] == str(moved)
    assert [h["dataset"] for h in config["history"]] == [trained.dataset, str(moved)]
    assert f"on `{moved}`" in (out / "README.md").read_text()
    dataset = json.loads((out / "dataset.json").read_text())  # normalisers: the init's
    assert dataset["stats"] == json.loads((exported / "dataset.json").read_text())["stats"]
    assert dataset["demo_stats"] != dataset["stats"]
    with pytest.raises(ValueError, match="normaliser statistics are not those"):  # the init's demos
        export(ExportConfig(run=cfg.output_dir, out=str(tmp_path / "m2"), dataset=trained.dataset))
    # a fine-tune that predates demo_stats: refused, with the way out named
    policy, _ = run.load_policy(cfg.output_dir)
    del policy.origin.dataset["demo_stats"]
    with pytest.raises(ValueError, match=r"records no statistics of its own demos.*leave out"):
        moved_dataset(policy.origin, moved)
    assert not (tmp_path / "m2").exists()


def test_init_from_a_folder_starts_from_its_weights_with_a_fresh_optimizer(
    trained, exported, tmp_path
):
    cfg = dataclasses.replace(
        trained, output_dir=str(tmp_path / "ft"), init_from=str(exported), resume=False
    )
    cfg.train = dataclasses.replace(cfg.train, steps=2)
    trainer = run.build_trainer(cfg, echo=lambda _: None)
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
        rollout=EnvRolloutConfig(n_episodes=2, compile="false", progress=False),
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
    with pytest.raises(HubError, match=r"not a local folder.*not in the Hugging Face cache"):
        MultiAgentPolicy.from_pretrained("nobody/no-such-mimicd-policy")


def _train(
    trained,
    out: Path,
    method="diffusion",
    other_states=True,
    init_from=None,
    resume=False,
    dataset=None,
    **train,
):
    """A 2-step run of ``method`` on the tiny dataset of ``trained`` (or on ``dataset``; or
    ``resume`` the one in ``out`` to ``train["steps"]``); returns (cfg, trainer)."""
    policy = MultiAgentPolicyConfig(
        method=method,
        observation=AgentObservationConfig(other_states=other_states),
        diffusion=trained.policy.diffusion,
        bc=BCConfig(hidden=(16, 16)),
        magail=GAILConfig(generator_hidden=(16,), discriminator_hidden=(16,)),
    )
    batching = "paired" if method in ("centralized", "latentom") else "independent"
    settings = dict(steps=2, batch_size=4, checkpoint_every=2, log_every=1, progress=False)
    cfg = TrainRunConfig(
        dataset=dataset or trained.dataset,
        output_dir=str(out),
        policy=policy,
        train=TrainConfig(**(settings | train), batching=batching, compile="false"),
        init_from=init_from,
        resume=resume,
    )
    trainer = run.train(cfg, echo=lambda _: None)
    return cfg, trainer


def _chunk(policy, obs):
    policy.reset(seed=3)
    with torch.no_grad():
        return policy.predict_action_chunk(obs)["agents", "action"]


@pytest.mark.parametrize(
    "method,other_states",
    [
        ("diffusion", True),
        ("diffusion", False),
        ("centralized", True),
        ("madiff", True),
        ("latentom", True),
        ("bc", True),
        ("magail", True),
    ],
)
def test_from_pretrained_of_save_pretrained_plans_bit_identically(
    trained, tmp_path, method, other_states
):
    from mimicd.data import load

    cfg, trainer = _train(trained, tmp_path / "run", method, other_states)
    policy, _ = run.load_policy(cfg.output_dir)
    folder = policy.save_pretrained(tmp_path / "folder")
    again = MultiAgentPolicy.from_pretrained(folder)
    obs = load(trained.dataset)[:5]
    assert torch.equal(_chunk(policy, obs), _chunk(again, obs))
    want = policy.state_dict()
    assert all(torch.equal(v, want[k]) for k, v in again.state_dict().items())
    config = json.loads((folder / "config.json").read_text())
    assert config["trained_steps"] == 2 and [h["steps"] for h in config["history"]] == [2]
    # the card says what runs where: only the centralized reference plans from the joint state
    card = (folder / "README.md").read_text()
    assert ("(decentralized)" in card) is (method != "centralized")
    assert ("conditioned on their joint state" in card) is (method == "centralized")
    # the trainer's own averaged weights save the same folder as the run's export
    live = trainer.ema.module.save_pretrained(tmp_path / "live")
    assert torch.equal(_chunk(MultiAgentPolicy.from_pretrained(live), obs), _chunk(again, obs))
    with pytest.raises(ValueError, match="built, not loaded or trained"):
        run.make_policy(cfg.policy, *_spec_stats(folder)).save_pretrained(tmp_path / "x")


def _spec_stats(folder: Path):
    from mimicd.checkpoint import stats_from_json
    from mimicd.data.schema import DatasetSpec

    dataset = json.loads((folder / "dataset.json").read_text())
    return DatasetSpec.from_json(dataset["spec"]), stats_from_json(dataset["stats"]), None, False


def test_a_continued_folder_counts_every_run_in_its_card(trained, exported, tmp_path):
    cfg, _ = _train(trained, tmp_path / "more", init_from=str(exported))
    folder = recipe("recipes/export.py")["main"](
        ExportConfig(run=cfg.output_dir, out=str(exported.parent / "continued"))
    )
    config = json.loads((folder / "config.json").read_text())
    assert config["trained_steps"] == 4 + 2
    assert [h["steps"] for h in config["history"]] == [4, 2]
    assert config["history"][1]["init_from"] == str(exported)
    # each run records its own demos and precision, and the card lists them run by run
    amp = config["run"]["train"]["amp"]  # "auto" resolved on this machine: bf16 or none
    assert amp in ("bf16", "none")
    assert [(h["dataset"], h["amp"]) for h in config["history"]] == [(trained.dataset, amp)] * 2
    card = (folder / "README.md").read_text()
    assert "6 optimizer steps" in card and "Trained in runs" in card
    precision = {"bf16": "bf16 autocast", "none": "fp32"}[amp]  # as a reader says it
    assert f"from `{exported}` on `{trained.dataset}`, precision {precision}" in card
    assert f"precision {precision} (the last run's)" in card and "each run's below" not in card


def test_a_run_exported_over_the_folder_it_started_from_and_again_counts_itself_once(
    trained, exported, tmp_path, caplog
):
    import shutil

    from mimicd.pretrained import LINEAGE

    folder = shutil.copytree(exported, tmp_path / "model")  # 4 steps
    export = recipe("recipes/export.py")["main"]
    cfg, _ = _train(trained, tmp_path / "more", init_from=str(folder))
    lineage = json.loads((tmp_path / "more" / LINEAGE).read_text())
    assert [h["steps"] for h in lineage["history"]] == [4]
    export(ExportConfig(run=cfg.output_dir, out=str(folder), overwrite=True))  # 4 + 2
    _train(trained, tmp_path / "more", init_from=str(folder), resume=True, steps=4)
    export(ExportConfig(run=cfg.output_dir, out=str(folder), overwrite=True))
    config = json.loads((folder / "config.json").read_text())
    assert [h["steps"] for h in config["history"]] == [4, 4] and config["trained_steps"] == 8
    assert "8 optimizer steps" in (folder / "README.md").read_text()
    # a run folder without its lineage file: the folder's last run, this one, is counted once
    (tmp_path / "more" / LINEAGE).unlink()
    with caplog.at_level("WARNING", logger="mimicd.pretrained"):
        export(ExportConfig(run=cfg.output_dir, out=str(folder), overwrite=True))
    assert "last exported from this run" in caplog.text
    config = json.loads((folder / "config.json").read_text())
    assert [h["steps"] for h in config["history"]] == [4, 4]


def carded(exported: Path, folder: Path) -> tuple[Path, EvaluateConfig]:
    """A copy of ``exported`` at ``folder``, evaluated (2 seeds x 2 episodes) into its card."""
    folder = shutil.copytree(exported, folder)
    cfg = EvaluateConfig(
        checkpoint=str(folder),
        env="swap",
        seeds="0,1",
        reference="none",
        card=True,
        out=str(folder.parent / "eval"),
        rollout=EnvRolloutConfig(n_episodes=2, compile="false", progress=False),
    )
    recipe("recipes/evaluate.py")["main"](cfg)
    return folder, cfg


def test_an_evaluation_written_into_the_card_is_reproduced_and_a_changed_one_is_caught(
    exported, tmp_path
):
    from huggingface_hub import ModelCard

    from mimicd.card_check import NoCardEvaluation, check_card
    from mimicd.pretrained import card_evaluation

    with pytest.raises(NoCardEvaluation, match="records no evaluation"):
        check_card(exported, echo=lambda _: None)  # exported, not yet evaluated
    folder, cfg = carded(exported, tmp_path / "carded")
    recorded = card_evaluation(folder)
    scores = json.loads((tmp_path / "eval/metrics.json").read_text())["results"]["mimicd"]
    assert recorded["results"] == scores and recorded["rollout"]["amp"] in ("none", "bf16")
    assert f"--checkpoint {folder}" in recorded["command"] and "--seeds 0,1" in recorded["command"]
    index = ModelCard.load(folder / "README.md").data.eval_results
    total = sum(r["collisions"]["total"] for r in scores) / 2
    assert any(e.metric_type == "total collisions" and e.metric_value == total for e in index)
    check = check_card(folder, echo=lambda _: None)
    assert check.differences == [] and check.seeds == [0, 1]
    text = (folder / "README.md").read_text()
    wrong = text.replace("total: ", "total: 1", 1)  # seed 0's total collisions, changed
    (folder / "README.md").write_text(wrong)
    changed = check_card(folder, echo=lambda _: None).differences
    assert any(d.startswith("seed 0: collisions") for d in changed)
    with pytest.raises(ValueError, match="not one"):
        recipe("recipes/evaluate.py")["main"](
            dataclasses.replace(cfg, checkpoint=str(tmp_path / "eval"))
        )


def test_a_card_made_on_another_cpu_kind_records_this_kinds_results_and_checks_against_them(
    exported, tmp_path
):
    from huggingface_hub import ModelCard

    from mimicd.card_check import check_card, record_other_cpu, results_for_cpu
    from mimicd.hardware import cpu_kind, describe
    from mimicd.pretrained import card_evaluation, write_evaluation

    folder, _ = carded(exported, tmp_path / "elsewhere")
    card = card_evaluation(folder)
    # as if the card had been made on a CPU of another kind, with other scores there
    other = "CPU Other (amx_bf16, avx512_bf16, avx512_f, avx2; native bf16: yes), 2 cores"
    elsewhere = [r | {"collisions": r["collisions"] | {"total": 99}} for r in card["results"]]
    write_evaluation(folder, card | {"machine": other, "results": elsewhere})
    assert results_for_cpu(card_evaluation(folder), describe()) is None
    check = check_card(folder, echo=lambda _: None)
    assert check.differences and check.compared_with == other  # not this kind's episodes' scores

    check = check_card(folder, echo=lambda _: None, record=True)
    assert check.recorded and check.differences == [] and check.card_machine == other
    recorded = card_evaluation(folder)
    assert recorded["results"] == elsewhere and recorded["machine"] == other  # its own, kept
    ((mine, made_on),) = [results_for_cpu(recorded, describe())]
    assert mine == card["results"] and cpu_kind(made_on) == cpu_kind(describe())
    check = check_card(folder, echo=lambda _: None)
    assert check.differences == [] and check.compared_with == made_on  # this kind's results
    text = ModelCard.load(folder / "README.md").text
    assert "### The same command on other CPU kinds" in text
    assert f"| {cpu_kind(other)} (this card's) |" in text and f"| {cpu_kind(describe())} |" in text
    # the model-index metadata stays the card's own results
    index = ModelCard.load(folder / "README.md").data.eval_results
    assert any(e.metric_type == "total collisions" and e.metric_value == 99 for e in index)

    with pytest.raises(ValueError, match="already records results for this CPU kind"):
        record_other_cpu(folder, mine, describe(), 1.0)
    with pytest.raises(ValueError, match="seeds"):
        record_other_cpu(folder, mine[:1], "CPU Third (avx2; native bf16: no), 2 cores", 1.0)
    changed = [r | {"sweep": {}} for r in mine]
    write_evaluation(
        folder, recorded | {"other_cpus": [{**recorded["other_cpus"][0], "results": changed}]}
    )
    assert any("sweep" in d for d in check_card(folder, echo=lambda _: None).differences)


# What a write to a folder is made of, as the audit hooks see it (safetensors' own writer is
# not audited: mimicd writes its bytes through Python).
WRITES = {"open", "os.rename", "os.replace", "os.remove", "os.rmdir", "os.mkdir", "os.chmod"}
WRITES |= {"shutil.rmtree", "ctypes.call_function"}


def _save_killed_at(policy, target: Path, kill_at: int, count_file: Path) -> int:
    """``policy.save_pretrained(target)`` in a forked child that is killed (``os._exit``, no
    clean-up runs) just before its ``kill_at``-th file-system write; returns its exit status.
    A child that is never killed writes how many writes it made to ``count_file``."""
    import os
    import sys

    pid = os.fork()
    if pid == 0:  # pragma: no cover (the child)
        seen = [0]

        def hook(event, args):
            if event not in WRITES:
                return
            if event == "open" and not (isinstance(args[1], str) and set(args[1]) & set("wax+")):
                return
            if seen[0] == kill_at:
                os._exit(9)
            seen[0] += 1

        sys.addaudithook(hook)
        try:
            policy.save_pretrained(target)
            count_file.write_text(str(seen[0]))
        finally:
            os._exit(0)
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


def test_an_export_killed_at_any_write_leaves_the_old_model_or_the_new_whole(trained, tmp_path):
    from safetensors.torch import load_file

    ckpts = sorted((Path(trained.output_dir) / "checkpoints").glob("checkpoint-*"))
    old, _ = run.load_policy(ckpts[0])  # step 2
    new, _ = run.load_policy(trained.output_dir)  # step 4
    target = tmp_path / "model"
    old.save_pretrained(target)
    weights = {2: load_file(target / WEIGHTS)}
    count, whole = tmp_path / "count", tmp_path / "whole"
    shutil.copytree(target, whole)  # the same write, not killed: how many writes it makes
    assert _save_killed_at(new, whole, 10**6, count) == 0
    n = int(count.read_text())
    weights[4] = load_file(whole / WEIGHTS)
    assert n >= 6
    steps = []
    for k in range(n):
        assert _save_killed_at(new, target, k, count) == 9
        left = [p for p in tmp_path.iterdir() if p.name.startswith(".model.")]
        assert len(left) <= 1  # the killed write's own staging folder at most
        if k < n - 1:
            for p in left:
                shutil.rmtree(p)  # each kill then starts where the counted write started
        config = json.loads((target / "config.json").read_text())
        step = config["trained_steps"]
        steps.append(step)
        assert f"{step} optimizer steps" in (target / "README.md").read_text(), k  # its card
        loaded = MultiAgentPolicy.from_pretrained(target)
        state = loaded.state_dict()
        want = weights[step]
        assert all(torch.equal(state[name], t) for name, t in want.items()), k
        for p in target.iterdir():
            assert p.stat().st_mode & 0o777 == 0o644, p
    assert steps == sorted(steps) and set(steps) == {2, 4}  # early: the old model; late: new
    old.save_pretrained(target)  # a write after the kills clears what they left beside it
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".model")) == []
