"""What one training update costs, from XLA's cost analysis of its compiled programs, without running.

``mjnav bench-train --cost`` compiles (does not run) an update at a configuration's exact shapes and
reports the FLOPs and the bytes accessed per agent-step of its two halves: the rollout (collect) and the
learning (normaliser and epochs of SGD). XLA's cost analysis is a property of the compiled program, so
these figures are the same on a laptop and on the card the preset is meant for (a GPU compiler fuses
differently, which moves the bytes somewhat; the FLOPs are the program's).

XLA counts the body of a loop once, whatever its trip count (measured: a ``lax.scan`` of 10 matmuls
reports the FLOPs of one). The update is therefore costed as its loop-free pieces
(:class:`mjnav.learn.ppo.UpdatePieces`, the functions the update itself is built from), each compiled
alone with every inner loop unrolled (the lidar's loop over primitives, the physics substeps, GAE's
scan over time), and multiplied by how often it runs::

    collect = unroll_length x actor_step + postprocess
    learn   = normalise + epochs x (shuffle + minibatches x grad_step)

(the update's metrics, a few sums over the outcome codes, are left out). A loop that cannot be unrolled
(a ``while_loop`` with a data-dependent trip count) stays counted once; ``loops_left`` says how many
remained in each piece (``rng_loops``: those inside JAX's random-number kernels, whose few integer
operations per random number are then undercounted).
"""

from __future__ import annotations

import contextlib
import functools
import re
import time
from collections.abc import Callable, Iterator
from typing import Any

import jax
import jax.numpy as jnp

from mjnav.errors import MjnavError
from mjnav.eval.bench import update_settings
from mjnav.eval.schema import stamp
from mjnav.eval.stats import rounded


@contextlib.contextmanager
def loops_unrolled() -> Iterator[None]:
    """Inside, ``jax.lax.scan`` and ``jax.lax.fori_loop`` unroll completely (``unroll=True``).

    For costing only: a program traced here holds every iteration of its loops, so XLA's cost
    analysis counts them all. Callers look these functions up on ``jax.lax`` when they run (the
    lidar, the dynamics, brax's GAE), which is what makes the patch reach them. JAX's trace caches
    are cleared on entry (a function traced before, by ``jax.eval_shape`` say, would otherwise come
    back from the cache with its loops rolled) and on exit (so no later program of the process
    reuses an unrolled trace).
    """
    scan, fori = jax.lax.scan, jax.lax.fori_loop

    @functools.wraps(scan)
    def full_scan(*args: Any, **kwargs: Any) -> Any:
        kwargs["unroll"] = True
        return scan(*args, **kwargs)

    @functools.wraps(fori)
    def full_fori(lower: Any, upper: Any, body: Any, init: Any, **kwargs: Any) -> Any:
        if isinstance(lower, int) and isinstance(upper, int):  # static bounds can unroll
            kwargs["unroll"] = True
        return fori(lower, upper, body, init, **kwargs)

    jax.clear_caches()
    jax.lax.scan, jax.lax.fori_loop = full_scan, full_fori
    try:
        yield
    finally:
        jax.lax.scan, jax.lax.fori_loop = scan, fori
        jax.clear_caches()


def compiled_cost(fn: Callable[..., Any], *args: Any, unroll: bool = True) -> dict[str, float]:
    """Compile ``fn(*args)`` (shape structs are enough) and return its cost analysis.

    Returns ``flops``, ``bytes`` (XLA's "bytes accessed"), ``compile_s`` and ``loops_left`` (while
    loops in the optimised program, each of which the analysis counted once).
    """
    t0 = time.perf_counter()
    with loops_unrolled() if unroll else contextlib.nullcontext():
        lowered = jax.jit(fn).lower(*args)
    compiled = lowered.compile()
    seconds = time.perf_counter() - t0
    analysis = compiled.cost_analysis()
    if isinstance(analysis, list):  # older jax: one dict per program
        analysis = analysis[0]
    if not analysis:
        raise MjnavError("cost: this backend's compiler gives no cost analysis")
    loops, rng_loops = _while_loops(compiled.as_text())
    return {
        "flops": float(analysis.get("flops", 0.0)),
        "bytes": float(analysis.get("bytes accessed", 0.0)),
        "compile_s": seconds,
        "loops_left": loops,
        "rng_loops": rng_loops,
    }


def _while_loops(hlo: str) -> tuple[int, int]:
    """(while loops, of which inside JAX's random-number kernels) of an optimised HLO module.

    The threefry hash runs its rounds in a loop of JAX's own (not ``jax.lax``'s, so it stays
    rolled); its few integer operations per random number are then counted once, not per round.
    """
    loops = rng = 0
    for line in hlo.splitlines():
        if re.search(r"\bwhile\(", line):
            name = re.search(r'op_name="([^"]*)"', line)
            if name and re.search(r"threefry|_uniform|_gumbel|_normal", name.group(1)):
                rng += 1
            else:
                loops += 1
    return loops, rng


def _stacked(tree: Any, *lead: int) -> Any:
    """Shape structs of ``tree`` with leading axes ``lead`` added."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(tuple(lead) + x.shape, x.dtype), tree)


def _piece_shapes(pieces: Any, init: Any, env: Any, next_observations: str) -> dict[str, Any]:
    """Abstract inputs of every piece, by ``jax.eval_shape`` (nothing is computed)."""
    key = jax.ShapeDtypeStruct((2,), jnp.uint32)
    state = jax.eval_shape(init, key)
    env_state = jax.eval_shape(env.reset, jax.ShapeDtypeStruct((env.num_envs, 2), jnp.uint32))
    _, transition = jax.eval_shape(pieces.actor_step, state, env_state, key)
    T = pieces.unroll_length
    data_t = _stacked(transition, T)
    obs = transition.observation
    # "last": only the final next observation is kept (as the update does); "all": Brax's stack.
    lead = (1,) if next_observations == "last" else (T,)
    data_t = data_t._replace(next_observation=_stacked(obs, *lead))
    data = jax.eval_shape(pieces.postprocess, data_t)
    minibatch = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct((pieces.per_minibatch,) + x.shape[1:], x.dtype), data
    )
    return {
        "key": key,
        "state": state,
        "env_state": env_state,
        "data_t": data_t,
        "data": data,
        "minibatch": minibatch,
    }


def update_cost(
    cfg: Any, progress: Callable[[str], None] | None = None, next_observations: str = "last"
) -> dict[str, Any]:
    """FLOPs and bytes per agent-step of ``cfg``'s update, by half and by piece (module docstring).

    ``next_observations="all"`` costs the data as Brax's ``generate_unroll`` stores it (every next
    observation), for comparison with what the update keeps (only the last one).
    """
    from mjnav.learn.ppo import make_trainer, update_pieces

    say = progress or (lambda _: None)
    t0 = time.perf_counter()
    env, _, _, init, update = make_trainer(cfg)
    built_s = time.perf_counter() - t0
    say(f"cost: worlds built in {built_s:.1f} s ({len(env.slots)} worlds, {env.num_envs} agents)")
    pieces = update_pieces(update)
    s = _piece_shapes(pieces, init, env, next_observations)
    state = s["state"]
    calls: dict[str, tuple[Callable[[], dict[str, float]], int]] = {
        "actor_step": (
            lambda: compiled_cost(pieces.actor_step, state, s["env_state"], s["key"]),
            pieces.unroll_length,
        ),
        "postprocess": (lambda: compiled_cost(pieces.postprocess, s["data_t"]), 1),
        "normalise": (
            lambda: compiled_cost(pieces.normalise, state.normalizer_params, s["data"].observation),
            1,
        ),
        "shuffle": (lambda: compiled_cost(pieces.shuffle, s["data"], s["key"]), pieces.epochs),
        "grad_step": (
            lambda: compiled_cost(
                pieces.grad_step,
                state.params,
                state.normalizer_params,
                s["minibatch"],
                s["key"],
                state.optimizer_state,
            ),
            pieces.epochs * pieces.minibatches,
        ),
    }
    per_piece = {}
    for name, (cost, count) in calls.items():
        c = cost()
        per_piece[name] = {**c, "count": count}
        say(
            f"cost: {name} compiled in {c['compile_s']:.1f} s: {c['flops'] / 1e9:.3f} GFLOP, "
            f"{c['bytes'] / 1e9:.3f} GB per call, x {count}"
        )
    return _summary(cfg, env, pieces, per_piece, built_s, next_observations)


_HALVES = {
    "collect": ("actor_step", "postprocess"),
    "learn": ("normalise", "shuffle", "grad_step"),
}


def _summary(
    cfg: Any, env: Any, pieces: Any, per_piece: dict, built_s: float, next_observations: str
) -> dict[str, Any]:
    """Totals per update and per agent-step, by half; the pieces as measured."""
    agent_steps = pieces.unroll_length * env.num_envs
    halves = {}
    for half, names in _HALVES.items():
        flops = sum(per_piece[n]["flops"] * per_piece[n]["count"] for n in names)
        nbytes = sum(per_piece[n]["bytes"] * per_piece[n]["count"] for n in names)
        halves[half] = {
            "flops_per_agent_step": flops / agent_steps,
            "bytes_per_agent_step": nbytes / agent_steps,
            "compile_s": sum(per_piece[n]["compile_s"] for n in names),
        }
    total_f = sum(h["flops_per_agent_step"] for h in halves.values())
    total_b = sum(h["bytes_per_agent_step"] for h in halves.values())
    return {
        "kind": "cost",
        **update_settings(cfg, env),
        "lidar_pool": int(cfg.lidar_pool),
        "next_observations": next_observations,
        "agent_steps_per_update": int(agent_steps),
        "minibatches_per_epoch": int(pieces.minibatches),
        "flops_per_agent_step": total_f,
        "bytes_per_agent_step": total_b,
        "halves": halves,
        "pieces": per_piece,
        "worlds_built_s": built_s,
        "backend": jax.default_backend(),
    }


def format_cost_report(r: dict[str, Any]) -> str:
    """Human-readable lines of an :func:`update_cost` result, ending with it as one JSON line."""
    import json

    lines = [
        f"{r['algo']} on {', '.join(r['worlds'])}: {r['agents']} agents, {r['num_beams']} beams, "
        f"lidar_pool {r['lidar_pool']}, unroll {r['unroll_length']}, minibatch "
        f"{r['minibatch_size']}, {r['num_updates_per_batch']} epochs, {r['compute_dtype']} "
        f"(XLA cost analysis, compiled on {r['backend']}, not run)",
    ]
    for half, h in r["halves"].items():
        lines.append(
            f"  {half:8s} {h['flops_per_agent_step'] / 1e6:9.2f} MFLOP "
            f"{h['bytes_per_agent_step'] / 1e3:9.1f} kB per agent-step "
            f"(compiled in {h['compile_s']:.1f} s)"
        )
    lines.append(
        f"  total    {r['flops_per_agent_step'] / 1e6:9.2f} MFLOP "
        f"{r['bytes_per_agent_step'] / 1e3:9.1f} kB per agent-step"
    )
    # No float noise (compile_s), and the schema of docs/json.md.
    lines.append(json.dumps(stamp("mjnav.cost", rounded(r, significant=6))))
    return "\n".join(lines)


__all__ = ["compiled_cost", "format_cost_report", "loops_unrolled", "update_cost"]
