"""Importers for the official MIMIC-D data files (layouts: the reference README, §3).

``import_official(env, src, dst)`` reads the ``.npy`` files of one environment from ``src`` (the
folder that holds them) and writes a mimicd dataset at ``dst``. The release has no license, so
mimicd ships none of it: point ``src`` at your own copy. Provenance (source repository and
commit, file checksums, conversion conventions) goes into the dataset card.

Conventions (arrays are cast from float64 to float32):

* swap / road: ``observation.state.<agent>`` = position p_t, ``action.<agent>`` = the next
  position p_{t+1} (the last frame repeats p_{T−1}: the agent stays), ``observation.goal.<agent>``
  = the demo's final position. Swap episodes get their coordination mode as task.
* lift / lift_hardware: the files hold commanded end-effector targets only, so
  ``action.<agent>`` = the target at t and ``observation.state.<agent>`` = the previous target
  (t−1; the first frame uses its own), the closest available proxy of the measured pose. Lift's
  ``observation.environment_state`` holds both pot-handle positions (handle 0 in robot 0's base
  frame, handle 1 in robot 1's).
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from mimicd.data.schema import AgentSpec, DatasetError, DatasetSpec, Obstacle, Scene
from mimicd.data.writer import MultiAgentDatasetWriter
from mimicd.modes import SWAP_MODES, swap_mode_task, swap_modes
from mimicd.reference import ENV_FOLDERS, ENVS, require_reference_dir

SOURCE = {
    "repository": "labicon/MIMIC-D",
    "commit": "546bafb92e33df2daa2714ae7255a9c823cc7077",
    "paper": "Dong, Bhatt, Choi, Mehr. MIMIC-D. arXiv:2509.14159, ICRA 2026",
    "license": "none given by the release: do not redistribute without the authors' permission",
}
XY = ("x", "y")
POSE7 = ("x", "y", "z", "rx", "ry", "rz", "gripper")
POSE10 = ("x", "y", "z", "r00", "r10", "r20", "r01", "r11", "r21", "gripper")


def _load(src: Path, name: str, shape_tail: tuple[int, ...]) -> np.ndarray:
    path = src / name
    if not path.exists():
        raise DatasetError(f"{path} is missing (an official MIMIC-D file this importer needs)")
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as e:
        raise DatasetError(f"{path} is corrupt (not a readable .npy file: {e})") from e
    if arr.ndim != len(shape_tail) + 1 or arr.shape[1:] != shape_tail:
        raise DatasetError(
            f"{path} has shape {arr.shape}, expected (n, {', '.join(map(str, shape_tail))})"
        )
    if not np.isfinite(arr).all():
        raise DatasetError(f"{path} holds NaN or inf")
    return arr


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def position_episode(paths: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    """State / action / goal per agent from one demo's ``(N, T, 2)`` positions.

    The navigation convention: state = p_t, action = p_{t+1} (the last frame repeats p_{T−1}:
    the agent stays), goal = the final position. Shared by the importers and the collectors.
    """
    state, action, goal = {}, {}, {}
    for k, traj in enumerate(paths):
        p = np.asarray(traj, dtype=np.float32)  # (T, 2)
        agent = f"agent_{k}"
        state[agent] = p
        action[agent] = np.concatenate([p[1:], p[-1:]])  # target of t+1; stay at the end
        goal[agent] = np.broadcast_to(p[-1], p.shape).copy()
    return {"state": state, "action": action, "goal": goal}


def _positions(trajs: list[np.ndarray]) -> list[dict[str, dict[str, np.ndarray]]]:
    """Per demo: state / action / goal of each agent from ``(n, T, 2)`` position arrays."""
    return [position_episode([t[i] for t in trajs]) for i in range(trajs[0].shape[0])]


def _previous_target(actions: np.ndarray) -> np.ndarray:
    """(T, D) commanded targets -> the previous target at every step (first repeats itself)."""
    return np.concatenate([actions[:1], actions[:-1]]).astype(np.float32)


def _arm_episodes(actions: np.ndarray, agents: tuple[str, str], tasks: list[str]) -> list[dict]:
    """Per demo of ``(n, T, 2·D)`` two-arm targets: state / action of each arm and its task.

    The first half of the rows has ``tasks[0]``, the second half ``tasks[1]``.
    """
    d = actions.shape[-1] // 2
    episodes = []
    for i in range(actions.shape[0]):
        arms = [actions[i, :, :d].astype(np.float32), actions[i, :, d:].astype(np.float32)]
        episodes.append(
            {
                "state": {
                    agent: _previous_target(a) for agent, a in zip(agents, arms, strict=True)
                },
                "action": dict(zip(agents, arms, strict=True)),
                "task": tasks[0] if i < actions.shape[0] // 2 else tasks[1],
            }
        )
    return episodes


def import_official(env: str, src: str | Path, dst: str | Path) -> Path:
    """Convert the official files of ``env`` in folder ``src`` into a new dataset at ``dst``.

    Args:
        env: ``swap`` | ``road`` (the 400-demo training set) | ``road100`` | ``lift`` |
            ``lift_hardware``.
        src: folder holding that environment's official ``.npy`` files.
        dst: the new dataset folder (must not exist).
    """
    if env not in ENVS:
        raise ValueError(f"env must be one of {ENVS}, got {env!r}")
    src, dst = Path(src), Path(dst)
    if not src.is_dir():
        raise DatasetError(f"{src} is not a folder (expected the official '{env}' files)")
    if env == "swap":
        names, episodes, tasks, spec, notes = _read_swap(src)
    elif env in ("road", "road100"):
        names, episodes, tasks, spec, notes = _read_road(src, env)
    elif env == "lift":
        names, episodes, tasks, spec, notes = _read_lift(src)
    else:
        names, episodes, tasks, spec, notes = _read_lift_hardware(src)
    provenance = {
        **SOURCE,
        "environment": env,
        "files": {n: _sha256(src / n) for n in names},
        "converted_by": f"mimicd.data.import_official({env!r}, ...)",
        "notes": notes,
    }
    card = {
        "description": f"MIMIC-D official '{env}' expert demonstrations, converted by mimicd.",
        "provenance": provenance,
        "license": "other",
        "paper": SOURCE["paper"],
        "tags": ["mimic-d", env],
    }
    with MultiAgentDatasetWriter.create(dst, spec, tasks=tasks, card=card) as writer:
        for ep in tqdm(episodes, desc=f"import {env}", unit="episode", leave=False):
            writer.add_episode(
                ep["state"],
                ep["action"],
                task=ep["task"],
                goal=ep.get("goal"),
                environment_state=ep.get("environment_state"),
            )
    return dst


def _read_swap(src: Path):
    names = ["expert_data1_100_traj.npy", "expert_data2_100_traj.npy"]
    trajs = [_load(src, n, (100, 2)) for n in names]
    episodes = _positions(trajs)
    for ep, m in zip(episodes, swap_modes(trajs[0], trajs[1]), strict=True):
        ep["task"] = swap_mode_task(int(m))
    spec = DatasetSpec(
        agents=tuple(AgentSpec(f"agent_{k}", XY, XY, XY) for k in range(2)),
        fps=10,
        scene=Scene("swap", (Obstacle(10.0, 0.0, 4.0),), xlim=(-1.0, 21.0), ylim=(-7.0, 7.0)),
    )
    notes = "task = coordination mode by the official rule (mimicd.modes.swap_modes)"
    return names, episodes, [swap_mode_task(m) for m in SWAP_MODES], spec, notes


def _read_road(src: Path, env: str):
    suffix = "400_traj_06_noise" if env == "road" else "100_traj"
    names = [f"expert_data{k}_{suffix}.npy" for k in (1, 2, 3)]
    episodes = _positions([_load(src, n, (100, 2)) for n in names])
    for ep in episodes:
        ep["task"] = "road crossing"
    spec = DatasetSpec(
        agents=tuple(AgentSpec(f"agent_{k}", XY, XY, XY) for k in range(3)),
        fps=10,
        scene=Scene("road"),
    )
    noise = "U(-0.6,0.6)^2" if env == "road" else "U(-0.3,0.3)^2"
    return names, episodes, [], spec, f"start/goal noise {noise}"


def _read_lift(src: Path):
    names = ["expert_actions_20.npy", "pot_states1_20.npy", "pot_states2_20.npy"]
    actions = _load(src, names[0], (700, 14))
    handles = [_load(src, n, (700, 3)) for n in names[1:]]
    tasks = ["lift mode 2", "lift mode 3"]  # rows 0-9, rows 10-19
    episodes = _arm_episodes(actions, ("agent_0", "agent_1"), tasks)
    for i, ep in enumerate(episodes):
        ep["environment_state"] = np.concatenate([handles[0][i], handles[1][i]], 1).astype(
            np.float32
        )
    spec = DatasetSpec(
        agents=tuple(AgentSpec(f"agent_{k}", POSE7, POSE7) for k in range(2)),
        fps=20,
        environment_state_names=tuple(f"handle{h}_{c}" for h in (0, 1) for c in "xyz"),
        scene=Scene("lift"),
    )
    notes = "rows 0-9 mode 2, rows 10-19 mode 3; end-padded to 700 steps by the release"
    return names, episodes, tasks, spec, notes


def _read_lift_hardware(src: Path):
    names = ["expert_actions_rotmat_sparse_1100.npy"]
    actions = _load(src, names[0], (1100, 20))
    agents = ("kinova", "xarm")
    tasks = ["close to xArm", "close to Kinova"]  # rows 0-7, rows 8-15
    episodes = _arm_episodes(actions, agents, tasks)
    spec = DatasetSpec(
        agents=tuple(AgentSpec(a, POSE10, POSE10) for a in agents),
        fps=20,
        scene=Scene("lift_hardware"),
    )
    notes = "teleoperated; downsampled x5 (about 20 Hz) and end-padded to 1100 steps by the release"
    return names, episodes, tasks, spec, notes


OFFICIAL_PREFIX = "official:"
CACHE_VAR = "MIMICD_CACHE"


def official_cache() -> Path:
    """Where ``official:<env>`` datasets are imported to: ``$MIMICD_CACHE/official``, else
    ``$XDG_CACHE_HOME/mimicd/official`` (``~/.cache/mimicd/official``). One place for the user,
    whatever the current directory, so a run, its export and its evaluation share one import."""
    if os.environ.get(CACHE_VAR):
        root = Path(os.environ[CACHE_VAR]).expanduser()
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser()
        root = root / "mimicd"
    return root / "official"


def resolve_official(name: str | Path, cache_dir: str | Path | None = None) -> Path:
    """The dataset folder ``name`` names: a path as it is, or for ``official:<env>`` the official
    MIMIC-D demos (:func:`mimicd.sources.resolve_dataset` also takes ``hf:USER/NAME``).

    ``official:swap`` (or ``road``, ``road100``, ``lift``, ``lift_hardware``) imports the files of
    the reference folder (``$MIMICD_REFERENCE``) once into ``cache_dir/<env>`` (default
    :func:`official_cache`) and reuses it.
    """
    text = str(name)
    if not text.startswith(OFFICIAL_PREFIX):
        return Path(name)
    env = text[len(OFFICIAL_PREFIX) :]
    if env not in ENVS:
        raise ValueError(f"{text!r}: the official datasets are {[f'official:{e}' for e in ENVS]}")
    cache_dir = Path(cache_dir) if cache_dir is not None else official_cache()
    dst = cache_dir / env
    if not (dst / "meta/info.json").exists():
        cache_dir.mkdir(parents=True, exist_ok=True)
        tmp = cache_dir / f".{env}.importing-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        import_official(env, require_reference_dir() / ENV_FOLDERS[env], tmp)
        try:
            tmp.replace(dst)  # atomic: a half-imported cache is never used
        except OSError:  # another process imported it meanwhile: use theirs
            if not (dst / "meta/info.json").exists():
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    return dst
