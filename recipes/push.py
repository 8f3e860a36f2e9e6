"""Share a dataset or a pretrained policy on the Hugging Face Hub.

    # a dataset, through LeRobotDataset.push_to_hub (card, tags, license, version tag)
    uv run python recipes/push.py --dataset datasets/swap_expert --repo_id USER/swap_expert
    # a pretrained-policy folder (recipes/export.py makes one), through upload_folder
    uv run python recipes/push.py --policy models/swap_mimicd --repo_id USER/swap_mimicd \
        --private true
    # what would be uploaded (files, sizes, card metadata), without a token or the network
    uv run python recipes/push.py --policy models/swap_mimicd --repo_id USER/swap_mimicd \
        --dry_run true

The folder is read back first the way training or evaluation reads it, so a damaged dataset or a
folder that is not a policy is refused before anything is sent. A push needs a token with write
access (``hf auth login``, or ``HF_TOKEN``) and fails with one line, before the first upload,
when there is none, when ``HF_HUB_OFFLINE`` is set, or when the Hub refuses the token. What was
pushed is pulled back with ``recipes/pull.py``, or named ``hf:USER/NAME`` wherever a dataset
(``--dataset``) or a policy (``--checkpoint``, ``--init_from``) is given.
"""

from __future__ import annotations

from mimicd.config import PushConfig


def main(cfg: PushConfig):
    from mimicd.hub import plan_dataset, plan_policy, push  # torch: not for --help

    if cfg.dataset:
        upload = plan_dataset(cfg.dataset, cfg.repo_id, cfg.private, cfg.license, cfg.tags)
    else:
        upload = plan_policy(cfg.policy, cfg.repo_id, cfg.private)
    print(upload.describe(card=cfg.dry_run))  # the card metadata (kilobytes) on a dry run only
    if cfg.dry_run:
        print("dry run: nothing was uploaded")
        return upload
    url = push(upload)
    print(f"pushed to {url}")
    return upload


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, PushConfig)
