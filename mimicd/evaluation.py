"""One evaluation path for every environment: an :class:`Evaluation` result, one save, and an
:class:`Evaluator` per environment that rolls a policy out and scores it.

Each environment registers its evaluator under its name in the ``mimicd.environments``
entry-point group (``pyproject.toml``): the swap and the road
(:class:`mimicd.navigation_evaluation.NavigationEvaluator`: collisions, Fréchet-EMD, modes) and
the two-arm lift (:class:`mimicd.lift_evaluation.LiftEvaluator`: the success rules). Everything
that evaluates (``recipes/evaluate.py``, the card check, the reproduction, the benchmarks) asks
:func:`evaluator` for the environment's and never branches on its name, so a package can add an
environment the same way it adds a method.

    ev = evaluator("swap").evaluate(EvaluateConfig(checkpoint="models/swap_mimicd", seeds="0"))
    print(save_evaluation(Path("outputs/eval/swap"), ev, "swap_mimicd"))
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

from mimicd.config import EvaluateConfig
from mimicd.distributed import SINGLE, World
from mimicd.plugins import registered

ENVIRONMENT_GROUP = "mimicd.environments"


@dataclass
class Evaluation:
    """One or more methods' per-seed scores in one environment, and what made them."""

    env: str
    results: dict[str, list[dict]]  # label -> one score per seed (its "seed" included)
    seconds: float = 0.0  # wall time of the rollouts
    info: dict = field(default_factory=dict)  # recorded in metrics.json (e.g. execution)
    runs: dict = field(default_factory=dict)  # planar scenes: label -> [(seed, (E, N, T, 2))]
    # planar scene rollouts: label -> [(seed, {"goals": (E, N, 2), "actions": (E, N, T-1, D)})]
    rollouts: dict = field(default_factory=dict)
    episodes: list[dict] = field(default_factory=list)  # lift: every episode's record
    # settings as resolved that a model card records (e.g. the EMD reference); not in metrics.json
    settings: dict = field(default_factory=dict)

    def relabel(self, label: str) -> None:
        """Name the one method evaluated ``label`` (its scores and trajectories)."""
        (self.results,) = [{label: v} for v in self.results.values()]
        if self.runs:
            (self.runs,) = [{label: v} for v in self.runs.values()]

    def warnings(self) -> list[str]:
        """What a reader of the table must know (run-away agents, placements not held out)."""
        return evaluator(self.env).warnings(self)


class Evaluator:
    """How one environment evaluates a policy and reports it: subclass and register it under
    the environment's name in the ``mimicd.environments`` entry-point group."""

    card_seeds = "0,10,20,30,40,50,60,70,80,90"  # the seeds a model card is evaluated on
    saves_rollouts = False  # save_rollouts writes this environment's rollouts as a dataset

    def __init__(self, env: str):
        self.env = env

    def evaluate(
        self,
        cfg: EvaluateConfig,
        execution: dict | None = None,
        out: Path | None = None,
        echo=print,
        world: World = SINGLE,
    ) -> Evaluation | None:
        """Roll the policy at ``cfg.checkpoint`` out over ``cfg.seeds`` with ``execution``
        replacing its trained execution settings; artefacts such as videos go under ``out``.
        Under torchrun rank 0 returns the evaluation and the others None."""
        raise NotImplementedError

    def quality(self, result: dict) -> float:
        """The one number of a seed's score a curve shows."""
        raise NotImplementedError

    def details(self, result: dict) -> str:
        """What lies under a seed's quality, in a few words."""
        return ""

    def headline(self, results: list[dict]) -> dict[str, float]:
        """The card's headline numbers: means over the seeds, rounded as the card shows them."""
        raise NotImplementedError

    def table(self, results: dict[str, list[dict]]) -> str:
        """The markdown table of ``results`` (label -> per-seed scores)."""
        raise NotImplementedError

    def warnings(self, ev: Evaluation) -> list[str]:
        return []

    def write_extras(self, out: Path, ev: Evaluation, title: str, trajectories: bool) -> None:
        """What the environment saves beside ``metrics.json`` and ``table.md``."""

    def against(self, card: dict) -> str:
        """What a card's scores were measured against, in its settings line."""
        raise NotImplementedError

    def card_flags(self, cfg: EvaluateConfig, ev: Evaluation, threads: int) -> list[str]:
        """The ``recipes/evaluate.py`` flags after ``--seeds`` that give the same episodes."""
        raise NotImplementedError

    def card_extra(self, ev: Evaluation) -> dict:
        """What a card records of the evaluation beyond every environment's fields."""
        return {}

    def evaluate_flags(self, dataset: str) -> list[str]:
        """The flags that evaluate a not-yet-evaluated pretrained folder into its card."""
        raise NotImplementedError

    def comparison_set(self, reference: str, datasets: list[str]) -> tuple[str, str]:
        """What several runs of this environment are scored against, fixed once for all of
        them: the ``--reference`` setting and its name (``("none", "none")``: nothing)."""
        return "none", "none"

    def artefacts(self, run: Path) -> Path:
        """Where an evaluation of the run folder ``run`` writes its files."""
        return run

    def protocol(self, cfg: EvaluateConfig, against: str) -> str:
        """One sentence: how ``cfg`` evaluates (seeds, episodes, what it scores against)."""
        raise NotImplementedError

    def save_rollouts(self, ev: Evaluation, spec, out: Path, source: str) -> Path:
        """Write the rollouts of ``ev`` as a LeRobot dataset ``out`` of the policy's dataset
        ``spec`` (where ``saves_rollouts``); ``source`` names the policy on its card."""
        raise NotImplementedError(f"saving the {self.env}'s rollouts as a dataset")


@functools.cache  # reading the installed packages' entry points takes ~10 ms
def evaluator(env: str) -> Evaluator:
    """The evaluator registered for ``env`` in the ``mimicd.environments`` entry-point group."""
    return registered(ENVIRONMENT_GROUP, env, Evaluator, "evaluator", "the environment")(env)


def save_evaluation(out: Path, ev: Evaluation, title: str, trajectories: bool = True) -> str:
    """Write ``metrics.json`` (every number, per seed) and ``table.md`` into ``out``, and what
    the environment adds (the planar scenes: ``trajectories.png`` and, with ``trajectories``,
    ``trajectories.npz``; the lift: ``episodes.jsonl``); returns the table."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scorer = evaluator(ev.env)
    record = {"env": ev.env, "results": ev.results, "rollout_seconds": ev.seconds, **ev.info}
    (out / "metrics.json").write_text(json.dumps(record, indent=2))
    text = scorer.table(ev.results)
    (out / "table.md").write_text(text)
    scorer.write_extras(out, ev, title, trajectories)
    return text
