"""Policy evaluation with per-agent-episode metrics and confidence intervals (the paper's Tables 3-5).

:func:`evaluate` runs ``num_worlds`` instances of an environment on MJX under a policy and records every
agent-episode that ends: its outcome, its duration (steps x ``ctrl_dt``), the distance its robot drove
(summed per-step displacement, carried through the scan), its start position and its goal. On the host,
each episode's shortest path is the A* length on the world's occupancy grid inflated by the robot radius
(one :func:`mjnav.worlds.grid.distance_field` per distinct goal node, cached), which gives the path-length
ratio (driven / shortest, successful episodes) and SPL (success weighted by shortest / max(driven,
shortest), all episodes; Anderson et al. 2018).

Outcome rates come with 95 % Wilson score intervals, means with normal-approximation intervals.
Episodes still running when the rollout ends are not counted (as in :mod:`mjnav.eval.rollout`); continuing a
rollout in chunks (:func:`evaluate_episodes`) keeps that censoring to the last chunk only.

:func:`paper_tables` runs the rows of the paper's Tables 3 (known worlds), 4 (unknown worlds, agent
sweep) and 5 (``multi`` with 500 and 1000 steps) and prints the paper's numbers beside ours.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjnav.cli.args import positive_int
from mjnav.errors import MjnavError
from mjnav.sim.env import OUTCOME_NAMES, NavEnv
from mjnav.worlds.schema import World

Policy = Callable[[jax.Array, jax.Array], jax.Array]

Z95 = 1.959963984540054  # two-sided 95 % normal quantile

# --------------------------------------------------------------------------------------------------
# Statistics


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; ``(nan, nan)`` when ``n == 0``.

    Unlike the normal (Wald) interval it stays inside ``[0, 1]`` and does not collapse to a point at
    rates of 0 or 100 %, which are common here (the paper reports several 100.00 % rows).
    """
    if n <= 0:
        return float("nan"), float("nan")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mean_ci(values: np.ndarray, z: float = Z95) -> tuple[float, float, float]:
    """``(mean, low, high)`` of finite ``values`` with a normal-approximation interval (NaN if empty)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(v.mean())
    if len(v) < 2:
        return m, float("nan"), float("nan")
    half = z * float(v.std(ddof=1)) / math.sqrt(len(v))
    return m, m - half, m + half


def spl(success: np.ndarray, travelled: np.ndarray, shortest: np.ndarray) -> np.ndarray:
    """Per-episode SPL terms ``S * l / max(p, l)``; NaN where the shortest path ``l`` is unknown."""
    s = np.asarray(success, np.float64)
    p = np.asarray(travelled, np.float64)
    lo = np.asarray(shortest, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = s * lo / np.maximum(p, lo)
    # A zero-length reference (start inside the goal tolerance) is a free success.
    out = np.where(lo <= 0, s, out)
    return np.where(np.isfinite(lo), out, np.nan)


def path_ratio(travelled: np.ndarray, shortest: np.ndarray) -> np.ndarray:
    """Per-episode ``driven / shortest``; NaN where the shortest path is unknown or zero."""
    p = np.asarray(travelled, np.float64)
    lo = np.asarray(shortest, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.isfinite(lo) & (lo > 0), p / lo, np.nan)


# --------------------------------------------------------------------------------------------------
# Shortest paths on the host

_FIELDS: dict[tuple[Any, ...], np.ndarray] = {}
_GRIDS: dict[tuple[Any, ...], tuple[np.ndarray, tuple[float, float], float]] = {}


def _world_key(world: World) -> tuple[Any, ...]:
    # World is a frozen dataclass of tuples: hashable by value, so equal worlds share a cache entry.
    return (world.name, world.width, world.height, world.boxes, world.circles)


def shortest_paths(
    world: World,
    starts: np.ndarray,
    goals: np.ndarray,
    radius: float,
    resolution: float = 0.1,
) -> np.ndarray:
    """A* path lengths (m) from ``starts [n, 2]`` to ``goals [n, 2]`` on the inflated occupancy grid.

    The grid is inflated by the robot ``radius`` so the path is one of the robot's centre. Goals are
    nodes of the world, so one Dijkstra field per distinct goal (cached across calls) answers every
    start. A start or goal whose cell is blocked after inflation (a node close to a wall) is moved to
    the nearest free cell within two cells; otherwise the length is ``inf``.
    """
    from mjnav.worlds.grid import distance_field, occupancy_grid, world_to_cell

    gkey = (_world_key(world), float(radius), float(resolution))
    if gkey not in _GRIDS:
        _GRIDS[gkey] = occupancy_grid(world, resolution=resolution, inflate=radius)
    grid, origin, res = _GRIDS[gkey]
    starts = np.asarray(starts, np.float64).reshape(-1, 2)
    goals = np.asarray(goals, np.float64).reshape(-1, 2)
    out = np.full(len(starts), np.inf)
    ny, nx = grid.shape

    def free_cell(cell: np.ndarray) -> tuple[int, int] | None:
        r0, c0 = int(cell[0]), int(cell[1])
        best, best_d = None, math.inf
        for dr in range(-2, 3):
            for dc in range(-2, 3):
                r, c = r0 + dr, c0 + dc
                if 0 <= r < ny and 0 <= c < nx and not grid[r, c] and dr * dr + dc * dc < best_d:
                    best, best_d = (r, c), dr * dr + dc * dc
        return best

    keys = np.round(goals, 3)
    for g in np.unique(keys, axis=0):
        fkey = (gkey, float(g[0]), float(g[1]))
        if fkey not in _FIELDS:
            cell = free_cell(world_to_cell(g, origin, res))
            _FIELDS[fkey] = (
                np.full(grid.shape, np.inf) if cell is None else distance_field(grid, cell)
            )
        field = _FIELDS[fkey]
        for i in np.nonzero((keys == g).all(-1))[0]:
            cell = free_cell(world_to_cell(starts[i], origin, res))
            if cell is not None:
                out[i] = field[cell] * res
    return out


# --------------------------------------------------------------------------------------------------
# Result


@dataclasses.dataclass
class EvalResult:
    """Every finished agent-episode of an evaluation, with summary statistics.

    Attributes:
      world: world name.
      num_agents: robots per world instance.
      num_worlds: parallel world instances.
      steps: control steps run (all chunks together).
      ctrl_dt: control step in seconds.
      max_steps: the environment's timeout in steps.
      outcome: ``[n]`` outcome code per episode (see ``mjnav.sim.env.OUTCOME_NAMES``).
      duration: ``[n]`` seconds from the episode's start to its end.
      travelled: ``[n]`` metres driven by the robot during the episode.
      start, goal: ``[n, 2]`` the episode's start position and goal.
      shortest: ``[n]`` A* length (m) from start to goal, minus the goal tolerance (``inf`` unknown).
      carry: the rollout state to continue from (not serialised).
    """

    world: str
    num_agents: int
    num_worlds: int
    steps: int
    ctrl_dt: float
    max_steps: int
    outcome: np.ndarray
    duration: np.ndarray
    travelled: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    shortest: np.ndarray
    carry: Any = dataclasses.field(default=None, repr=False)

    @property
    def episodes(self) -> int:
        return int(len(self.outcome))

    def counts(self) -> dict[str, int]:
        """Finished agent-episodes per outcome name."""
        return {name: int((self.outcome == c).sum()) for c, name in OUTCOME_NAMES.items()}

    def rates(self) -> dict[str, float]:
        """Fraction per outcome, plus ``collision`` (world + robot); NaN when none finished."""
        n = self.episodes
        r = {k: (v / n if n else float("nan")) for k, v in self.counts().items()}
        r["collision"] = r["collision_world"] + r["collision_robot"] if n else float("nan")
        return r

    def rate_cis(self) -> dict[str, tuple[float, float]]:
        """95 % Wilson intervals of :meth:`rates`."""
        c = self.counts()
        c["collision"] = c["collision_world"] + c["collision_robot"]
        return {k: wilson_interval(v, self.episodes) for k, v in c.items()}

    def metrics(self) -> dict[str, tuple[float, float, float]]:
        """``(mean, low, high)`` of time to goal (s), path ratio and SPL, and of driven distance (m)."""
        goal = self.outcome == 1
        return {
            "time_to_goal_s": mean_ci(self.duration[goal]),
            "path_length_m": mean_ci(self.travelled[goal]),
            "path_ratio": mean_ci(path_ratio(self.travelled[goal], self.shortest[goal])),
            "spl": mean_ci(spl(goal, self.travelled, self.shortest)),
        }

    def merge(self, other: EvalResult) -> EvalResult:
        """This result followed by ``other`` (a continuation: same env, later steps)."""
        cat = np.concatenate
        return dataclasses.replace(
            self,
            steps=self.steps + other.steps,
            outcome=cat([self.outcome, other.outcome]),
            duration=cat([self.duration, other.duration]),
            travelled=cat([self.travelled, other.travelled]),
            start=cat([self.start, other.start]),
            goal=cat([self.goal, other.goal]),
            shortest=cat([self.shortest, other.shortest]),
            carry=other.carry,
        )

    def to_dict(self, episodes: bool = False) -> dict[str, Any]:
        """JSON-ready summary (and the per-episode arrays when ``episodes``)."""
        f = lambda x: None if not math.isfinite(x) else x  # noqa: E731 (JSON has no NaN)
        d: dict[str, Any] = {
            "world": self.world,
            "num_agents": self.num_agents,
            "num_worlds": self.num_worlds,
            "steps": self.steps,
            "max_steps": self.max_steps,
            "episodes": self.episodes,
            "counts": self.counts(),
            "rates": {k: f(v) for k, v in self.rates().items()},
            "rate_ci95": {k: [f(a), f(b)] for k, (a, b) in self.rate_cis().items()},
            "metrics": {
                k: {"mean": f(m), "ci95": [f(a), f(b)]} for k, (m, a, b) in self.metrics().items()
            },
        }
        if episodes:
            d["per_episode"] = {
                "outcome": self.outcome.tolist(),
                "duration_s": self.duration.tolist(),
                "travelled_m": self.travelled.tolist(),
                "start": self.start.tolist(),
                "goal": self.goal.tolist(),
                "shortest_m": [f(float(x)) for x in self.shortest],
            }
        return d

    def markdown(self) -> str:
        """A one-row Markdown table of this result (see :func:`markdown_table`)."""
        return markdown_table([(self.world, self)])


def _pct(rate: float, ci: tuple[float, float]) -> str:
    if not math.isfinite(rate):
        return "n/a"
    return f"{100 * rate:.2f} % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _num(m: tuple[float, float, float], digits: int = 2) -> str:
    mean, lo, hi = m
    if not math.isfinite(mean):
        return "n/a"
    if not math.isfinite(lo):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {(hi - lo) / 2:.{digits}f}"


def markdown_table(rows: list[tuple[str, EvalResult]]) -> str:
    """Markdown table, one row per ``(label, result)``: rates with 95 % CIs and path metrics."""
    lines = [
        "| Environment | Num. agents | Episodes | Reached goal | Timeout | Collision (world) | "
        "Collision (robot) | Time to goal (s) | Path ratio | SPL |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, r in rows:
        rt, ci, m = r.rates(), r.rate_cis(), r.metrics()
        cells = [label, str(r.num_agents), str(r.episodes)]
        cells += [_pct(rt[k], ci[k]) for k in ("goal", "timeout", "collision_world")]
        cells += [_pct(rt["collision_robot"], ci["collision_robot"])]
        cells += [_num(m["time_to_goal_s"], 1), _num(m["path_ratio"]), _num(m["spl"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# The batched rollout


def _make_runner(env: NavEnv, policy: Policy, num_worlds: int, num_steps: int):
    """A jitted ``(carry, key) -> (carry, records)`` running ``num_steps`` steps of ``num_worlds``."""

    def init(key: jax.Array):
        state = jax.vmap(env.reset)(jax.random.split(key, num_worlds))
        pos = jax.vmap(env.poses)(state.pipeline_state)[..., :2]
        return state, jnp.zeros(pos.shape[:2]), pos

    def run(carry, key):
        def body(carry, key):
            state, travelled, start = carry
            keys = jax.random.split(key, num_worlds)
            action = jax.vmap(policy)(state.obs, keys)
            prev_pos = jax.vmap(env.poses)(state.pipeline_state)[..., :2]
            prev_info = state.info
            state = jax.vmap(env.step)(state, action)
            pos = jax.vmap(env.poses)(state.pipeline_state)[..., :2]
            out = state.info["outcome"]
            finished = out > 0
            # end_xy is the pose before a finished agent is moved to its next start: exact.
            step_dist = jnp.linalg.norm(state.info["end_xy"] - prev_pos, axis=-1)
            total = travelled + jnp.where(prev_info["parked"], 0.0, step_dist)
            rec = {
                "outcome": out,
                "steps": prev_info["steps"] + 1,
                "travelled": total,
                "start": start,
                "goal": prev_info["goal"],
            }
            # A finished or previously parked agent begins a new episode at its (teleported) position.
            restart = finished | prev_info["parked"]
            travelled = jnp.where(restart, 0.0, total)
            start = jnp.where(restart[..., None], pos, start)
            return (state, travelled, start), rec

        return jax.lax.scan(body, carry, jax.random.split(key, num_steps))

    return jax.jit(init), jax.jit(run)


def _collect(env: NavEnv, rec: dict[str, np.ndarray], resolution: float) -> dict[str, np.ndarray]:
    """Host side: the finished episodes of a chunk's records, with their shortest paths."""
    mask = rec["outcome"] > 0
    start = rec["start"][mask].astype(np.float64)
    goal = rec["goal"][mask].astype(np.float64)
    astar = shortest_paths(env.world, start, goal, env.config.robot.radius, resolution)
    return {
        "outcome": rec["outcome"][mask].astype(np.int32),
        "duration": rec["steps"][mask].astype(np.float64) * env.config.ctrl_dt,
        "travelled": rec["travelled"][mask].astype(np.float64),
        "start": start,
        "goal": goal,
        # The episode ends within goal_tolerance of the goal, so that much of the path is never driven.
        "shortest": np.maximum(astar - env.config.goal_tolerance, 0.0),
    }


def evaluate_episodes(
    env: NavEnv,
    policy: Policy,
    rng: jax.Array,
    num_worlds: int,
    min_episodes: int | None = None,
    chunk_steps: int = 100,
    max_steps_total: int | None = None,
    resolution: float = 0.1,
) -> EvalResult:
    """Run in chunks of ``chunk_steps`` until ``min_episodes`` agent-episodes have finished.

    The rollout continues across chunks (one compilation), so long episodes are counted like short
    ones. Stops early at ``max_steps_total`` steps (default: 100 timeouts' worth).
    """
    if num_worlds < 1 or chunk_steps < 1:
        raise MjnavError(f"num_worlds and steps must be positive, got {num_worlds}, {chunk_steps}")
    if min_episodes is not None and min_episodes < 1:
        raise MjnavError(f"episodes must be positive, got {min_episodes}")
    limit = max_steps_total or 100 * env.config.max_steps
    init, run = _make_runner(env, policy, num_worlds, chunk_steps)
    k_reset, rng = jax.random.split(rng)
    carry = init(k_reset)
    result: EvalResult | None = None
    while True:
        rng, key = jax.random.split(rng)
        carry, rec = run(carry, key)
        chunk = _collect(env, jax.device_get(rec), resolution)
        part = EvalResult(
            world=env.world.name,
            num_agents=env.num_agents,
            num_worlds=num_worlds,
            steps=chunk_steps,
            ctrl_dt=float(env.config.ctrl_dt),
            max_steps=int(env.config.max_steps),
            carry=carry,
            **chunk,
        )
        result = part if result is None else result.merge(part)
        if min_episodes is None or result.episodes >= min_episodes or result.steps >= limit:
            return result


def evaluate(
    env: NavEnv,
    policy: Policy,
    rng: jax.Array,
    num_worlds: int,
    num_steps: int,
    resolution: float = 0.1,
) -> EvalResult:
    """Run ``policy`` in ``num_worlds`` worlds for ``num_steps`` steps; every finished agent-episode."""
    return evaluate_episodes(env, policy, rng, num_worlds, None, num_steps, resolution=resolution)


# --------------------------------------------------------------------------------------------------
# Policies from the command line


def policy_from_arg(arg: str, env: NavEnv, deterministic: bool = True) -> Policy:
    """``scripted`` (gap follower), ``random``, or a run directory saved by ``mjnav train``.

    Raises:
      MjnavError: the directory or its files are missing or corrupt, or the policy's beam count or
        observation size differs from the environment's (naming both).
    """
    from mjnav.eval.policies import gap_follower, random_policy

    if arg == "scripted":
        return gap_follower(env)
    if arg == "random":
        return random_policy(env)
    from mjnav.learn.training import load_run, make_policy

    _, spec, params = load_run(arg)
    beams = int(spec.get("num_beams", -1))
    if beams != env.lidar.num_beams:
        raise MjnavError(
            f"{arg}: policy was trained with {beams} lidar beams, the environment has "
            f"{env.lidar.num_beams} (pass a matching beam count)"
        )
    obs_size = int(spec.get("frames", 4)) * (beams + 5)
    if obs_size != env.observation_size:
        raise MjnavError(
            f"{arg}: policy observation size {obs_size} != environment observation size "
            f"{env.observation_size}"
        )
    space = spec.get("action_space", "continuous")
    if space != env.config.action_space:
        raise MjnavError(
            f"{arg}: policy action space {space} != environment's {env.config.action_space}"
        )
    return make_policy(spec, params, env.observation_size, deterministic=deterministic)


def policy_beams(arg: str) -> int | None:
    """The lidar beam count a policy argument needs (``None`` for scripted/random: any)."""
    if arg in ("scripted", "random"):
        return None
    f = Path(arg) / "network.json"
    try:
        return int(json.loads(f.read_text())["num_beams"])
    except (OSError, ValueError, KeyError, TypeError):
        return None  # policy_from_arg reports the missing or corrupt file


# --------------------------------------------------------------------------------------------------
# The paper's tables

# (world, agents, max_steps, paper goal %, timeout %, collision %)
PaperRow = tuple[str, int, int, float, float, float]

PAPER_TABLES: dict[str, tuple[str, list[PaperRow]]] = {
    "known": (
        "Table 3: evaluation in known worlds",
        [
            ("tube", 2, 500, 100.00, 0.00, 0.00),
            ("room", 5, 500, 100.00, 0.00, 0.00),
            ("four_rooms", 12, 500, 99.69, 0.03, 0.28),
            ("hall", 16, 500, 98.38, 1.39, 0.23),
            ("roblab", 14, 500, 98.28, 0.01, 1.71),
            ("swap", 16, 500, 100.00, 0.00, 0.00),
            ("intersection", 8, 500, 100.00, 0.00, 0.00),
            ("intersection", 16, 500, 99.99, 0.00, 0.01),
            ("bottleneck", 4, 500, 100.00, 0.00, 0.00),
            ("bottleneck", 8, 500, 99.44, 0.39, 0.17),
            ("constriction", 8, 500, 99.89, 0.04, 0.07),
        ],
    ),
    "unknown": (
        "Table 4: evaluation in unknown worlds (trained on tube, room, four rooms)",
        [
            ("hall", 1, 500, 74.00, 23.70, 2.30),
            ("hall", 2, 500, 71.30, 27.00, 1.70),
            ("hall", 4, 500, 71.00, 27.35, 1.65),
            ("hall", 8, 500, 71.73, 26.71, 1.56),
            ("hall", 16, 500, 72.86, 25.77, 1.37),
            ("roblab", 1, 500, 51.70, 3.40, 44.90),
            ("roblab", 2, 500, 51.50, 3.05, 45.45),
            ("roblab", 4, 500, 51.85, 3.43, 44.72),
            ("roblab", 8, 500, 50.45, 4.21, 45.34),
            ("roblab", 14, 500, 48.46, 5.51, 46.03),
        ],
    ),
    "multi": (
        "Table 5: evaluation in the unknown world multi (24 agents), 500 and 1000 steps to timeout",
        [
            ("multi", 24, 500, 87.38, 11.02, 1.60),
            ("multi", 24, 1000, 93.32, 4.37, 2.31),
        ],
    ),
}


def paper_tables(
    kind: str,
    policy_arg: str,
    *,
    num_worlds: int = 16,
    episodes_scale: float = 1.0,
    num_steps: int | None = None,
    num_beams: int | None = None,
    seed: int = 0,
    worlds: dict[str, World] | None = None,
    max_agents: int | None = None,
    deterministic: bool = True,
    progress: Callable[[str], None] | None = None,
) -> str:
    """Markdown of one of the paper's tables with its numbers beside ours.

    Args:
      kind: ``known`` (Table 3), ``unknown`` (Table 4) or ``multi`` (Table 5).
      policy_arg: as :func:`policy_from_arg`.
      num_worlds: parallel world instances per row.
      episodes_scale: steps per row are ``episodes_scale * 4 * max_steps`` (enough for several
        episodes per agent even when some time out), unless ``num_steps`` is given.
      num_steps: steps per row (overrides ``episodes_scale``).
      num_beams: lidar beams (default: the policy's, else 1081).
      seed: evaluation seed.
      worlds: replace registered world names by these worlds (tests use tiny worlds).
      max_agents: run at most this many agents per row (smoke tests; the row says so).
      deterministic: deterministic (mean) or stochastic policy actions.
      progress: called with a line per finished row.
    """
    from mjnav.sim.env import make_env

    if kind not in PAPER_TABLES:
        raise MjnavError(f"unknown table {kind!r} (one of {', '.join(PAPER_TABLES)})")
    title, rows = PAPER_TABLES[kind]
    beams = num_beams or policy_beams(policy_arg) or 1081
    lines = [
        f"### {title}",
        "",
        f"Policy `{policy_arg}`, {beams} beams, {num_worlds} worlds per row; ours with 95 % Wilson "
        "intervals, collision = world + robot.",
        "",
        "| Environment | Num. agents | Steps before timeout | Episodes | Reached goal (ours) | "
        "paper | Timeout (ours) | paper | Collision (ours) | paper | Path ratio | SPL |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, (name, agents, max_steps, p_goal, p_to, p_col) in enumerate(rows):
        t0 = time.time()
        world: str | World = (worlds or {}).get(name, name)
        n = min(agents, max_agents) if max_agents else agents
        env = make_env(world, n, lidar__num_beams=beams, max_steps=max_steps)
        policy = policy_from_arg(policy_arg, env, deterministic)
        steps = num_steps or max(1, int(round(episodes_scale * 4 * max_steps)))
        r = evaluate(env, policy, jax.random.PRNGKey(seed + i), num_worlds, steps)
        rt, ci, m = r.rates(), r.rate_cis(), r.metrics()
        label = str(agents) if n == agents else f"{agents} (ran {n})"
        cells = [name, label, str(max_steps), str(r.episodes)]
        cells += [_pct(rt["goal"], ci["goal"]), f"{p_goal:.2f} %"]
        cells += [_pct(rt["timeout"], ci["timeout"]), f"{p_to:.2f} %"]
        cells += [_pct(rt["collision"], ci["collision"]), f"{p_col:.2f} %"]
        cells += [_num(m["path_ratio"]), _num(m["spl"])]
        lines.append("| " + " | ".join(cells) + " |")
        if progress is not None:
            progress(f"{name} {agents} agents: {r.episodes} episodes in {time.time() - t0:.1f} s")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Command line


def cmd_eval(args: argparse.Namespace) -> None:
    """Evaluate a policy: outcome rates with 95 % intervals, time to goal, path ratio and SPL."""
    from mjnav.sim.env import make_env

    beams = args.beams or policy_beams(args.policy) or 1081
    env = make_env(
        args.world,
        args.agents,
        lidar__num_beams=beams,
        max_steps=args.max_steps,
        dynamics=args.dynamics,
        physics__engine=args.engine,
        randomize__enabled=args.randomize,
    )
    policy = policy_from_arg(args.policy, env, deterministic=not args.stochastic)
    t0 = time.time()
    r = evaluate_episodes(
        env,
        policy,
        jax.random.PRNGKey(args.seed),
        args.worlds,
        args.episodes,
        chunk_steps=args.chunk,
    )
    dt = time.time() - t0
    mode = "stochastic" if args.stochastic else "deterministic"
    print(
        f"world {env.world.name}: {env.num_agents} agents x {args.worlds} worlds, policy "
        f"{args.policy} ({mode}), {beams} beams, timeout {env.config.max_steps} steps, "
        f"{args.dynamics} dynamics on {args.engine}{', randomized' if args.randomize else ''}"
    )
    print(r.markdown())
    print(f"{r.episodes} agent-episodes in {r.steps} steps, {dt:.1f} s (compile included)")
    if r.episodes < args.episodes:
        print(f"warning: only {r.episodes} of {args.episodes} episodes finished (step limit)")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(r.to_dict(episodes=args.per_episode), indent=1))
        print(f"wrote {out}")


def cmd_paper(args: argparse.Namespace) -> None:
    """Run one of the paper's tables (3 known, 4 unknown, 5 multi) and print it beside the paper's."""
    quick = dict(num_worlds=4, num_steps=200) if args.quick else {}
    text = paper_tables(
        args.table,
        args.policy,
        num_worlds=quick.get("num_worlds", args.worlds),
        num_steps=quick.get("num_steps", args.steps),
        num_beams=args.beams,
        seed=args.seed,
        deterministic=not args.stochastic,
        progress=lambda s: print(s, flush=True),
    )
    print(text)
    if args.output:
        Path(args.output).write_text(text + "\n")
        print(f"wrote {args.output}")


def register(subparsers: Any) -> None:
    """Add the ``eval`` and ``paper`` commands to the ``mjnav`` CLI's subparsers."""
    s = subparsers.add_parser(
        "eval", help="evaluate a policy (rates, CIs, SPL)", description=cmd_eval.__doc__
    )
    s.add_argument("--policy", required=True, help="run directory, 'scripted' or 'random'")
    s.add_argument("--world", default="swap", help="world name or file (default: swap)")
    s.add_argument(
        "--agents", type=positive_int, default=None, help="robots (default: the world's)"
    )
    s.add_argument(
        "--episodes",
        type=positive_int,
        default=200,
        help="finish at least this many agent-episodes",
    )
    s.add_argument("--max-steps", type=positive_int, default=500, help="steps before a timeout")
    s.add_argument("--worlds", type=positive_int, default=16, help="parallel world instances")
    s.add_argument("--chunk", type=positive_int, default=100, help="steps per compiled chunk")
    s.add_argument("--dynamics", default="planar", help="planar or wheeled")
    s.add_argument("--engine", default="mjx", help="physics engine: mjx (batched) or c (MuJoCo C)")
    s.add_argument("--randomize", action="store_true", help="domain randomization (per world)")
    s.add_argument(
        "--beams", type=positive_int, default=None, help="lidar beams (default: policy's)"
    )
    s.add_argument("--stochastic", action="store_true", help="sample actions (default: mean)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", default=None, help="also write the summary as JSON here")
    s.add_argument("--per-episode", action="store_true", help="include every episode in the JSON")
    s.set_defaults(func=cmd_eval)

    s = subparsers.add_parser(
        "paper", help="the paper's Tables 3-5 beside ours", description=cmd_paper.__doc__
    )
    s.add_argument("table", choices=tuple(PAPER_TABLES), help="known (3), unknown (4), multi (5)")
    s.add_argument("--policy", required=True, help="run directory, 'scripted' or 'random'")
    s.add_argument("--quick", action="store_true", help="4 worlds x 200 steps per row")
    s.add_argument("--worlds", type=positive_int, default=16, help="parallel worlds per row")
    s.add_argument(
        "--steps", type=positive_int, default=None, help="steps per row (default 4 x timeout)"
    )
    s.add_argument(
        "--beams", type=positive_int, default=None, help="lidar beams (default: policy's)"
    )
    s.add_argument("--stochastic", action="store_true", help="sample actions (default: mean)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("-o", "--output", default=None, help="also write the Markdown here")
    s.set_defaults(func=cmd_paper)


__all__ = [
    "EvalResult",
    "evaluate",
    "evaluate_episodes",
    "markdown_table",
    "mean_ci",
    "paper_tables",
    "path_ratio",
    "policy_from_arg",
    "register",
    "shortest_paths",
    "spl",
    "wilson_interval",
]
