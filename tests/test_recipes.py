"""Subprocess smoke tests of the data recipes, run exactly as the README shows them."""

from __future__ import annotations

import time

import pytest
from conftest import REPO, recipe, run_recipe

from mimicd.data import load

run = run_recipe


@pytest.mark.parametrize(
    ("config", "flag"),
    [
        ("TrainRunConfig", "--policy.diffusion.execution.num_inference_steps"),
        ("EvaluateConfig", "--execution.plan_bound"),
        ("ReproduceConfig", "--progress"),
    ],
)
def test_help_explains_every_setting(config, flag, capsys):
    import draccus

    from mimicd import config as configs

    with pytest.raises(SystemExit):
        draccus.parse(getattr(configs, config), args=["--help"])
    out = capsys.readouterr().out
    assert "usage" in out.lower() and flag in out


def test_evaluate_replaces_only_the_execution_settings_given():
    import dataclasses

    import draccus

    from mimicd.config import EXECUTION_SETTINGS, EvaluateConfig, ExecutionOverrides

    # every execution setting can be replaced, and nothing else
    assert [f.name for f in dataclasses.fields(ExecutionOverrides)] == list(EXECUTION_SETTINGS)

    def given(*flags):
        args = ["--checkpoint", "models/swap_mimicd", *flags]
        return draccus.parse(EvaluateConfig, args=args).execution.given()

    assert given() == {}
    assert given("--execution.num_inference_steps", "4") == {"num_inference_steps": 4}
    assert given("--execution.sampler=heun", "--execution.plan_bound", "0.1") == {
        "sampler": "heun",
        "plan_bound": 0.1,
    }
    assert given("--execution.plan_bound", "-1") == {"plan_bound": None}  # off
    for flags, why in (
        (["--execution.sampler", "ddim"], "sampler must be one of"),
        (["--execution.plan_bound", "-0.5"], "plan_bound must be >= 0, or -1"),
    ):
        with pytest.raises(Exception) as e:
            given(*flags)
        root = e.value
        while root.__cause__ is not None:  # draccus wraps the config's own error
            root = root.__cause__
        assert why in str(root)


RECIPES = sorted(p.stem for p in (REPO / "recipes").glob("*.py") if not p.stem.startswith("_"))
HEAVY = ("torch", "lerobot", "robosuite", "mujoco", "tensordict", "torchrl", "ot")
# Runs a recipe's --help (and then a bad flag) as ``python recipes/<name>.py`` would, and
# prints which heavy libraries were imported by then.
PROBE = """
import runpy, sys
sys.path.insert(0, "recipes")
heavy = {heavy!r}
for argv in (["--help"], ["--no_such_flag", "1"]):
    sys.argv = ["recipes/{name}.py", *argv]
    try:
        runpy.run_path("recipes/{name}.py", run_name="__main__")
    except SystemExit as e:
        print("exit", e.code, file=sys.stderr)
print(sorted(m for m in heavy if m in sys.modules))
"""


@pytest.mark.parametrize("name", RECIPES)
def test_help_and_a_bad_flag_import_no_heavy_library(name):
    """``--help`` and a mistyped flag answer without importing torch, lerobot or MuJoCo
    (importing torch alone takes about 3 s on 2 cores: benchmarks/startup.py times it)."""
    import subprocess
    import sys

    probe = PROBE.format(heavy=HEAVY, name=name)
    proc = subprocess.run(
        [sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert "exit 0" in proc.stderr and "exit 2" in proc.stderr, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]", f"{name} imported {proc.stdout}"


def test_train_smoke_preset_resume_and_errors(tmp_path, capsys):
    """The train recipe's command line, in process (the subprocess runs of train.py are the
    Ctrl-C tests below)."""
    from conftest import cli, make_spec, write_dataset

    from mimicd import run as runs
    from mimicd.config import TrainRunConfig, from_dict

    write_dataset(tmp_path / "ds", make_spec(2), [30, 40, 20])
    out = tmp_path / "run"
    args = ["recipes/train.py", "--config_path=recipes/configs/smoke.yaml"]
    args += [f"--dataset={tmp_path / 'ds'}", f"--output_dir={out}"]
    code, stdout, _ = cli(*args, capsys=capsys)
    assert code == 0 and "step 20: loss_agent_0" in stdout and "M parameters" in stdout
    assert (out / "config.yaml").exists() and (out / "metrics.jsonl").exists()
    policy, cfg = runs.load_policy(out)
    assert not policy.training and cfg.train.steps == 20 and cfg.policy.diffusion.horizon == 8
    code, _, stderr = cli(*args, capsys=capsys)  # a used folder: one line, nothing overwritten
    assert code == 2
    assert stderr.strip().splitlines() == [
        f"error: {out} already holds a run: pass --resume=true to continue it, or choose "
        "another --output_dir"
    ]
    # resume in process, with the config the recipe saved
    saved = from_dict(TrainRunConfig, __import__("json").loads((out / "config.json").read_text()))
    saved.resume, saved.train.steps, lines = True, 25, []
    trainer = runs.build_trainer(saved, echo=lines.append)
    assert any("resumed from" in x and "(step 20)" in x for x in lines)
    trainer.train()
    assert trainer.step == 25


def test_a_setting_renamed_since_a_run_was_made_still_reads_under_its_old_name(tmp_path, capsys):
    """``train.num_threads`` is ``train.threads`` now: a stored ``config.json``, an older run's
    ``config.yaml`` given as ``--config_path`` and the old flag all mean the new field, and
    stderr says so."""
    import draccus

    from mimicd.config import TrainRunConfig, from_dict, renamed_fields, to_dict

    assert renamed_fields(TrainRunConfig) == {"train.num_threads": "train.threads"}
    stored = to_dict(TrainRunConfig())
    del stored["train"]["threads"]
    stored["train"]["num_threads"] = 3
    assert from_dict(TrainRunConfig, stored).train.threads == 3
    stored["train"]["threads"] = 1  # an old and a new name at once is no rename: refused
    with pytest.raises(ValueError, match="num_threads"):
        from_dict(TrainRunConfig, stored)
    current_names = recipe("recipes/_cli.py")["current_names"]
    old = tmp_path / "config.yaml"  # as an older run wrote it
    old.write_text((REPO / "recipes/configs/smoke.yaml").read_text())
    old.write_text(old.read_text().replace("train:\n", "train:\n  num_threads: 1\n", 1))
    args = current_names([f"--config_path={old}"], TrainRunConfig)
    assert draccus.parse(TrainRunConfig, args=args).train.threads == 1
    assert f"note: {old}: train.num_threads is now train.threads" in capsys.readouterr().err
    assert "num_threads" in old.read_text()  # the run's own file is left as it was
    args = current_names(["--train.num_threads", "2"], TrainRunConfig)
    assert draccus.parse(TrainRunConfig, args=args).train.threads == 2
    assert "note: --train.num_threads is now --train.threads" in capsys.readouterr().err


def test_the_collection_recipes_older_flat_flags_set_the_nested_lift_settings(capsys):
    """``--grasp_cue`` and ``--episode_steps`` (the commands the shipped lift datasets' cards
    hold) are ``--expert.grasp_cue`` and ``--lift.steps`` now, on the command line and in a
    stored mapping alike; a lift setting for another scene is refused by name."""
    import draccus

    from mimicd.config import CollectConfig, from_dict

    current_names = recipe("recipes/_cli.py")["current_names"]
    old = ["--env", "lift", "--grasp_cue", "0.025", "--episode_steps=880", "--start_hold", "20"]
    cfg = draccus.parse(CollectConfig, args=current_names(old, CollectConfig))
    assert (cfg.expert.grasp_cue, cfg.expert.start_hold, cfg.lift.steps) == (0.025, 20, 880)
    assert "note: --episode_steps is now --lift.steps" in capsys.readouterr().err
    stored = from_dict(CollectConfig, {"env": "lift", "reach_cue": 0.1, "camera": "frontview"})
    assert stored.expert.reach_cue == 0.1 and stored.lift.camera == "frontview"
    with pytest.raises(ValueError, match=r"--lift\.steps: lift settings, not 'swap'"):
        from_dict(CollectConfig, {"env": "swap", "episode_steps": 800})


# What each preset must parse to: (method, dataset, steps, other_states, batching, extra checks)
@pytest.mark.parametrize("preset", sorted((REPO / "recipes/configs").glob("*.yaml")))
def test_every_preset_parses_and_builds_its_policy_for_its_dataset(preset):
    """Each preset parses, names a dataset that exists (a shipped folder, or official:<env>,
    whose features the shipped demos of that environment share), is named after its method,
    and builds its policy for that dataset's agents and features."""
    import draccus

    from mimicd.config import TrainRunConfig
    from mimicd.data import load_stats, read_info
    from mimicd.policy import make_policy
    from mimicd.reference import ENVS

    cfg = draccus.parse(TrainRunConfig, config_path=str(preset), args=[])
    if cfg.dataset.startswith("official:"):
        env = cfg.dataset.removeprefix("official:")
        assert env in ENVS, cfg.dataset
        root = REPO / "datasets" / f"{env}_expert"
    else:
        root = REPO / cfg.dataset
    assert (root / "meta/info.json").is_file(), f"{preset.name}: no dataset {cfg.dataset}"
    if preset.stem != "smoke":
        env, label, *_ = preset.stem.split("_")
        assert cfg.policy.label == label and read_info(root).spec.scene.env == env
    info = read_info(root)
    policy = make_policy(cfg.policy, info.spec, load_stats(root), measure=False)
    assert policy.agents == info.spec.agent_names
    assert sum(p.numel() for p in policy.parameters()) > 0
    # every preset leaves precision and compilation to the hardware (mimicd.hardware)
    assert (cfg.train.amp, cfg.train.compile) == ("auto", "auto")


def test_convert_and_inspect(reference, tmp_path, capsys):
    ds, h5, back, png = (
        tmp_path / "swap",
        tmp_path / "swap.hdf5",
        tmp_path / "back",
        tmp_path / "swap.png",
    )
    out = run(
        "recipes/convert.py", "--env", "swap", "--src", str(reference / "swap"), "--dst", str(ds)
    ).stdout
    assert "100 episodes, 10000 frames" in out
    convert = recipe("recipes/convert.py")  # the HDF5 directions in process
    convert["main"](convert["ConvertConfig"](src=ds, dst=h5))
    convert["main"](convert["ConvertConfig"](src=h5, dst=back))
    assert (load(ds) == load(back)).all()
    inspect = recipe("recipes/inspect_dataset.py")  # in process (its CLI: the next test)
    inspect["main"](inspect["InspectConfig"](dataset=ds, plot=png))
    out = capsys.readouterr().out
    assert "episodes  100   frames 10000" in out
    assert "[3]     7 (  7.0 %)  swap mode 4" in out
    assert "agents/action" in out and png.stat().st_size > 10_000


def test_errors_are_one_clear_line(tmp_path):
    proc = run("recipes/inspect_dataset.py", "--dataset", str(tmp_path / "missing"), check=False)
    assert proc.returncode != 0 and "error:" in proc.stderr and "is not a folder" in proc.stderr
    convert = recipe("recipes/convert.py")
    with pytest.raises(ValueError, match="cannot tell what to convert"):
        convert["main"](convert["ConvertConfig"](src=tmp_path, dst=tmp_path / "x"))


def test_ctrl_c_stops_after_the_step_in_progress_and_saves_it_and_stopped_time_is_not_training(
    tmp_path,
):
    import json
    import os
    import re
    import signal
    import subprocess
    import sys

    from conftest import REPO, make_spec, write_dataset

    from mimicd import run as runs
    from mimicd.config import TrainRunConfig, from_dict
    from mimicd.sources import resolve_checkpoint

    write_dataset(tmp_path / "ds", make_spec(2), [30, 40])
    out = tmp_path / "run"
    args = [sys.executable, "recipes/train.py", "--config_path=recipes/configs/smoke.yaml"]
    args += [f"--dataset={tmp_path / 'ds'}", f"--output_dir={out}", "--train.steps=1000000"]
    args += ["--train.checkpoint_every=1000000", "--train.progress=false", "--train.compile=false"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE, text=True)
    try:
        metrics = out / "metrics.jsonl"
        deadline = time.monotonic() + 120
        while (
            not (metrics.exists() and metrics.read_text().strip()) and time.monotonic() < deadline
        ):
            time.sleep(0.2)
        while len(metrics.read_text().splitlines()) < 4 and time.monotonic() < deadline:
            time.sleep(0.2)  # past the first, slow steps
        # stopped for 3 s (kill -STOP; Ctrl-Z's SIGTSTP stops alike, but the kernel discards it in
        # an orphaned process group, as a test run detached from its shell can be), then continued
        # (SIGCONT, as fg does): the 3 s are suspended, not training time
        proc.send_signal(signal.SIGSTOP)
        time.sleep(3)
        proc.send_signal(signal.SIGCONT)
        seen = len(metrics.read_text().splitlines())
        while len(metrics.read_text().splitlines()) < seen + 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=120)
    finally:  # a failed or timed-out test leaves no 1,000,000-step training behind
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    records = [json.loads(x) for x in metrics.read_text().splitlines()]
    suspended = [r for r in records if "suspended_s" in r]
    rates = sorted(r["steps_per_s"] for r in records[1:-1])  # whole windows past the first
    step_s = 1 / rates[len(rates) // 2]  # the estimate is good to about a step's time
    assert len(suspended) == 1 and abs(suspended[0]["suspended_s"] - 3) < 0.5 + 2 * step_s
    assert suspended[0]["steps_per_s"] > 0.3 * rates[len(rates) // 2], (suspended, rates)
    assert proc.returncode == 130, stdout
    step = int(re.search(r"stopped by SIGINT at step (\d+) of 1000000, saved", stdout)[1])
    assert step >= 5 and f"--resume true --output_dir {out}" in stdout
    assert resolve_checkpoint(out).name == f"checkpoint-{step:012d}.torchrl"
    assert json.loads(metrics.read_text().splitlines()[-1])["step"] == step
    saved = from_dict(TrainRunConfig, json.loads((out / "config.json").read_text()))
    saved.resume, saved.train.steps, lines = True, step + 3, []
    trainer = runs.build_trainer(saved, echo=lines.append)
    assert any(f"(step {step})" in x for x in lines)
    trainer.train()
    assert trainer.step == step + 3 and trainer.stopped_by is None


def test_the_printed_resume_hint_continues_exactly_the_interrupted_run(tmp_path, capsys):
    """Ctrl-C a 300-step smoke run; the command it prints continues that run (its saved
    config: 300 steps, not the defaults) to step 300, leaving ``config.yaml`` as it was; a flag
    that changes the run is refused by name."""
    import json
    import os
    import shlex
    import signal
    import subprocess
    import sys

    from conftest import cli, make_spec, write_dataset

    write_dataset(tmp_path / "ds", make_spec(2), [30, 40])
    out = tmp_path / "run"
    args = [sys.executable, "recipes/train.py", "--config_path=recipes/configs/smoke.yaml"]
    args += [f"--dataset={tmp_path / 'ds'}", f"--output_dir={out}", "--train.steps=300"]
    args += ["--train.checkpoint_every=100", "--train.progress=false"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE, text=True)
    metrics = out / "metrics.jsonl"
    deadline = time.monotonic() + 120
    while not (metrics.exists() and metrics.read_text().strip()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
        time.sleep(0.01)
    # stopped, then interrupted and continued: SIGINT is handled as the run goes on
    proc.send_signal(signal.SIGSTOP)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGCONT)
    stdout, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, stdout
    yaml = (out / "config.yaml").read_bytes()
    hint = stdout.split("continue with: ")[1].splitlines()[0]
    assert hint == f"uv run python recipes/train.py --resume true --output_dir {out}"
    argv = shlex.split(hint)[3:]  # after "uv run python"; run as the command line, in process
    code, _, stderr = cli(*argv, "--train.steps", "50000", capsys=capsys)
    assert code == 2 and "train.steps: 300 -> 50000" in stderr and hint in stderr
    code, stdout, _ = cli(*argv, capsys=capsys)
    assert code == 0 and "resumed from" in stdout and "step 300:" in stdout
    steps = [json.loads(x)["step"] for x in metrics.read_text().splitlines()]
    assert steps[-1] == 300 and steps == sorted(set(steps))
    assert (out / "config.yaml").read_bytes() == yaml
