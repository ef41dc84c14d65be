"""Preemption-safe jobs: a stop signal ends training at a clean point, with a checkpoint on disk.

Schedulers announce the end of a job with a signal some time before they kill it: submitit's
checkpoint signal (SIGUSR2 unless ``SUBMITIT_PREEMPT_SIGNAL`` names another) ``signal_delay_s``
before the time limit, Slurm's SIGTERM on preemption or ``scancel``, SIGUSR1 from ``sbatch
--signal``. Inside :func:`stop_on_signals` (``python -m trackrl.run`` and ``python -m
predictor.train`` run in it) these signals only set a flag. The training loops poll it at
their clean points with :func:`check` — PPO after each learning iteration but the last
(:class:`runners.runner.CurveLogger`), stage 2 after each epoch — which raises
:class:`StopRequested`; the loop writes its checkpoint and lets it through. Leaving the block with it:

* if the signal had a Python handler before (submitit's: it pickles the same job again, requeues it
  and exits), that handler runs now, with the checkpoint already written;
* then the process exits with status 128 + the signal's number (the shell's "ended by signal N"),
  without a traceback.

Ctrl-C (SIGINT) is a stop signal too, the person's own: the first one stops at the next clean point
with a checkpoint (exit status 130), a second one stops at once — a ``KeyboardInterrupt`` that every
write on its way cleans up after (:mod:`trackrl_core.atomic`), ending in one line, not a traceback
(:func:`interruptible`; the stages without a training loop run in it alone).

The relaunched job (same folder, same config) resumes from that checkpoint without ``resume=true``:
``resume: auto`` (conf/run.yaml, :mod:`runners.resume`) for PPO, the key's ``checkpoint.pt`` for
stage 2. A signal that comes after the last iteration changes nothing: the run finishes as usual.
Under torchrun every rank stops after the same iteration (:func:`check` agrees across ranks).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from typing import Iterator

# submitit's checkpoint signal is configurable (submitit.core.job_environment reads the same variable)
STOP_SIGNALS = tuple(dict.fromkeys(
    getattr(signal, name) for name in ("SIGTERM", "SIGUSR1", "SIGUSR2",
                                       "SIG" + os.environ.get("SUBMITIT_PREEMPT_SIGNAL", "USR2"))
    if hasattr(signal, name)))

_received: list[int] = []   # signals caught inside stop_on_signals, first first


class StopRequested(Exception):
    """Raised by :func:`check` at a clean point after a stop signal; the loop checkpoints first.

    Not a TrackrlError: nothing is wrong with the user's input, and the entry point's
    ``user_errors()`` must let it through to :func:`stop_on_signals`."""

    def __init__(self, signum: int, where: str, iteration: int) -> None:
        super().__init__(f"{signal.Signals(signum).name} received: stopped after {where} {iteration}")
        self.signum, self.where, self.iteration = signum, where, iteration


INTERRUPT = signal.SIGINT
_AT_ONCE = ("[trackrl] stopped at once (a second Ctrl-C): no checkpoint of the current iteration/epoch; "
            "temporary files removed, the folder keeps its last checkpoint\n")


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Ctrl-C (``KeyboardInterrupt``) inside the block: one line and exit status 130, no traceback."""
    try:
        yield
    except KeyboardInterrupt:
        os.write(2, (_AT_ONCE if _received else "[trackrl] interrupted (Ctrl-C): stopped, nothing half-written "
                     "left (temporary files removed)\n").encode())
        raise SystemExit(128 + INTERRUPT) from None


@contextlib.contextmanager
def exit_quietly() -> Iterator[None]:
    """Around a command's whole run: once it is exiting (stopped, its checkpoint written, or refused),
    a further Ctrl-C has nothing left to stop and is ignored — else it lands in the interpreter's
    teardown (warp's, torch's, TensorBoard's threads) and the process dies of SIGINT instead of
    ending with its own status."""
    try:
        yield
    except SystemExit:
        if threading.current_thread() is threading.main_thread():
            signal.signal(INTERRUPT, signal.SIG_IGN)
        raise


def received() -> int | None:
    """The first stop signal caught so far in this process (None: none)."""
    return _received[0] if _received else None


def check(where: str, iteration: int, world_size: int = 1, device: str = "cpu") -> None:
    """Raise :class:`StopRequested` if a stop signal came (on any torchrun rank when ``world_size > 1``:
    the next update is collective, so every rank must stop after the same iteration)."""
    signum = received() or 0
    if world_size > 1:
        import torch
        import torch.distributed as dist

        flag = torch.tensor([signum], dtype=torch.int64, device=device)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        signum = int(flag.item())
    if signum:
        raise StopRequested(signum, where, iteration)


@contextlib.contextmanager
def stop_on_signals(signals: tuple[int, ...] = STOP_SIGNALS) -> Iterator[None]:
    """Catch ``signals`` as stop requests for the duration of the block (see the module docstring)."""
    if threading.current_thread() is not threading.main_thread():  # Python sets handlers only there
        yield
        return
    signals = tuple(dict.fromkeys((*signals, INTERRUPT)))
    previous = {s: signal.getsignal(s) for s in signals}

    def note(signum, frame) -> None:
        if signum == INTERRUPT and _received:   # a second Ctrl-C: at once (interruptible() says so)
            _received.append(signum)
            raise KeyboardInterrupt
        if not _received:  # os.write: print() here could re-enter a stderr write the signal interrupted
            again = "; Ctrl-C again stops at once, without it" if signum == INTERRUPT else ""
            os.write(2, f"[trackrl] {signal.Signals(signum).name} received: stopping at the next clean "
                        f"point (end of this iteration/epoch) with a checkpoint{again}\n".encode())
        _received.append(signum)

    for s in signals:
        signal.signal(s, note)
    try:
        with interruptible():
            yield
    except StopRequested as stop:
        print(f"[trackrl] {stop}; checkpoint written, exiting", file=sys.stderr, flush=True)
        for s, handler in previous.items():
            signal.signal(s, handler)
        handler = previous[stop.signum]
        if callable(handler) and handler is not signal.default_int_handler:
            # e.g. submitit's checkpoint_and_try_requeue: requeues, then exits (Python's own SIGINT
            # handler would only raise the KeyboardInterrupt this stop replaced)
            handler(stop.signum, None)
        raise SystemExit(128 + stop.signum) from None
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _received.clear()
