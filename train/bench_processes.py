"""Multi-process training on one machine: 1, 2 and 4 processes with the same global batch.

For each process count this starts that many processes on 127.0.0.1 (JAX's distributed runtime,
gloo collectives on the CPU, one device each, as ``mjnav train --distributed`` runs them), and
each process reports:

- ``startup_s``: from its start (interpreter, imports, joining the cluster, building the worlds,
  initialising, resetting its share of the worlds) to the end of its first update, compilation
  included (no compile cache unless ``JAX_COMPILATION_CACHE_DIR`` is set);
- ``agent_steps_per_s``: the global batch's agent-steps per second of the timed updates (median),
  the number ``mjnav train`` logs as ``perf/agent_steps_per_s``;
- ``allreduce_s``: one all-reduce of a gradient's worth of float32 (every parameter of the
  policy and value networks) over the processes, timed on its own (median of ``--repeats``
  calls, after three untimed ones), and ``collectives_s_per_update``: that times the gradient all-reduces of one update
  (one per minibatch and epoch; the update's few small metric reductions are left out);
- ``env_state_mib``: the environment state the process holds (its share of the worlds);
- ``peak_rss_mib``: the process's peak resident memory.

    python train/bench_processes.py --processes 1 2 4 --updates 6 --json bench_processes.json

docs/benchmarks.md records the numbers. The launcher writes the JSON only after every worker
reported; a worker that fails ends the launch with its last lines.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(n: int, args: argparse.Namespace, logs: Path) -> list[dict]:
    """Start ``n`` worker processes of one cluster and return their reports (process order).

    Each worker writes to files under ``logs`` (a pipe nobody reads while another worker is
    awaited could fill and block its writer in the middle of a collective).
    """
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")
    procs, files = [], []
    for i in range(n):
        cmd = [
            sys.executable, __file__, "--worker", "--num-processes", str(n), "--process-id",
            str(i), "--port", str(port), "--preset", args.preset, "--updates", str(args.updates),
            "--repeats", str(args.repeats), "--t0", repr(time.time()),
        ]  # fmt: skip
        out, err = (logs / f"{n}p.{i}.{k}" for k in ("out", "err"))
        files.append((out, err))
        with out.open("w") as o, err.open("w") as e:
            procs.append(subprocess.Popen(cmd, env=env, stdout=o, stderr=e))
    deadline = time.time() + args.timeout
    try:
        for p in procs:
            p.wait(max(1.0, deadline - time.time()))
    except subprocess.TimeoutExpired:
        raise SystemExit(f"bench_processes: {n} processes took over {args.timeout:.0f} s") from None
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    reports = []
    for i, (p, (out, err)) in enumerate(zip(procs, files, strict=True)):
        if p.returncode != 0:
            tail = err.read_text(errors="replace").strip().splitlines()[-5:]
            raise SystemExit(f"bench_processes: process {i} of {n} failed ({p.returncode}):\n  "
                             + "\n  ".join(tail))  # fmt: skip
        reports.append(json.loads(out.read_text().strip().splitlines()[-1]))
    return reports


def _allreduce_seconds(params: object, repeats: int) -> float:
    """Median seconds of one all-reduce of ``params``' size in float32 over every device."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    size = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(params))
    devices = jax.devices()
    mesh = Mesh(np.asarray(devices), ("p",))
    rows, whole = NamedSharding(mesh, PartitionSpec("p")), NamedSharding(mesh, PartitionSpec())
    # One row per device, each process filling its own: the sum over rows is the all-reduce.
    x = jax.make_array_from_callback(
        (len(devices), size), rows, lambda index: np.ones((1, size), np.float32)
    )
    reduce = jax.jit(lambda a: jnp.sum(a, axis=0), out_shardings=whole)
    for _ in range(3):  # compile, and let every process arrive before the timed calls
        jax.block_until_ready(reduce(x))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(reduce(x))
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def worker(args: argparse.Namespace) -> dict:
    """One process of the cluster: the benchmark of ``mjnav bench-train`` on the global batch."""
    import jax

    if args.num_processes > 1:
        from mjnav.learn.distributed import Cluster, initialize

        cluster = Cluster(f"127.0.0.1:{args.port}", args.num_processes, args.process_id)
        initialize(cluster, init_timeout_s=120, heartbeat_timeout_s=120)
    from mjnav.eval.bench import run_train_bench
    from mjnav.learn.config import make_config, ppo_kwargs
    from mjnav.learn.increment import process_start_time
    from mjnav.learn.ppo import make_trainer, reset_over_devices

    cfg = make_config(args.preset, out="")
    result = run_train_bench(cfg, updates=args.updates)
    # run_train_bench's phases run from this process's start (its clock reads /proc: imports and
    # joining the cluster are in the first) to the end of the first update; the launch before.
    startup = max(0.0, process_start_time() - args.t0) + sum(result["phases_s"].values())
    env, _, _, init, _ = make_trainer(cfg)
    kw = ppo_kwargs(cfg, env.num_envs)
    minibatches, epochs = kw["num_minibatches"], kw["num_updates_per_batch"]
    # The environment state this process holds: its share of the worlds, reset as training does.
    keys = jax.random.split(jax.random.PRNGKey(1), env.num_envs)
    env_state = reset_over_devices(env, keys)
    held = sum(s.data.nbytes for x in jax.tree.leaves(env_state) for s in x.addressable_shards)
    allreduce = 0.0
    if jax.device_count() > 1:
        allreduce = _allreduce_seconds(init(jax.random.PRNGKey(0)).params, args.repeats)
    return {
        "processes": args.num_processes,
        "process_id": args.process_id,
        "agents": result["agents"],
        "agents_here": result["agents"] // args.num_processes,
        "startup_s": round(startup, 2),
        "phases_s": {k: round(v, 2) for k, v in result["phases_s"].items()},
        "update_s": round(result["time_s"], 4),
        "agent_steps_per_s": round(result["agent_steps_per_s"], 1),
        "allreduce_s": round(allreduce, 5),
        "allreduces_per_update": minibatches * epochs,
        "collectives_s_per_update": round(allreduce * minibatches * epochs, 4),
        "env_state_mib": round(held / 2**20, 3),
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }


def _table(rows: list[dict]) -> str:
    head = "| processes | process | agents here | start-up s | agent-steps/s | s per update | "
    head += "all-reduce ms | collectives s per update | env state MiB | peak RSS MiB |\n|"
    head += "---|" * 10
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['processes']} | {r['process_id']} | {r['agents_here']} | {r['startup_s']:.1f} | "
            f"{r['agent_steps_per_s']:,.0f} | {r['update_s']:.3f} | {1e3 * r['allreduce_s']:.2f} | "
            f"{r['collectives_s_per_update']:.3f} | {r['env_state_mib']:.2f} | "
            f"{r['peak_rss_mib']:,.0f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--processes", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--preset", default="smoke")
    p.add_argument("--updates", type=int, default=6, help="timed updates after the first")
    p.add_argument("--repeats", type=int, default=20, help="timed all-reduces")
    p.add_argument("--timeout", type=float, default=1800, help="seconds per process count")
    p.add_argument("--json", type=Path, help="write every process's report here")
    for hidden in ("--num-processes", "--process-id", "--port"):
        p.add_argument(hidden, type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--t0", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args)), flush=True)
        return 0
    if args.json and args.json.suffix != ".json":
        p.error(f"--json {args.json}: expected a .json file")
    if args.json and not args.json.parent.is_dir():
        p.error(f"--json {args.json}: no folder {args.json.parent}")
    if any(n < 1 for n in args.processes) or args.updates < 1 or args.repeats < 1:
        p.error("--processes, --updates and --repeats must be >= 1")
    rows = []
    with tempfile.TemporaryDirectory(prefix="mjnav-bench-processes-") as logs:
        for n in args.processes:
            reports = launch(n, args, Path(logs))
            rows += reports
            print(_table(reports), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
