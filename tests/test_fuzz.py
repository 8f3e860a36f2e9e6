"""Seeded fuzzing of what mimicd reads: damaged datasets and checkpoints.

Every case damages a fresh copy of a small dataset or checkpoint in one way (truncate a file,
flip bytes, drop a file, change a dtype, make a list column ragged, duplicate an episode index,
put a task index out of range) and reads it back the way training and evaluation do. The case
passes when the read raises a mimicd error that names the damaged file, or, where the damage is
harmless, returns exactly the original data. Another result without an error fails it.

Datasets are fuzzed both as mimicd writes them (sealed with per-file checksums) and without
their checksums (as another tool writes them), where only the reader's structural checks apply:
byte flips are left out there, since LeRobot's format has no checksum that could catch a flipped
value.

``MIMICD_FUZZ_SEED`` (default 0) picks the corruptions, ``MIMICD_FUZZ_CASES`` (default 50) how
many; ``MIMICD_FUZZ_LOG=FILE`` appends one line per case (what was damaged, and whether it was
refused or harmless). A failing case prints its seed, case number and corruption.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import shutil
import zipfile
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from conftest import make_spec, unseal, write_dataset

from mimicd import run
from mimicd.checkpoint import CheckpointError, checkpoints
from mimicd.data import DatasetError, load, load_stats, read_info

SEED = int(os.environ.get("MIMICD_FUZZ_SEED", "0"))
CASES = int(os.environ.get("MIMICD_FUZZ_CASES", "50"))
LOG = os.environ.get("MIMICD_FUZZ_LOG")
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
TASKS = "meta/tasks.parquet"


# --- corruptions of one file: each returns what it did --------------------------------------
def truncate(path: Path, rng: random.Random) -> str:
    data = path.read_bytes()
    keep = rng.randrange(len(data))
    path.write_bytes(data[:keep])
    return f"truncate to {keep} of {len(data)} bytes"


def flip(path: Path, rng: random.Random) -> str:
    data = bytearray(path.read_bytes())
    where = sorted(rng.sample(range(len(data)), min(len(data), rng.randint(1, 4))))
    for i in where:
        data[i] ^= rng.randint(1, 255)
    path.write_bytes(bytes(data))
    return f"flip bytes {where}"


def drop(path: Path, rng: random.Random) -> str:
    path.unlink()
    return "drop"


def _set_column(path: Path, name: str, values: list, type_) -> None:
    table = pq.read_table(path)
    column = pa.array(values, type=type_)
    pq.write_table(table.set_column(table.column_names.index(name), name, column), path)


def _feature(table: pa.Table, rng: random.Random) -> str:
    return rng.choice([n for n in table.column_names if n.startswith(("observation.", "action."))])


def retype(path: Path, rng: random.Random) -> str:
    table = pq.read_table(path)
    name = _feature(table, rng)
    to = rng.choice([pa.float64(), pa.float16(), pa.int32()])
    column = table[name].cast(pa.list_(to), safe=False)
    pq.write_table(table.set_column(table.column_names.index(name), name, column), path)
    return f"cast {name} to {to}"


def make_ragged(path: Path, rng: random.Random) -> str:
    table = pq.read_table(path)
    name = _feature(table, rng)
    rows = table[name].to_pylist()
    i = rng.randrange(len(rows) - 1)
    rows[i], rows[i + 1] = rows[i] + rows[i + 1][:1], rows[i + 1][1:]
    _set_column(path, name, rows, pa.list_(pa.float32()))
    return f"move a value of {name} from row {i + 1} to row {i}"


def duplicate_episode(path: Path, rng: random.Random) -> str:
    table = pq.read_table(path)
    index = table["episode_index"].to_pylist()
    starts = [i for i in range(1, len(index)) if index[i] != index[i - 1]]
    i = rng.choice(starts)  # the first row of an episode gets the previous episode's index
    index[i] = index[i - 1]
    _set_column(path, "episode_index", index, table["episode_index"].type)
    return f"row {i}: episode_index {index[i] + 1} -> {index[i]}"


def bad_task(path: Path, rng: random.Random) -> str:
    table = pq.read_table(path)
    tasks = table["task_index"].to_pylist()
    i = rng.randrange(len(tasks))
    tasks[i] = rng.choice([-1, 3 + rng.randrange(20)])
    _set_column(path, "task_index", tasks, table["task_index"].type)
    return f"row {i}: task_index -> {tasks[i]}"


# --- corruptions of a checkpoint's entries (the zip stays valid) ------------------------------
def _rezip(path: Path, change) -> None:
    with zipfile.ZipFile(path) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    change(entries)
    with zipfile.ZipFile(path, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)


def drop_entry(path: Path, rng: random.Random) -> str:
    names = zipfile.ZipFile(path).namelist()
    name = rng.choice(names)
    _rezip(path, lambda entries: entries.pop(name))
    return f"drop entry {name}"


def retype_entry(path: Path, rng: random.Random) -> str:
    with zipfile.ZipFile(path) as z:
        metas = {n: json.loads(z.read(n)) for n in z.namelist() if n.endswith("state/meta.json")}
    tensors = [(n, k) for n, m in metas.items() for k, v in m.items() if "dtype" in v]
    meta_name, key = rng.choice(tensors)
    meta = metas[meta_name]
    to = rng.choice(["torch.float64", "torch.float16", "torch.bfloat16", "torch.int32"])
    meta[key]["dtype"] = "torch.uint8" if meta[key]["dtype"] == to else to
    _rezip(path, lambda entries: entries.update({meta_name: json.dumps(meta).encode()}))
    return f"{meta_name}: {key} -> {meta[key]['dtype']}"


BYTES = [truncate, flip, drop]
TABLES = {DATA: [retype, make_ragged, duplicate_episode, bad_task], EPISODES: [duplicate_episode]}
TABLES[TASKS] = [bad_task]


def record(about: str, outcome: str) -> None:
    if LOG:
        with open(LOG, "a") as f:
            f.write(f"{about}\t{outcome}\n")


# --- what is read, and the comparison ---------------------------------------------------------
@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> tuple[Path, tuple]:
    root = tmp_path_factory.mktemp("fuzz") / "ds"
    write_dataset(root, make_spec(2), [7, 5, 6], tasks=("t0", "t1", "t2"))
    return root, read_dataset(root)


def read_dataset(root: Path) -> tuple:
    return load(root), read_info(root), load_stats(root)


def same_dataset(got: tuple, want: tuple) -> bool:
    (td, info, stats), (td0, info0, stats0) = got, want
    return (
        set(td.keys(True, True)) == set(td0.keys(True, True))
        and all(torch.equal(td[k], td0[k]) for k in td0.keys(True, True))
        and dataclasses.replace(info, root=info0.root) == info0
        and all(torch.equal(stats[k], stats0[k]) for k in stats0.keys(True, True))
    )


def policy_weights(path: Path, ema: bool) -> dict[str, torch.Tensor]:
    policy, _ = run.load_policy(path, ema=ema)
    return policy.state_dict()


def case_plan(case: int) -> tuple[str, random.Random]:
    """Case ``case`` cycles through every kind of damage (shuffled by the seed)."""
    kinds = [("sealed", f) for f in ("bytes", "table")] + [("unsealed", "bytes")]
    kinds += [("unsealed", "table"), ("checkpoint", "bytes"), ("checkpoint", "entries")]
    order = random.Random(SEED).sample(kinds, len(kinds))
    return order[case % len(order)], random.Random(f"{SEED}/{case}")


@pytest.mark.parametrize("case", range(CASES))
def test_damage_is_named_or_harmless(case, pristine, trained, tmp_path):
    (target, how), rng = case_plan(case)
    if target == "checkpoint":
        return check_checkpoint(how, rng, trained, tmp_path, case)
    source, original = pristine
    root = shutil.copytree(source, tmp_path / "ds")
    if target == "unsealed":
        unseal(root)
    if how == "bytes":
        files = [p for p in sorted(root.rglob("*")) if p.is_file() and p.stat().st_size]
        files = [p.relative_to(root).as_posix() for p in files]
        rel = rng.choice([f for f in files if f.startswith(("data/", "meta/"))])
        corrupt = rng.choice(BYTES if target == "sealed" else [truncate, drop])
    else:
        rel = rng.choice(sorted(TABLES))
        corrupt = rng.choice(TABLES[rel])
    did = corrupt(root / rel, rng)
    about = f"seed {SEED} case {case}: {target} {rel}: {did}"
    try:
        got = read_dataset(root)
    except DatasetError as e:
        assert str(root / rel) in str(e), f"{about}: the error does not name it: {e}"
        record(about, "refused")
    else:
        assert same_dataset(got, original), f"{about}: read other data without an error"
        record(about, "harmless")


def check_checkpoint(how, rng, trained, tmp_path, case):
    source = checkpoints(Path(trained.output_dir) / "checkpoints")[-1]
    path = tmp_path / source.name
    shutil.copy(source, path)
    corrupt = rng.choice([truncate, flip] if how == "bytes" else [drop_entry, retype_entry])
    did, ema = corrupt(path, rng), rng.random() < 0.5
    about = f"seed {SEED} case {case}: checkpoint (ema={ema}): {did}"
    try:
        got = policy_weights(path, ema)
    except CheckpointError as e:
        assert str(path) in str(e), f"{about}: the error does not name the file: {e}"
        record(about, "refused")
    else:
        want = policy_weights(source, ema)
        assert got.keys() == want.keys(), about
        assert all(torch.equal(got[k], want[k]) for k in want), f"{about}: other weights, no error"
        record(about, "harmless")


# --- pretrained folders: hostile JSON values and damaged safetensors headers ------------------
HOSTILE = [None, "abc", [8], {"a": 1}, -1, 0, 2**40, 1e308, float("nan"), True, ""]


def _leaves(d, prefix=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, (*prefix, k))
    elif isinstance(d, list) and d and not all(isinstance(x, int | float) for x in d):
        for i, v in enumerate(d):
            yield from _leaves(v, (*prefix, i))
    else:
        yield prefix


def hostile_value(path: Path, rng: random.Random) -> str:
    data = json.loads(path.read_text())
    top = data["run"] if path.name == "config.json" else data
    where = rng.choice(list(_leaves(top)))
    node = top
    for k in where[:-1]:
        node = node[k]
    value = rng.choice(HOSTILE)
    node[where[-1]] = value
    path.write_text(json.dumps(data))
    return f"{'.'.join(map(str, where))} -> {value!r}"


def safetensors_header(path: Path, rng: random.Random) -> str:
    data = bytearray(path.read_bytes())
    size = int.from_bytes(data[:8], "little")
    i = rng.randrange(8 + size)
    data[i] ^= rng.randint(1, 255)
    path.write_bytes(bytes(data))
    return f"flip header byte {i} of {8 + size}"


@pytest.fixture(scope="module")
def pretrained(trained, tmp_path_factory) -> Path:
    policy, _ = run.load_policy(trained.output_dir)
    return policy.save_pretrained(tmp_path_factory.mktemp("fuzz_pretrained") / "tiny")


@pytest.mark.parametrize("case", range(CASES // 2))
def test_a_damaged_pretrained_folder_is_named_or_harmless(case, pretrained, tmp_path):
    """A hostile value anywhere in config.json's run or in dataset.json, or a flipped byte in
    the safetensors header: a CheckpointError naming the file, or the folder loads as it was
    (a value another setting may take, the same weights)."""
    rng = random.Random(f"{SEED}/pretrained/{case}")
    folder = shutil.copytree(pretrained, tmp_path / "tiny")
    name = rng.choice(["config.json", "dataset.json", "model.safetensors"])
    corrupt = safetensors_header if name == "model.safetensors" else hostile_value
    did = corrupt(folder / name, rng)
    about = f"seed {SEED} pretrained case {case}: {name}: {did}"
    try:
        got = policy_weights(folder, True)
    except CheckpointError as e:
        assert str(folder / name) in str(e) or str(folder) in str(e), f"{about}: {e}"
        assert "\n" not in str(e), f"{about}: not one line: {e}"
        record(about, "refused")
    else:
        want = policy_weights(pretrained, True)
        assert all(torch.equal(got[k], want[k]) for k in want), f"{about}: other weights"
        record(about, "harmless")


@pytest.mark.parametrize("case", range(CASES // 5))
def test_a_damaged_merge_source_is_named_before_anything_is_written(case, pristine, tmp_path):
    from mimicd.data.merge import merge_datasets

    rng = random.Random(f"{SEED}/merge/{case}")
    source, _ = pristine
    bad = shutil.copytree(source, tmp_path / "bad")
    files = [p.relative_to(bad).as_posix() for p in sorted(bad.rglob("*")) if p.is_file()]
    rel = rng.choice(
        [f for f in files if f.startswith(("data/", "meta/")) and (bad / f).stat().st_size]
    )
    did = rng.choice(BYTES)(bad / rel, rng)
    about = f"seed {SEED} merge case {case}: {rel}: {did}"
    out = tmp_path / "merged"
    try:
        merge_datasets([source, bad], out)
    except DatasetError as e:
        assert str(bad / rel) in str(e), f"{about}: the error does not name it: {e}"
        assert not out.exists(), f"{about}: a refused merge left {out}"
        record(about, "refused")
    else:
        assert read_info(out).num_episodes == 2 * read_info(source).num_episodes, about
        record(about, "harmless")
