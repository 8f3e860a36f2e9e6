"""HDF5 interop in robomimic's layout, with per-agent observation keys.

    data                 attrs: total, env_args, mimicd_agents, mimicd_tasks, mimicd_card (JSON)
    data/demo_<i>             attrs: num_samples, task
    data/demo_<i>/obs/<agent>_state, <agent>_goal, environment_state     (T, D) float32
    data/demo_<i>/actions     (T, sum of the agents' action dims), agents concatenated in order
    data/demo_<i>/dones       (T,) uint8, 1 at the last step
    data/demo_<i>/rewards     (T,) float32, zeros (imitation data has none)

``mimicd_agents`` holds ``meta/agents.json`` and ``env_args`` the fps and scene, so
``from_hdf5(to_hdf5(d))`` rebuilds the same dataset exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
from tqdm.auto import tqdm

from mimicd import keys
from mimicd.data.lerobot_io import CARD_META_PATH
from mimicd.data.reader import load, read_info
from mimicd.data.schema import AgentSpec, DatasetError, DatasetSpec, Scene
from mimicd.data.writer import MultiAgentDatasetWriter

_OBS_KIND = {keys.FEATURE_STATE: "state", keys.FEATURE_GOAL: "goal"}


def to_hdf5(dataset: str | Path, file: str | Path) -> Path:
    """Export the dataset folder ``dataset`` to a new robomimic-style HDF5 ``file``."""
    file = Path(file)
    if file.exists():
        raise FileExistsError(f"{file} already exists; choose a new file name")
    info = read_info(dataset)
    spec = info.spec
    td = load(dataset, group="per_agent")
    starts = np.cumsum((0, *info.episode_lengths))
    tmp = file.with_name(file.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        data.attrs["total"] = info.num_frames
        data.attrs["env_args"] = json.dumps(
            {
                "env_name": spec.scene.env,
                "type": "mimicd",
                "env_kwargs": {"fps": spec.fps, "scene": spec.scene.to_json()},
            }
        )
        data.attrs["mimicd_agents"] = json.dumps(_spec_json(spec))
        data.attrs["mimicd_tasks"] = json.dumps(list(info.tasks))
        card = Path(dataset) / CARD_META_PATH
        data.attrs["mimicd_card"] = card.read_text() if card.exists() else "{}"
        for i in tqdm(
            range(info.num_episodes), desc=f"export {file.name}", unit="episode", leave=False
        ):
            sl = slice(int(starts[i]), int(starts[i + 1]))
            ep = td[sl]
            demo = data.create_group(f"demo_{i}")
            demo.attrs["num_samples"] = sl.stop - sl.start
            demo.attrs["task"] = info.episode_tasks[i]
            obs = demo.create_group("obs")
            for agent in spec.agent_names:
                for kind, name in _OBS_KIND.items():
                    if kind in spec.agents[0].feature_names():
                        obs[f"{agent}_{name}"] = ep[(agent, *keys.AGENT_FEATURES[kind])].numpy()
            if spec.environment_state_names is not None:
                obs["environment_state"] = ep[
                    keys.SHARED_FEATURES[keys.FEATURE_ENVIRONMENT_STATE]
                ].numpy()
            demo["actions"] = np.concatenate(
                [ep[a, keys.ACTION].numpy() for a in spec.agent_names], axis=1
            )
            dones = np.zeros(len(ep), dtype=np.uint8)
            dones[-1] = 1
            demo["dones"] = dones
            demo["rewards"] = np.zeros(len(ep), dtype=np.float32)
    tmp.replace(file)
    return file


def from_hdf5(file: str | Path, dataset: str | Path) -> Path:
    """Import a robomimic-style HDF5 ``file`` written by :func:`to_hdf5` into a new dataset."""
    file = Path(file)
    if not file.exists():
        raise DatasetError(f"{file} is missing")
    try:
        f = h5py.File(file, "r")
    except OSError as e:
        raise DatasetError(f"{file} is corrupt (not a readable HDF5 file: {e})") from e
    with f:
        if "data" not in f or "mimicd_agents" not in f["data"].attrs:
            raise DatasetError(
                f"{file}: no 'data' group with a 'mimicd_agents' attribute; mimicd reads the "
                "robomimic layout with that attribute listing the agents and their dims"
            )
        data = f["data"]
        spec = _spec_from_json(
            json.loads(data.attrs["mimicd_agents"]), json.loads(data.attrs["env_args"])
        )
        tasks = json.loads(data.attrs.get("mimicd_tasks", "[]"))
        card = json.loads(data.attrs.get("mimicd_card", "{}")) or {
            "description": f"Imported from {file.name}."
        }
        demos = sorted(data.keys(), key=lambda k: int(k.split("_")[1]))
        splits = np.cumsum([len(a.action_names) for a in spec.agents])[:-1]
        with MultiAgentDatasetWriter.create(dataset, spec, tasks=tasks, card=card) as w:
            for name in tqdm(demos, desc=f"import {file.name}", unit="episode", leave=False):
                demo = data[name]
                where = f"{file}:data/{name}"
                try:
                    obs = demo["obs"]
                    state = {a: obs[f"{a}_state"][()] for a in spec.agent_names}
                    goal = (
                        {a: obs[f"{a}_goal"][()] for a in spec.agent_names}
                        if spec.has_goal
                        else None
                    )
                    env = obs["environment_state"][()] if spec.environment_state_names else None
                    actions = np.split(demo["actions"][()], splits, axis=1)
                except KeyError as e:
                    raise DatasetError(f"{where}: missing {e}") from e
                w.add_episode(
                    state,
                    dict(zip(spec.agent_names, actions, strict=True)),
                    task=str(demo.attrs["task"]),
                    goal=goal,
                    environment_state=env,
                )
    return Path(dataset)


def _spec_json(spec: DatasetSpec) -> dict:
    return {
        "agents": [
            {"name": a.name, "features": {k: list(v) for k, v in a.feature_names().items()}}
            for a in spec.agents
        ],
        "environment_state_names": list(spec.environment_state_names)
        if spec.environment_state_names
        else None,
    }


def _spec_from_json(d: dict, env_args: dict) -> DatasetSpec:
    agents = tuple(
        AgentSpec(
            a["name"],
            tuple(a["features"][keys.FEATURE_STATE]),
            tuple(a["features"][keys.FEATURE_ACTION]),
            tuple(a["features"][keys.FEATURE_GOAL]) if keys.FEATURE_GOAL in a["features"] else None,
        )
        for a in d["agents"]
    )
    env_names = d.get("environment_state_names")
    kwargs = env_args.get("env_kwargs", {})
    return DatasetSpec(
        agents=agents,
        fps=int(kwargs.get("fps", 10)),
        environment_state_names=tuple(env_names) if env_names else None,
        scene=Scene.from_json(kwargs.get("scene", {})),
    )
