"""Swap diagnostics beyond the paper's metrics: meetings, next-waypoint error, EMD by mode.

    # same-side approaches in stored rollouts: who gave way, and how many collided
    uv run python recipes/diagnose.py --diagnostic meetings \
        --trajectories outputs/eval/RUN/trajectories.npz
    uv run python recipes/diagnose.py --diagnostic meetings \
        --trajectories $MIMICD_REFERENCE/swap_sampled.npz --methods ours,vanillaCTDE
    # the meeting without the approach: same-side demos restarted at t and rolled out
    uv run python recipes/diagnose.py --diagnostic closed_loop --checkpoint RUN --start_t 38,42
    # teacher-forced: how far the first planned waypoint lands from the demonstrated one
    uv run python recipes/diagnose.py --diagnostic next_waypoint --checkpoint RUN --phases 0,10,40
    # where a Fréchet-EMD comes from: each agent's transport cost split by swap mode
    uv run python recipes/diagnose.py --diagnostic emd_by_mode \
        --trajectories $MIMICD_REFERENCE/swap_sampled.npz --methods ours

What each one measures is in :mod:`mimicd.diagnostics`. ``emd_by_mode`` compares against the
official expert set (``$MIMICD_REFERENCE``).
"""

from __future__ import annotations

import numpy as np

from mimicd.config import DiagnoseConfig, parse_seeds

# torch and the library's diagnostics are imported inside the functions that use them, so that
# --help and a bad flag answer at once.


def meetings(cfg: DiagnoseConfig) -> None:
    from mimicd import diagnostics as diag
    from mimicd.navigation_evaluation import load_arrays

    arrays = {
        f"{m}_seed{s}": t
        for m, v in load_arrays(cfg.trajectories, cfg.methods, cfg.seeds).items()
        for s, t in v
    }
    if len(arrays) > 1:  # every array together, as one set of episodes
        arrays["(all arrays)"] = np.concatenate(list(arrays.values()))
    for name, trajs in arrays.items():
        r = diag.stored_meetings(trajs, cfg.side_t, cfg.threshold)
        print(
            f"{name}: {r['same_side']} of {r['episodes']} episodes on the same side at "
            f"t = {cfg.side_t}; of those, {r['same_side_collided']} collided and "
            f"{r['same_side_gave_way']} had an agent give way (all collisions: {r['collided']})"
        )
        gave = ", ".join(
            f"{k} {r[f'same_side_{k}_gave_way']} ({r[f'same_side_{k}_gave_way_collided']})"
            for k in diag.GAVE_WAY
        )
        print(
            f"  gave way (collided): {gave}; a lone yielder first beyond |y| = "
            f"{diag.YIELD_Y:g} at t = {r['lone_yielder_first_out_t']:.1f}"
        )


def closed_loop(cfg: DiagnoseConfig, policy, data) -> None:
    from mimicd import diagnostics as diag

    for t0 in parse_seeds(cfg.start_t):
        r = diag.closed_loop_meetings(
            policy, data, t0, cfg.steps, cfg.repeats, cfg.samples, cfg.threshold, cfg.seed
        )
        print(
            f"t = {t0}: {r['meetings']} meetings, collided {r['collided']:.2f}, gave way "
            f"agent_0 {r['agent0_gave_way']:.2f} / agent_1 {r['agent1_gave_way']:.2f}; "
            "teacher-forced plans giving way when the demo has that agent give way / the other: "
            + ", ".join(
                f"agent_{i} {r[f'tf_agent{i}_when_it_yields']:.2f} / "
                f"{r[f'tf_agent{i}_when_other_yields']:.2f} (decisiveness "
                f"{r[f'tf_agent{i}_decisiveness']:.2f})"
                for i in (0, 1)
            ),
            flush=True,
        )


def next_waypoint(cfg: DiagnoseConfig, policy, data) -> None:
    from mimicd import diagnostics as diag

    r = diag.next_waypoint_error(policy, data, cfg.n, cfg.seed)
    print(
        f"next-waypoint error median {r['error_median']:.3f}, p90 {r['error_p90']:.3f} "
        f"(demonstrated step median {r['step_median']:.3f}; {cfg.n} frames)"
    )
    for t in parse_seeds(cfg.phases) if cfg.phases else []:
        bias = diag.along_track_bias(policy, data, t, cfg.seed)
        print(f"  t = {t}: along-track error per agent (median) {bias}")


def emd_by_mode(cfg: DiagnoseConfig) -> None:
    from mimicd import diagnostics as diag
    from mimicd.navigation_evaluation import load_arrays, official_reference
    from mimicd.reference import require_reference_dir

    runs = load_arrays(cfg.trajectories, cfg.methods, cfg.seeds)
    arrays = [t for v in runs.values() for _, t in v]
    names = [f"{m}, seed {s}" for m, v in runs.items() for s, _ in v]
    r = diag.emd_by_mode(arrays, official_reference("swap", require_reference_dir()))
    print(f"{'array':>22s}  EMD agent_0  agent_1")
    for k, name in enumerate(names):
        print(f"{name:>22s}  {r['emd'][0][k]:11.4f}  {r['emd'][1][k]:7.4f}")
    for a in (0, 1):
        print(f"\nagent_{a}: pooled EMD {np.mean(r['emd'][a]):.4f}, split by mode")
        print("mode  expert share  share  mean cost  contribution")
        for m in r["modes"][a]:
            print(
                f"{m['mode']:4d}  {m['reference_share']:12.2f}  {m['share']:5.3f}  "
                f"{m['mean_cost']:9.3f}  {m['contribution']:12.3f}"
            )


def main(cfg: DiagnoseConfig) -> None:
    import torch

    from mimicd.data import load
    from mimicd.hardware import available_cores
    from mimicd.policy import load_policy
    from mimicd.sources import resolve_dataset

    torch.set_num_threads(cfg.threads or available_cores())
    if cfg.diagnostic == "meetings":
        return meetings(cfg)
    if cfg.diagnostic == "emd_by_mode":
        return emd_by_mode(cfg)
    policy, run = load_policy(cfg.checkpoint)
    data = load(resolve_dataset(cfg.dataset or run.datasets[0]))
    if cfg.diagnostic == "closed_loop":
        return closed_loop(cfg, policy, data)
    return next_waypoint(cfg, policy, data)


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, DiagnoseConfig)
