"""``mjnav train --distributed``: the options and the per-process session around a training run.

:func:`session` joins ``jax.distributed`` (when asked), locks the run folder (process 0 only),
gives every other process a scratch ``out`` and turns failures into one line per process: a user
error is printed and ends the process at once (JAX's shutdown would wait for the others), a lost
process is named (see :mod:`mjnav.learn.distributed`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import shutil
import signal
import sys
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mjnav.cli.args import positive_int
from mjnav.errors import ConfigError, MjnavError


def add_options(s: argparse.ArgumentParser) -> None:
    """The ``--distributed`` options of ``mjnav train``."""
    g = s.add_argument_group(
        "several processes (jax.distributed; see docs/training.md, 'Several devices')"
    )
    g.add_argument(
        "--distributed",
        action="store_true",
        help="train data-parallel over the devices of several processes or hosts; the cluster "
        "comes from the options below, $JAX_COORDINATOR_ADDRESS / $JAX_NUM_PROCESSES / "
        "$JAX_PROCESS_ID, or a SLURM job step",
    )
    g.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="process 0's address")
    g.add_argument("--num-processes", type=positive_int, default=None, help="processes in all")
    g.add_argument("--process-id", type=int, default=None, help="this process's index (0: writes)")
    g.add_argument(
        "--init-timeout",
        type=positive_int,
        default=120,
        metavar="S",
        help="seconds to wait for the coordinator and every process to join",
    )
    g.add_argument(
        "--heartbeat-timeout",
        type=positive_int,
        default=60,
        metavar="S",
        help="seconds of silence after which a process is declared lost and the others stop",
    )


@dataclasses.dataclass
class Session:
    """One process's part in a (possibly one-process) training run."""

    distributed: bool
    primary: bool = True
    lock: Any = None
    scratch: Path | None = None
    out: str | None = None  # the run folder (a follower's ``cfg.out`` is its scratch copy)

    def public(self, text: str) -> str:
        """``text`` with this process's scratch folder named as the run folder it copies: what a
        follower says (a resume command, a checkpoint) is about the run, not about its /tmp."""
        if self.scratch is None or self.out is None:
            return text
        return text.replace(str(self.scratch), self.out)

    def lock_out(self, out: Path) -> None:
        """Take ``out``'s run lock on process 0; every process learns whether that worked."""
        from mjnav.learn import distributed

        error = None
        if self.primary:
            try:
                self.lock = distributed.RunLock(out).acquire()
            except MjnavError as e:
                error = str(e)
        distributed.agree("lock", error)

    def for_process(self, cfg: Any, resume: bool) -> Any:
        """``cfg`` for this process: process 0 keeps the run folder, the others a scratch copy."""
        from mjnav.learn import distributed

        if self.distributed:
            distributed.check_divides(cfg)
        if self.primary:
            distributed.agree("copied", None)
            return cfg
        self.out = str(cfg.out)
        self.scratch = distributed.follower_dir(cfg.out, resume)
        distributed.agree("copied", None)  # process 0 changes nothing before every copy is made
        return dataclasses.replace(cfg, out=str(self.scratch))

    def trained(self) -> None:
        """Leave the cluster once training is done on every process (process 0 then evaluates
        alone)."""
        if self.distributed:
            from mjnav.learn import distributed

            distributed.leave()


@contextlib.contextmanager
def session(args: argparse.Namespace) -> Iterator[Session]:
    """The :class:`Session` of ``mjnav train``'s options; on exit the lock is released and the
    scratch folder removed.

    Raises:
      ConfigError: a bad cluster description, or ``--state`` with ``--distributed``.
    """
    from mjnav.learn import distributed

    if not args.distributed:
        s = Session(False)
        try:
            yield s
        finally:
            _cleanup(s)
        return
    if args.state:
        raise ConfigError(
            "state", "--state (single-machine increments) cannot be combined with --distributed"
        )
    cluster = distributed.resolve_cluster(args.coordinator, args.num_processes, args.process_id)
    distributed.initialize(
        cluster, init_timeout_s=args.init_timeout, heartbeat_timeout_s=args.heartbeat_timeout
    )
    s = Session(True, primary=distributed.process_index() == 0)
    if not s.primary:
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (one log: process 0's)
        # Until training takes SIGTERM over (a checkpoint, then the stop): end through the
        # cleanup below, so no scratch folder is left in /tmp.
        signal.signal(signal.SIGTERM, _terminated)
    try:
        yield s
    except _Terminated as e:
        _cleanup(s)
        said = "SIGTERM outside training (nothing of this process kept)"
        distributed.exit_after_error(f"mjnav {args.command}: {said}", int(e.code or 143))
    except MjnavError as e:
        _cleanup(s)
        distributed.exit_after_error(f"mjnav {args.command}: error: {e}")
    except Exception as e:
        _cleanup(s)
        if (lost := distributed.lost_processes()) is not None:  # JAX's store decides, not the text
            distributed.lost_process_exit(lost)
        traceback.print_exc()
        distributed.exit_after_error(f"mjnav {args.command}: error: {type(e).__name__}: {e}", 1)
    finally:
        _cleanup(s)


class _Terminated(SystemExit):
    """SIGTERM to a follower outside training (its start-up): it ends at once, as the signal
    would, through the cleanup."""


def _terminated(signum: int, frame: Any) -> None:
    raise _Terminated(128 + signum)


def _cleanup(s: Session) -> None:
    """Release the run lock and remove the scratch folder (before any early exit, too)."""
    if s.lock is not None:
        s.lock.release()
        s.lock = None
    if s.scratch is not None:
        shutil.rmtree(s.scratch, ignore_errors=True)
        s.scratch = None


__all__ = ["Session", "add_options", "session"]
