"""Writer: the DESIGN.md §3 convention, validation with clear errors, crash safety, resume."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import make_spec, random_episode, write_dataset

from mimicd.data import DatasetError, MultiAgentDatasetWriter, load, read_info, recover


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_writes_the_multi_agent_convention(tmp_path):
    spec = make_spec(env_state=True)
    write_dataset(tmp_path / "ds", spec, [5, 7], tasks=("mode b", "mode a"))
    info = json.loads((tmp_path / "ds/meta/info.json").read_text())
    f = info["features"]
    assert f["observation.state.agent_1"]["names"] == ["x", "y"]
    assert f["action.agent_0"]["info"] == {"agent": "agent_0"}
    assert f["observation.goal.agent_0"]["dtype"] == "float32"
    assert f["observation.environment_state"]["shape"] == [3]
    agents = json.loads((tmp_path / "ds/meta/agents.json").read_text())
    assert [a["name"] for a in agents["agents"]] == ["agent_0", "agent_1"]
    assert agents["agents"][0]["features"]["action"] == {"dim": 2, "names": ["x", "y"]}
    # declared task order fixes task_index, whatever order episodes arrive in
    r = read_info(tmp_path / "ds")
    assert r.tasks == ("mode b", "mode a") and r.episode_tasks == ("mode b", "mode a")
    assert not (tmp_path / "ds/.mimicd_session").exists()
    assert "agent_0" in (tmp_path / "ds/README.md").read_text()


def test_add_frame_equals_add_episode(tmp_path):
    spec = make_spec()
    ep = random_episode(spec, 6, np.random.default_rng(1))
    with MultiAgentDatasetWriter.create(tmp_path / "a", spec) as w:
        w.add_episode(ep["state"], ep["action"], task="x", goal=ep["goal"])
    with MultiAgentDatasetWriter.create(tmp_path / "b", spec) as w:
        for t in range(6):
            w.add_frame(
                {k: v[t] for k, v in ep["state"].items()},
                {k: v[t] for k, v in ep["action"].items()},
                goal={k: v[t] for k, v in ep["goal"].items()},
            )
        assert w.save_episode("x") == 0
    a, b = load(tmp_path / "a"), load(tmp_path / "b")
    assert (a == b).all()


def _frame(spec, rng):
    ep = random_episode(spec, 1, rng)
    return (
        {k: v[0] for k, v in ep["state"].items()},
        {k: v[0] for k, v in ep["action"].items()},
        {k: v[0] for k, v in ep["goal"].items()},
    )


BAD_FRAMES = {
    "float64": (
        lambda s, a, g: s.update(agent_0=s["agent_0"].astype(np.float64)),
        r"episode 1, frame 0: 'observation.state.agent_0' is float64",
    ),
    "nan": (
        lambda s, a, g: a["agent_1"].__setitem__(0, np.nan),
        r"'action.agent_1' holds NaN or inf",
    ),
    "inf": (
        lambda s, a, g: g["agent_0"].__setitem__(1, np.inf),
        r"'observation.goal.agent_0' holds NaN or inf",
    ),
    "dims": (
        lambda s, a, g: s.update(agent_1=np.zeros(3, np.float32)),
        r"'observation.state.agent_1' has shape \(3,\), expected \(2,\)",
    ),
    "missing agent": (lambda s, a, g: a.pop("agent_1"), r"'action' lacks agent\(s\) \['agent_1'\]"),
    "unknown agent": (
        lambda s, a, g: s.update(agent_9=s["agent_0"]),
        r"unknown agent\(s\) \['agent_9'\]",
    ),
}


@pytest.mark.parametrize("case", BAD_FRAMES)
def test_bad_frame_is_rejected_and_data_untouched(tmp_path, case):
    spec = make_spec()
    root = tmp_path / "ds"
    write_dataset(root, spec, [4])
    before = tree_digest(root)
    mutate, message = BAD_FRAMES[case]
    rng = np.random.default_rng(0)
    w = MultiAgentDatasetWriter.resume(root)
    s, a, g = _frame(spec, rng)
    w.add_frame(s, a, goal=g)  # frame 0 of episode 1 is fine
    s, a, g = _frame(spec, rng)
    mutate(s, a, g)
    with pytest.raises(
        DatasetError,
        match=message if case != "float64" else r"'observation.state.agent_0' is float64",
    ):
        w.add_frame(s, a, goal=g)
    w.clear_episode()
    w.close()
    assert tree_digest(root) == before or _same_data(root, before)
    assert read_info(root).num_episodes == 1


def _same_data(root, before):
    # resume()+close() with no new episode may rewrite the card; the data files must be unchanged
    after = tree_digest(root)
    return {k: v for k, v in after.items() if k.startswith("data/")} == {
        k: v for k, v in before.items() if k.startswith("data/")
    }


def test_error_names_episode_and_frame(tmp_path):
    spec = make_spec()
    rng = np.random.default_rng(0)
    with MultiAgentDatasetWriter.create(tmp_path / "ds", spec) as w:
        for _ in range(3):
            w.add_frame(*_frame(spec, rng)[:2], goal=_frame(spec, rng)[2])
        s, a, g = _frame(spec, rng)
        s["agent_0"][1] = np.nan
        with pytest.raises(
            DatasetError, match=r"ds, episode 0, frame 3: 'observation.state.agent_0'"
        ):
            w.add_frame(s, a, goal=g)


def test_whole_episode_dims_and_float64(tmp_path):
    spec = make_spec()
    ep = random_episode(spec, 5, np.random.default_rng(0))
    with MultiAgentDatasetWriter.create(tmp_path / "ds", spec) as w:
        w.add_episode(ep["state"], ep["action"], task="x", goal=ep["goal"])
        bad = dict(
            ep["action"], agent_0=np.zeros((5, 3), np.float32)
        )  # dims change between episodes
        with pytest.raises(
            DatasetError, match=r"episode 1: 'action.agent_0' has shape \(5, 3\), expected \(5, 2\)"
        ):
            w.add_episode(ep["state"], bad, task="x", goal=ep["goal"])
        bad = dict(ep["state"], agent_1=ep["state"]["agent_1"].astype(np.float64))
        with pytest.raises(DatasetError, match="float64"):
            w.add_episode(bad, ep["action"], task="x", goal=ep["goal"])
    assert read_info(tmp_path / "ds").num_episodes == 1


def test_one_frame_episode_rejected_before_writing(tmp_path):
    spec = make_spec()
    root = tmp_path / "ds"
    write_dataset(root, spec, [3, 3])
    before = {
        k: v for k, v in tree_digest(root).items() if k.startswith(("data/", "meta/episodes"))
    }
    ep = random_episode(spec, 1, np.random.default_rng(0))
    with MultiAgentDatasetWriter.resume(root) as w:
        with pytest.raises(
            DatasetError, match=r"episode 2: an episode needs at least 2 frames, got 1"
        ):
            w.add_episode(ep["state"], ep["action"], task="x", goal=ep["goal"])
        with pytest.raises(DatasetError, match="no frames to save"):
            w.save_episode("x")
    after = {k: v for k, v in tree_digest(root).items() if k.startswith(("data/", "meta/episodes"))}
    assert after == before
    assert read_info(root).episode_lengths == (3, 3)


def test_create_refuses_existing_folder(tmp_path):
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds/keep.txt").write_text("mine")
    with pytest.raises(DatasetError, match="already exists"):
        MultiAgentDatasetWriter.create(tmp_path / "ds", make_spec())
    assert (tmp_path / "ds/keep.txt").read_text() == "mine"


def test_goal_and_environment_state_must_match_spec(tmp_path):
    spec = make_spec(goal=False)
    ep = random_episode(make_spec(goal=True), 3, np.random.default_rng(0))
    with MultiAgentDatasetWriter.create(tmp_path / "ds", spec) as w:
        with pytest.raises(DatasetError, match="'goal' given"):
            w.add_episode(ep["state"], ep["action"], task="x", goal=ep["goal"])
        with pytest.raises(DatasetError, match="environment_state' given"):
            w.add_episode(
                ep["state"], ep["action"], task="x", environment_state=np.zeros((3, 3), np.float32)
            )


def test_resume_continues_indices(tmp_path):
    spec = make_spec()
    root = tmp_path / "ds"
    first = write_dataset(root, spec, [4, 5])
    rng = np.random.default_rng(7)
    with MultiAgentDatasetWriter.resume(root) as w:
        assert w.num_episodes == 2
        ep = random_episode(spec, 6, rng)
        assert w.add_episode(ep["state"], ep["action"], task="t1", goal=ep["goal"]) == 2
    td = load(root)
    assert td["episode"].unique().tolist() == [0, 1, 2]
    assert torch.equal(td["index"], torch.arange(15))
    np.testing.assert_array_equal(
        td["agents", "action"][:4, 0].numpy(), first[0]["action"]["agent_0"]
    )
    np.testing.assert_array_equal(td["agents", "action"][9:, 1].numpy(), ep["action"]["agent_1"])


WRITER_SCRIPT = textwrap.dedent("""
    import sys, time, numpy as np
    sys.path.insert(0, {tests!r})
    from conftest import make_spec, random_episode
    from mimicd.data import MultiAgentDatasetWriter
    KINDS = ("state", "action", "goal")
    spec = make_spec()
    rng = np.random.default_rng(0)
    w = MultiAgentDatasetWriter.create({root!r}, spec, tasks=["t0", "t1"])
    for i in range(3):
        ep = random_episode(spec, 10 + i, rng)
        w.add_episode(ep["state"], ep["action"], task="t%d" % (i % 2), goal=ep["goal"])
        np.save({root!r} + "_ep%d.npy" % i, ep["action"]["agent_0"])
    open({flag!r}, "w").write("3 episodes saved")
    ep = random_episode(spec, 1000, rng)
    for t in range(1000):  # the 4th episode: killed while its frames come in
        frame = {{kind: {{k: v[t] for k, v in ep[kind].items()}} for kind in KINDS}}
        w.add_frame(frame["state"], frame["action"], goal=frame["goal"])
        time.sleep(0.01)
""")


def test_sigkill_mid_episode_keeps_completed_episodes(tmp_path):
    root, flag = tmp_path / "ds", tmp_path / "flag"
    script = WRITER_SCRIPT.format(tests=str(Path(__file__).parent), root=str(root), flag=str(flag))
    proc = subprocess.Popen(
        [sys.executable, "-c", script], env={**os.environ, "HF_HUB_OFFLINE": "1"}
    )
    deadline = time.time() + 120
    while not flag.exists():
        assert proc.poll() is None, "writer process died before saving its episodes"
        assert time.time() < deadline, "writer process too slow"
        time.sleep(0.05)
    time.sleep(0.3)  # inside the 4th episode
    with pytest.raises(DatasetError, match=rf"being written by process {proc.pid}"):
        load(root)  # a live writer's session is never "recovered" under its feet
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (root / ".mimicd_session/session.json").exists()  # the writer did not get to close

    before = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    with pytest.raises(DatasetError, match=r"interrupted writer.*mimicd.data.recover"):
        load(root)  # reading never writes: it says what to run
    assert {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()} == before
    assert recover(root) == 3  # the explicit recovery replays the journaled episodes
    td = load(root)
    assert td["episode"].unique().tolist() == [0, 1, 2]
    for i in range(3):
        np.testing.assert_array_equal(
            td["agents", "action"][td["episode"] == i, 0].numpy(),
            np.load(str(root) + f"_ep{i}.npy"),
        )
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/ds", root=root)
    assert (ds.num_episodes, ds.num_frames) == (3, 33)

    spec = make_spec()
    with MultiAgentDatasetWriter.resume(root) as w:
        for n in (4, 5):
            ep = random_episode(spec, n, np.random.default_rng(n))
            w.add_episode(ep["state"], ep["action"], task="t0", goal=ep["goal"])
    info = read_info(root)
    assert info.episode_lengths == (10, 11, 12, 4, 5)
    td = load(root)
    assert torch.equal(td["index"], torch.arange(42))
    assert td["episode"].unique().tolist() == [0, 1, 2, 3, 4]


def test_recovery_is_idempotent_after_a_torn_save(tmp_path):
    """A kill inside save_episode (LeRobot files half written) loses nothing journaled."""
    spec = make_spec()
    root = tmp_path / "ds"
    write_dataset(root, spec, [3])
    rng = np.random.default_rng(3)
    w = MultiAgentDatasetWriter.resume(root)
    eps = [random_episode(spec, 4, rng) for _ in range(2)]
    for ep in eps:
        w.add_episode(ep["state"], ep["action"], task="t0", goal=ep["goal"])
    # simulate the torn state a kill leaves: an open (footerless) data file, info.json ahead
    data_files = sorted((root / "data").rglob("*.parquet"))
    assert len(data_files) == 2
    data_files[-1].write_bytes(data_files[-1].read_bytes()[:40])
    del w  # no close(): the process "died"
    recover(root)
    td = load(root)
    assert td["episode"].unique().tolist() == [0, 1, 2]
    np.testing.assert_array_equal(
        td["agents", "observation", "state"][-4:, 1].numpy(), eps[1]["state"]["agent_1"]
    )


def _frames(t: int, size: int = 32, seed: int = 0) -> np.ndarray:
    """Distinct frames of 8 × 8-pixel colour blocks: ``(t, size, size, 3)`` uint8."""
    blocks = np.random.default_rng(seed).integers(0, 256, (t, size // 8, size // 8, 3))
    return blocks.repeat(8, axis=1).repeat(8, axis=2).astype(np.uint8)


def test_camera_frames_are_video_features_that_resume_and_recovery_keep(tmp_path):
    import shutil

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from mimicd.data.integrity import CHECKSUMS_PATH, verify
    from mimicd.data.schema import DatasetSpec, SceneCamera

    base = make_spec()
    spec = DatasetSpec(
        base.agents, fps=10, scene=base.scene, cameras=(SceneCamera("front", 32, 32),)
    )
    root, rng = tmp_path / "ds", np.random.default_rng(0)
    frames = {}
    with MultiAgentDatasetWriter.create(root, spec, tasks=["t0"]) as w:
        for i, n in enumerate((6, 5)):
            ep = random_episode(spec, n, rng)
            frames[i] = _frames(n, seed=i)
            w.add_episode(
                ep["state"], ep["action"], "t0", goal=ep["goal"], images={"front": frames[i]}
            )
        with pytest.raises(DatasetError, match=r"camera 'front' frames are float32"):
            w.add_episode(
                ep["state"],
                ep["action"],
                "t0",
                goal=ep["goal"],
                images={"front": frames[1].astype(np.float32)},
            )
        with pytest.raises(DatasetError, match=r"images given for cameras \[\]"):
            w.add_episode(ep["state"], ep["action"], "t0", goal=ep["goal"])
    sealed = json.loads((root / CHECKSUMS_PATH).read_text())["files"]
    videos = sorted(k for k in sealed if k.startswith("videos/"))
    assert videos and all(k.endswith(".mp4") for k in videos)
    assert verify(root) and load(root)["agents", "action"].shape == (11, 2, 2)

    def decoded(path, index):  # the stock reader, offline: (3, H, W) floats in [0, 1]
        image = LeRobotDataset("local/ds", root=path)[index]["observation.images.front"]
        return (image.permute(1, 2, 0).numpy() * 255).astype(np.float32)

    assert np.abs(decoded(root, 8) - frames[1][2]).mean() < 12  # lossy, but the same picture
    assert np.abs(decoded(root, 8) - frames[0][2]).mean() > 20  # not another frame

    before = {k: (root / k).read_bytes() for k in videos}
    w = MultiAgentDatasetWriter.resume(root)
    ep = random_episode(spec, 7, rng)
    frames[2] = _frames(7, seed=2)
    w.add_episode(ep["state"], ep["action"], "t0", goal=ep["goal"], images={"front": frames[2]})
    crashed = tmp_path / "crashed"  # the folder as a killed writer leaves it
    shutil.copytree(root, crashed)
    w.close()
    assert all((root / k).read_bytes() == b for k, b in before.items())  # earlier videos kept
    assert recover(crashed) == 1  # the journal replays the frames too
    for path in (root, crashed):
        ds = LeRobotDataset("local/ds", root=path)
        assert (ds.num_episodes, ds.num_frames) == (3, 18) and verify(path)
        assert np.abs(decoded(path, 14) - frames[2][3]).mean() < 12


def test_flush_makes_saved_episodes_readable_and_writing_goes_on(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, spec, rng = tmp_path / "ds", make_spec(), np.random.default_rng(0)
    w = MultiAgentDatasetWriter.create(root, spec, tasks=["t0"])
    episodes = [random_episode(spec, n, rng) for n in (6, 7, 8)]
    for ep in episodes[:2]:
        w.add_episode(ep["state"], ep["action"], task="t0", goal=ep["goal"])
    w.flush()
    assert LeRobotDataset("local/ds", root=root).num_episodes == 2  # complete on disk now
    ep = episodes[2]
    w.add_frame(
        {a: v[0] for a, v in ep["state"].items()},
        {a: v[0] for a, v in ep["action"].items()},
        goal={a: v[0] for a, v in ep["goal"].items()},
    )
    with pytest.raises(DatasetError, match="between episodes"):
        w.flush()
    w.clear_episode()
    w.add_episode(ep["state"], ep["action"], task="t0", goal=ep["goal"])
    w.close()
    td = load(root)
    assert read_info(root).episode_lengths == (6, 7, 8)
    np.testing.assert_array_equal(
        td["agents", "action"][td["episode"] == 2, 0].numpy(), ep["action"]["agent_0"]
    )
