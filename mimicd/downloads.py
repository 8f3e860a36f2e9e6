"""Pulling from the Hugging Face Hub: a dataset or a pretrained policy, downloaded into the
Hugging Face cache (``HF_HUB_CACHE``) with ``snapshot_download`` and read from there; a repo
already in the cache loads offline. Recipes and configs name a Hub repo as ``hf:USER/NAME``
wherever they take a dataset or a policy folder (:mod:`mimicd.sources` resolves it).
Pushing is :mod:`mimicd.hub`.
"""

from __future__ import annotations

import os
from pathlib import Path

from mimicd import pretrained
from mimicd.config.hub import check_repo_id
from mimicd.data.reader import read_info
from mimicd.errors import HubError

HUB_PREFIX = "hf:"


# LeRobot's push leaves out image folders; huggingface_hub never commits .git or its cache
DATASET_PARTS = ("README.md", "data/", "meta/", "videos/")


def _network_errors() -> tuple[type[BaseException], ...]:
    """What a Hub request raises when the Hub refuses it or cannot be reached."""
    import httpx
    from huggingface_hub.errors import HfHubHTTPError, LocalEntryNotFoundError

    return HfHubHTTPError, LocalEntryNotFoundError, httpx.HTTPError, OSError, ValueError


def hub_repo(name: str | Path) -> str | None:
    """The repo id of ``hf:USER/NAME`` (checked), or None for anything else."""
    text = str(name)
    return check_repo_id(text[len(HUB_PREFIX) :]) if text.startswith(HUB_PREFIX) else None


def offline() -> bool:
    """Whether Hub access is switched off (``HF_HUB_OFFLINE``, read now, not at import)."""
    from huggingface_hub import constants

    flag = os.environ.get("HF_HUB_OFFLINE") or os.environ.get("TRANSFORMERS_OFFLINE") or ""
    return constants.HF_HUB_OFFLINE or flag.upper() in {"1", "ON", "YES", "TRUE"}


def _download(repo_id: str, repo_type: str, revision: str | None, patterns=None) -> Path:
    from huggingface_hub import snapshot_download

    check_repo_id(repo_id)
    try:
        path = snapshot_download(
            repo_id, repo_type=repo_type, revision=revision, allow_patterns=patterns
        )
    except _network_errors() as e:
        why = (
            "HF_HUB_OFFLINE is set, so it cannot be downloaded"
            if offline()
            else "it cannot be downloaded from the Hub"
        )
        raise HubError(
            f"the {repo_type} {repo_id!r} is not in the Hugging Face cache and {why} "
            f"({type(e).__name__}: {e})"
        ) from e
    return Path(path)


def pull_policy(repo_id: str, revision: str | None = None) -> Path:
    """A pretrained-policy folder from the Hub (its four files only), in the HF cache."""
    path = _download(repo_id, "model", revision, list(pretrained.FILES))
    if not pretrained.is_pretrained(path):
        raise HubError(f"{repo_id!r} is not a mimicd pretrained policy (no config.json/weights)")
    return path


def pull_dataset(repo_id: str, revision: str | None = None) -> Path:
    """A dataset from the Hub, in the HF cache, verified (checksums, frames) before use."""
    path = _download(repo_id, "dataset", revision, list(DATASET_PARTS))
    read_info(path)
    return path
