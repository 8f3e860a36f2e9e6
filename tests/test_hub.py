"""Hub sharing, offline: what a push would send (files and card), the refusals before any upload,
and pulls from a cache laid out as ``snapshot_download`` leaves it."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, make_spec, recipe, write_dataset

from mimicd.config import ExportConfig, PullConfig, PushConfig
from mimicd.data import DatasetError, load
from mimicd.hub import HubError, check_repo_id, plan_dataset, plan_policy, pull_policy, push
from mimicd.policy import MultiAgentPolicy
from mimicd.pretrained import FILES
from mimicd.sources import resolve_dataset


@pytest.fixture(scope="module")
def folder(trained, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("hub") / "tiny"
    recipe("recipes/export.py")["main"](ExportConfig(run=trained.output_dir, out=str(out)))
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("hub_ds") / "ds"
    write_dataset(root, make_spec(2), [12, 15])
    return root


def test_repo_ids_must_be_user_slash_name():
    for good in ("user/name", "my-org/swap_mimicd.v2", "A1/b"):
        assert check_repo_id(good) == good
    for bad in ("name", "a/b/c", "", "user/", "/name", "us er/name", "user/..", "-x/name"):
        with pytest.raises(ValueError, match="not a Hub repo id of the form user/name"):
            check_repo_id(bad)
    with pytest.raises(ValueError, match="exactly one of --dataset and --policy"):
        PushConfig(repo_id="user/x")
    with pytest.raises(ValueError, match="not a Hub repo id"):
        PushConfig(policy="models/x", repo_id="x")
    with pytest.raises(ValueError, match="not a Hub repo id"):
        PullConfig(dataset="just-a-name")


def _all_files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


def test_a_dataset_push_sends_exactly_its_lerobot_files_and_card(dataset, tmp_path):
    from huggingface_hub.utils import filter_repo_objects

    root = shutil.copytree(dataset, tmp_path / "ds")
    (root / "notes.txt").write_text("not part of the dataset")
    (root / "images").mkdir()
    (root / "images/frame.png").write_bytes(b"png")
    before = {f: (root / f).read_bytes() for f in _all_files(root)}
    upload = plan_dataset(root, "user/tiny", private=True, license="mit", tags=("extra",))
    lerobot = [f for f in before if f == "README.md" or f.startswith(("data/", "meta/"))]
    assert upload.files == sorted(lerobot) and "meta/mimicd_checksums.json" in upload.files
    # what upload_folder selects with these patterns is this list, and nothing else
    assert list(filter_repo_objects(before, allow_patterns=upload.allow_patterns())) == sorted(
        lerobot
    )
    assert upload.repo_type == "dataset" and upload.private is True
    assert upload.card["license"] == "mit"
    assert {"LeRobot", "mimicd", "multi-agent", "extra"} <= set(upload.card["tags"])
    assert (
        upload.card_kwargs["license"] == "mit"
        and "agent_1" in (upload.card_kwargs["dataset_description"])
    )
    assert upload.nbytes == sum(len(before[f]) for f in upload.files)
    assert {f: (root / f).read_bytes() for f in _all_files(root)} == before  # nothing written


def test_a_damaged_dataset_is_refused_before_any_upload(dataset, tmp_path):
    root = shutil.copytree(dataset, tmp_path / "ds")
    frames = next((root / "data").rglob("*.parquet"))
    frames.write_bytes(frames.read_bytes()[:-10])
    with pytest.raises(DatasetError, match=str(frames)):
        plan_dataset(root, "user/tiny")
    with pytest.raises(ValueError, match="not a dataset folder"):
        plan_dataset(tmp_path, "user/tiny")


def test_a_policy_push_sends_its_four_files_only(folder, tmp_path):
    copy = shutil.copytree(folder, tmp_path / "p")
    (copy / "optimizer.pt").write_bytes(b"not shared")
    upload = plan_policy(copy, "user/tiny")
    assert upload.files == list(FILES) and upload.repo_type == "model"
    assert upload.card["library_name"] == "mimicd" and "mimicd" in upload.card["tags"]
    with pytest.raises(ValueError, match=r"not a pretrained-policy folder.*recipes/export\.py"):
        plan_policy(tmp_path, "user/tiny")
    (copy / "model.safetensors").write_bytes(b"\0" * 64)
    with pytest.raises(Exception, match=r"model\.safetensors is truncated or corrupt"):
        plan_policy(copy, "user/tiny")


def test_offline_mode_is_refused_before_anything_is_sent(folder):
    upload = plan_policy(folder, "user/tiny")
    with pytest.raises(HubError, match=r"HF_HUB_OFFLINE is set.*nothing of .* was uploaded"):
        push(upload)


def _push_cli(args: list[str], tmp_path: Path, **env) -> subprocess.CompletedProcess:
    """recipes/push.py as a user runs it, online, with HF_HOME in ``tmp_path`` (no saved token)."""
    base = {k: v for k, v in os.environ.items() if not k.startswith("HF_")}
    base |= {"HF_HOME": str(tmp_path / "hf"), "HF_HUB_OFFLINE": "0", **env}
    return subprocess.run(
        [sys.executable, "recipes/push.py", *args],
        cwd=REPO,
        env=base,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_no_token_or_an_unreachable_hub_is_one_line_before_any_upload(folder, dataset, tmp_path):
    args = ["--policy", str(folder), "--repo_id", "user/tiny"]
    proc = _push_cli(args, tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "error: no Hugging Face token" in proc.stderr and "was uploaded" in proc.stderr
    assert "card: " not in proc.stdout  # the card metadata (kilobytes) on a dry run only
    # a token, but a Hub that does not answer (a closed local port): refused at the token check
    proc = _push_cli(
        ["--dataset", str(dataset), "--repo_id", "user/tiny"],
        tmp_path,
        HF_TOKEN="hf_notarealtoken",
        HF_ENDPOINT="http://127.0.0.1:9",
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "the Hub refused the token or cannot be reached" in proc.stderr
    proc = _push_cli([*args, "--dry_run", "true"], tmp_path)  # needs neither
    assert proc.returncode == 0 and "dry run: nothing was uploaded" in proc.stdout
    assert all(f in proc.stdout for f in FILES) and "card: " in proc.stdout


def _cache(cache: Path, kind: str, repo_id: str, src: Path) -> Path:
    """Lay ``src`` out in ``cache`` as snapshot_download leaves a repo: blobs named by hash,
    a snapshot of symlinks to them, and refs/main naming the snapshot's commit."""
    repo = cache / f"{kind}s--{repo_id.replace('/', '--')}"
    commit = hashlib.sha1(repo_id.encode()).hexdigest()
    snapshot = repo / "snapshots" / commit
    for f in _all_files(src):
        data = (src / f).read_bytes()
        blob = repo / "blobs" / hashlib.sha256(data).hexdigest()
        blob.parent.mkdir(parents=True, exist_ok=True)
        blob.write_bytes(data)
        link = snapshot / f
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(os.path.relpath(blob, link.parent))
    (repo / "refs").mkdir(parents=True, exist_ok=True)
    (repo / "refs/main").write_text(commit)
    return snapshot


def test_pulls_load_from_the_hf_cache_offline(folder, dataset, tmp_path, monkeypatch):
    import torch
    from huggingface_hub import constants

    cache = tmp_path / "hub"
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(cache))
    snapshot = _cache(cache, "model", "user/tiny", folder)
    assert pull_policy("user/tiny") == snapshot
    pulled = MultiAgentPolicy.from_pretrained("hf:user/tiny")
    local = MultiAgentPolicy.from_pretrained(folder)
    want = local.state_dict()
    assert all(torch.equal(v, want[k]) for k, v in pulled.state_dict().items())
    assert MultiAgentPolicy.from_pretrained("user/tiny").state_dict().keys() == want.keys()
    data = _cache(cache, "dataset", "user/ds", dataset)
    assert resolve_dataset("hf:user/ds") == data
    assert load(data).batch_size == load(dataset).batch_size
    with pytest.raises(HubError, match="'user/other' is not in the Hugging Face cache"):
        resolve_dataset("hf:user/other")
    # a damaged file in the cache is refused by name, as a local one is
    link = next((data / "data").rglob("*.parquet"))
    link.resolve().write_bytes(link.resolve().read_bytes()[:-10])
    with pytest.raises(DatasetError, match=link.relative_to(data).as_posix()):
        resolve_dataset("hf:user/ds")


def test_the_pull_recipe_reads_the_cache_it_is_given(folder, tmp_path):
    cache = tmp_path / "hub"
    _cache(cache, "model", "user/tiny", folder)
    env = {**os.environ, "HF_HUB_CACHE": str(cache), "HF_HUB_OFFLINE": "1"}

    def pull(*args: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "recipes/pull.py", *args]
        return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)

    proc = pull("--policy", "user/tiny")
    assert proc.returncode == 0, proc.stderr
    assert "user/tiny: mimicd policy of agents agent_0, agent_1" in proc.stdout
    assert "--checkpoint hf:user/tiny" in proc.stdout
    missing = pull("--dataset", "user/none")
    assert missing.returncode == 2 and "HF_HUB_OFFLINE is set" in missing.stderr
    assert json.loads((folder / "config.json").read_text())["mimicd_pretrained"] == 1
