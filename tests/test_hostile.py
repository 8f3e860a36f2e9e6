"""Hostile input: checkpoints that try to run code, and corrupt checkpoints named as such."""

from __future__ import annotations

import json
import logging
import os
import pickle
import zipfile
from pathlib import Path

import pytest
import torch
from conftest import make_spec, recipe, unseal, write_dataset

from mimicd import checkpoint as ckpt_io
from mimicd import run
from mimicd.checkpoint import CheckpointError, checkpoints
from mimicd.config import TrainRunConfig


class Payload:
    """Unpickling it runs a shell command that creates ``marker``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def arm(src: Path, dst: Path, marker: Path) -> Path:
    """A copy of checkpoint ``src`` with a pickled payload registered in its policy weights, as
    ``TensorDict({"evil": NonTensorData(obj)}).memmap()`` writes one."""
    with zipfile.ZipFile(src) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    meta_name = next(n for n in entries if n.endswith("-policy/state/meta.json"))
    meta = json.loads(entries[meta_name])
    meta["evil"] = {"type": "NonTensorData"}
    entries[meta_name] = json.dumps(meta).encode()
    evil = meta_name.removesuffix("meta.json") + "evil/"
    entries[evil + "meta.json"] = json.dumps(
        {
            "_type": "<class 'tensordict.tensorclass.NonTensorData'>",
            "_is_non_tensor": True,
            "_metadata": None,
        }
    ).encode()
    entries[evil + "other.pickle"] = pickle.dumps(Payload(marker))
    manifest = json.loads(entries["manifest.json"])
    files = manifest["components"]["policy"]["files"]
    files += ["state/evil/meta.json", "state/evil/other.pickle"]
    entries["manifest.json"] = json.dumps(manifest).encode()
    with zipfile.ZipFile(dst, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return dst


def test_a_checkpoint_with_a_pickled_payload_never_runs_it(trained, tmp_path):
    out = Path(trained.output_dir)
    newest = checkpoints(out / "checkpoints")[-1]
    marker = tmp_path / "payload_ran"
    evil_run = tmp_path / "evil_run"
    (evil_run / "checkpoints").mkdir(parents=True)
    (evil_run / "config.json").write_text((out / "config.json").read_text())
    evil = arm(newest, evil_run / "checkpoints" / newest.name, marker)
    refused = r"holds the entry '.*evil/other\.pickle'"

    paths = {
        "load_policy": lambda: run.load_policy(evil),
        "load_policy of the run folder": lambda: run.load_policy(evil_run),
        "--init_from": lambda: run.make_dataset(
            TrainRunConfig(dataset=trained.dataset, init_from=str(evil_run))
        ),
        "--resume": lambda: resume(trained, evil_run),
        "evaluate.py --checkpoint": lambda: evaluate(evil_run, tmp_path),
    }
    for name, load in paths.items():
        with pytest.raises(CheckpointError, match=refused):
            load()
        assert not marker.exists(), f"{name} ran the payload"
    # the payload is live: without the check, loading the weights unpickles it
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ckpt_io, "check_archive", lambda path: None)
        try:
            run.load_policy(evil, ema=False)
        except Exception:
            pass
    assert marker.exists()


def resume(cfg: TrainRunConfig, folder: Path) -> None:
    cfg = TrainRunConfig(**{**cfg.__dict__, "output_dir": str(folder), "resume": True})
    run.build_trainer(cfg, echo=lambda _: None)


def evaluate(folder: Path, tmp: Path) -> None:
    from mimicd.config import EvaluateConfig

    cfg = EvaluateConfig(checkpoint=str(folder), env="swap", reference="none", out=str(tmp / "e"))
    recipe("recipes/evaluate.py")["main"](cfg)


def test_unreadable_checkpoints_are_logged_and_all_corrupt_is_said(trained, tmp_path, caplog):
    import shutil

    folder = tmp_path / "ckpts"
    shutil.copytree(Path(trained.output_dir) / "checkpoints", folder)
    files = sorted(folder.glob("checkpoint-*.torchrl"))
    assert len(files) == 2
    files[-1].write_bytes(files[-1].read_bytes()[:100])  # truncated: no readable manifest
    with caplog.at_level(logging.WARNING):
        assert checkpoints(folder) == files[:1]
    assert f"skipping {files[-1]}: its manifest cannot be read" in caplog.text
    files[0].write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match=r"every checkpoint in .* is corrupt"):
        ckpt_io.newest_checkpoint(folder)
    cp = ckpt_io.make_checkpoint(policy=torch.nn.Linear(1, 1))
    with pytest.raises(CheckpointError, match=r"is corrupt: \['checkpoint-"):
        ckpt_io.load_latest_good(cp, folder)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--train.steps=-5"], "error: TrainConfig.steps must be >= 1, got -5"),
        (["--policy.method=nosuch"], "error: MultiAgentPolicyConfig.method must be one of"),
        (["--train.batching=sometimes"], "error: TrainConfig.batching must be one of"),
    ],
)
def test_a_bad_cli_value_is_one_error_line_and_exit_status_2(args, message, capsys):
    cli = recipe("recipes/_cli.py")
    with pytest.raises(SystemExit) as exit_:
        cli["run"](lambda cfg: None, TrainRunConfig, argv=args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(message)
    with pytest.raises(Exception) as raised:  # --debug: the exception (and traceback) instead
        cli["run"](lambda cfg: None, TrainRunConfig, argv=[*args, "--debug"])
    assert "must be" in cli["reason"](raised.value)


def test_errors_raised_while_running_are_one_line_too(capsys):
    from mimicd.data import DatasetError

    def main(cfg):
        raise DatasetError("episode 3, frame 7: feature action.agent_0 is not finite")

    with pytest.raises(SystemExit) as exit_:
        recipe("recipes/_cli.py")["run"](main, TrainRunConfig, argv=[])
    assert exit_.value.code == 2
    assert (
        capsys.readouterr().err
        == "error: episode 3, frame 7: feature action.agent_0 is not finite\n"
    )


def test_stored_trajectories_of_the_wrong_shape_are_named(tmp_path):
    import numpy as np

    from mimicd.navigation_evaluation import load_arrays

    path = tmp_path / "swapped.npz"
    np.savez(path, ours_seed0=np.zeros((2, 20, 100, 2), np.float32))  # agents and episodes swapped
    with pytest.raises(
        ValueError, match=r"swapped.npz: array 'ours_seed0' has shape \(2, 20, 100, 2\)"
    ):
        load_arrays(path, env="swap")
    np.savez(path, ours_seed0=np.zeros((20, 3, 100, 2), np.float32))
    assert load_arrays(path, env="road")["ours"][0][1].shape == (20, 3, 100, 2)
    with pytest.raises(ValueError, match="2 agents"):
        load_arrays(path, env="swap")


def _rewrite(root: Path, change) -> Path:
    """Apply ``change(table) -> table`` to the dataset's (single) frame parquet file."""
    import pyarrow.parquet as pq

    (path,) = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    pq.write_table(change(pq.read_table(path)), path)
    return path


@pytest.fixture
def small(tmp_path) -> Path:
    """A dataset without checksums (as another tool writes them): the structural checks alone."""
    write_dataset(tmp_path / "ds", make_spec(2, goal=False), [12, 9])
    return unseal(tmp_path / "ds")


def test_a_ragged_list_column_is_refused_naming_feature_episode_and_frame(small):
    import pyarrow as pa

    from mimicd.data import DatasetError, load

    name = "action.agent_0"

    def ragged(table):
        rows = table[name].to_pylist()
        rows[10], rows[11] = rows[10] + [rows[11][0]], rows[11][1:]  # 3 and 1: same total
        col = pa.array(rows, type=pa.list_(pa.float32()))
        return table.set_column(table.column_names.index(name), name, col)

    _rewrite(small, ragged)
    with pytest.raises(DatasetError, match=f"'{name}' holds 3 values at episode 0, frame 10"):
        load(small)


def test_a_float64_column_gets_the_writers_message(small):
    import pyarrow as pa

    from mimicd.data import DatasetError, load

    name = "observation.state.agent_1"

    def widen(table):
        col = table[name].cast(pa.list_(pa.float64()))
        return table.set_column(table.column_names.index(name), name, col)

    _rewrite(small, widen)
    with pytest.raises(
        DatasetError, match=f"'{name}' is float64, but mimicd datasets store float32"
    ):
        load(small)


def test_a_task_index_outside_the_task_list_is_refused(small):
    import pyarrow as pa

    from mimicd.data import DatasetError, load

    def bad_task(table):
        tasks = table["task_index"].to_pylist()
        tasks[15] = 17
        col = pa.array(tasks, type=table["task_index"].type)
        return table.set_column(table.column_names.index("task_index"), "task_index", col)

    _rewrite(small, bad_task)
    with pytest.raises(
        DatasetError, match=r"task_index 17 at episode 1, frame 3 is not in meta/tasks"
    ):
        load(small)


def test_inspect_recovers_only_when_asked(tmp_path, capsys):
    import numpy as np

    from mimicd.data import DatasetError, MultiAgentDatasetWriter, read_info

    spec = make_spec(2, goal=False)
    write_dataset(tmp_path / "ds", spec, [5])
    w = MultiAgentDatasetWriter.resume(tmp_path / "ds")
    x = np.zeros((4, 2), np.float32)
    w.add_episode({"agent_0": x, "agent_1": x}, {"agent_0": x, "agent_1": x}, task="t0")
    del w  # killed before close(): the episode is journaled
    inspect = recipe("recipes/inspect_dataset.py")
    with pytest.raises(DatasetError, match="interrupted writer"):
        inspect["main"](inspect["InspectConfig"](dataset=tmp_path / "ds"))
    inspect["main"](inspect["InspectConfig"](dataset=tmp_path / "ds", recover=True))
    assert "recovered 1 journaled episode(s)" in capsys.readouterr().out
    assert read_info(tmp_path / "ds").episode_lengths == (5, 4)


def test_a_flipped_bit_that_parquet_reads_as_other_numbers_is_refused_by_the_seal(tmp_path):
    import shutil

    import numpy as np

    from mimicd.data import DatasetError, load, seal

    write_dataset(tmp_path / "ds", make_spec(2, goal=False), [12, 9])
    original = load(tmp_path / "ds")
    rel = "data/chunk-000/file-000.parquet"

    def flipped(at: int) -> Path:
        root = tmp_path / f"flip{at}"
        shutil.copytree(tmp_path / "ds", root)
        data = bytearray((root / rel).read_bytes())
        data[at] ^= 0x10
        (root / rel).write_bytes(bytes(data))
        return root

    def silently_other(root: Path) -> bool:  # read without the seal: other numbers, no error
        sealed = root / "meta/mimicd_checksums.json"
        kept = sealed.read_bytes()
        sealed.unlink()
        try:
            td = load(root)
        except DatasetError:
            return False
        finally:
            sealed.write_bytes(kept)
        return not np.array_equal(td["agents", "action"].numpy(), original["agents", "action"])

    size = (tmp_path / "ds" / rel).stat().st_size
    root = next(r for r in map(flipped, range(4, size, 7)) if silently_other(r))
    with pytest.raises(
        DatasetError, match=f"{root / rel} has changed since the dataset was written"
    ):
        load(root)
    seal(root)  # accepting the change on purpose: it then reads, as the edited numbers
    assert not np.array_equal(load(root)["agents", "action"].numpy(), original["agents", "action"])


def test_a_frame_file_added_to_a_sealed_dataset_is_refused(small, tmp_path):
    import shutil

    from mimicd.data import DatasetError, load, seal

    seal(small)
    extra = small / "data/chunk-000/file-001.parquet"
    shutil.copy(small / "data/chunk-000/file-000.parquet", extra)
    with pytest.raises(DatasetError, match=f"{extra} is not part of the dataset as written"):
        load(small)


@pytest.mark.parametrize("dtype", ["torch.int32", "torch.float16"])
def test_a_checkpoint_tensor_of_another_dtype_is_refused(trained, tmp_path, dtype):
    """int32 has float32's size, so only the stored dtype can tell; float16 has half the bytes."""
    source = checkpoints(Path(trained.output_dir) / "checkpoints")[-1]
    path = tmp_path / source.name
    with zipfile.ZipFile(source) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    meta_name = next(n for n in entries if n.endswith("-ema/state/meta.json"))
    meta = json.loads(entries[meta_name])
    key = next(k for k, v in meta.items() if v.get("dtype") == "torch.float32" and v["shape"])
    meta[key]["dtype"] = dtype
    entries[meta_name] = json.dumps(meta).encode()
    with zipfile.ZipFile(path, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)
    expected = "is stored as torch.int32" if dtype == "torch.int32" else "bytes, but"
    with pytest.raises(CheckpointError, match=f"checkpoint {path} .*{expected}"):
        run.load_policy(path)


def test_readable_checkpoints_of_a_relative_folder_are_not_called_corrupt(
    trained, monkeypatch, caplog
):
    out = Path(trained.output_dir)
    monkeypatch.chdir(out)
    with caplog.at_level(logging.WARNING):
        found = checkpoints(Path("checkpoints"))
    assert len(found) == 2 and "cannot be read" not in caplog.text
