"""One agent of a mimicd policy as a LeRobot policy (``lerobot_policy_mimicd``): found by
LeRobot's own plugin discovery, loaded by LeRobot's ``make_policy`` and processors, and planning
exactly as mimicd's policy does for that agent."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from conftest import REPO, TINY, make_spec, write_dataset
from tensordict import TensorDict

from mimicd import keys
from mimicd.config import (
    BCConfig,
    EnvRolloutConfig,
    ExecutionConfig,
    ExportConfig,
    GAILConfig,
    MultiAgentDiffusionConfig,
    MultiAgentPolicyConfig,
    TrainConfig,
    TrainRunConfig,
)

SWAP = REPO / "datasets" / "swap_expert"


def _train(root, method: str = "diffusion", dataset=SWAP, name: str = "run"):
    from mimicd import run

    policy = MultiAgentPolicyConfig(
        method=method,
        diffusion=MultiAgentDiffusionConfig(
            horizon=8, network=TINY, execution=ExecutionConfig(n_action_steps=3)
        ),
        bc=BCConfig(hidden=(16,), horizon=8),
        magail=GAILConfig(generator_hidden=(16,), discriminator_hidden=(16,), horizon=8),
    )
    cfg = TrainRunConfig(
        dataset=str(dataset),
        output_dir=str(root / name),
        policy=policy,
        train=TrainConfig(steps=6, batch_size=8, progress=False, compile="false"),
    )
    run.train(cfg, echo=lambda _: None)
    return root / name


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A tiny MIMIC-D run on the shipped swap demos, and its agent_0 as a LeRobot folder."""
    from lerobot_policy_mimicd.export import export_agent

    root = tmp_path_factory.mktemp("lerobot")
    run_dir = _train(root)
    return run_dir, export_agent(run_dir, "agent_0", root / "agent_0")


def _lerobot_agent(folder):
    """agent_0 as LeRobot loads it: its discovery, ``make_policy`` with the dataset's metadata,
    and the saved pre/post-processor pipelines."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    cfg = PreTrainedConfig.from_pretrained(folder)
    cfg.pretrained_path = folder
    policy = make_policy(cfg, ds_meta=LeRobotDatasetMetadata("swap_expert", root=SWAP))
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(folder))
    return policy, pre, post


def test_lerobot_discovers_the_plugin_by_its_distribution_name():
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    assert "mimicd" in PreTrainedConfig.get_known_choices()
    assert get_policy_class("mimicd").__name__ == "MimicdPolicy"


def test_an_exported_agent_holds_its_own_weights_only(exported):
    from safetensors.torch import load_file

    run_dir, folder = exported
    names = {p.name for p in folder.iterdir()}
    assert {"config.json", "model.safetensors"} <= names
    assert {"policy_preprocessor.json", "policy_postprocessor.json"} <= names
    weights = load_file(folder / "model.safetensors")
    assert weights and all(k.startswith(("model.heads.0.", "model.bounds.0.")) for k in weights)
    from mimicd.policy import load_policy

    whole, _ = load_policy(run_dir)
    own = {k: v for k, v in whole.state_dict().items() if k.startswith("heads.0.")}
    assert own and all(torch.equal(weights[f"model.{k}"], v) for k, v in own.items())


def test_select_action_on_lerobot_frames_equals_mimicd_for_the_same_seed(exported):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from mimicd.policy import load_policy

    run_dir, folder = exported
    policy, pre, post = _lerobot_agent(folder)
    assert type(policy).__name__ == "MimicdPolicy" and policy.config.type == "mimicd"
    whole, _ = load_policy(run_dir)
    frames = LeRobotDataset("swap_expert", root=SWAP)
    policy.reset(seed=7)
    whole.reset(seed=7)
    for index in range(5):  # across a replan (h = 3): queue and generator stay in step
        frame = frames[index]
        ours = post(policy.select_action(pre(dict(frame))))
        batch = {k: v[None] for k, v in frame.items() if isinstance(v, torch.Tensor)}
        theirs = whole.select_action(batch)  # a flat batch in, flat actions out
        assert set(theirs) == {"action.agent_0", "action.agent_1"}
        assert torch.equal(ours, theirs["action.agent_0"])
    policy.reset(seed=7)
    whole.reset(seed=7)
    chunk = policy.predict_action_chunk(pre(dict(frames[0])))
    first = {k: v[None] for k, v in frames[0].items() if isinstance(v, torch.Tensor)}
    assert torch.equal(chunk, whole.predict_action_chunk(first)["action.agent_0"])
    assert chunk.shape == (1, 7, 2)  # the plan after the current state, [B, H - 1, D]


def test_a_swap_episode_with_one_lerobot_agent_equals_the_all_mimicd_episode(exported):
    from mimicd.policy import load_policy
    from mimicd.rollout import make_eval_env, rollout

    run_dir, folder = exported
    cfg = EnvRolloutConfig(n_episodes=3, amp="none", compile="false", progress=False)
    whole, _ = load_policy(run_dir)
    alone = rollout(whole, "swap", 4, cfg)["trajs"]

    agent_0, pre, post = _lerobot_agent(folder)
    agent_1, _ = load_policy(run_dir)  # mimicd's, planning for agent_1 only
    env = make_eval_env("swap", 4, cfg)
    agent_0.reset(seed=4)
    agent_1.reset(seed=4)
    state = (keys.AGENTS, keys.OBSERVATION, keys.STATE)

    def act(td):
        batch = {f"observation.state.agent_{j}": td[state][:, j] for j in range(2)}
        first = post(agent_0.select_action(pre(batch)))  # LeRobot's processors and policy
        (second,) = agent_1.select_agent_actions(td, [1])
        td[keys.AGENTS, keys.ACTION] = torch.stack([first, second], dim=1)
        return td

    out = env.rollout(
        env.cfg.steps - 1, act, auto_reset=False, tensordict=env.reset(), break_when_any_done=False
    )
    trajs = torch.cat([out[state][:, :1], out[("next", *state)]], dim=1).transpose(1, 2)
    assert torch.equal(trajs, torch.from_numpy(alone))


@pytest.mark.parametrize("method", ["bc", "magail"])
def test_baselines_export_one_agent_and_the_centralized_reference_is_refused(tmp_path, method):
    from lerobot_policy_mimicd.export import export_agent
    from safetensors.torch import load_file

    write_dataset(tmp_path / "ds", make_spec(2), [30, 30])
    run_dir = _train(tmp_path, method, tmp_path / "ds")
    folder = export_agent(run_dir, "agent_1", tmp_path / "agent_1")
    weights = load_file(folder / "model.safetensors")
    assert weights and all(k.startswith("model.heads.1.") for k in weights)  # no discriminator
    if method == "bc":
        central = _train(tmp_path, "centralized", tmp_path / "ds", "central")
        with pytest.raises(ValueError, match="needs communication"):
            export_agent(central, "agent_0", tmp_path / "central_agent")
        with pytest.raises(ValueError, match="not one of this policy's agents"):
            export_agent(run_dir, "agent_7", tmp_path / "nobody")


def test_a_missing_weight_fails_the_load_instead_of_planning_at_random(exported, tmp_path):
    import shutil

    from lerobot_policy_mimicd.modeling_mimicd import MimicdPolicy
    from safetensors.torch import load_file, save_file

    _, folder = exported
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken)
    weights = load_file(broken / "model.safetensors")
    weights.pop(sorted(weights)[0])
    save_file(weights, broken / "model.safetensors")
    with pytest.raises(RuntimeError, match="Missing key"):
        MimicdPolicy.from_pretrained(broken)


def test_flat_batches_name_what_is_wrong():
    from mimicd.flat_batch import from_flat, to_flat

    agents = ["agent_0", "agent_1"]
    with pytest.raises(KeyError, match=r"observation\.state\.agent_0"):
        from_flat({"index": torch.zeros(2)}, agents)
    with pytest.raises(ValueError, match="disagree on the batch size"):
        from_flat(
            {
                f"observation.state.{a}": torch.zeros(n, 2)
                for a, n in zip(agents, (2, 3), strict=True)
            },
            agents,
        )
    td = from_flat({"observation.state.agent_1": torch.ones(2), "task": "swap"}, agents)
    assert td.batch_size == torch.Size([1]) and td["agent_1", "observation", "state"].shape == (
        1,
        2,
    )
    stacked = TensorDict(
        {"agents": TensorDict({"action": torch.arange(8.0).view(2, 2, 2)}, [2, 2])}, [2]
    )
    flat = to_flat(stacked, agents)
    assert torch.equal(flat["action.agent_1"], torch.tensor([[2.0, 3.0], [6.0, 7.0]]))


@pytest.mark.parametrize(
    "args",
    [dict(agent="agent_0"), dict(lerobot="out"), dict(agent="agent_0", lerobot="o", out="x")],
)
def test_export_config_names_what_the_lerobot_export_needs(args):
    with pytest.raises(ValueError, match=r"--agent and --lerobot|without --out"):
        ExportConfig(run="models/swap_mimicd", **args)


def test_no_mimicd_class_shares_a_name_with_a_lerobot_class():
    import ast

    import lerobot

    def classes(root: Path) -> set[str]:
        return {
            node.name
            for path in root.rglob("*.py")
            for node in ast.parse(path.read_text()).body
            if isinstance(node, ast.ClassDef)
        }

    ours = classes(REPO / "mimicd") | classes(REPO / "plugins")
    assert "MultiAgentPolicy" in ours and "MimicdPolicy" in ours
    assert ours & classes(Path(lerobot.__file__).parent) == set()
