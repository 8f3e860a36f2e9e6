"""Sharing on the Hugging Face Hub: push a dataset or a pretrained policy, pull one back.

Datasets go through LeRobot's own ``LeRobotDataset.push_to_hub`` (its card, tags, license and
codebase-version tag); pretrained-policy folders (:mod:`mimicd.pretrained`) through
``huggingface_hub``'s ``upload_folder``, one commit. What is pushed is decided first, offline,
by :func:`plan_dataset` / :func:`plan_policy`: the folder is read back the way training and
evaluation read it (a damaged or foreign folder is refused here), and the exact files and card
metadata are fixed. :func:`push` then checks that the Hub can be reached with a token before the
first request that writes, and uploads exactly the planned files (each passed as its own
``allow_patterns`` entry).

Pulling downloads into the Hugging Face cache (``HF_HUB_CACHE``) with ``snapshot_download`` and
loads from there; a repo already in the cache loads offline. Recipes and configs name a Hub repo
as ``hf:USER/NAME`` wherever they take a dataset or a policy folder.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass, field
from pathlib import Path

from mimicd.config.hub import check_repo_id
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


@dataclass
class Upload:
    """What a push sends: the repo, and the files of ``folder`` (POSIX paths relative to it)."""

    kind: str  # "dataset" or "policy"
    repo_id: str
    folder: Path
    files: list[str]
    card: dict  # the card's metadata (its YAML header) as the Hub will show it
    private: bool | None = None
    card_kwargs: dict = field(default_factory=dict)  # dataset: LeRobot's card arguments

    @property
    def repo_type(self) -> str:
        return "dataset" if self.kind == "dataset" else "model"

    @property
    def url(self) -> str:
        prefix = "datasets/" if self.kind == "dataset" else ""
        return f"https://huggingface.co/{prefix}{self.repo_id}"

    @property
    def nbytes(self) -> int:
        return sum((self.folder / f).stat().st_size for f in self.files)

    def allow_patterns(self) -> list[str]:
        """One pattern per planned file, escaped: the upload matches these files and no other."""
        return [glob.escape(f) for f in self.files]

    def describe(self, card: bool = True) -> str:
        """What goes where: the files and their size, and with ``card`` the card metadata."""
        lines = [
            f"{self.kind} {self.folder} -> {self.url}"
            f"{' (private)' if self.private else ''}: {len(self.files)} files, "
            f"{self.nbytes / 1e6:.1f} MB",
        ]
        if card:
            lines.append("card: " + ", ".join(f"{k}={v}" for k, v in sorted(self.card.items())))
        return "\n".join(lines + [f"  {f}" for f in self.files])


def _listing(folder: Path, parts: tuple[str, ...]) -> list[str]:
    """The files of ``folder`` under ``parts`` that ``upload_folder`` would send (its own
    filter, with its defaults and LeRobot's ``images/`` left out)."""
    from huggingface_hub.utils import filter_repo_objects
    from huggingface_hub.utils._paths import DEFAULT_IGNORE_PATTERNS

    files = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())
    ignore = ["images/", *DEFAULT_IGNORE_PATTERNS]
    return list(filter_repo_objects(files, allow_patterns=list(parts), ignore_patterns=ignore))


def plan_dataset(
    folder: str | Path,
    repo_id: str,
    private: bool | None = None,
    license: str | None = None,
    tags: tuple[str, ...] = (),
) -> Upload:
    """The push of the mimicd dataset ``folder``: it is verified and read first (its checksums,
    every frame); ``license`` and ``tags`` add to those of its own card."""
    from lerobot.datasets.io_utils import load_info
    from lerobot.datasets.utils import create_lerobot_dataset_card

    from mimicd.data import load
    from mimicd.data.lerobot_io import card_fields

    folder = Path(folder)
    check_repo_id(repo_id)
    if not (folder / "meta/info.json").is_file():
        raise ValueError(f"{folder} is not a dataset folder (no meta/info.json)")
    load(folder)  # the seal, episodes, tasks and every frame, as training reads them
    kwargs = card_fields(folder)
    kwargs["tags"] = list(dict.fromkeys([*kwargs["tags"], *tags]))
    kwargs["license"] = license or kwargs["license"]
    card = create_lerobot_dataset_card(dataset_info=load_info(folder), repo_id=repo_id, **kwargs)
    files = _listing(folder, DATASET_PARTS)
    return Upload("dataset", repo_id, folder, files, card.data.to_dict(), private, kwargs)


def plan_policy(folder: str | Path, repo_id: str, private: bool | None = None) -> Upload:
    """The push of the pretrained-policy ``folder``: its four files, after the policy has been
    rebuilt from them (so what is shared loads)."""
    from huggingface_hub import ModelCard

    from mimicd import pretrained
    from mimicd.run import load_policy

    folder = Path(folder)
    check_repo_id(repo_id)
    if not pretrained.is_pretrained(folder):
        raise ValueError(
            f"{folder} is not a pretrained-policy folder (it needs {pretrained.CONFIG} and "
            f"{pretrained.WEIGHTS}); make one from a training run with recipes/export.py"
        )
    load_policy(folder)  # config, dataset spec, statistics and weights fit together
    missing = [f for f in pretrained.FILES if not (folder / f).is_file()]
    if missing:
        raise ValueError(f"{folder} lacks {missing}; re-export it with recipes/export.py")
    card = ModelCard.load(folder / pretrained.CARD).data.to_dict()
    return Upload("policy", repo_id, folder, list(pretrained.FILES), card, private)


def offline() -> bool:
    """Whether Hub access is switched off (``HF_HUB_OFFLINE``, read now, not at import)."""
    from huggingface_hub import constants

    flag = os.environ.get("HF_HUB_OFFLINE") or os.environ.get("TRANSFORMERS_OFFLINE") or ""
    return constants.HF_HUB_OFFLINE or flag.upper() in {"1", "ON", "YES", "TRUE"}


def preflight(upload: Upload, token: str | None = None) -> str:
    """Check, before anything is written, that the Hub is on, a token is there and the Hub
    accepts it; returns the account name."""
    from huggingface_hub import HfApi, get_token

    what = f"nothing of {upload.folder} was uploaded"
    if offline():
        raise HubError(f"HF_HUB_OFFLINE is set, so the Hub cannot be reached; {what}")
    token = token or get_token()
    if not token:
        raise HubError(
            "no Hugging Face token: log in with `hf auth login` or set HF_TOKEN (a token with "
            f"write access); {what}"
        )
    try:
        return HfApi(token=token).whoami()["name"]
    except _network_errors() as e:
        raise HubError(
            f"the Hub refused the token or cannot be reached ({type(e).__name__}: {e}); {what}"
        ) from e


def push(upload: Upload, token: str | None = None) -> str:
    """Upload ``upload`` (after :func:`preflight`); returns the repo's URL."""
    from huggingface_hub import HfApi

    preflight(upload, token)
    api = HfApi(token=token)
    try:
        if upload.kind == "dataset":
            from lerobot.datasets.lerobot_dataset import LeRobotDataset

            dataset = LeRobotDataset(upload.repo_id, root=upload.folder)
            dataset.push_to_hub(
                private=upload.private, allow_patterns=upload.allow_patterns(), **upload.card_kwargs
            )
        else:
            api.create_repo(upload.repo_id, private=upload.private, exist_ok=True)
            api.upload_folder(
                repo_id=upload.repo_id,
                folder_path=upload.folder,
                allow_patterns=upload.allow_patterns(),
                commit_message=f"mimicd policy from {upload.folder.name}",
            )
    except _network_errors() as e:
        raise HubError(f"pushing {upload.folder} to {upload.repo_id} failed: {e}") from e
    return upload.url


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
    from mimicd import pretrained

    path = _download(repo_id, "model", revision, list(pretrained.FILES))
    if not pretrained.is_pretrained(path):
        raise HubError(f"{repo_id!r} is not a mimicd pretrained policy (no config.json/weights)")
    return path


def pull_dataset(repo_id: str, revision: str | None = None) -> Path:
    """A dataset from the Hub, in the HF cache, verified (checksums, frames) before use."""
    from mimicd.data import read_info

    path = _download(repo_id, "dataset", revision, list(DATASET_PARTS))
    read_info(path)
    return path
