"""A trained mimicd policy's agent written as a LeRobot ``pretrained_model`` folder."""

from __future__ import annotations

from pathlib import Path

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import make_pre_post_processors

from lerobot_policy_mimicd.configuration_mimicd import MimicdConfig
from lerobot_policy_mimicd.modeling_mimicd import MimicdPolicy
from mimicd import keys
from mimicd.one_agent import agent_index, one_agent
from mimicd.policy import load_policy


def _feature_type(feature: str) -> FeatureType:
    shared = (keys.FEATURE_ENVIRONMENT_STATE, keys.FEATURE_ENVIRONMENT_START)
    return FeatureType.ENV if feature in shared else FeatureType.STATE


def export_agent(
    source: str | Path, agent: str, out: str | Path, ema: bool = True, overwrite: bool = False
) -> Path:
    """Write agent ``agent`` of the policy at ``source`` (a pretrained folder, run folder,
    checkpoint or ``hf:`` id) into ``out``: LeRobot's ``config.json`` (type ``mimicd``),
    ``model.safetensors`` (that agent's weights only) and the pre/post-processor pipelines
    that LeRobot's ``make_pre_post_processors`` loads."""
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} is not empty: choose a new folder, or pass overwrite")
    whole, _ = load_policy(source, ema=ema)
    i = agent_index(whole, agent)
    obs_fn = whole.obs_fns[i]
    inputs = {
        f: PolicyFeature(_feature_type(f), (d,))
        for f, d in zip(obs_fn.features, obs_fn.dims, strict=True)
    }
    spec = whole.origin.dataset["spec"]
    width = len(next(a for a in spec["agents"] if a["name"] == whole.agents[i])["action_names"])
    config = MimicdConfig(
        agent=whole.agents[i],
        run=whole.origin.run,
        dataset=whole.origin.dataset,
        input_features=inputs,
        output_features={keys.FEATURE_ACTION: PolicyFeature(FeatureType.ACTION, (width,))},
        device="cpu",
        push_to_hub=False,
    )
    policy = MimicdPolicy(config)
    policy.model.load_state_dict(one_agent(whole, i).state_dict())
    policy.save_pretrained(out)
    for pipeline in make_pre_post_processors(config):
        pipeline.save_pretrained(out)
    return out
