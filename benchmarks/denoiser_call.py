"""Where the batch-1 planning time goes: one paper-size DiT denoiser call, several ways.

    uv run python -m benchmarks.denoiser_call                  # 2 threads
    uv run python -m benchmarks.denoiser_call --max_autotune true  # + C++ GEMM templates

A plan is 10 such calls (N = 10 Euler steps), so the plan-latency target of 10 ms at batch 1
needs about 1 ms per call. Printed (medians; variants timed in turn within each repeat):

* the matmul floor: the block's matmul shapes at M = 25 tokens, fp32 and bf16 (AMX), summed
  over the network (``floor``);
* one call at batch 1 and at batch 100: eager fp32, compiled fp32 (``torch.compile`` with frozen
  weights, as ``policy.compile_planner()``), a bf16 copy of the network (weights and activations
  in bf16, no autocast casts), eager and compiled, and optionally compiled with max-autotune;
* both agents' calls stacked into one batched network (``torch.func.stack_module_state`` +
  ``vmap``) against the two calls in sequence.

The weights are the initial ones plus small noise (speed does not depend on the values; the
zero-initialised output layers would otherwise make every call trivially exact).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import draccus
import torch
from torch.func import functional_call, stack_module_state, vmap

from benchmarks.common import header, interleaved
from mimicd.config import DiTConfig
from mimicd.nn import DiTDenoiser

HORIZON = 25


class Embedded(torch.nn.Module):
    """``DiT.forward_embedded`` as a module's forward, for ``functional_call``."""

    def __init__(self, net: DiTDenoiser):
        super().__init__()
        self.net = net

    def forward(self, x, c_noise, e):
        return self.net.forward_embedded(x, c_noise, e)


def matmul_floor(cfg: DiTConfig, repeats: int) -> dict[str, float]:
    """Seconds of one call's block matmuls at batch 1 (M = horizon), fp32 and bf16."""
    w, m, hidden = cfg.width, HORIZON, int(cfg.width * cfg.mlp_ratio)
    shapes = [(m, w, 3 * w), (m, w, w), (m, w, hidden), (m, hidden, w), (1, w, 6 * w)]
    out = {}
    for dtype in (torch.float32, torch.bfloat16):
        fns = {}
        for mm, k, n in shapes:
            a, wt, b = (torch.randn(s, dtype=dtype) for s in ((mm, k), (n, k), (n,)))
            fns[(mm, k, n)] = lambda a=a, wt=wt, b=b: torch.addmm(b, a, wt.t())
        with torch.inference_mode():
            t = interleaved(fns, repeats, warmup=5)
        out[str(dtype).removeprefix("torch.")] = cfg.depth * sum(t.values())
    return out


@dataclass
class Config:
    threads: int = 2
    repeats: int = 100
    max_autotune: bool = False  # also Inductor max-autotune


def main(cfg: Config):
    torch.set_num_threads(cfg.threads)
    header()
    torch.manual_seed(0)
    dit = DiTConfig()  # paper size
    nets = [DiTDenoiser(dit, action_dim=2, obs_dim=4, horizon=HORIZON).eval() for _ in range(2)]
    with torch.no_grad():
        for p in (p for net in nets for p in net.parameters()):
            p.add_(0.02 * torch.randn_like(p))
    net = nets[0]
    n = sum(p.numel() for p in net.parameters())
    print(f"DiT width {dit.width}, depth {dit.depth}, H = {HORIZON}: {n / 1e6:.2f} M params")
    floor = matmul_floor(dit, cfg.repeats)
    print(
        "matmul floor per call, batch 1: "
        + ", ".join(f"{k} {v * 1e3:.3f} ms" for k, v in floor.items())
    )

    half = copy.deepcopy(net).to(torch.bfloat16)
    frozen = {"freezing": True, "cpp_wrapper": True}
    compiled = {
        "fp32 compiled": torch.compile(net.forward_embedded, options=frozen, dynamic=False),
        "bf16 net compiled": torch.compile(half.forward_embedded, options=frozen, dynamic=False),
    }
    if cfg.max_autotune:
        tuned = {**frozen, "max_autotune": True, "max_autotune_gemm_backends": "CPP,ATEN"}
        compiled["bf16 net max-autotune"] = torch.compile(
            half.forward_embedded, options=tuned, dynamic=False
        )
    params, buffers = stack_module_state([Embedded(m) for m in nets])
    base = Embedded(net)
    stacked = vmap(lambda p, b, x, c, e: functional_call(base, (p, b), (x, c, e)))

    for batch in (1, 100):
        time_batch(batch, nets, half, compiled, stacked, params, buffers, cfg.repeats)


def time_batch(batch, nets, half, compiled, stacked, params, buffers, repeats):
    """Check every variant against fp32 eager at ``batch``, then time them."""
    net, cfg = nets[0], nets[0].cfg
    x = torch.randn(2, batch, HORIZON, 2)
    c, e = torch.randn(2, batch), torch.randn(2, batch, cfg.width)
    xb, cb, eb = x[0].bfloat16(), c[0].bfloat16(), e[0].bfloat16()
    fns = {
        "fp32 eager": lambda: net.forward_embedded(x[0], c[0], e[0]),
        "bf16 net eager": lambda: half.forward_embedded(xb, cb, eb),
    }
    for name, f in compiled.items():
        args_ = (x[0], c[0], e[0]) if name.startswith("fp32") else (xb, cb, eb)
        fns[name] = lambda f=f, a=args_: f(*a)
    fns["2 agents in sequence"] = lambda: [
        m.forward_embedded(x[i], c[i], e[i]) for i, m in enumerate(nets)
    ]
    fns["2 agents stacked (vmap)"] = lambda: stacked(params, buffers, x, c, e)
    with torch.inference_mode():
        ref = net.forward_embedded(x[0], c[0], e[0])
        t0 = time.perf_counter()
        for name, f in fns.items():
            out = f()
            out = out[0] if isinstance(out, list) or "stacked" in name else out
            err = ((out.float() - ref).abs().max() / ref.abs().max()).item()
            print(f"  batch {batch:3d} {name:24s} max rel. difference to fp32 eager {err:.4f}")
        print(f"  (compiling and checking took {time.perf_counter() - t0:.0f} s)")
        reps = repeats if batch == 1 else max(repeats // 10, 5)
        for name, t in interleaved(fns, reps, warmup=5).items():
            print(f"batch {batch:3d}  {name:24s} {t * 1e3:8.3f} ms")


if __name__ == "__main__":
    main(draccus.parse(Config))
