"""Joint trajectory optimisation for the scripted navigation experts (swap, road).

Every agent's path over T steps is a smooth start-to-goal motion plus K sine modes:

    p_i(τ) = s_i + (g_i − s_i)·φ(τ) + Σ_k c_ik · sin(kπτ)·sin(πτ),     τ = t / (T − 1)

with φ(τ) = τ + τ² − τ³, the cubic that leaves the start at the mean speed (φ'(0) = 1) and
stops at the goal (φ'(1) = 0), like the official demos (they are already moving at t = 0 and
come to rest at the end). A profile starting from rest would make the first states of every
demo nearly identical: a receding-horizon policy that sees only positions then learns to stand
still at its start. The sine modes have zero velocity at both ends and the endpoints are exact.
The unknowns are the coefficients c (N agents × K modes × 2 dims: 40 numbers for the swap at
K = 10), and positions, velocities and accelerations are linear in them, so the objective
(Σ speed² + w·Σ accel²) is a quadratic with analytic gradient and every constraint has an
analytic Jacobian:

* disc obstacles: |p_i(t) − o| ≥ r for every step (squared form),
* agent pairs: |p_i(t) − p_j(t)| ≥ d for every step,
* box bounds on x and y (linear),
* per-step speed ≤ v_max and acceleration ≤ a_max (squared forms).

Solver: SciPy's SLSQP (``scipy.optimize.minimize``). It handles smooth nonlinear inequality
constraints directly, needs no extra dependency (SciPy is already required) and, with ~40
unknowns and analytic Jacobians, solves a swap demo in a few tens of milliseconds. A local solver
keeps the homotopy class of its initial guess (which side of the obstacle, who passes first), which
is exactly how the experts steer the coordination mode: the initial guess picks the mode, the
optimiser makes it feasible and smooth, and the result is checked and labelled afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize


@dataclass(frozen=True)
class Problem:
    """A joint planning problem for N agents over T steps (all lengths in world units)."""

    starts: np.ndarray  # [N, 2]
    goals: np.ndarray  # [N, 2]
    steps: int = 100  # T
    modes: int = 10  # K sine modes per agent and dim
    obstacles: tuple[tuple[float, float, float], ...] = ()  # (cx, cy, clearance) discs
    pair_clearance: float = 0.0  # minimum distance between any two agents
    x_bounds: tuple[float, float] = (-np.inf, np.inf)
    y_bounds: tuple[float, float] = (-np.inf, np.inf)
    max_step: float = np.inf  # |p(t+1) − p(t)| ≤ max_step
    max_accel: float = np.inf  # |p(t+1) − 2 p(t) + p(t−1)| ≤ max_accel
    accel_weight: float = 10.0  # w of Σ accel² in the objective


@dataclass(frozen=True)
class Solution:
    paths: np.ndarray  # [N, T, 2]
    success: bool  # solver converged and every constraint holds (to ``tol``)
    violation: float  # largest constraint violation
    iterations: int
    message: str


def basis(steps: int, modes: int) -> tuple[np.ndarray, np.ndarray]:
    """``(φ [T], B [T, K])``: the start-to-goal profile and the sine modes."""
    tau = np.linspace(0.0, 1.0, steps)
    phi = tau + tau**2 - tau**3
    k = np.arange(1, modes + 1)
    return phi, np.sin(np.pi * np.outer(tau, k)) * np.sin(np.pi * tau)[:, None]


class _Model:
    """Paths, objective and constraints as functions of the flat coefficients c [N·2·K]."""

    def __init__(self, pb: Problem):
        self.pb = pb
        n, t, k = len(pb.starts), pb.steps, pb.modes
        self.n, self.t, self.k = n, t, k
        phi, self.B = basis(t, k)  # [T], [T, K]
        self.base = pb.starts[:, None] + (pb.goals - pb.starts)[:, None] * phi[None, :, None]
        self.D1 = np.diff(self.B, axis=0)  # [T-1, K] velocity of each mode
        self.D2 = np.diff(self.B, 2, axis=0)  # [T-2, K]
        self.v0 = np.diff(self.base, axis=1)  # [N, T-1, 2]
        self.a0 = np.diff(self.base, 2, axis=1)  # [N, T-2, 2]
        # quadratic objective ½ cᵀ H c + gᵀ c, per agent and dim (block diagonal)
        w = pb.accel_weight
        self.Hk = self.D1.T @ self.D1 + w * self.D2.T @ self.D2  # [K, K]
        self.gk = np.einsum("tk,ntd->ndk", self.D1, self.v0) + w * np.einsum(
            "tk,ntd->ndk", self.D2, self.a0
        )  # [N, 2, K]
        self.pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]

    def coef(self, c: np.ndarray) -> np.ndarray:
        return c.reshape(self.n, 2, self.k)

    def paths(self, c: np.ndarray) -> np.ndarray:
        return self.base + np.einsum("tk,ndk->ntd", self.B, self.coef(c))  # [N, T, 2]

    def objective(self, c):
        cc = self.coef(c)
        quad = np.einsum("ndk,kl,ndl->", cc, self.Hk, cc)
        return 0.5 * quad + np.sum(self.gk * cc), (
            np.einsum("kl,ndl->ndk", self.Hk, cc) + self.gk
        ).ravel()

    def _jac_points(self, grad_p: np.ndarray, agents: list[int], mat: np.ndarray) -> np.ndarray:
        """Jacobian rows of constraints g(p_a(t)) given dg/dp ``[A, T', 2]`` of agents ``a``."""
        rows = np.zeros((len(agents), grad_p.shape[1], self.n, 2, self.k))
        for r, a in enumerate(agents):
            rows[r, :, a] = grad_p[r][:, :, None] * mat[:, None, :]  # [T', 2, K]
        return rows.reshape(len(agents) * grad_p.shape[1], -1)

    def inequalities(self, c):
        """Constraint values g(c) ≥ 0 and their Jacobian."""
        pb, p = self.pb, self.paths(c)
        vals, jacs = [], []
        for cx, cy, r in pb.obstacles:
            d = p - np.array([cx, cy])  # [N, T, 2]
            vals.append(((d**2).sum(-1) - r**2).ravel())
            jacs.append(self._jac_points(2 * d, list(range(self.n)), self.B))
        for i, j in self.pairs:
            d = p[i] - p[j]  # [T, 2]
            vals.append((d**2).sum(-1) - pb.pair_clearance**2)
            jac = self._jac_points(np.stack([2 * d, -2 * d]), [i, j], self.B)
            jacs.append(jac[: self.t] + jac[self.t :])
        for dim, (lo, hi) in enumerate((pb.x_bounds, pb.y_bounds)):
            for bound, sign in ((lo, 1.0), (hi, -1.0)):
                if np.isfinite(bound):
                    vals.append((sign * (p[..., dim] - bound)).ravel())
                    g = np.zeros((self.n, self.t, 2))
                    g[..., dim] = sign
                    jacs.append(self._jac_points(g, list(range(self.n)), self.B))
        for limit, mat, off in ((pb.max_step, self.D1, self.v0), (pb.max_accel, self.D2, self.a0)):
            if np.isfinite(limit):
                v = off + np.einsum("tk,ndk->ntd", mat, self.coef(c))  # [N, T', 2]
                vals.append((limit**2 - (v**2).sum(-1)).ravel())
                jacs.append(self._jac_points(-2 * v, list(range(self.n)), mat))
        return np.concatenate(vals), np.concatenate(jacs)


def fit_guess(pb: Problem, paths: np.ndarray) -> np.ndarray:
    """Least-squares coefficients whose paths come closest to ``paths`` ``[N, T, 2]``."""
    model = _Model(pb)
    resid = (paths - model.base).transpose(0, 2, 1).reshape(-1, pb.steps).T  # [T, N·2]
    coef, *_ = np.linalg.lstsq(model.B, resid, rcond=None)  # [K, N·2]
    return coef.T.ravel()


def solve(pb: Problem, guess: np.ndarray, tol: float = 1e-6, maxiter: int = 200) -> Solution:
    """Optimise from the initial coefficients ``guess`` (see :func:`fit_guess`)."""
    model = _Model(pb)
    cache: dict = {}

    def cons(c):
        key = c.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = model.inequalities(c)
        return cache[key]

    res = minimize(
        model.objective,
        guess,
        jac=True,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda c: cons(c)[0], "jac": lambda c: cons(c)[1]}],
        options={"maxiter": maxiter, "ftol": 1e-9},
    )
    g, _ = model.inequalities(res.x)
    paths = model.paths(res.x)
    violation = _violation(pb, paths)
    return Solution(
        paths=paths,
        success=bool(res.success) and violation <= tol and float(np.min(g)) > -1e-6,
        violation=violation,
        iterations=int(res.nit),
        message=str(res.message),
    )


def _violation(pb: Problem, paths: np.ndarray) -> float:
    """Largest violation of any constraint, in distance units."""
    worst = 0.0
    for cx, cy, r in pb.obstacles:
        worst = max(worst, r - float(np.linalg.norm(paths - np.array([cx, cy]), axis=-1).min()))
    n = len(paths)
    for i in range(n):
        for j in range(i + 1, n):
            gap = float(np.linalg.norm(paths[i] - paths[j], axis=-1).min())
            worst = max(worst, pb.pair_clearance - gap)
    for dim, (lo, hi) in enumerate((pb.x_bounds, pb.y_bounds)):
        worst = max(worst, lo - float(paths[..., dim].min()), float(paths[..., dim].max()) - hi)
    step = np.linalg.norm(np.diff(paths, axis=1), axis=-1)
    acc = np.linalg.norm(np.diff(paths, 2, axis=1), axis=-1)
    worst = max(worst, float(step.max()) - pb.max_step, float(acc.max()) - pb.max_accel)
    return max(worst, 0.0)
