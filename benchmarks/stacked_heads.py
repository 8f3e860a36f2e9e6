"""What batching the agents' heads into one network would buy a training step.

    uv run python benchmarks/stacked_heads.py                 # 2 agents, 2 threads
    uv run python benchmarks/stacked_heads.py --agents 3

Forward + backward of every agent's paper-size DiT (width 256, depth 3, batch 32 per agent,
bf16 autocast, ``torch.compile``, dropout on), three ways:

* ``heads in turn``: each agent's compiled DiT on its own batch, as the trainer runs them;
* ``stacked weights``: every weight held as one ``[A, ...]`` tensor and every linear layer one
  ``baddbmm`` over the agents (attention and element-wise ops over all agents' tokens at once),
  so one call runs all heads: the best case, which would change every head's checkpoint layout;
* ``stacked per step``: the same batched network, fed ``torch.stack`` of the heads' own
  parameters inside the compiled graph (checkpoint layout unchanged; gradients flow back to
  each head through the stack).

Agent a's output depends only on agent a's weights and inputs in every variant (the batched
matmul keeps the agents apart); the batched network is checked against the heads in turn in
fp32 before timing. Medians, variants timed in turn within each repeat.
"""

from __future__ import annotations

import argparse

import torch
import torch.nn.functional as F
from policy_speed import interleaved

from mimicd.nn import DiT, DiTConfig
from mimicd.nn.dit import modulate
from mimicd.nn.dropout import Dropout


def linear(x, w, b):
    """``x`` [A, ..., in], ``w`` [A, out, in], ``b`` [A, out]: each agent's own linear layer."""
    s = x.shape
    y = torch.baddbmm(b.unsqueeze(1), x.reshape(s[0], -1, s[-1]), w.transpose(1, 2))
    return y.view(*s[:-1], w.shape[1])


def attention(x, w_in, b_in, heads, drop: Dropout | None = None):
    """Self-attention over the token axis of ``x`` [A, B, T, W], with dropout ``drop`` on the
    attention weights when it is training."""
    a, b, t, w = x.shape[0], x.shape[1], x.shape[2], w_in.shape[1] // 3
    qkv = linear(x, w_in, b_in).view(a * b, t, 3, heads, w // heads).permute(2, 0, 3, 1, 4)
    q, k, v = qkv.unbind(0)
    if drop is not None and drop.training and drop.p > 0:
        weights = (q @ k.transpose(-2, -1) * q.shape[-1] ** -0.5).softmax(-1)
        out = drop(weights) @ v
    else:
        out = F.scaled_dot_product_attention(q, k, v)
    return out.transpose(1, 2).reshape(a, b, t, w)


def stacked_dit(p, x, c_noise, obs, cfg: DiTConfig, drop: Dropout):
    """Every agent's :class:`DiT` forward at once: ``p`` maps its parameter names to
    ``[A, ...]`` stacks; ``x`` [A, B, H, D], ``c_noise`` [A, B], ``obs`` [A, B, Do]; ``drop``
    the blocks' dropout (a no-op unless training)."""
    a, b, w = x.shape[0], x.shape[1], cfg.width
    tokens = linear(obs, p["obs_embed.embedding.weight"], p["obs_embed.embedding.bias"])
    tokens = tokens.view(a, b, cfg.obs_dim, cfg.obs_token_width)
    heads = max(1, min(8, cfg.obs_token_width // 16))
    tokens = attention(
        tokens, p["obs_embed.attn.in_proj_weight"], p["obs_embed.attn.in_proj_bias"], heads
    )
    tokens = linear(tokens, p["obs_embed.attn.out_proj.weight"], p["obs_embed.attn.out_proj.bias"])
    e = linear(tokens.flatten(2), p["obs_embed.proj.weight"], p["obs_embed.proj.bias"])
    h = linear(x, p["action_in.weight"], p["action_in.bias"]) + p["position"]
    c = linear(c_noise.unsqueeze(-1), p["noise_embed.0.weight"], p["noise_embed.0.bias"])
    c = linear(F.mish(c), p["noise_embed.2.weight"], p["noise_embed.2.bias"]) + e
    for i in range(cfg.depth):
        q = f"blocks.{i}."
        m = linear(F.silu(c), p[q + "modulation.1.weight"], p[q + "modulation.1.bias"])
        shift1, scale1, gate1, shift2, scale2, gate2 = m.chunk(6, -1)
        y = modulate(F.layer_norm(h, (w,), eps=1e-6), shift1, scale1)
        y = attention(y, p[q + "attn.qkv.weight"], p[q + "attn.qkv.bias"], cfg.heads, drop)
        h = h + gate1.unsqueeze(2) * linear(y, p[q + "attn.proj.weight"], p[q + "attn.proj.bias"])
        y = modulate(F.layer_norm(h, (w,), eps=1e-6), shift2, scale2)
        y = drop(F.gelu(linear(y, p[q + "mlp.0.weight"], p[q + "mlp.0.bias"])))
        h = h + gate2.unsqueeze(2) * linear(y, p[q + "mlp.3.weight"], p[q + "mlp.3.bias"])
    m = linear(F.silu(c), p["modulation_out.1.weight"], p["modulation_out.1.bias"])
    y = modulate(F.layer_norm(h, (w,), eps=1e-6), *m.chunk(2, -1))
    return linear(y, p["action_out.weight"], p["action_out.bias"])  # [A, B, H, D]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    a, b = args.agents, 32
    cfg = DiTConfig(action_dim=2, obs_dim=2 * a)  # MIMIC-D: own and the others' positions
    nets = [DiT(cfg) for _ in range(a)]
    for net in nets:  # initial weights plus noise: the zeroed layers would stop the gradients
        for q in net.parameters():
            q.data.add_(torch.randn_like(q), alpha=0.02)
    own = [dict(net.named_parameters()) for net in nets]
    names = list(own[0])
    x = torch.randn(a, b, cfg.horizon, cfg.action_dim)
    c_noise, obs = torch.randn(a, b), torch.randn(a, b, cfg.obs_dim)

    def stack(params):
        return {k: torch.stack([q[k] for q in params]) for k in names}

    with torch.no_grad():
        ref = torch.stack([net.eval()(x[i], c_noise[i], obs[i]) for i, net in enumerate(nets)])
        diff = (
            (stacked_dit(stack(own), x, c_noise, obs, cfg, Dropout(cfg.dropout).eval()) - ref)
            .abs()
            .max()
            .item()
        )
    print(
        f"{a} agents x batch {b}; batched network against the heads in turn, fp32, "
        f"no dropout: max |difference| {diff:.1e} (outputs up to {ref.abs().max():.2f})"
    )
    for net in nets:
        net.train()

    drop = Dropout(cfg.dropout)  # training mode
    leaf = {k: v.detach().clone().requires_grad_() for k, v in stack(own).items()}
    compiled_heads = [torch.compile(net) for net in nets]
    batched = torch.compile(lambda p: stacked_dit(p, x, c_noise, obs, cfg, drop))
    batched_own = torch.compile(
        lambda params: stacked_dit(stack(params), x, c_noise, obs, cfg, drop)
    )

    def loss(out):  # per agent, then summed, as the joint loss
        return out.float().square().mean(dim=(-3, -2, -1)).sum()

    def in_turn():
        for net in nets:
            net.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            total = sum(loss(f(x[i], c_noise[i], obs[i])) for i, f in enumerate(compiled_heads))
        total.backward()

    def stacked_weights():
        for v in leaf.values():
            v.grad = None
        with torch.autocast("cpu", dtype=torch.bfloat16):
            total = loss(batched(leaf))
        total.backward()

    def stacked_per_step():
        for net in nets:
            net.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            total = loss(batched_own(own))
        total.backward()

    fns = {
        "heads in turn": in_turn,
        "stacked weights": stacked_weights,
        "stacked per step": stacked_per_step,
    }
    times = interleaved(fns, args.repeats)
    print(
        f"forward + backward, bf16 + compile, {args.threads} threads (medians of {args.repeats}):"
    )
    for k, t in times.items():
        print(f"  {k:18s} {1000 * t:7.1f} ms   {times['heads in turn'] / t:.2f}x")


if __name__ == "__main__":
    main()
