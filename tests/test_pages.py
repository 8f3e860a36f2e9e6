"""The static pages (``inspect_dataset --html``, ``evaluate --html``), opened in headless
Chromium: the page shows every agent's paths and its episodes' videos play."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest
from conftest import make_spec, random_episode

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="a headless browser for the pages: apt-get install chromium"
)


def _dataset_with_video(root):
    from mimicd.data import DatasetSpec, MultiAgentDatasetWriter
    from mimicd.data.schema import SceneCamera

    base = make_spec()
    spec = DatasetSpec(
        base.agents, fps=10, scene=base.scene, cameras=(SceneCamera("front", 64, 64),)
    )
    rng = np.random.default_rng(0)
    with MultiAgentDatasetWriter.create(root, spec, tasks=["t0", "t1"]) as writer:
        for i, n in enumerate((20, 16)):
            ep = random_episode(spec, n, rng)
            frames = np.zeros((n, 64, 64, 3), np.uint8)
            for t in range(n):  # a red bar that grows: a video that plays
                frames[t, :, : 4 + 3 * t] = (255, 40, 40)
            writer.add_episode(
                ep["state"],
                ep["action"],
                ("t0", "t1")[i],
                goal=ep["goal"],
                images={"front": frames},
            )
    return root


def _chromium(page, *args) -> subprocess.CompletedProcess:
    flags = ["--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1200,1600"]
    flags += ["--autoplay-policy=no-user-gesture-required", "--virtual-time-budget=5000"]
    return subprocess.run(
        [CHROMIUM, *flags, *args, page.as_uri()], capture_output=True, text=True, timeout=120
    )


def _near(image: np.ndarray, colour, tolerance: int = 24) -> int:
    return int((np.abs(image.astype(int) - colour).max(axis=-1) <= tolerance).sum())


@needs_chromium
def test_a_dataset_page_shows_the_paths_and_plays_the_videos(tmp_path):
    from PIL import Image

    from mimicd.pages import dataset_page

    page = dataset_page(_dataset_with_video(tmp_path / "ds"), tmp_path / "page")
    dom = _chromium(page, "--dump-dom").stdout
    videos = re.findall(r"<video[^>]*>", dom)
    assert len(videos) == 2 and all('data-playing="yes"' in v for v in videos), videos
    assert "t0" in dom and "t1" in dom and "2 episodes, 36 frames at 10 fps" in dom
    shot = tmp_path / "shot.png"
    _chromium(page, f"--screenshot={shot}")
    image = np.asarray(Image.open(shot).convert("RGB"))
    # agent_0's and agent_1's paths (tab10 blue and orange at alpha 0.35 on white) and the
    # video's red bar are on screen
    assert _near(image, (177, 207, 229)) > 200 and _near(image, (255, 210, 171)) > 200
    assert _near(image, (255, 40, 40), tolerance=40) > 500


def test_an_evaluation_page_holds_its_tables_and_plot(tmp_path):
    from mimicd.pages import evaluation_page

    ev = tmp_path / "eval"
    ev.mkdir()
    (ev / "table.md").write_text(
        "## Collisions\n\n| method | agent | total |\n|---|---|---|\n| mimicd | 12 | 14 |\n\nnote\n"
    )
    (ev / "trajectories.png").write_bytes(b"\x89PNG")
    page = evaluation_page(ev, tmp_path / "page", "swap_mimicd: swap evaluation")
    text = page.read_text()
    assert "<h2>Collisions</h2>" in text and "<td>mimicd</td><td>12</td><td>14</td>" in text
    assert "<th>method</th>" in text and "|---|" not in text and "<p>note</p>" in text
    assert (tmp_path / "page/trajectories.png").exists() and 'src="trajectories.png"' in text
