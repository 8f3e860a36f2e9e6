"""Swap diagnostics: meetings, teacher-forced waypoints, EMD by mode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mimicd import diagnostics as diag
from mimicd.config import DiagnoseConfig, MultiAgentPolicyConfig
from mimicd.data import compute_stats, load, read_info
from mimicd.metrics import frechet_emd
from mimicd.policy import make_policy

SWAP = Path(__file__).resolve().parents[1] / "datasets/swap_expert"


def pair(y0: float, y1: float, yield0: bool, yield1: bool, t: int = 60) -> np.ndarray:
    """Two agents crossing x in opposite directions at heights y0, y1; a yielder swings out."""
    x = np.linspace(0, 20, t)
    a = np.stack([x, np.full(t, y0)], -1)
    b = np.stack([x[::-1], np.full(t, y1)], -1)
    if yield0:
        a[20:, 1] = 6.0 * np.sign(y0)
    if yield1:
        b[20:, 1] = 6.0 * np.sign(y1)
    return np.stack([a, b])  # [2, T, 2]


def test_stored_meetings_count_who_gave_way_and_the_collisions():
    trajs = np.stack(
        [
            pair(1.0, 1.0, True, False),  # same side, agent_0 gives way
            pair(1.0, 1.5, False, False),  # same side, nobody: they collide (0.5 apart)
            pair(1.0, -1.0, False, False),  # opposite sides: not a meeting
            pair(-1.0, -1.0, False, True),  # same side, agent_1 gives way
        ]
    )
    r = diag.stored_meetings(trajs, side_t=35, threshold=0.75)
    assert (r["episodes"], r["same_side"], r["same_side_collided"]) == (4, 3, 1)
    assert [r[f"same_side_{k}_gave_way"] for k in diag.GAVE_WAY] == [1, 1, 0, 1]
    assert r["same_side_neither_gave_way_collided"] == 1 and r["lone_yielder_first_out_t"] == 20
    with pytest.raises(ValueError, match="T > 35"):
        diag.stored_meetings(trajs[:, :, :30], side_t=35, threshold=0.75)


def test_emd_by_mode_splits_the_exact_emd():
    rng = np.random.default_rng(0)
    ref = np.stack([pair(rng.normal(), rng.normal(), k % 2 == 0, k % 3 == 0) for k in range(12)])
    gen = [ref[::-1] + rng.normal(0, 0.3, ref.shape), ref + rng.normal(0, 0.5, ref.shape)]
    r = diag.emd_by_mode(gen, ref)
    for a in (0, 1):
        for k, g in enumerate(gen):
            assert r["emd"][a][k] == pytest.approx(frechet_emd(ref[:, a], g[:, a]), rel=1e-9)
        pooled = sum(m["contribution"] for m in r["modes"][a])
        assert pooled == pytest.approx(np.mean(r["emd"][a]), rel=1e-9)
        assert sum(m["share"] for m in r["modes"][a]) == pytest.approx(1.0)


def test_teacher_forced_diagnostics_run_on_a_policy():
    data = load(SWAP)
    policy = make_policy(
        MultiAgentPolicyConfig(method="bc"), read_info(SWAP).spec, compute_stats(data), data
    )
    policy.eval()
    r = diag.next_waypoint_error(policy, data, n=50, seed=0)
    assert 0.15 < r["step_median"] < 0.35 and r["error_median"] > 0  # the demos' step is ~0.23
    assert len(diag.along_track_bias(policy, data, 10, seed=0)) == 2
    meet = diag.closed_loop_meetings(policy, data, 38, 3, 1, 2, 2.7, 0)
    assert meet["meetings"] > 0 and 0 <= meet["collided"] <= 1
    with pytest.raises(ValueError, match="needs --checkpoint"):
        DiagnoseConfig(diagnostic="closed_loop")
