"""Multi-agent policies: joint loss, gradient ownership, decentralization, sampling, queues."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from conftest import TINY, make_spec, write_dataset

from mimicd import keys
from mimicd.config import (
    AgentObservationConfig,
    DiffusionLossConfig,
    DiTConfig,
    EDMConfig,
    ExecutionConfig,
    MultiAgentDiffusionConfig,
    MultiAgentPolicyConfig,
    TrainRunConfig,
    from_dict,
    to_dict,
)
from mimicd.data import WindowSampler, compute_stats, load
from mimicd.observation import ObservationFunction, perturb_states
from mimicd.policy import make_policy

METHODS = ["diffusion", "centralized", "madiff", "latentom", "bc", "magail"]
TINY_NO_DROPOUT = dataclasses.replace(TINY, dropout=0.0)
GROUPS = {"edm": EDMConfig, "loss": DiffusionLossConfig, "execution": ExecutionConfig}


def diffusion_cfg(**settings) -> MultiAgentDiffusionConfig:
    """A MultiAgentDiffusionConfig from flat settings, each sorted into its group (network,
    edm, ...)."""
    groups = {g: {} for g in GROUPS}
    for name in list(settings):
        for g, cls in GROUPS.items():
            if name in cls.__dataclass_fields__:
                groups[g][name] = settings.pop(name)
    return MultiAgentDiffusionConfig(**settings, **{g: GROUPS[g](**kw) for g, kw in groups.items()})


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy") / "ds"
    spec = make_spec(3, goal=True, env_state=True)
    write_dataset(root, spec, [30, 25, 40])
    data = load(root)
    return spec, data, compute_stats(data)


def policy_cfg(method="diffusion", other_states=True, **diffusion):
    diffusion = {"horizon": 6, "network": TINY, **diffusion}
    return MultiAgentPolicyConfig(
        method=method,
        observation=AgentObservationConfig(other_states=other_states),
        diffusion=diffusion_cfg(**diffusion),
    )


def build(dataset, cfg: MultiAgentPolicyConfig, seed=0):
    spec, data, stats = dataset
    torch.manual_seed(seed)
    return make_policy(cfg, spec, stats, data)


def windows(dataset, horizon, batch=8, seed=0):
    return WindowSampler(dataset[1], horizon, batch, torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("independent", [False, True])
def test_joint_loss_is_the_exact_sum_of_every_agent_term(dataset, method, independent):
    cfg = policy_cfg(method)
    policy = build(dataset, cfg)
    s = windows(dataset, cfg.horizon)
    batch = torch.stack([s.sample() for _ in range(3)]) if independent else s.sample()
    if method == "latentom" and independent:  # its consistency term compares the same moments
        with pytest.raises(ValueError, match=r"--train\.batching paired"):
            policy(batch)
        return
    out = policy(batch, generator=torch.Generator().manual_seed(1))
    terms = [k for k in out.keys() if k != "loss"]
    expected = {
        "diffusion": ["loss_agent_0", "loss_agent_1", "loss_agent_2"],
        "madiff": ["loss_agent_0", "loss_agent_1", "loss_agent_2"],
        "latentom": ["loss_agent_0", "loss_agent_1", "loss_agent_2", "loss_consistency"],
        "bc": ["loss_agent_0", "loss_agent_1", "loss_agent_2"],
        "magail": ["loss_agent_0", "loss_agent_1", "loss_agent_2", "loss_discriminator"],
        "centralized": ["loss_joint"],
    }[method]
    assert sorted(terms) == expected
    total = out[terms[0]].clone()
    for k in terms[1:]:
        total = total + out[k]
    assert torch.equal(out["loss"], total)
    assert all(out[k].ndim == 0 and torch.isfinite(out[k]) and out[k] > 0 for k in terms)


def _warm(policy, cfg, dataset, steps=3):
    """A few optimizer steps, so zero-initialised layers pass gradients on."""
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-2)
    s = windows(dataset, cfg.horizon)
    for _ in range(steps):
        opt.zero_grad()
        policy(s.sample())["loss"].backward()
        opt.step()
    opt.zero_grad(set_to_none=True)
    return s


@pytest.mark.parametrize("method", ["diffusion", "madiff", "latentom", "bc", "magail"])
def test_gradients_reach_every_head_and_only_its_own(dataset, method):
    diffusion = method in ("diffusion", "madiff", "latentom")
    cfg = policy_cfg(method, network=TINY_NO_DROPOUT) if diffusion else policy_cfg(method)
    policy = build(dataset, cfg)
    s = _warm(policy, cfg, dataset)
    batch = s.sample()
    for i, agent in enumerate(policy.agents):
        policy.zero_grad(set_to_none=True)
        policy(batch, generator=torch.Generator().manual_seed(2))[f"loss_{agent}"].backward()
        for j, head in enumerate(policy.heads):
            grads = [p.grad for p in head.parameters()]
            if j == i:
                assert all(g is not None for g in grads), f"head {j} misses gradients"
                assert sum(g.abs().sum() for g in grads) > 0
            else:
                assert all(g is None or not g.any() for g in grads), f"loss_{agent} reached {j}"
    if method == "magail":  # the generator terms never train the discriminator, and back
        policy.zero_grad(set_to_none=True)
        out = policy(batch)
        (out["loss_agent_0"] + out["loss_agent_1"] + out["loss_agent_2"]).backward()
        assert all(p.grad is None or not p.grad.any() for p in policy.discriminator.parameters())
        policy.zero_grad(set_to_none=True)
        policy(batch)["loss_discriminator"].backward()
        assert all(p.grad is None or not p.grad.any() for p in policy.heads.parameters())
        assert any(p.grad.abs().sum() > 0 for p in policy.discriminator.parameters())


def test_diffusion_heads_output_zero_at_init(dataset):
    policy = build(dataset, policy_cfg())
    for head in policy.heads:
        x = torch.randn(4, 6, 2)
        out = head.net(x, torch.randn(4), torch.randn(4, head.obs_norm.mean.numel()))
        assert torch.equal(out, torch.zeros_like(out))


def test_observation_functions_select_the_configured_features(dataset):
    spec, data, stats = dataset
    dims, agents = spec.feature_dims(), spec.agent_names
    mimic = ObservationFunction(agents, 1, AgentObservationConfig(), dims)
    assert mimic.features == [
        "observation.state.agent_1",
        "observation.state.agent_0",
        "observation.state.agent_2",
    ]
    vanilla = ObservationFunction(agents, 1, AgentObservationConfig(other_states=False), dims)
    assert vanilla.features == ["observation.state.agent_1"]
    extra = AgentObservationConfig(other_states=False, own_goal=True, environment_state=True)
    full = ObservationFunction(agents, 2, extra, dims)
    assert full.features == [
        "observation.state.agent_2",
        "observation.goal.agent_2",
        "observation.environment_state",
    ]
    frames = data[:5]
    want = torch.cat(
        [
            frames["agents", "observation", "state"][:, 2],
            frames["agents", "observation", "goal"][:, 2],
            frames["observation", "environment_state"],
        ],
        -1,
    )
    assert torch.equal(full(frames), want) and full.dim == 7
    mean, std = full.stats(stats)
    assert mean.shape == std.shape == (7,)
    assert torch.allclose(mean[:2], data["agents", "observation", "state"][:, 2].mean(0))
    assert torch.allclose(std[4:], data["observation", "environment_state"].std(0, correction=0))
    with pytest.raises(ValueError, match="selects no feature"):
        AgentObservationConfig(own_state=False, other_states=False)
    # the episode's start: read from its own entry, normalised as the environment state
    begun = AgentObservationConfig(own_state=False, other_states=False, environment_start=True)
    start = ObservationFunction(agents, 0, begun, dims)
    assert start.features == ["observation.environment_start"] and start.dim == 3
    windows = WindowSampler(data, horizon=4, batch_size=8).sample(torch.arange(0, 40, 5))
    first = windows["observation", "environment_start"]
    assert torch.equal(start(windows), first)
    assert not torch.equal(first, windows["observation", "environment_state"])
    assert torch.equal(start.stats(stats)[1], full.stats(stats)[1][4:])
    with pytest.raises(KeyError, match="environment_start"):
        start(frames)


def test_observation_functions_work_on_per_agent_groups(tmp_path):
    spec = make_spec(2, goal=False, hetero=True)
    write_dataset(tmp_path / "ds", spec, [12, 9])
    data = load(tmp_path / "ds")  # heterogeneous: one group per agent
    f = ObservationFunction(spec.agent_names, 0, AgentObservationConfig(), spec.feature_dims())
    want = torch.cat(
        [data["agent_0", "observation", "state"], data["agent_1", "observation", "state"]], -1
    )
    assert torch.equal(f(data), want)
    with pytest.raises(ValueError, match="no goals"):
        ObservationFunction(
            spec.agent_names, 0, AgentObservationConfig(own_goal=True), spec.feature_dims()
        )


def _plan(policy, obs, i, seed=7):
    policy.eval()
    return policy.plan(i, obs, torch.Generator().manual_seed(seed))


def _perturb_everything_but(obs, keep_state_of: list[int]):
    """Change every feature except the states of the given agents."""
    out = obs.clone()
    state = out["agents", "observation", "state"]
    for j in range(state.shape[1]):
        if j not in keep_state_of:
            state[:, j] += 3.0
    out["agents", "observation", "goal"] += 5.0
    out["observation", "environment_state"] -= 2.0
    out["agents", "action"] += 1.0
    return out


@pytest.mark.parametrize("plan_frame", ["absolute", "relative"])
def test_madiff_plans_the_team_from_its_own_observation_and_keeps_its_part(dataset, plan_frame):
    from mimicd.policy import STATE_KEY

    cfg = policy_cfg("madiff", plan_frame=plan_frame, state_noise=0.1)
    policy = build(dataset, cfg)
    _warm(policy, cfg, dataset, steps=5)  # a trained-looking net, not the zero init
    obs = dataset[1][:6]
    with torch.no_grad():
        for i in range(3):
            base = _plan(policy, obs, i)
            assert base.shape == (6, 5, 2)  # its own part of the team's plan
            unseen = _perturb_everything_but(obs, keep_state_of=[0, 1, 2])  # goals, scene
            assert torch.equal(_plan(policy, unseen, i), base)  # bit-identical
            mate = (i + 1) % 3  # a teammate's state is observed: the plan follows it
            moved = _perturb_everything_but(obs, keep_state_of=[j for j in range(3) if j != mate])
            assert not torch.equal(_plan(policy, moved, i), base)
        state = policy._joint(obs, STATE_KEY)
        team = policy.heads[1].sample(
            policy.obs_fns[1](obs), state, torch.Generator().manual_seed(7)
        )
        assert team.shape[-1] == 6 and torch.equal(team[..., 2:4], _plan(policy, obs, 1))
    with pytest.raises(ValueError, match=r"observation\.other_states true"):
        build(dataset, policy_cfg("madiff", other_states=False))
    assert not policy.needs_communication and build(
        dataset, policy_cfg("madiff", other_states=False, inpaint_state=False)
    )


def test_latentom_plans_from_its_own_latents_and_its_consensus_term_is_the_pairs_gap(dataset):
    from mimicd.one_agent import one_agent

    cfg = policy_cfg("latentom", other_states=False)  # each agent observes itself only
    policy = build(dataset, cfg)
    _warm(policy, cfg, dataset, steps=5)
    obs = dataset[1][:6]
    with torch.no_grad():
        for i in range(3):
            base = _plan(policy, obs, i)
            others = _perturb_everything_but(obs, keep_state_of=[i])
            assert torch.equal(_plan(policy, others, i), base)  # bit-identical: decentralized
        batch = windows(dataset, cfg.horizon).sample()
        policy.eval()
        out = policy(batch)
        shared = [h.encoder(policy.obs_fns[i](batch))[1] for i, h in enumerate(policy.heads)]
        gaps = [((shared[i] - shared[j]) ** 2).mean() for i in range(3) for j in range(i)]
        want = cfg.latentom.consistency_weight * torch.stack(gaps).mean()
        assert torch.allclose(out["loss_consistency"], want) and out["loss_consistency"] > 0
    assert not policy.needs_communication and one_agent(policy, 1).heads[1] is not None

    talk = dataclasses.replace(cfg, latentom=dataclasses.replace(cfg.latentom, communicate=True))
    policy = build(dataset, talk)
    _warm(policy, talk, dataset, steps=5)
    with torch.no_grad():  # the averaged consensus carries what the others observe
        base = _plan(policy, obs, 0)
        assert not torch.equal(_plan(policy, _perturb_everything_but(obs, [0]), 0), base)
    assert policy.needs_communication and talk.label == "latentom_comm"
    with pytest.raises(ValueError, match="needs communication"):
        one_agent(policy, 0)


@pytest.mark.parametrize("plan_frame", ["absolute", "relative"])
def test_decentralization_plans_depend_only_on_the_observation_function(dataset, plan_frame):
    data = dataset[1]
    obs = data[:6]
    for other_states in (True, False):
        cfg = policy_cfg(other_states=other_states, plan_frame=plan_frame, state_noise=0.1)
        policy = build(dataset, cfg)
        _warm(policy, cfg, dataset, steps=5)  # a trained-looking net, not the zero init
        with torch.no_grad():
            for i in range(3):
                base = _plan(policy, obs, i)
                seen = [i, *([j for j in range(3) if j != i] if other_states else [])]
                same = _perturb_everything_but(obs, keep_state_of=seen)
                assert torch.equal(_plan(policy, same, i), base)  # bit-identical
                others = _perturb_everything_but(obs, keep_state_of=[i])
                changed = not torch.equal(_plan(policy, others, i), base)
                assert changed == other_states  # MIMIC-D sees the others; Vanilla does not
    # agent 0's plan does not depend on whether (or with what noise) the others plan
    policy.reset(seed=3)
    chunk = policy.predict_action_chunk(obs)["agents", "action"]
    policy.reset(seed=3)
    with torch.no_grad():
        alone = policy.plan(0, obs, policy._generators[0])
    assert torch.equal(chunk[:, 0], alone)


def test_sampling_is_deterministic_under_a_seed(dataset):
    policy = build(dataset, policy_cfg())
    _warm(policy, policy_cfg(), dataset)
    policy.eval()
    obs = dataset[1][:4]
    runs = []
    for seed in (1, 1, 2):
        policy.reset(seed=seed)
        runs.append(policy.predict_action_chunk(obs)["agents", "action"])
    assert runs[0].shape == (4, 3, 5, 2)  # inpainted plan: H - 1 = 5 actions
    assert torch.equal(runs[0], runs[1]) and not torch.equal(runs[0], runs[2])


def test_select_action_executes_h_steps_then_replans(dataset):
    cfg = policy_cfg(n_action_steps=3)
    policy = build(dataset, cfg).eval()
    obs = dataset[1][:2]
    calls = []
    plan = policy.plan

    def counting(i, o, g=None):
        calls.append(i)
        return plan(i, o, g)

    policy.plan = counting
    policy.reset(seed=0)
    chunk = policy.predict_action_chunk(obs)["agents", "action"]  # [B, N, 5, 2]
    policy.reset(seed=0)
    calls.clear()
    actions = [policy.select_action(obs)["agents", "action"] for _ in range(4)]
    assert calls == [0, 1, 2, 0, 1, 2]  # each agent replans after 3 executed steps
    for k in range(3):
        assert torch.equal(actions[k], chunk[:, :, k])
    assert actions[0].shape == (2, 3, 2)


def test_heterogeneous_agents_and_inpainting_needs_equal_dims(tmp_path):
    spec = make_spec(2, goal=False, hetero=True)
    write_dataset(tmp_path / "ds", spec, [12, 9])
    data = load(tmp_path / "ds")
    stats = compute_stats(data)
    with pytest.raises(ValueError, match="agent agent_1 has 2 state and 3 action dims"):
        make_policy(policy_cfg(), spec, stats, data)
    for method in ("diffusion", "centralized", "bc", "magail"):
        policy = make_policy(policy_cfg(method, inpaint_state=False), spec, stats, data)
        s = WindowSampler(data, 6, 4, torch.Generator().manual_seed(0))
        assert torch.isfinite(policy(s.sample())["loss"])
        policy.eval().reset(seed=0)
        out = policy.predict_action_chunk(data[:3])
        assert out["agent_0", "action"].shape[-1] == 2 and out["agent_1", "action"].shape[-1] == 3


def test_guidance_and_sigma_data(dataset):
    policy = build(dataset, policy_cfg())
    sd = [float(h.sigma_data) for h in policy.heads]
    assert all(0.8 < s < 1.2 for s in sd)  # std of mean/std-normalised plans ≈ 1
    fixed = build(dataset, policy_cfg(sigma_data=0.5))
    assert all(float(h.sigma_data) == 0.5 for h in fixed.heads)
    guided = build(dataset, policy_cfg(guidance_scale=3.0))
    _warm(guided, policy_cfg(), dataset)
    obs = dataset[1][:4]
    with torch.no_grad():
        a = _plan(guided, obs, 0)
        guided.heads[0].cfg.execution.guidance_scale = 1.0
        b = _plan(guided, obs, 0)
    assert not torch.equal(a, b)
    with pytest.raises(ValueError, match="condition_dropout > 0"):
        diffusion_cfg(guidance_scale=2.0, condition_dropout=0.0)


def test_condition_dropout_changes_only_the_training_loss(dataset):
    torch.manual_seed(0)
    batch = windows(dataset, 6).sample()
    losses = {}
    for p_drop in (0.0, 0.5):
        policy = build(dataset, policy_cfg(condition_dropout=p_drop))
        with torch.no_grad():  # undo adaLN-Zero, so that what the network sees matters
            for p in policy.parameters():
                if not p.any():
                    p.normal_(0, 0.3)
        policy.train()
        gen = torch.Generator().manual_seed(3)
        losses[p_drop] = policy(batch, generator=gen)["loss"].item()
        policy.eval()
        with torch.no_grad():
            losses[p_drop, "plan"] = _plan(policy, dataset[1][:4], 0)
    assert losses[0.0] != losses[0.5]
    assert torch.equal(losses[0.0, "plan"], losses[0.5, "plan"])
    with pytest.raises(ValueError, match="condition_dropout must be in"):
        DiffusionLossConfig(condition_dropout=1.0)


def test_one_batch_overfit(dataset):
    big = DiTConfig(width=64, depth=2, heads=4, obs_token_width=16, dropout=0.0)
    cfg = policy_cfg(network=big, condition_dropout=0.0)
    policy = build(dataset, cfg)
    batch = windows(dataset, cfg.horizon, batch=16).sample()
    opt = torch.optim.AdamW(policy.parameters(), lr=2e-3)

    def loss():  # the same noise every step: a fixed objective
        return policy(batch, generator=torch.Generator().manual_seed(0))["loss"]

    first = loss().item()
    for _ in range(200):
        opt.zero_grad()
        loss().backward()
        opt.step()
    assert loss().item() < first / 10


def test_configs_validate_and_round_trip():
    with pytest.raises(
        ValueError, match=r"MultiAgentPolicyConfig.method must be one of .* got 'gail'"
    ):
        MultiAgentPolicyConfig(method="gail")
    with pytest.raises(ValueError, match=r"n_action_steps .* exceeds the actions in a plan"):
        diffusion_cfg(horizon=4, n_action_steps=4)
    with pytest.raises(ValueError, match="sampler"):
        ExecutionConfig(sampler="ddim")
    cfg = TrainRunConfig()
    cfg.policy.bc.hidden = (7, 8)
    cfg.train.betas = (0.8, 0.9)
    back = from_dict(TrainRunConfig, to_dict(cfg))
    assert back == cfg
    with pytest.raises(ValueError, match="unknown fields"):
        from_dict(TrainRunConfig, {"polcy": {}})


def test_action_keys_match_the_dataset_layout(dataset):
    policy = build(dataset, policy_cfg("bc"))
    out = policy.eval().predict_action_chunk(dataset[1][:3])
    assert out[keys.AGENTS, keys.ACTION].shape == (3, 3, 1, 2)


def test_relative_plan_frame_round_trips_and_restores_from_a_state_dict(dataset):
    spec, data, stats = dataset
    cfg = policy_cfg(plan_frame="relative")
    policy = build(dataset, cfg)
    head = policy.heads[1]
    assert head.action_norm.mean.shape == (6, 2)  # per plan step and dim
    assert torch.equal(head.action_norm.mean[0], torch.zeros(2))  # step 0 is the state itself
    assert torch.equal(head.action_norm.std[0], torch.ones(2))
    batch = windows(dataset, 6).sample()
    actions = batch["agents", "action"][:, 1]
    state = batch["agents", "observation", "state"][:, 1]
    plan = torch.cat([state.unsqueeze(1), actions[:, :5]], dim=1)
    x0 = head.clean_plan(actions, state)
    torch.testing.assert_close(head.raw_plan(x0, state), plan)
    torch.testing.assert_close(x0[:, 0], torch.zeros_like(x0[:, 0]))
    # offsets from the state are normalised to unit scale at every step past the first
    windows_all = windows(dataset, 6, batch=4000).sample()
    offsets = head.clean_plan(
        windows_all["agents", "action"][:, 1], windows_all["agents", "observation", "state"][:, 1]
    )
    assert 0.7 < float(offsets[:, 1:].std()) < 1.3
    _warm(policy, cfg, dataset, steps=3)
    restored = make_policy(cfg, spec, stats, data=None, measure=False)
    restored.load_state_dict(policy.state_dict())
    obs = data[:5]
    for i in range(3):
        torch.testing.assert_close(_plan(restored, obs, i), _plan(policy, obs, i), rtol=0, atol=0)
    with pytest.raises(ValueError, match="relative"):
        make_policy(cfg, spec, stats, data=None)


def test_state_noise_perturbs_only_states_and_only_in_training(dataset):
    batch = windows(dataset, 6, batch=512).sample()
    noisy = perturb_states(batch, [], 0.25, torch.Generator().manual_seed(0))
    delta = noisy["agents", "observation", "state"] - batch["agents", "observation", "state"]
    assert 0.22 < float(delta.std()) < 0.28 and abs(float(delta.mean())) < 0.03
    for key in [("agents", "action"), ("agents", "observation", "goal")]:
        assert torch.equal(noisy[key], batch[key])
    cfg = policy_cfg(state_noise=0.25, condition_dropout=0.0, network=TINY_NO_DROPOUT)
    policy = build(dataset, cfg)
    _warm(policy, cfg, dataset, steps=3)
    small = batch[:16]

    def loss(p):
        return p(small, torch.Generator().manual_seed(1))["loss"]

    policy.train()
    noisy_loss = loss(policy)
    policy.cfg.loss.state_noise = 0.0
    clean_loss = loss(policy)
    assert not torch.equal(noisy_loss, clean_loss)
    policy.eval()  # evaluation losses never see the noise
    eval_clean = loss(policy)
    policy.cfg.loss.state_noise = 0.25
    assert torch.equal(loss(policy), eval_clean)
    with pytest.raises(ValueError, match="state_noise"):
        DiffusionLossConfig(state_noise=-1.0)


def test_compiled_planner_matches_eager_planning_and_leaves_training_eager(dataset):
    cfg = policy_cfg()
    policy = build(dataset, cfg)
    _warm(policy, cfg, dataset, steps=3)
    policy.eval()
    obs = dataset[1][:4]
    eager = [_plan(policy, obs, 0)]
    policy.heads[0].compile_planner()  # one head: each head compiles at its first plan
    with torch.no_grad():
        compiled = [_plan(policy, obs, 0)]
    for a, b in zip(eager, compiled, strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-4)
    assert policy.heads[0]._planner is not None
    policy.train()  # training never goes through the frozen graph
    loss = policy(windows(dataset, 6).sample())["loss"]
    loss.backward()
    assert all(p.grad is not None for p in policy.heads[0].net.parameters() if p.requires_grad)
    policy.compile_planner(False)
    assert policy.heads[0]._planner is None


@pytest.mark.parametrize("method", ["diffusion", "centralized"])
def test_plan_bound_clamps_plans_to_the_demonstrated_action_range(dataset, method):
    _, data, stats = dataset
    free = build(dataset, policy_cfg(method)).eval()
    bounded = build(dataset, policy_cfg(method, plan_bound=0.1)).eval()
    bounded.load_state_dict(free.state_dict())  # the range is not part of the weights
    heads = [free.head, bounded.head] if method == "centralized" else [*free.heads, *bounded.heads]
    for head in heads:
        head.action_norm.std.mul_(50)  # plans spread far outside the demonstrations
    obs = data[:6]
    with torch.no_grad():
        free.reset(seed=2), bounded.reset(seed=2)
        a = free.predict_action_chunk(obs)["agents", "action"]  # [B, N, h, D]
        b = bounded.predict_action_chunk(obs)["agents", "action"]
    low = stats["agents", "action", "min"][:, None]  # [N, 1, D]
    high = stats["agents", "action", "max"][:, None]
    low, high = low - 0.1 * (high - low), high + 0.1 * (high - low)
    assert ((a < low) | (a > high)).any()  # unbounded, the plans leave the range
    assert ((b >= low) & (b <= high)).all()
    torch.testing.assert_close(b, torch.maximum(torch.minimum(a, high), low))  # exactly clamped
    assert bounded.state_dict().keys() == free.state_dict().keys()
    with pytest.raises(ValueError, match="plan_bound"):
        ExecutionConfig(plan_bound=-0.5)


def test_the_endpoint_term_is_its_weight_times_the_first_steps_squared_error(dataset):
    from mimicd import edm
    from mimicd.diffusion import endpoint_loss
    from mimicd.observation import agent_entry
    from mimicd.policy import STATE_KEY

    batch = windows(dataset, 6, batch=16).sample()
    losses = {}
    for w in (0.0, 2.0, 3.0):
        cfg = policy_cfg(network=TINY_NO_DROPOUT, condition_dropout=0.0, endpoint_loss_weight=w)
        policy = build(dataset, cfg)
        with torch.no_grad():  # a network that is not zero, so the first step's error is too
            for p in policy.parameters():
                p.add_(0.05 * torch.randn_like(p))
        losses[w] = policy(batch, generator=torch.Generator().manual_seed(4))
    # the same draws in every run: the term is linear in its weight, and exactly w · E[...]
    for k in ("loss_agent_0", "loss_agent_1", "loss_agent_2"):
        d2, d3 = losses[2.0][k] - losses[0.0][k], losses[3.0][k] - losses[0.0][k]
        assert d2 > 0 and torch.allclose(d3, 1.5 * d2, rtol=1e-4)
    # recompute agent 0's term from the EDM loss the head calls
    head, agents = policy.heads[0], policy.agents
    state = agent_entry(batch, agents, 0, STATE_KEY)
    y = head.clean_plan(agent_entry(batch, agents, 0, ("action",)), state)
    mask = torch.cat(
        [
            torch.ones_like(batch["agents", "action_is_pad"][:, 0, :1]),
            ~batch["agents", "action_is_pad"][:, 0, :5],
        ],
        dim=1,
    )
    gen = torch.Generator().manual_seed(4)
    o = head.obs_norm(policy.obs_fns[0](batch))
    base, d = edm.edm_loss(head.net, y, o, head.sigma_data, gen, mask, -1.2, 1.2)
    torch.testing.assert_close(
        losses[3.0]["loss_agent_0"], (base + 3.0 * endpoint_loss(d, y)).mean()
    )
    # without inpainting there is no first step to hold: the weight changes nothing
    free = {}
    for w in (0.0, 2.0):
        cfg = policy_cfg(inpaint_state=False, network=TINY_NO_DROPOUT, endpoint_loss_weight=w)
        free[w] = build(dataset, cfg)(batch, generator=torch.Generator().manual_seed(4))["loss"]
    assert torch.equal(free[0.0], free[2.0])


def test_every_method_is_a_registered_plugin_that_the_base_module_never_imports():
    """Each MultiAgentPolicyConfig.method names a policy class in the ``mimicd.methods`` entry
    points, and building or loading one needs no import of the method modules from
    ``mimicd.policy`` (they are loaded from their entry points, so the base sits below every
    method)."""
    import subprocess
    import sys

    from mimicd.config.policy import METHODS
    from mimicd.policy import MultiAgentPolicy, method_class

    for m in METHODS:
        cls = method_class(m)
        assert issubclass(cls, MultiAgentPolicy) and cls is not MultiAgentPolicy
        assert cls.build.__func__ is not MultiAgentPolicy.build.__func__, m
    with pytest.raises(ValueError, match="no policy class is registered for method 'nope'"):
        method_class("nope")
    code = (
        "import sys, mimicd.policy; "
        "print(sorted(m for m in sys.modules if m.startswith(('mimicd.baselines', "
        "'mimicd.diffusion'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
