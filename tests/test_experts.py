"""Scripted experts and the collector: constraints, modes, seeds, parallel and resumed runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mimicd.collect import collect, episode_seed
from mimicd.config import CollectConfig
from mimicd.data import load, read_info, recover
from mimicd.envs.experts import ExpertFailure, RoadExpert, SwapExpert
from mimicd.modes import swap_mode_task, swap_modes
from mimicd.workers import WorkerDied

REPO = Path(__file__).resolve().parents[1]
DATASETS = REPO / "datasets"


def swap_violations(paths: np.ndarray) -> dict[str, float]:
    """Smallest obstacle distance, pairwise distance and largest |y| of ``[..., 2, T, 2]``."""
    obstacle = np.linalg.norm(paths - np.array([10.0, 0.0]), axis=-1).min()
    pair = np.linalg.norm(paths[..., 0, :, :] - paths[..., 1, :, :], axis=-1).min()
    return {
        "obstacle": float(obstacle),
        "pair": float(pair),
        "y": float(np.abs(paths[..., 1]).max()),
    }


def road_min_pair(paths: np.ndarray) -> float:
    pairs = [(0, 1), (0, 2), (1, 2)]
    return min(
        float(np.linalg.norm(paths[..., i, :, :] - paths[..., j, :, :], axis=-1).min())
        for i, j in pairs
    )


def test_swap_expert_reaches_every_mode_within_the_constraints():
    expert = SwapExpert()
    for episode in range(6):
        demo = expert.demonstrate(episode, seed=episode_seed(0, episode, 0))
        p = demo.paths
        assert p.shape == (2, 100, 2) and p.dtype == np.float32
        v = swap_violations(p)
        assert v["obstacle"] >= 4 - 1e-3 and v["pair"] >= 3 - 1e-3 and v["y"] <= 7 + 1e-3
        assert int(swap_modes(p[0], p[1])) == episode + 1
        assert demo.task == swap_mode_task(episode + 1)
        assert np.linalg.norm(np.diff(p, axis=1), axis=-1).max() <= 0.5 + 1e-3
    again = expert.demonstrate(3, seed=episode_seed(0, 3, 0))
    assert np.array_equal(again.paths, expert.demonstrate(3, episode_seed(0, 3, 0)).paths)


def test_road_expert_keeps_clearance_and_varies_the_order():
    expert = RoadExpert()
    orders = set()
    for episode in range(12):
        for attempt in range(30):
            try:
                demo = expert.demonstrate(episode, episode_seed(0, episode, attempt))
                break
            except ExpertFailure as e:
                assert "solver" in str(e)
        assert road_min_pair(demo.paths) >= 0.75 - 1e-3
        orders.add(tuple(demo.info["order"]))
        assert demo.task == RoadExpert.order_task(tuple(demo.info["order"]))
    assert len(orders) >= 4  # not one fixed pattern


def test_collect_is_deterministic_across_workers(tmp_path):
    one = collect(CollectConfig("swap", 4, tmp_path / "one", workers=1, progress=False))
    two = collect(CollectConfig("swap", 4, tmp_path / "two", workers=2, progress=False))
    assert one.episodes == two.episodes == 4 and one.written == 4
    assert (load(tmp_path / "one") == load(tmp_path / "two")).all()
    log = [
        json.loads(x) for x in (tmp_path / "one/meta/mimicd_collect.jsonl").read_text().splitlines()
    ]
    assert [r["episode"] for r in log] == [0, 1, 2, 3]
    assert log[2]["seed"] == episode_seed(0, 2, log[2]["attempts"] - 1)
    card = (tmp_path / "one/README.md").read_text()
    assert "SwapExpert" in card and "task_histogram" in card
    with pytest.raises(FileExistsError, match="already exists"):
        collect(CollectConfig("swap", 4, tmp_path / "one", progress=False))
    with pytest.raises(ValueError, match="resume with the same --env and --seed"):
        collect(CollectConfig("swap", 5, tmp_path / "one", seed=1, resume=True, progress=False))


def test_paired_starts_demonstrate_every_start_in_each_mode(tmp_path):
    from mimicd.data.provenance import collected_seeds

    out = tmp_path / "paired"
    collect(CollectConfig("swap", 8, out, progress=False, paired_starts=True, seed=3))
    log = [json.loads(x) for x in (out / "meta/mimicd_collect.jsonl").read_text().splitlines()]
    modes = len(SwapExpert().modes)
    for r in log:  # episodes i*M .. i*M+M-1 draw from the seeds of start i, each its own mode
        assert r["seed"] == episode_seed(3, r["episode"] // modes, r["attempts"] - 1)
    assert len({r["task"] for r in log[:modes]}) == modes  # one start, every mode
    data = load(out)
    first = data["frame"] == 0
    start = data["agents", "observation", "state"][first]  # [episodes, 2, 2]
    goal = data["agents", "observation", "goal"][first]
    same = [r["episode"] for r in log[:modes] if r["seed"] == log[0]["seed"]]
    assert len(same) >= 2  # a retried attempt may move one episode of the pair
    for e in same:
        assert (start[e] == start[same[0]]).all() and (goal[e] == goal[same[0]]).all()
    assert not (start[modes] == start[0]).all()  # the next start is another
    want = {episode_seed(3, r["episode"] // modes, a) for r in log for a in range(r["attempts"])}
    assert collected_seeds(out) == want  # the held-out check sees the paired seeds
    with pytest.raises(ValueError, match="resume with the same --paired_starts"):
        collect(CollectConfig("swap", 9, out, resume=True, progress=False, seed=3))
    with pytest.raises(ValueError, match="expert's mode follows from the start"):
        collect(CollectConfig("road", 2, tmp_path / "road", progress=False, paired_starts=True))


def test_killed_collection_resumes_to_exactly_the_requested_episodes(tmp_path):
    out = tmp_path / "killed"
    args = [
        sys.executable,
        "recipes/collect.py",
        "--env",
        "swap",
        "--n_episodes",
        "10",
        "--out",
        str(out),
        "--progress",
        "false",
    ]
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    log = out / "meta/mimicd_collect.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline:
        if log.exists() and len(log.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    recover(out)  # the completed episodes; reading alone would refuse the folder
    partial = read_info(out).num_episodes
    assert 2 <= partial < 10
    done = collect(
        CollectConfig("swap", 10, out, resume=True, progress=False)
    )  # resumed in process
    assert (done.episodes, done.written) == (10, 10 - partial)
    ref = collect(CollectConfig("swap", 10, tmp_path / "ref", progress=False))
    assert ref.episodes == 10
    got, want = load(out), load(tmp_path / "ref")
    assert got.batch_size == want.batch_size and (got == want).all()  # none missing or repeated
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert [r["episode"] for r in lines] == list(range(10))


def _spawned_workers() -> list[int]:
    """The pids of this process's spawned worker processes."""
    found = subprocess.run(
        ["pgrep", "-P", str(os.getpid()), "-f", "spawn_main"], capture_output=True, text=True
    )
    return [int(p) for p in found.stdout.split()]


def test_a_killed_worker_stops_the_collection_at_once_and_resume_completes_it(tmp_path):
    """A collection worker that dies (here SIGKILL, as the OOM killer sends it) raises within
    seconds, naming the episodes in flight, instead of hanging the run; ``resume`` then
    completes exactly the requested dataset."""
    out, n = tmp_path / "killed", 24
    log = out / "meta/mimicd_collect.jsonl"
    killed = []

    def kill_a_worker():
        deadline = time.time() + 120
        while time.time() < deadline:
            pids = _spawned_workers()
            if pids and log.exists() and len(log.read_text().splitlines()) >= 2:
                os.kill(pids[-1], signal.SIGKILL)
                killed.append(time.time())
                return
            time.sleep(0.02)

    import threading

    killer = threading.Thread(target=kill_a_worker, daemon=True)
    killer.start()
    with pytest.raises(WorkerDied, match=r"killed by SIGKILL.*episode \d+.*--resume true"):
        collect(CollectConfig("swap", n, out, workers=2, progress=False))
    assert killed and time.time() - killed[0] < 15  # seconds, not a hang
    killer.join()
    recover(out)
    partial = read_info(out).num_episodes
    assert 2 <= partial < n
    done = collect(CollectConfig("swap", n, out, workers=2, resume=True, progress=False))
    assert (done.episodes, done.written) == (n, n - partial)
    ref = collect(CollectConfig("swap", n, tmp_path / "ref", progress=False))
    got, want = load(out), load(ref.root)
    assert got.batch_size == want.batch_size and (got == want).all()


@pytest.mark.parametrize("name", ["swap_expert", "road_expert"])
def test_shipped_datasets_satisfy_their_constraints(name):
    root = DATASETS / name
    info = read_info(root)
    td = load(root)
    state = td["agents", "observation", "state"].numpy()  # [F, N, 2]
    goal = td["agents", "observation", "goal"].numpy()
    lengths = np.array(info.episode_lengths)
    assert (lengths == 100).all()
    paths = state.reshape(len(lengths), 100, *state.shape[1:]).transpose(0, 2, 1, 3)  # [E, N, T, 2]
    goals = goal.reshape(len(lengths), 100, *goal.shape[1:])[:, 0]  # [E, N, 2]
    assert np.abs(paths[:, :, -1] - goals).max() < 1e-5  # every agent ends at its goal
    if name == "swap_expert":
        assert info.num_episodes >= 300
        for e in range(len(paths)):
            v = swap_violations(paths[e])
            assert v["obstacle"] >= 4 - 1e-3 and v["pair"] >= 3 - 1e-3 and v["y"] <= 7 + 1e-3, e
        nominal = np.array([[20.0, 0.0], [0.0, 0.0]])
        assert np.abs(goals - nominal).max() <= 1.0 + 1e-5
        modes = swap_modes(paths[:, 0], paths[:, 1])
        share = np.bincount(modes, minlength=7)[1:] / len(modes)
        assert ((share >= 0.12) & (share <= 0.22)).all(), share
        assert [swap_mode_task(int(m)) for m in modes] == list(info.episode_tasks)
    else:
        assert info.num_episodes >= 400
        for e in range(len(paths)):
            assert road_min_pair(paths[e]) >= 0.75 - 1e-3, e
        nominal = np.array([[2.0, 0.0], [0.5, 2.0], [1.75, 0.75]])
        assert np.abs(goals - nominal).max() <= 0.6 + 1e-5
        counts = np.unique(np.array(info.episode_tasks), return_counts=True)[1]
        assert len(counts) >= 4 and counts.max() <= 0.5 * len(paths)  # varied orders
