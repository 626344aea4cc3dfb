"""The adaptive world mix: the batch's agent-steps go where the policy fails.

The rule (``--world-mix adaptive``), applied after every update to each group of worlds that share
one compiled step (:class:`~mjnav.learn.agent_batch.StepGroup`):

1. A world's **priority** is ``q = 1 - s + floor``, ``s`` its success rate over the last
   ``success_window`` updates (the stopping rule's window; a world with no ended episode in the
   window counts as ``s = 0``, as the stopping rule does), ``floor = mix_floor``.
2. Its **target share** of the group's live agent-steps is ``q / sum(q)``: a solved world keeps
   ``floor / sum(q)``, so no world is ever dropped and forgetting stays bounded.
3. An instance of world ``w`` carries ``a_w`` robots, so the share becomes instances
   ``n_w ~ share_w / a_w``, rounded by largest remainders to the group's instances, each world
   keeping at least one.
4. At most ``ceil(mix_rate * instances)`` instances change world per update, from the worlds most
   over their target to those most under it; their robots restart in the new world at the update
   boundary (the update that ended was bootstrapped from its last state, as every unroll is).

This is the score-proportional prioritisation of Prioritized Level Replay (Jiang, Grefenstette and
Rocktäschel, "Prioritized Level Replay", ICML 2021), with the learning-progress score replaced by
the failure rate, and of the teacher's sampling in Teacher-Student Curriculum Learning (Matiisen et
al., IEEE TNNLS 2020); PLR's staleness term is replaced here by the floor, which keeps every world
in every batch (each world's windowed success is measured on every update, so none goes stale).

Everything here is host-side numpy: the assignment is data of the environment state, so a new mix
never compiles anything again (:meth:`AgentBatchEnv.reassign`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from mjnav.learn.agent_batch import AgentBatchEnv


def priorities(rates: Mapping[str, float], labels: Sequence[str], floor: float) -> np.ndarray:
    """Each world's priority ``1 - windowed success + floor``, in ``labels`` order."""
    return np.asarray([1.0 - float(rates.get(k, 0.0)) + floor for k in labels], np.float64)


def target_instances(priority: np.ndarray, agents: Sequence[int], total: int) -> np.ndarray:
    """Instances per world of one group for agent-step shares proportional to ``priority``:
    ``n_w ~ priority_w / agents_w``, whole, summing to ``total``, at least one each.

    Raises:
      ValueError: fewer instances than worlds (one each is the least).
    """
    k = len(agents)
    if total < k:
        raise ValueError(f"{total} instances cannot hold {k} worlds")
    ideal = priority / np.asarray(agents, np.float64)
    if ideal.sum() <= 0:
        ideal = np.ones(k)
    spare = total - k  # one each first, the rest by largest remainders
    want = ideal / ideal.sum() * total - 1.0
    want = np.clip(want, 0.0, None)
    if want.sum() > 0:
        want = want / want.sum() * spare
    base = np.floor(want).astype(np.int64)
    left = spare - int(base.sum())
    order = np.argsort(-(want - base), kind="stable")
    base[order[:left]] += 1
    return base + 1


def next_assignment(assign: np.ndarray, target: np.ndarray, max_moves: int) -> np.ndarray:
    """Move at most ``max_moves`` instances of ``assign`` (each instance's member index) from the
    members most over ``target`` (instances per member) to those most under it."""
    assign = np.array(assign, copy=True)
    count = np.bincount(assign, minlength=len(target))
    for _ in range(max_moves):
        excess = count - target
        src, dst = int(np.argmax(excess)), int(np.argmin(excess))
        if excess[src] <= 0 or excess[dst] >= 0:
            break
        inst = int(np.flatnonzero(assign == src)[-1])  # the last instance of the richest world
        assign[inst] = dst
        count[src] -= 1
        count[dst] += 1
    return assign


class WorldMix:
    """The adaptive mix of one :class:`AgentBatchEnv`: the next assignment from the windowed
    success rates (see the module's rule)."""

    def __init__(self, env: AgentBatchEnv, floor: float, rate: float) -> None:
        self.env, self.floor, self.rate = env, float(floor), float(rate)

    def step(
        self, assign: Sequence[np.ndarray], rates: Mapping[str, float]
    ) -> tuple[np.ndarray, ...]:
        """The assignment after one update, group by group."""
        out = []
        for g, a in zip(self.env.groups, assign, strict=True):
            labels = [self.env.slots[k].label for k in g.members]
            agents = [self.env.slots[k].env.num_agents for k in g.members]
            target = target_instances(priorities(rates, labels, self.floor), agents, g.num_worlds)
            moves = max(1, math.ceil(self.rate * g.num_worlds))
            out.append(next_assignment(a, target, moves))
        return tuple(out)

    def from_counts(self, counts: Mapping[str, float]) -> tuple[np.ndarray, ...] | None:
        """An assignment with the given instances per world (a resumed run's last line), or None
        where they do not fit the groups (another batch)."""
        out = []
        for g in self.env.groups:
            n = [int(round(counts.get(self.env.slots[k].label, -1))) for k in g.members]
            if min(n) < 1 or sum(n) != g.num_worlds:
                return None
            out.append(np.repeat(np.arange(len(g.members)), n))
        return tuple(out)


__all__ = ["WorldMix", "next_assignment", "priorities", "target_instances"]
