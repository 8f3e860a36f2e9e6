"""Sharing on the Hugging Face Hub: the push and pull recipes (mimicd.hub)."""

from __future__ import annotations

import re
from dataclasses import dataclass

# user/name: what the Hub accepts for a namespace and a repo name (letters, digits, -, _, .)
_REPO_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*/[A-Za-z0-9][A-Za-z0-9_.-]*$")


def check_repo_id(repo_id: str) -> str:
    """``repo_id`` itself if it has the Hub's ``user/name`` form, else a :class:`ValueError`."""
    if not isinstance(repo_id, str) or not _REPO_ID.match(repo_id) or ".." in repo_id:
        raise ValueError(
            f"{repo_id!r} is not a Hub repo id of the form user/name (letters, digits, '-', "
            "'_' and '.', one '/')"
        )
    return repo_id


def _one_of(cfg, what: str) -> None:
    given = [name for name in ("dataset", "policy") if getattr(cfg, name)]
    if len(given) != 1:
        got = given or "none"
        raise ValueError(f"give exactly one of --dataset and --policy ({what}), got {got}")


@dataclass
class PushConfig:
    """``recipes/push.py``: a dataset or a pretrained-policy folder -> a Hub repo."""

    dataset: str | None = None  # a mimicd dataset folder, pushed with LeRobotDataset.push_to_hub
    policy: str | None = None  # a pretrained-policy folder (recipes/export.py makes one)
    repo_id: str = ""  # USER/NAME (or ORG/NAME) on the Hub
    private: bool = False  # create the repo private (an existing repo keeps its visibility)
    license: str | None = None  # dataset card license (default: the dataset's own, if any)
    tags: tuple[str, ...] = ()  # extra dataset card tags
    dry_run: bool = False  # print the files and card that would be uploaded; needs no token

    def __post_init__(self):
        _one_of(self, "the folder to push")
        if not self.repo_id:
            raise ValueError("give --repo_id USER/NAME, the Hub repo to push to")
        check_repo_id(self.repo_id)
        if self.policy and (self.license or self.tags):
            raise ValueError(
                "--license and --tags are dataset card fields; a policy's card is its README.md"
            )


@dataclass
class PullConfig:
    """``recipes/pull.py``: a Hub repo -> the Hugging Face cache, loaded and checked."""

    dataset: str | None = None  # USER/NAME of a mimicd dataset on the Hub
    policy: str | None = None  # USER/NAME of a mimicd pretrained policy on the Hub
    revision: str | None = None  # branch, tag or commit (default: main)

    def __post_init__(self):
        _one_of(self, "the repo id to pull")
        check_repo_id(self.dataset or self.policy)
