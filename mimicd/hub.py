"""Sharing on the Hugging Face Hub: push a dataset or a pretrained policy.

Datasets go through LeRobot's own ``LeRobotDataset.push_to_hub`` (its card, tags, license and
codebase-version tag); pretrained-policy folders (:mod:`mimicd.pretrained`) through
``huggingface_hub``'s ``upload_folder``, one commit. What is pushed is decided first, offline,
by :func:`plan_dataset` / :func:`plan_policy`: the folder is read back the way training and
evaluation read it (a damaged or foreign folder is refused here), and the exact files and card
metadata are fixed. :func:`push` then checks that the Hub can be reached with a token before the
first request that writes, and uploads exactly the planned files (each passed as its own
``allow_patterns`` entry).

Pulling is :mod:`mimicd.downloads` (its functions are importable from here too).
"""

from __future__ import annotations

import glob
from dataclasses import dataclass, field
from pathlib import Path

from mimicd import pretrained
from mimicd.config.hub import check_repo_id
from mimicd.data import load
from mimicd.data.lerobot_io import card_fields
from mimicd.downloads import (  # noqa: F401  (the pull side, importable from here as before)
    DATASET_PARTS,
    HUB_PREFIX,
    _network_errors,
    hub_repo,
    offline,
    pull_dataset,
    pull_policy,
)
from mimicd.errors import HubError
from mimicd.policy import load_policy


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
