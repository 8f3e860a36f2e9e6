"""Download a dataset or a pretrained policy from the Hugging Face Hub and check that it loads.

    uv run python recipes/pull.py --policy USER/swap_mimicd
    uv run python recipes/pull.py --dataset USER/swap_expert --revision v3.0

Files go to the Hugging Face cache (``HF_HUB_CACHE``, by default ``~/.cache/huggingface/hub``)
and are read from there: a policy is rebuilt from its folder, a dataset is verified (checksums,
episodes, every frame). A repo already in the cache loads with ``HF_HUB_OFFLINE=1``. The same
repos are named ``hf:USER/NAME`` in the other recipes, which pull them the same way:

    uv run python recipes/evaluate.py --checkpoint hf:USER/swap_mimicd --seeds 0 \
        --reference datasets/swap_expert
    uv run python recipes/train.py --dataset hf:USER/swap_expert --output_dir outputs/train/mine
"""

from __future__ import annotations

from mimicd.config import PullConfig


def main(cfg: PullConfig):
    from mimicd.downloads import pull_dataset, pull_policy  # torch: not for --help

    if cfg.policy:
        from mimicd.policy import load_policy

        path = pull_policy(cfg.policy, cfg.revision)
        policy, run = load_policy(path)
        agents = ", ".join(getattr(a, "name", str(a)) for a in policy.agents)
        print(f"{cfg.policy}: {run.policy.label} policy of agents {agents} at {path}")
        print(f"evaluate it: uv run python recipes/evaluate.py --checkpoint hf:{cfg.policy}")
        return path
    from mimicd.data import load, read_info

    path = pull_dataset(cfg.dataset, cfg.revision)
    info = read_info(path)
    frames = load(path)
    print(
        f"{cfg.dataset}: {info.num_episodes} episodes, {frames.batch_size[0]} frames, agents "
        f"{info.spec.agent_names} at {path}"
    )
    print(f"train on it: uv run python recipes/train.py --dataset hf:{cfg.dataset} ...")
    return path


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, PullConfig)
