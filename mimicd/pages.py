"""Static pages to look at: a dataset (``inspect_dataset --html OUT``) and an evaluation
(``evaluate --html OUT``), each one folder with an ``index.html`` that any browser opens from
disk, nothing to serve or install.

A dataset's page: its agents, frame rate, scene and cameras; its tasks with their episodes;
every agent's paths (:func:`mimicd.data.plot.plot_demos`, one colour per agent); and a table of
the episodes, each with its camera videos where the dataset has them (the dataset's own MP4
files, copied beside the page and played from the episode's span, ``#t=from,to``). An
evaluation's page: its results tables (``table.md``) and its trajectory plot.

Every page's script marks a video that plays (``data-playing="yes"`` once its time advances),
which the tests read back from headless Chromium.
"""

from __future__ import annotations

import html
import shutil
from pathlib import Path

from mimicd.data.plot import plot_demos
from mimicd.data.reader import read_info

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; }
th { background: #f3f3f3; }
img.plot { max-width: 100%; border: 1px solid #ddd; }
video { width: 160px; background: #000; }
"""
# a video counts as playing once its time has advanced (read back by tests/test_pages.py)
SCRIPT = """
for (const v of document.querySelectorAll("video")) {
  v.addEventListener("timeupdate", () => { if (v.currentTime > 0) v.dataset.playing = "yes"; });
  v.play().catch(() => {});
}
"""


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _page(title: str, body: str) -> str:
    return (
        f'<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{STYLE}</style></head><body><h1>{html.escape(title)}</h1>{body}"
        f"<script>{SCRIPT}</script></body></html>\n"
    )


def _videos(root: Path, out: Path, episodes: int) -> dict[int, list[str]]:
    """Each shown episode's ``<video>`` elements, one per camera (the dataset's MP4 files
    copied into ``out/videos``, each played over the episode's span)."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    cells: dict[int, list[str]] = {}
    for key in meta.video_keys:
        for e in range(episodes):
            source = root / meta.get_video_file_path(e, key)
            target = out / "videos" / source.relative_to(root / "videos")
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(source, target)
            ep = meta.episodes[e]
            span = f"{ep[f'videos/{key}/from_timestamp']},{ep[f'videos/{key}/to_timestamp']}"
            src = html.escape(f"{target.relative_to(out).as_posix()}#t={span}")
            cells.setdefault(e, []).append(
                f'<video src="{src}" muted loop playsinline title="{html.escape(key)}"></video>'
            )
    return cells


def dataset_page(dataset: str | Path, out: str | Path, max_episodes: int = 20) -> Path:
    """Write the page of the dataset at ``dataset`` into the folder ``out``; returns its
    ``index.html``. The first ``max_episodes`` episodes are listed, drawn and filmed."""
    root, out = Path(dataset), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    info = read_info(root)
    spec, shown = info.spec, min(max_episodes, info.num_episodes)
    plot_demos(root, out / "paths.png", shown)
    agents = [
        [
            html.escape(a.name),
            html.escape(", ".join(a.state_names)),
            html.escape(", ".join(a.action_names)),
        ]
        for a in spec.agents
    ]
    counts: dict[str, int] = {}
    for task in info.episode_tasks:
        counts[task] = counts.get(task, 0) + 1
    videos = _videos(root, out, shown) if spec.cameras else {}
    episodes = [
        [
            str(e),
            html.escape(info.episode_tasks[e]),
            str(info.episode_lengths[e]),
            *videos.get(e, []),
        ]
        for e in range(shown)
    ]
    cameras = ", ".join(f"{c.name} ({c.width}×{c.height})" for c in spec.cameras) or "none"
    body = (
        f"<p>{info.num_episodes} episodes, {info.num_frames} frames at {spec.fps} fps; scene "
        f"{html.escape(str(spec.scene.env))}; cameras: {html.escape(cameras)}.</p>"
        + "<h2>Agents</h2>"
        + _table(["agent", "state", "action"], agents)
        + "<h2>Tasks</h2>"
        + _table(["task", "episodes"], [[html.escape(t), str(n)] for t, n in counts.items()])
        + '<h2>Paths</h2><img class="plot" src="paths.png" alt="every agent\'s paths">'
        + f"<h2>Episodes (the first {shown})</h2>"
        + _table(["episode", "task", "frames", *[c.name for c in spec.cameras]], episodes)
    )
    page = out / "index.html"
    page.write_text(_page(f"{root.name}: a mimicd dataset", body))
    return page


def markdown_tables(text: str) -> str:
    """The pipe tables and headings of ``table.md`` as HTML (other lines as paragraphs)."""
    parts, rows = [], []

    def flush():
        if rows:
            header, *rest = rows
            parts.append(_table(header, [[html.escape(c) for c in r] for r in rest]))
            rows.clear()

    for line in text.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= set("-: ") for c in cells):  # not the |---| rule
                rows.append(cells)
            continue
        flush()
        if line.startswith("#"):
            parts.append(f"<h2>{html.escape(line.lstrip('#').strip())}</h2>")
        elif line.strip():
            parts.append(f"<p>{html.escape(line)}</p>")
    flush()
    return "".join(parts)


def evaluation_page(evaluation: str | Path, out: str | Path, title: str) -> Path:
    """Write the page of the evaluation folder ``evaluation`` (``table.md``, and
    ``trajectories.png`` where the environment draws one) into ``out``; returns it."""
    evaluation, out = Path(evaluation), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    body = markdown_tables((evaluation / "table.md").read_text())
    plot = evaluation / "trajectories.png"
    if plot.exists():
        if plot.parent.resolve() != out.resolve():
            shutil.copyfile(plot, out / plot.name)
        body += '<h2>Trajectories</h2><img class="plot" src="trajectories.png" alt="rollouts">'
    page = out / "index.html"
    page.write_text(_page(title, body))
    return page
