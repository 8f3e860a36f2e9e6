"""What a multi-agent dataset holds: agents, their features, the scene, and ``meta/agents.json``.

A :class:`DatasetSpec` is the single description the writer, the reader, the HDF5 interop and the
importers share. It maps to LeRobot features (DESIGN.md §3):

* ``observation.state.<agent>`` and ``action.<agent>`` for every agent (required),
* ``observation.goal.<agent>`` for every agent (optional, all agents or none),
* ``observation.environment_state`` (optional, shared),
* ``observation.images.<camera>`` for each camera (optional, shared): a LeRobot **video**
  feature, ``(height, width, 3)`` uint8 frames stored as MP4 under ``videos/``.

Each per-agent feature carries ``names`` (its dims) and ``info: {"agent": <agent>}``. Because
LeRobot drops unknown keys of ``meta/info.json``, agent order and dims are also written to
``meta/agents.json`` and the scene (obstacles, plot window) to ``meta/scene.json``.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from mimicd import files, keys
from mimicd.config.checks import from_dict
from mimicd.errors import DatasetError

AGENTS_PATH = "meta/agents.json"
SCENE_PATH = "meta/scene.json"
AGENT_NAME = re.compile(r"^[a-z0-9_]+$")
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Obstacle:
    """A disc obstacle in the plane."""

    cx: float
    cy: float
    r: float


@dataclass(frozen=True)
class Scene:
    """Static scene facts used for plots and metrics (never part of an agent's observation)."""

    env: str = ""  # environment name, e.g. "swap"
    obstacles: tuple[Obstacle, ...] = ()
    xlim: tuple[float, float] | None = None  # plot window
    ylim: tuple[float, float] | None = None

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> Scene:
        """The scene of ``meta/scene.json``, type-checked (a ``ValueError`` names the field)."""
        if not isinstance(d, dict):
            raise ValueError(f"the scene must be a JSON object, got {type(d).__name__}")
        obstacles = d.get("obstacles") or ()
        if not isinstance(obstacles, list | tuple):
            raise ValueError(f"Scene.obstacles: expected a list, got {obstacles!r}")
        fields = {k: v for k, v in d.items() if k != "obstacles"}
        scene = from_dict(cls, fields | {"obstacles": ()}, "Scene")
        return replace(
            scene,
            obstacles=tuple(
                from_dict(Obstacle, o, f"Scene.obstacles[{i}]") for i, o in enumerate(obstacles)
            ),
        )


@dataclass(frozen=True)
class SceneCamera:
    """One camera stream of a dataset, stored as a LeRobot video feature."""

    name: str
    height: int
    width: int

    def __post_init__(self):
        if not AGENT_NAME.match(self.name):
            raise DatasetError(
                f"camera name {self.name!r} is not allowed: use lower-case letters, digits and '_'"
            )
        if self.height < 2 or self.width < 2:
            raise DatasetError(f"camera {self.name!r}: {self.height}x{self.width} is too small")

    @property
    def feature(self) -> str:
        return keys.image_feature(self.name)


@dataclass(frozen=True)
class AgentSpec:
    """One agent: its name and the names of the dims of each of its features."""

    name: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    goal_names: tuple[str, ...] | None = None

    def __post_init__(self):
        if not AGENT_NAME.match(self.name):
            raise DatasetError(
                f"agent name {self.name!r} is not allowed: use lower-case letters, digits and '_'"
            )
        for kind, names in (("state", self.state_names), ("action", self.action_names)):
            if not names:
                raise DatasetError(f"agent {self.name!r}: {kind}_names is empty")

    def feature_names(self) -> dict[str, tuple[str, ...]]:
        """LeRobot per-agent feature kind -> dim names (goal only when present)."""
        out = {keys.FEATURE_STATE: self.state_names, keys.FEATURE_ACTION: self.action_names}
        if self.goal_names is not None:
            out[keys.FEATURE_GOAL] = self.goal_names
        return out


@dataclass(frozen=True)
class DatasetSpec:
    """Agents, optional shared environment state, frame rate and scene of a dataset."""

    agents: tuple[AgentSpec, ...]
    fps: int = 10
    environment_state_names: tuple[str, ...] | None = None
    scene: Scene = field(default_factory=Scene)
    cameras: tuple[SceneCamera, ...] = ()

    def __post_init__(self):
        if not self.agents:
            raise DatasetError("a dataset needs at least one agent")
        names = [a.name for a in self.agents]
        if len(set(names)) != len(names):
            raise DatasetError(f"agent names must be unique, got {names}")
        with_goal = {a.goal_names is not None for a in self.agents}
        if len(with_goal) > 1:
            raise DatasetError("observation.goal must be given for every agent or for none")
        if self.fps <= 0:
            raise DatasetError(f"fps must be positive, got {self.fps}")
        if len({c.name for c in self.cameras}) != len(self.cameras):
            raise DatasetError(f"camera names must be unique, got {[c.name for c in self.cameras]}")

    @property
    def agent_names(self) -> list[str]:
        return [a.name for a in self.agents]

    @property
    def has_goal(self) -> bool:
        return self.agents[0].goal_names is not None

    @property
    def homogeneous(self) -> bool:
        """True when all agents have the same features with the same dims (stackable)."""
        first = {k: len(v) for k, v in self.agents[0].feature_names().items()}
        return all({k: len(v) for k, v in a.feature_names().items()} == first for a in self.agents)

    def lerobot_features(self) -> dict[str, dict]:
        """The ``features`` argument of ``LeRobotDataset.create``."""
        out = {}
        for agent in self.agents:
            for kind, names in agent.feature_names().items():
                out[keys.agent_feature(kind, agent.name)] = {
                    "dtype": "float32",
                    "shape": (len(names),),
                    "names": list(names),
                    "info": {"agent": agent.name},
                }
        if self.environment_state_names is not None:
            out[keys.FEATURE_ENVIRONMENT_STATE] = {
                "dtype": "float32",
                "shape": (len(self.environment_state_names),),
                "names": list(self.environment_state_names),
            }
        for cam in self.cameras:
            out[cam.feature] = {
                "dtype": "video",
                "shape": (cam.height, cam.width, 3),
                "names": ["height", "width", "channels"],
            }
        return out

    def feature_dims(self) -> dict[str, int]:
        """LeRobot feature name -> dim, for every vector feature of this spec (not videos)."""
        feats = self.lerobot_features().items()
        return {k: v["shape"][0] for k, v in feats if v["dtype"] == "float32"}

    def to_json(self) -> dict:
        """The spec as plain JSON data (stored in checkpoints)."""
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> DatasetSpec:
        def names(v):
            if v is None:
                return None
            if not isinstance(v, list | tuple) or not all(isinstance(n, str) and n for n in v):
                raise ValueError(f"feature names must be a list of non-empty strings, got {v!r}")
            return tuple(v)

        return cls(
            agents=tuple(
                AgentSpec(
                    a["name"],
                    names(a["state_names"]),
                    names(a["action_names"]),
                    names(a.get("goal_names")),
                )
                for a in d["agents"]
            ),
            fps=int(d["fps"]),
            environment_state_names=names(d.get("environment_state_names")),
            scene=Scene.from_json(d.get("scene", {})),
            cameras=tuple(SceneCamera(**c) for c in d.get("cameras", ())),
        )

    # --- meta/agents.json + meta/scene.json ----------------------------------------------------
    def write_meta(self, root: Path) -> None:
        agents = {
            "schema_version": SCHEMA_VERSION,
            "agents": [
                {
                    "name": a.name,
                    "features": {
                        kind: {"dim": len(names), "names": list(names)}
                        for kind, names in a.feature_names().items()
                    },
                }
                for a in self.agents
            ],
            "homogeneous": self.homogeneous,
            "environment_state_names": (
                list(self.environment_state_names) if self.environment_state_names else None
            ),
            "cameras": [asdict(c) for c in self.cameras],
        }
        _write_json(root / AGENTS_PATH, agents)
        _write_json(root / SCENE_PATH, self.scene.to_json())

    @classmethod
    def read(cls, root: Path) -> DatasetSpec:
        """Read the spec of the dataset at ``root`` (meta/agents.json, scene.json, info.json)."""
        root = Path(root)
        agents_json = read_json(root / AGENTS_PATH, "the agent list of a mimicd dataset")
        info = read_json(root / "meta/info.json", "LeRobot's dataset info")
        scene_json = read_json(root / SCENE_PATH, "the scene, written with agents.json")
        try:
            scene = Scene.from_json(scene_json)
        except (AttributeError, KeyError, TypeError, ValueError) as e:
            raise DatasetError(f"{root / SCENE_PATH} is malformed ({e})") from e
        try:
            agents = tuple(
                AgentSpec(
                    name=a["name"],
                    state_names=tuple(a["features"][keys.FEATURE_STATE]["names"]),
                    action_names=tuple(a["features"][keys.FEATURE_ACTION]["names"]),
                    goal_names=(
                        tuple(a["features"][keys.FEATURE_GOAL]["names"])
                        if keys.FEATURE_GOAL in a["features"]
                        else None
                    ),
                )
                for a in agents_json["agents"]
            )
            env_names = agents_json.get("environment_state_names")
            spec = cls(
                agents=agents,
                fps=int(info["fps"]),
                environment_state_names=tuple(env_names) if env_names else None,
                scene=scene,
                cameras=tuple(SceneCamera(**c) for c in agents_json.get("cameras") or ()),
            )
        except (KeyError, TypeError) as e:
            raise DatasetError(
                f"{root / AGENTS_PATH} is malformed (missing {e}); it must list every agent with "
                f"its '{keys.FEATURE_STATE}' and '{keys.FEATURE_ACTION}' names"
            ) from e
        missing = set(spec.lerobot_features()) - set(info.get("features", {}))
        if missing:
            raise DatasetError(
                f"{root / 'meta/info.json'} lacks the features {sorted(missing)} that "
                f"{root / AGENTS_PATH} declares"
            )
        return spec


def _write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    files.write_text(path, json.dumps(obj, indent=2) + "\n")


MAX_JSON_BYTES = 64 << 20  # metadata is kilobytes; anything this large is not a dataset's


def read_json(path: Path, what: str = ""):
    """A dataset's JSON metadata file: a regular file (a FIFO or device would block or never
    end) of bounded size, valid JSON; a :class:`DatasetError` names the file otherwise."""
    if not path.exists():
        hint = f" ({what})" if what else ""
        raise DatasetError(
            f"{path} is missing{hint}: is {path.parent.parent} a mimicd dataset folder?"
        )
    if not path.is_file():
        raise DatasetError(f"{path} is not a regular file")
    if path.stat().st_size > MAX_JSON_BYTES:
        raise DatasetError(f"{path} is {path.stat().st_size} bytes: not dataset metadata")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path} is corrupt (not valid JSON: {e})") from e
