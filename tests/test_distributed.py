"""Training over several processes (``mjnav train --distributed``), tested with two CPU processes of
one device each on 127.0.0.1, exactly as across hosts: JAX's distributed runtime, gloo collectives."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

# The smoke preset (32 instances of a 2-robot tube, 64 beams): its one-process update is the one
# most tests train with, compiled first in the suite (conftest.FIRST), so the one-process runs here
# load it from the suite's compile cache instead of compiling their own. No run warms its worlds
# up on resume (warmup_steps=0): what these tests check (steps, curves, stops) does not need it,
# and tests/test_world_mix.py tests the warm-up.
PER_UPDATE = 64 * 16  # agents x unroll_length
HEARTBEAT_S = 30  # generous: this 2-core machine is shared, and a compile may starve a heartbeat
REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def train_args(out: Path, updates: int, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "mjnav", "train", "--preset", "smoke",
        "--timesteps", str(updates * PER_UPDATE), "--out", str(out), "--no-eval",
        "--checkpoint-every", "2", "--set", "warmup_steps=0", *extra,
    ]  # fmt: skip


def launch(
    out: Path, updates: int, *extra: str, n: int = 2, env_extra: dict[str, str] | None = None
) -> list[subprocess.Popen]:
    """``n`` processes of one distributed run; their output goes to files beside ``out`` (a pipe
    that nobody reads while another process is awaited would fill and block its writer)."""
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu", **(env_extra or {}))
    procs = []
    for i in range(n):
        dist = ["--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n)]
        dist += ["--process-id", str(i), "--heartbeat-timeout", str(HEARTBEAT_S)]
        logs = [(out.parent / f"{out.name}.{port}.{i}.{k}").open("w+") for k in ("out", "err")]
        p = subprocess.Popen(
            train_args(out, updates, *dist, *extra), env=env, stdout=logs[0], stderr=logs[1]
        )
        p.logs = logs
        procs.append(p)
    return procs


def finish(procs: list[subprocess.Popen], timeout: float = 1200) -> list[tuple[int, str, str]]:
    """(status, stdout, stderr) of each process once it ends (all killed if one takes too long)."""
    deadline = time.time() + timeout
    for p in procs:
        try:
            p.wait(max(1.0, deadline - time.time()))
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            raise
    results = []
    for p in procs:
        texts = []
        for f in p.logs:
            f.seek(0)
            texts.append(f.read())
            f.close()
        results.append((p.returncode, *texts))
    return results


def trainer_of(proc: subprocess.Popen) -> int:
    """The pid of the trainer that ``mjnav train --distributed`` (a supervising parent) runs:
    its child with ``MJNAV_SUPERVISED`` set (not a short-lived helper it may start first)."""
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    deadline = time.time() + 60
    while True:
        for pid in children.read_text().split():
            with contextlib.suppress(OSError):
                if b"MJNAV_SUPERVISED=" in Path(f"/proc/{pid}/environ").read_bytes():
                    return int(pid)
        assert time.time() < deadline and proc.poll() is None, "no trainer child"
        time.sleep(0.1)


def cfg(out: Path, updates: int):
    from mjnav.learn.config import make_config

    return make_config("smoke", out=str(out), num_timesteps=updates * PER_UPDATE, warmup_steps=0)


def curve_updates(out: Path) -> list[int]:
    lines = (out / "progress.jsonl").read_text().splitlines()
    return [json.loads(x)["update"] for x in lines]


def wait_for_checkpoint(out: Path, update: int, lead: subprocess.Popen) -> None:
    """Until ``out`` holds checkpoint ``update`` (or a later one) while ``lead`` runs."""
    deadline = time.time() + 600
    while not ((out / "checkpoints").is_dir() and last_checkpoint(out) >= update):
        assert time.time() < deadline and lead.poll() is None, lead.communicate()
        time.sleep(0.2)


def last_checkpoint(out: Path) -> int:
    names = (p.name for p in (out / "checkpoints").iterdir())
    return max((int(x) for x in names if x.isdigit()), default=0)


def sigterm_one(
    out: Path, procs: list[subprocess.Popen], target: int, tmp: Path, after: int = 2
) -> int:
    """SIGTERM to process ``target`` only, once ``out`` holds a checkpoint ``after`` updates past
    its newest one at the start: both processes stop after the same update, within 60 s, as an interrupted
    run (143), process 0 having checkpointed that update; both name the run folder (not process
    1's scratch copy, which is gone). Returns that update."""
    before = last_checkpoint(out) if (out / "checkpoints").is_dir() else 0
    wait_for_checkpoint(out, before + after, procs[0])
    assert list(tmp.glob("mjnav-process1-*")), "process 1 trains in a scratch folder"
    procs[target].send_signal(signal.SIGTERM)
    signalled = time.time()
    results = finish(procs, timeout=60)
    assert time.time() - signalled < 60
    assert [r[0] for r in results] == [143, 143], [r[2][-2000:] for r in results]
    saved = last_checkpoint(out)
    assert curve_updates(out) == list(range(1, saved + 1))  # the checkpoint is the last update
    resume = f"resume with: mjnav train --out {out} --resume"
    for _, _, err in results:
        last = err.strip().splitlines()[-1]
        assert last.startswith(f"mjnav train: SIGTERM: saved update {saved} ("), last
        assert last.endswith(resume) and "mjnav-process" not in last, last
    assert not list(tmp.glob("mjnav-process*")) and not (out / "train.lock").exists()
    # One log, process 0's (gloo's own line about its peers is all process 1 prints).
    assert "interrupted by SIGTERM" in results[0][1] and "agent-steps" not in results[1][1]
    return saved


@pytest.mark.slow
def test_two_processes_train_what_one_does_stop_together_resume_and_survive_a_kill(tmp_path):
    """Two processes compute the update of one process over the same global batch and write the
    run once; SIGTERM to any one process stops both after the same update; the run resumes in one
    process and from one in two; a killed process makes the other stop with one line naming it,
    leaving a checkpoint that resumes."""
    import jax
    import numpy as np

    from mjnav.learn.loop import train
    from mjnav.learn.ppo import make_trainer
    from mjnav.learn.runs import load_run

    quiet = dict(progress_bar=False, log=lambda s: None, checkpoint_every=2)
    two, one, dev2, tmp = (tmp_path / x for x in ("two", "one", "dev2", "tmp"))
    tmp.mkdir()
    scratch = {"TMPDIR": str(tmp)}
    # SIGTERM to process 1 once update 4 is checkpointed: the stop is agreed at an update boundary.
    saved = sigterm_one(two, launch(two, 400, env_extra=scratch), 1, tmp, after=4)
    assert saved >= 4 and (two / "checkpoints" / "4").is_dir()
    split = json.loads((two / "devices.jsonl").read_text().splitlines()[0])
    assert split["devices"] == 2 and split["agents_per_device"] == 32

    # Two processes of one device each run the program of one process with two devices (forced
    # host devices): the same partitioned update, so the same weights (measured: bit for bit).
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    p = subprocess.run(
        train_args(dev2, 4), env=env, capture_output=True, text=True, timeout=900, check=False
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert json.loads((dev2 / "devices.jsonl").read_text().splitlines()[0])["devices"] == 2

    def flat(tree) -> np.ndarray:
        return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(tree)])

    a, d = load_run(f"{two}@4", note=lambda s: None)[2], load_run(dev2)[2]
    assert np.linalg.norm(flat(a) - flat(d)) <= 1e-5 * np.linalg.norm(flat(d))

    # Against one device the weights differ, and the cause is not the split: XLA:CPU's kernels
    # order a row's sums by the operand's shape, so a policy row computed among 32 rows differs
    # from the same row among 64 in its last bits (measured: 3e-8 of logits of 0.08), and the
    # rollouts amplify that (the smoke preset, two forced devices against one: relative weight
    # difference 7.9e-6 of the update after update 1, 3.6e-3 after update 4). Hence only a loose
    # check here: a wrong minibatch order or key split would differ by the update itself.
    train(cfg(one, 4), **quiet)
    b = load_run(one)[2]
    for x, y in zip(jax.tree_util.tree_leaves(a[0]), jax.tree_util.tree_leaves(b[0]), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-2, atol=5e-4)
    init = make_trainer(cfg(one, 4))[3](jax.random.PRNGKey(0)).params
    w1, w0 = flat(b[1:]), flat((init.policy, init.value))
    assert np.linalg.norm(flat(a[1:]) - w1) < 0.1 * np.linalg.norm(w1 - w0)

    # The two-process run resumes in one process, and from there in two, where SIGTERM to
    # process 0 alone stops both after the same update.
    _, _, rec = train(cfg(two, saved + 2), resume=True, **quiet)
    assert [r["update"] for r in rec] == [saved + 1, saved + 2]
    # Each process loads the programs it compiled at the first launch from the compile cache
    # (JAX alone writes process 0's entries only, and on the CPU process 1's keys differ).
    log = tmp_path / "compiles.jsonl"
    procs = launch(two, 400, "--resume", env_extra={**scratch, "MJNAV_COMPILE_LOG": str(log)})
    trainers = [trainer_of(p) for p in procs]
    saved = sigterm_one(two, procs, 0, tmp)
    updates = [json.loads(x) for x in log.read_text().splitlines()]
    updates = {
        r["pid"]: r["cached"]
        for r in updates
        if r["fun"] == "jit(update)" and r["stage"] == "compile"
    }
    assert updates == dict.fromkeys(trainers, True), updates

    # Process 1 is killed once a later checkpoint is written: process 0 stops with one line
    # naming it, and the last good checkpoint, written by the two processes, resumes in one.
    procs = launch(two, 400, "--resume")
    wait_for_checkpoint(two, saved + 2, procs[0])
    os.kill(trainer_of(procs[1]), signal.SIGKILL)  # the host of process 1 is gone: its
    procs[1].send_signal(signal.SIGKILL)  # trainer and the parent that supervises it
    killed = time.time()
    rc, _, err = finish(procs[:1], timeout=HEARTBEAT_S + 90)[0]
    assert time.time() - killed < HEARTBEAT_S + 60
    assert rc == 75, err[-2000:]
    assert err.strip().splitlines()[-1].startswith("mjnav train: error: process 1 lost"), err[-800:]
    saved = last_checkpoint(two)
    assert not (two / "train.lock").exists()
    _, _, rec = train(cfg(two, saved + 2), resume=True, **quiet)
    assert [r["update"] for r in rec] == [saved + 1, saved + 2]
    assert curve_updates(two) == list(range(1, saved + 3))

    # Process 0 (the coordinator) is lost the same way: JAX aborts process 1's trainer, and its
    # supervising parent says so in one line (75, resumable). The lock process 0 left is taken
    # over by the resubmitted job, two processes at another coordinator address, which ends the
    # budget with no update repeated or missing (its process 1 sweeps the scratch folder the
    # aborted one left).
    saved = last_checkpoint(two)
    procs = launch(two, 400, "--resume", env_extra=scratch)
    wait_for_checkpoint(two, saved + 2, procs[0])
    os.kill(trainer_of(procs[0]), signal.SIGKILL)
    procs[0].send_signal(signal.SIGKILL)
    killed = time.time()
    rc, _, err = finish(procs[1:], timeout=HEARTBEAT_S + 120)[0]
    assert time.time() - killed < HEARTBEAT_S + 90
    assert rc == 75, err[-2000:]
    assert "@     0x" not in err, err[-2000:]  # no C++ stack trace
    last = err.strip().splitlines()[-1]
    assert last.startswith("mjnav train: error: process 0 (the coordinator at 127.0.0.1:"), last
    assert ") lost; resume the run" in last, last
    saved = last_checkpoint(two)
    assert (two / "train.lock").exists()  # left by the killed process 0
    results = finish(launch(two, saved + 2, "--resume", env_extra=scratch), timeout=600)
    assert [r[0] for r in results] == [0, 0], [r[2][-2000:] for r in results]
    assert "taken over" in results[0][2] or "taken over" in results[0][1], results[0][2][-2000:]
    assert curve_updates(two) == list(range(1, saved + 3))
    assert not (two / "train.lock").exists() and not list(tmp.glob("mjnav-process*"))


def test_bad_distributed_input_is_refused_in_one_line(tmp_path):
    """A process count that does not divide a world's instances: both processes refuse before
    building anything; an unreachable coordinator: a bounded wait, then one line."""
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu")
    base = [sys.executable, "-m", "mjnav", "train", "--out", str(tmp_path / "r"), "--no-eval"]
    dist = ["--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    procs = []
    for i in range(2):
        logs = [(tmp_path / f"bad.{i}.{k}").open("w+") for k in ("out", "err")]
        cmd = [*base, "--worlds", "tube:2:3", *dist, "--process-id", str(i)]
        procs.append(subprocess.Popen(cmd, env=env, stdout=logs[0], stderr=logs[1]))
        procs[-1].logs = logs
    for rc, _, err in finish(procs, timeout=300):
        assert rc == 2, err[-2000:]
        last = err.strip().splitlines()[-1]
        assert last.endswith("tube:2:3: 3 instances do not divide over 2 processes"), last
    assert not (tmp_path / "r" / "config.json").exists()

    t0 = time.time()
    p = subprocess.run(
        [*base, *dist, "--process-id", "1", "--init-timeout", "3"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2 and time.time() - t0 < 120
    last = p.stderr.strip().splitlines()[-1]
    assert f"cannot reach the coordinator at 127.0.0.1:{port} within 3 s" in last, last
    # A SLURM step without task 0 (JAX derives the address from the step's first node): JAX's
    # client aborted after 12.7 s; now the same bounded wait and line, at the derived address.
    slurm = dict(SLURM_JOB_ID="7", SLURM_NTASKS="2", SLURM_PROCID="1", SLURM_LOCALID="0")
    slurm.update(SLURM_STEP_NODELIST="127.0.0.1", SLURM_NODELIST="127.0.0.1")
    p = subprocess.run(
        [*base, "--distributed", "--init-timeout", "3"],
        env=dict(env, **slurm, JAX_COORDINATOR_PORT=str(port)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-2000:]
    last = p.stderr.strip().splitlines()[-1]
    assert f"process 1 of 2: cannot reach the coordinator at 127.0.0.1:{port} within 3 s" in last


def test_two_runs_on_one_folder_are_refused_and_a_stale_lock_is_taken_over(tmp_path, capsys):
    from mjnav.cli import main
    from mjnav.errors import ConfigError
    from mjnav.learn.distributed import RunLock

    out = tmp_path / "run"
    out.mkdir()
    held = RunLock(out).acquire()
    assert json.loads(held.path.read_text())["pid"] == os.getpid()
    # A second run (here: the CLI, in this process that holds the lock) is refused at once.
    assert main(["train", "--out", str(out), "--no-eval"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"in use by another training run (pid {os.getpid()} on" in err[0]
    with pytest.raises(ConfigError, match="in use by another training run"):
        RunLock(out).acquire()
    held.release()
    assert not held.path.exists()
    # The lock of a process that is gone (same host) is stale: the next run takes it over.
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    held.path.write_text(json.dumps({"pid": gone.pid, "host": socket.gethostname(), "since": 0}))
    taken = RunLock(out).acquire(log=lambda s: None)
    assert json.loads(taken.path.read_text())["pid"] == os.getpid()
    taken.release()
    # Another host's lock without a lease cannot be checked from here: refused, naming the host.
    held.path.write_text(json.dumps({"pid": 1, "host": "elsewhere", "since": 0}))
    with pytest.raises(ConfigError, match="pid 1 on elsewhere"):
        RunLock(out).acquire()
    # Another host's live lease is never taken over; an expired one is, with a note (a job
    # resubmitted to another node after its first node died).
    lease = {"pid": 1, "host": "elsewhere", "since": 0, "lease_s": 60}
    held.path.write_text(json.dumps(dict(lease, renewed=time.time() - 30)))
    with pytest.raises(ConfigError, match=r"pid 1 on elsewhere, .*lease renewed 3\d s ago"):
        RunLock(out).acquire()
    held.path.write_text(json.dumps(dict(lease, renewed=time.time() - 90)))
    notes: list[str] = []
    taken = RunLock(out).acquire(log=notes.append)
    assert len(notes) == 1 and "stale lock of pid 1 on elsewhere: its lease expired 3" in notes[0]
    taken.release()
    # A held lock's lease is renewed while its run lives, and no longer once it is released.
    held = RunLock(out, lease_s=0.2).acquire()
    first = json.loads(held.path.read_text())["renewed"]
    time.sleep(0.5)
    assert json.loads(held.path.read_text())["renewed"] > first
    assert RunLock(out)._stale(json.loads(held.path.read_text())) is None
    held.release()
    assert not held.path.exists() and not held._thread.is_alive()


def test_cluster_comes_from_options_jax_or_slurm_variables():
    from mjnav.errors import ConfigError
    from mjnav.learn.distributed import Cluster, resolve_cluster

    assert resolve_cluster("h:1", 2, 1, environ={}) == Cluster("h:1", 2, 1)
    jax_env = {"JAX_COORDINATOR_ADDRESS": "h:2", "JAX_NUM_PROCESSES": "4", "JAX_PROCESS_ID": "3"}
    assert resolve_cluster(environ=jax_env) == Cluster("h:2", 4, 3)
    slurm = {"SLURM_JOB_ID": "7", "SLURM_NTASKS": "8", "SLURM_PROCID": "5"}
    assert resolve_cluster(environ=slurm) == Cluster(None, 8, 5)  # address: JAX's detection
    with pytest.raises(ConfigError, match="needs --num-processes"):
        resolve_cluster("h:1", environ={})
    with pytest.raises(ConfigError, match="process id 2 is not one of 2 processes"):
        resolve_cluster("h:1", 2, 2, environ={})
    with pytest.raises(ConfigError, match="needs --coordinator"):
        resolve_cluster(None, 2, 0, environ={})


def test_the_liveness_thread_stops_before_the_process_leaves():
    """The pulse thread is stopped and joined before JAX's runtime shuts down and at exit: a daemon
    thread still inside the client's C++ at interpreter exit aborts the process (SIGABRT, "FATAL:
    exception not rethrown"), which a finished run's process 1 once did."""
    import threading

    from mjnav.learn import distributed

    calls: list[str] = []

    class Client:
        def key_value_increment(self, key: str, by: int) -> None:
            calls.append(key)

    distributed._PULSE.stop.clear()
    thread = threading.Thread(target=distributed._pulse, args=(Client(), 1), daemon=True)
    distributed._PULSE.thread = thread
    thread.start()
    while not calls:
        time.sleep(0.01)
    t0 = time.time()
    distributed.stop_pulse()
    assert not thread.is_alive() and time.time() - t0 < 2.0  # woken at once, not after its sleep
    assert calls == ["mjnav/alive/1"] * len(calls) and distributed._PULSE.thread is None


def test_processes_of_other_counts_are_refused_at_start_up(tmp_path):
    """``--num-processes 2`` on process 0 and ``3`` on process 1: JAX lets both join (the id is
    below process 0's count), then they would hang in the first collective. Both refuse in one
    line, before building anything, from the counts each posted in the coordinator's store."""
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu")
    base = [sys.executable, "-m", "mjnav", "train", "--out", str(tmp_path / "r"), "--no-eval"]
    procs = []
    for i, n in enumerate((2, 3)):
        logs = [(tmp_path / f"count.{i}.{k}").open("w+") for k in ("out", "err")]
        dist = ["--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n)]
        cmd = [*base, *dist, "--process-id", str(i), "--preset", "smoke"]
        procs.append(subprocess.Popen(cmd, env=env, stdout=logs[0], stderr=logs[1]))
        procs[-1].logs = logs
    t0 = time.time()
    results = finish(procs, timeout=120)
    assert time.time() - t0 < 60
    for i, (rc, _, err) in enumerate(results):
        assert rc == 2, err[-2000:]
        last = err.strip().splitlines()[-1]
        assert last.startswith("mjnav train: error: process "), last
        mine, theirs = (2, 3)[i], (3, 2)[i]
        said = f"process {i} was started with --num-processes {mine}, process {1 - i} (pid "
        assert said in last and last.endswith(
            f"with {theirs}; start every process with the same count"
        )
    assert not (tmp_path / "r").exists()


def test_a_duplicate_id_and_a_peer_that_never_joins_end_in_one_line(tmp_path):
    """Two processes with one ``--process-id``: JAX's coordination service aborts every process
    (status 134 and a C++ stack trace, nothing Python can catch), so ``mjnav train
    --distributed`` runs its trainer under a parent that turns the abort into one line: the
    process that could not join says so (exit 2), process 0 quotes the service's error, and no
    stack trace is shown. A process 0 whose peer never comes says so after ``--init-timeout``."""
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu")
    base = [sys.executable, "-m", "mjnav", "train", "--preset", "smoke", "--no-eval"]
    dist = ["--distributed", "--num-processes", "2", "--init-timeout", "20"]

    def start(name: str, process_id: int, at: int = port) -> subprocess.Popen:
        logs = [(tmp_path / f"{name}.{k}").open("w+") for k in ("out", "err")]
        cmd = [*base, "--out", str(tmp_path / name), *dist, "--coordinator", f"127.0.0.1:{at}"]
        p = subprocess.Popen([*cmd, "--process-id", str(process_id)], env=env, stdout=logs[0],
                             stderr=logs[1])  # fmt: skip
        p.logs = logs
        return p

    t0 = time.time()
    procs = [start("zero", 0), start("one", 1), start("again", 1)]
    alone = start("alone", 0, free_port())  # its process 1 never starts
    results = finish([*procs, alone], timeout=240)
    assert time.time() - t0 < 180
    lines = []
    for rc, _, err in results:
        assert rc in (2, 75), err[-2000:]
        assert "@     0x" not in err and "Check failure stack trace" not in err, err[-2000:]
        lines.append(err.strip().splitlines()[-1])
        assert lines[-1].startswith("mjnav train: error: process "), lines[-1]
    assert "different incarnation" in lines[0], lines[0]  # the service's own words, quoted
    assert any("could not join the cluster" in x for x in lines[1:3]), lines
    assert results[3][0] == 2
    assert lines[3].startswith("mjnav train: error: process 0: the other processes did not all "
                               "join the cluster at 127.0.0.1:"), lines[3]  # fmt: skip
    assert "within --init-timeout" in lines[3]


def test_scratch_folders_of_gone_followers_are_swept(tmp_path):
    """What a follower ended from outside Python (SIGKILL, JAX's abort) leaves in /tmp is removed
    by the next follower; a live process's folder is kept."""
    from mjnav.learn.distributed import sweep_scratch

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    dead = tmp_path / f"mjnav-process1-pid{gone.pid}-abc"
    live = tmp_path / f"mjnav-process1-pid{os.getpid()}-def"
    other = tmp_path / "mjnav-process1-xyz"  # not named by a pid: not ours to judge
    for d in (dead, live, other):
        (d / "checkpoints").mkdir(parents=True)
    assert sweep_scratch(tmp_path) == [dead]
    assert not dead.exists() and live.is_dir() and other.is_dir()


def test_the_stop_is_agreed_from_every_process_and_its_keys_dropped(monkeypatch):
    """``agree_stop`` (a fake store of two processes, seen from process 0): another process's
    signal and reason become this one's, named; each boundary drops this process's previous key."""
    import jax

    from mjnav.learn import distributed

    class Store(dict):
        def key_value_set(self, k: str, v: str) -> None:
            assert k not in self
            self[k] = v

        def blocking_key_value_get(self, k: str, timeout_ms: int) -> str:
            return self[k]

        def key_value_delete(self, k: str) -> None:
            del self[k]

        def key_value_dir_get(self, d: str) -> list[tuple[str, str]]:
            return [("mjnav/alive/1", "3")]  # process 1's liveness count stands still

    store = Store()
    monkeypatch.setattr(jax, "process_count", lambda: 2)
    monkeypatch.setattr(jax, "process_index", lambda: 0)
    monkeypatch.setattr(distributed, "_client", lambda: store)
    monkeypatch.setattr(distributed._TIMEOUT, "last_stop_key", None)
    store["mjnav/stop/7/1"] = json.dumps([None, None])
    assert distributed.agree_stop("7", None, None) == (None, None)
    store["mjnav/stop/8/1"] = json.dumps(["interrupted by SIGTERM", 15])
    got = distributed.agree_stop("8", None, None)
    assert got == ("interrupted by SIGTERM on process 1", 15)
    assert "mjnav/stop/7/0" not in store and "mjnav/stop/8/0" in store
    store["mjnav/stop/9/1"] = json.dumps(["time limit of 60 s of training reached", None])
    assert distributed.agree_stop("9", "interrupted by SIGINT", 2) == ("interrupted by SIGINT", 2)

    # Process 1 is gone before it posted: named within two waits, as a collective failure.
    def timed_out(k: str, timeout_ms: int) -> str:
        if k in store:
            return store[k]
        raise RuntimeError(f"DEADLINE_EXCEEDED: GetKeyValue() timed out with key: {k}")

    monkeypatch.setattr(store, "blocking_key_value_get", timed_out, raising=False)
    with pytest.raises(RuntimeError, match="process 1: no heartbeat"):
        distributed._await(store, "mjnav/stop/10/1", 1, slice_s=0.01)
    # The store, not the error's text, says who is gone: process 1's count stands still, then
    # moves (every other process alive: the failure is this process's own).
    monkeypatch.setattr(distributed, "_PULSE_WINDOW_S", 0.01)
    store["mjnav/failed/1"] = "out of memory"
    monkeypatch.setattr(store, "key_value_try_get", store.get, raising=False)
    assert distributed.lost_processes() == "process 1 lost (process 1: out of memory)"
    counts = iter(["3", "4"])
    monkeypatch.setattr(
        store, "key_value_dir_get", lambda d: [("mjnav/alive/1", next(counts))], raising=False
    )
    assert distributed.lost_processes() is None


def _fake_server(reply: bytes | None) -> tuple[socket.socket, int]:
    """A TCP server on 127.0.0.1 that accepts, sends ``reply`` (None: nothing) and holds on."""
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    held: list[socket.socket] = []

    def serve() -> None:
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            held.append(conn)
            if reply is not None:
                conn.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    return srv, srv.getsockname()[1]


def test_a_port_that_is_not_jaxs_coordinator_is_named_before_jax_aborts(tmp_path):
    """A coordinator address whose port accepts connections but is not JAX's service (a proxy,
    another program) made JAX's client abort with a stack trace (status 134 after 24 s). The
    follower now asks for the HTTP/2 reply a gRPC server gives, and refuses in one line; JAX's
    own service passes."""
    from jax._src.lib import _jax

    from mjnav.errors import MjnavError
    from mjnav.learn.distributed import Cluster, _wait_for_port

    http1, port1 = _fake_server(b"HTTP/1.1 400 Bad Request\r\n\r\n")
    silent, port2 = _fake_server(None)
    try:
        for port, said in (
            (port1, "it answered b'HTTP/1.1 '"),
            (port2, "said nothing"),
        ):
            t0 = time.time()
            with pytest.raises(MjnavError, match="is not JAX's coordinator") as e:
                _wait_for_port(Cluster(f"127.0.0.1:{port}", 2, 1), 3)
            assert said in str(e.value) and time.time() - t0 < 10
        service_port = free_port()
        service = _jax.get_distributed_runtime_service(f"127.0.0.1:{service_port}", 2)
        try:
            _wait_for_port(Cluster(f"127.0.0.1:{service_port}", 2, 1), 3)  # passes
        finally:
            service.shutdown()
        # The command: one line, status 2, nothing built.
        p = subprocess.run(
            [
                sys.executable, "-m", "mjnav", "train", "--out", str(tmp_path / "r"), "--no-eval",
                "--distributed", "--coordinator", f"127.0.0.1:{port1}", "--num-processes", "2",
                "--process-id", "1", "--init-timeout", "5",
            ],
            env=dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu"),
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-2000:]
        last = p.stderr.strip().splitlines()[-1]
        assert f"127.0.0.1:{port1} is not JAX's coordinator" in last, last
        assert not (tmp_path / "r" / "config.json").exists()
    finally:
        http1.close()
        silent.close()
