"""TensorDict keys and LeRobot feature names, defined once.

Shape letters used in comments throughout mimicd:

    B  batch (training windows)      E  episodes (batched environments / rollouts)
    N  agents                        H  plan horizon (action chunk length)
    T  time (frames of an episode)   D  feature dimension
    F  frames of a whole dataset

In memory mimicd follows TorchRL's multi-agent layout: homogeneous agents are stacked under the
group ``"agents"`` (batch ``[*B, N]``); heterogeneous agents get one group per agent name. Entries
shared by all agents (episode, frame, task, environment state) stay at the root.
"""

# --- groups -----------------------------------------------------------------------------------
AGENTS = "agents"  # group of stacked homogeneous agents, batch [*B, N]

# --- per-agent entries (inside a group) -------------------------------------------------------
OBSERVATION = "observation"
STATE = "state"  # (OBSERVATION, STATE): what the agent measures of itself
GOAL = "goal"  # (OBSERVATION, GOAL): optional goal of the agent
ACTION = "action"  # the command the agent issued at t (a chunk [H, D] in training windows)
ACTION_IS_PAD = "action_is_pad"  # bool [H]: True where the chunk was end-padded
REWARD = "reward"  # environments: ("agents", "reward") [E, N, 1]
ENVIRONMENT_STATE = "environment_state"  # (OBSERVATION, ENVIRONMENT_STATE) at the root
# (OBSERVATION, ENVIRONMENT_START) at the root: the environment state at the episode's first
# frame (the lift's pot placement). Not stored: training windows derive it from their episode's
# first frame, and environments that have an environment state report it at every step.
ENVIRONMENT_START = "environment_start"

# --- root entries -----------------------------------------------------------------------------
EPISODE = "episode"  # episode index, int64
FRAME = "frame"  # frame index within the episode, int64
INDEX = "index"  # global frame index in the dataset, int64
TASK = "task"  # task index (the episode's mode id), int64
TIMESTAMP = "timestamp"  # seconds since the episode start, float32

# --- LeRobot feature names (DESIGN.md §3) ------------------------------------------------------
# Per-agent features are "<kind>.<agent>"; shared ones have no agent suffix.
FEATURE_STATE = "observation.state"
FEATURE_GOAL = "observation.goal"
FEATURE_ACTION = "action"
FEATURE_ENVIRONMENT_STATE = "observation.environment_state"
# derived from observation.environment_state (ENVIRONMENT_START above), never stored
FEATURE_ENVIRONMENT_START = "observation.environment_start"
FEATURE_IMAGES = "observation.images"  # + ".<camera>": LeRobot video features, (H, W, 3) uint8

# Per-agent feature kind -> key inside the agent group of the TensorDict.
AGENT_FEATURES: dict[str, tuple[str, ...]] = {
    FEATURE_STATE: (OBSERVATION, STATE),
    FEATURE_GOAL: (OBSERVATION, GOAL),
    FEATURE_ACTION: (ACTION,),
}
# Shared feature -> key at the TensorDict root.
SHARED_FEATURES: dict[str, tuple[str, ...]] = {
    FEATURE_ENVIRONMENT_STATE: (OBSERVATION, ENVIRONMENT_STATE),
}
# Derived shared feature -> (its key at the TensorDict root, the stored feature it comes from).
DERIVED_FEATURES: dict[str, tuple[tuple[str, ...], str]] = {
    FEATURE_ENVIRONMENT_START: ((OBSERVATION, ENVIRONMENT_START), FEATURE_ENVIRONMENT_STATE),
}
REQUIRED_AGENT_FEATURES = (FEATURE_STATE, FEATURE_ACTION)


def agent_feature(kind: str, agent: str) -> str:
    """LeRobot feature name of a per-agent feature, e.g. ``observation.state.agent_0``."""
    return f"{kind}.{agent}"


def image_feature(camera: str) -> str:
    """LeRobot feature name of a camera stream, e.g. ``observation.images.front``."""
    return f"{FEATURE_IMAGES}.{camera}"
