"""Export a training run as a pretrained-policy folder: config.json, model.safetensors,
dataset.json (agents, scene, normaliser statistics) and a README.md model card.

    uv run python recipes/export.py --run outputs/train/swap_mimicd --out models/swap_mimicd
    # replace a shipped model by a longer-trained one, in place
    uv run python recipes/export.py --run RUN --out models/swap_mimicd --overwrite true
    # a run trained on outputs/demos, whose demos now ship in datasets/demos
    uv run python recipes/export.py --run RUN --out models/NAME --dataset datasets/demos
    # one agent as a LeRobot policy (type "mimicd"): LeRobot's pretrained_model folder, which
    # make_policy / PreTrainedPolicy.from_pretrained load once lerobot_policy_mimicd is installed
    uv run python recipes/export.py --run models/swap_mimicd --agent agent_0 --lerobot OUT

The folder is what ``evaluate.py --checkpoint``, ``train.py --init_from`` (weights and EMA, a
fresh optimizer) and ``MultiAgentPolicy.from_pretrained`` accept; it holds JSON and safetensors
only. The card lists the run's data, budget and wall time, and its results where the run folder
holds an evaluation (``table.md``, as ``reproduce.py`` writes one).
"""

from __future__ import annotations

from mimicd.config import ExportConfig


def main(cfg: ExportConfig):
    if cfg.lerobot is not None:
        from lerobot_policy_mimicd.export import export_agent

        out = export_agent(cfg.run, cfg.agent, cfg.lerobot, ema=cfg.ema, overwrite=cfg.overwrite)
        print(f"wrote {out}: agent {cfg.agent} as a LeRobot policy (type mimicd)")
        return out
    from mimicd.export import export  # torch: imported where the work starts, not for --help

    out = export(cfg.run, cfg.out, ema=cfg.ema, overwrite=cfg.overwrite, dataset=cfg.dataset)
    print(f"wrote {out}: " + ", ".join(sorted(p.name for p in out.iterdir())))
    return out


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, ExportConfig)
