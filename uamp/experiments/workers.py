"""A crash-proof pool of worker processes that run generator tasks, one simulation per process.

libsumo runs one simulation per process (docs/design.md, "One simulation per process"), so parallel
rollouts need one worker *process* per simulation. This module owns those
processes: it hands tasks to free workers, and when a worker's process dies
(SUMO crashed and took it down) or stops answering (SUMO hung), it kills it,
starts a new one, and re-runs the task from the first undelivered unit. The
unit that was being produced is lost and counted; no partial or duplicated
unit ever reaches a result.

A task names a module-level generator function, ``"package.module:function"``,
which the worker imports and calls as ``fn(args, attempt, skip)``:

- ``attempt`` is 0 on the first try and grows by one on each restart of the
  task, so the generator can draw replacement data (e.g. a fresh SUMO seed);
- ``skip`` is how many units of the task were already delivered; the
  generator resumes after them.

Each yielded item is one complete unit (e.g. a finished episode) and is sent
to the parent at once; the worker takes exactly the units still owed and then
closes the generator. A generator may also yield :data:`ALIVE` to show it is
still working on a long unit (that resets the hang timer and delivers
nothing).

A Python exception raised by the generator is a bug, not a crash: it is
raised in the parent as :class:`WorkerError` with the worker's traceback, and
nothing is restarted.

Workers persist across :meth:`WorkerPool.run` calls, so a generator may keep
per-process state (an env, a loaded policy) in module globals.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading
import time
import traceback
import weakref
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any, Callable, Iterator, Sequence

log = logging.getLogger(__name__)

DEFAULT_WORKER_ENV: dict[str, str] = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
"""Set in every worker before the task's module is imported: one simulation per
process already uses the cores, and N workers x N BLAS threads oversubscribe them."""

_JOIN_TIMEOUT_S = 10.0  # [s] a SIGKILLed process is gone at once unless stuck in the kernel
_STOP_GRACE_S = 2.0  # [s] idle workers asked to stop have this long before they are killed


class _Alive:
    def __repr__(self) -> str:
        return "ALIVE"


ALIVE: Any = _Alive()
"""Yield this from a task's generator to say "still working" without delivering a unit."""


HANG_TIMEOUT_S = 300.0
"""a worker silent this long is considered hung and restarted [s]"""


class WorkerError(RuntimeError):
    """A task raised in its worker, or workers kept dying; ``worker_traceback`` is the worker's text."""

    def __init__(self, message: str, *, task_index: int | None = None, worker_traceback: str = "") -> None:
        super().__init__(message)
        self.task_index = task_index
        self.worker_traceback = worker_traceback


@dataclass(frozen=True)
class Task:
    """One piece of work: ``units`` items from the generator ``fn(args, attempt, skip)``."""

    fn: str
    """"package.module:function" of a module-level generator function, importable in the worker"""
    args: Any
    """picklable arguments, passed as they are"""
    units: int
    """how many items the task must deliver"""

    def __post_init__(self) -> None:
        module, _, name = self.fn.partition(":")
        if not module or not name:
            raise ValueError(f"Task.fn is {self.fn!r}; expected 'package.module:function'")
        if isinstance(self.units, bool) or not isinstance(self.units, int) or self.units < 1:
            raise ValueError(f"Task.units is {self.units!r}; expected an int >= 1")


@dataclass
class TaskResult:
    """What one task delivered, and what it cost."""

    items: list[Any]
    """exactly ``units`` items, in the order delivered"""
    attempts: int
    """1 + restarts of this task"""
    dropped: int
    """units lost to crashes and hangs of this task (the unit in progress when its worker died)"""


# ---------------------------------------------------------------- worker side


class _ParentGone(Exception):
    pass


def _dumps(message: Any) -> bytes:
    """Plain pickle, never ``Connection.send``'s ForkingPickler.

    Once torch is imported, ForkingPickler shares a tensor's storage by passing
    a file descriptor through a helper thread (multiprocessing's resource
    sharer) that the receiver connects to later. A worker killed before it
    connects (Ctrl-C, a hang) leaves that thread printing a traceback, and each
    tensor costs a socket handshake. By value, a message is complete once written.
    """
    return pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)


def _send(conn: Connection, message: tuple) -> None:
    # Pickled before the write, so an unpicklable item raises its own error
    # (reported as a task error); only a failed write lands here.
    data = _dumps(message)
    try:
        conn.send_bytes(data)
    except (OSError, EOFError) as exc:
        raise _ParentGone from exc


def _exit_when_readable(fd: int) -> None:
    wait([fd])
    os._exit(1)


def die_with_parent(parent_pid: int | None) -> None:
    """Make sure this process never outlives the one that started it (a pool's worker its pool, a grid's
    lane its grid), even if that is SIGKILLed. ``parent_pid``: the starter's pid if it started this
    process from its main thread (else None: the kernel's signal would fire when that thread ends)."""
    parent = mp.parent_process()
    if parent is not None:  # its sentinel reads EOF once the parent is gone
        threading.Thread(target=_exit_when_readable, args=(parent.sentinel,), daemon=True,
                         name="uamp-parent-watch").start()
    # The thread cannot run while a C call (a hung libsumo step) holds the GIL;
    # the kernel's parent-death signal can. It fires when the *thread* that
    # started us ends, so the pool asks for it only when started from the main thread.
    if parent_pid is not None and sys.platform.startswith("linux"):
        try:
            import ctypes  # Linux only: prctl

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
        if os.getppid() != parent_pid:  # the parent died before the signal was armed
            os._exit(1)


BOOTSTRAP_EXIT = 78
"""exit code of a spawned child that reached uamp's work while importing the main script
(:func:`refuse_while_bootstrapping`): a parent that sees it stops at once instead of restarting"""

MAIN_GUARD_HINT = ("a spawned process (a rollout worker or a grid lane) imports the main script again, so "
                   "the script's top level ran in it: put the script's work under "
                   "`if __name__ == \"__main__\":`")


class MainNotGuarded(WorkerError):
    """A spawned child ended while it imported the main script (:data:`BOOTSTRAP_EXIT`): every
    restart would too, so the run stops, and a grid stops rather than fail each cell so."""


def refuse_while_bootstrapping(what: str) -> None:
    """End this process with :data:`BOOTSTRAP_EXIT` if it is a spawned child still importing
    the parent's main script (multiprocessing re-imports it in every spawned child). A script
    that trains or runs a grid at its top level, with no ``__main__`` guard, would otherwise
    train again in every worker: each would fail on the run folder's lock and be restarted
    until the restarts ran out. ``what`` names the work, for the message on stderr."""
    if getattr(mp.current_process(), "_inheriting", False):
        print(f"uamp: stopped {what} in a process still being spawned from {sys.argv[0] or 'the main script'}; "
              f"{MAIN_GUARD_HINT}", file=sys.stderr, flush=True)
        os._exit(BOOTSTRAP_EXIT)


def start_ignoring_sigint(process: BaseProcess) -> None:
    """Start ``process`` with SIGINT ignored from its first instruction. A spawned child runs
    multiprocessing's bootstrap (imports, unpickling) before its own code can ignore Ctrl-C, and a
    Ctrl-C to the process group in that window printed a KeyboardInterrupt traceback from it. An
    ignored signal stays ignored across exec, and Python then installs no handler of its own (it
    turns SIGINT into KeyboardInterrupt only "if the parent process has not changed it"). So the
    starter ignores SIGINT for the moment of the start; a Ctrl-C to the starter in those few
    milliseconds is lost. Off the main thread (where signal handlers cannot be set), or where the
    handler was not set from Python (it could not be put back), the child starts as before."""
    refuse_while_bootstrapping(f"the start of process {process.name}")
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is None:
        process.start()
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        process.start()
    finally:
        signal.signal(signal.SIGINT, previous)


def _resolve(fn: str) -> Callable[[Any, int, int], Iterator[Any]]:
    module_name, _, name = fn.partition(":")
    module = importlib.import_module(module_name)
    if "torch" in sys.modules:  # the env var is too late if torch came in with the spawn
        sys.modules["torch"].set_num_threads(int(os.environ.get("OMP_NUM_THREADS") or 1))
    return getattr(module, name)


def _run_task(conn: Connection, fn: str, args: Any, attempt: int, skip: int, owed: int) -> None:
    units = _resolve(fn)(args, attempt, skip)
    delivered = 0
    try:
        while delivered < owed:
            try:
                item = next(units)
            except StopIteration:
                raise RuntimeError(f"{fn} stopped after {skip + delivered} of {skip + owed} units "
                                   f"(attempt {attempt}, skip {skip})") from None
            if item is ALIVE:
                _send(conn, ("alive",))
                continue
            _send(conn, ("item", item))
            delivered += 1
    finally:
        close = getattr(units, "close", None)
        if close is not None:
            close()  # runs the generator's finally blocks
    _send(conn, ("done",))


def _worker_main(conn: Connection, env: dict[str, str], parent_pid: int | None) -> None:
    """One worker process: run tasks from ``conn`` until told to stop (``None``) or the parent goes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
    os.environ.update(env)
    die_with_parent(parent_pid)
    while True:
        try:
            request = conn.recv_bytes()
        except (OSError, EOFError):
            return
        try:  # unpickled here, so that args this process cannot load are a task error, not a death
            task = pickle.loads(request)
            if task is None:
                return
            _run_task(conn, *task)
        except _ParentGone:
            return
        except BaseException as exc:  # noqa: BLE001 - every task error goes to the parent
            try:
                _send(conn, ("error", f"{type(exc).__name__}: {exc}", "".join(traceback.format_exception(exc))))
            except _ParentGone:
                return


# ---------------------------------------------------------------- parent side


@dataclass(eq=False)  # compared by identity: two idle slots are not "equal"
class _Slot:
    """One worker process and the task it is running (an index into the current run's tasks)."""

    process: BaseProcess | None = None
    conn: Connection | None = None
    task: int | None = None
    last_heard_s: float = 0.0
    """time.monotonic() of its last message, or of when it was given its task"""


@dataclass
class _Run:
    """The state of one :meth:`WorkerPool.run`."""

    tasks: list[Task]
    on_item: Callable[[int, Any], None] | None
    items: list[list[Any]] = field(init=False)
    attempts: list[int] = field(init=False)
    dropped: list[int] = field(init=False)
    pending: deque[int] = field(init=False)
    unfinished: int = field(init=False)
    deaths: int = 0

    def __post_init__(self) -> None:
        n = len(self.tasks)
        self.items = [[] for _ in range(n)]
        self.attempts = [0] * n
        self.dropped = [0] * n
        self.pending = deque(range(n))
        self.unfinished = n


def _discard(slot: _Slot) -> None:
    """Forget a slot's process, which must have been joined (or never exited: then it is left to the OS)."""
    if slot.conn is not None:
        slot.conn.close()
    if slot.process is not None and slot.process.exitcode is not None:
        slot.process.close()
    slot.process, slot.conn, slot.task = None, None, None


def _kill(slot: _Slot) -> int | None:
    """SIGKILL and join a slot's process; its exit code (None if it would not go)."""
    assert slot.process is not None
    if slot.process.is_alive():
        slot.process.kill()
    slot.process.join(_JOIN_TIMEOUT_S)
    return slot.process.exitcode


def _stop_workers(slots: list[_Slot]) -> None:
    """Ask idle workers to exit (so their atexit hooks run), kill busy or deaf ones, join all."""
    for slot in slots:
        if slot.process is None:
            continue
        if slot.task is None:
            try:
                slot.conn.send_bytes(_dumps(None))
            except OSError:
                pass
        else:
            slot.process.kill()
    deadline = time.monotonic() + _STOP_GRACE_S
    for slot in slots:
        if slot.process is None:
            continue
        slot.process.join(max(0.0, deadline - time.monotonic()))
        if slot.process.exitcode is None:
            _kill(slot)
        _discard(slot)


def _death_reason(exitcode: int | None) -> str:
    """Why a worker ended, for a restart's message; :class:`WorkerError` at once if it ended
    while importing the main script (:func:`refuse_while_bootstrapping`): every restart would too."""
    if exitcode == BOOTSTRAP_EXIT:
        raise MainNotGuarded(f"a worker ended while it imported the main script ({_exit_reason(exitcode)}): "
                             f"{MAIN_GUARD_HINT}")
    return _exit_reason(exitcode)


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "did not exit after SIGKILL"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


class WorkerPool:
    """``n_workers`` spawned processes that run :class:`Task` generators and survive their crashes.

    Not thread-safe: call ``run`` and ``close`` from one thread at a time.
    """

    def __init__(self, n_workers: int, *, hang_timeout_s: float = HANG_TIMEOUT_S, max_restarts: int = 20,
                 worker_env: dict[str, str] | None = None) -> None:
        if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
            raise ValueError(f"n_workers is {n_workers!r}; expected an int >= 1")
        if not hang_timeout_s > 0:
            raise ValueError(f"hang_timeout_s is {hang_timeout_s!r}; expected a number of seconds > 0")
        if isinstance(max_restarts, bool) or not isinstance(max_restarts, int) or max_restarts < 0:
            raise ValueError(f"max_restarts is {max_restarts!r}; expected an int >= 0")
        self.n_workers = n_workers
        self.hang_timeout_s = float(hang_timeout_s)
        """[s] a busy worker silent this long (no unit, no ALIVE) is hung: it is killed and restarted.
        It must exceed the worker's start-up, the task module's import and the longest unit."""
        self.max_restarts = max_restarts
        """restarts allowed in one ``run``; the death after them raises WorkerError"""
        self.worker_env = {**DEFAULT_WORKER_ENV, **(worker_env or {})}
        self.restarts = 0
        """total worker restarts so far"""
        self.dropped_units = 0
        """total units lost so far to workers that died mid-task"""
        self._ctx = mp.get_context("spawn")  # fork would copy the parent's libsumo state and threads
        self._slots = [_Slot() for _ in range(n_workers)]
        # The finalizer holds the slots, not the pool: it runs on close(), when
        # the pool is collected, or at interpreter exit, whichever comes first.
        self._finalizer = weakref.finalize(self, _stop_workers, self._slots)
        for slot in self._slots:
            self._start(slot)

    # -- public

    @property
    def pids(self) -> list[int]:
        """The pids of the current worker processes, in slot order."""
        return [s.process.pid for s in self._slots if s.process is not None]

    @property
    def closed(self) -> bool:
        """Whether ``close`` has run (explicitly, by the context manager, or at exit)."""
        return not self._finalizer.alive

    def run(self, tasks: Sequence[Task], *, on_item: Callable[[int, Any], None] | None = None) -> list[TaskResult]:
        """Run ``tasks`` on the free workers; their results, in task order.

        ``on_item(task_index, item)`` is called in this process for each unit as
        it arrives (progress, logging); every unit it sees is in the results.
        A task's exception raises :class:`WorkerError` (the pool stays usable);
        so does a worker dying more than ``max_restarts`` times in this run.
        """
        if self.closed:
            raise RuntimeError("WorkerPool is closed")
        tasks = list(tasks)
        for i, task in enumerate(tasks):
            if not isinstance(task, Task):
                raise TypeError(f"tasks[{i}] is a {type(task).__name__}, not a Task")
        run = _Run(tasks, on_item)
        try:
            self._serve(run)
        except BaseException:
            # WorkerError, Ctrl-C, a failing on_item: workers still busy would
            # send the abandoned tasks' units into the next run, so they go.
            for slot in self._slots:
                if slot.task is not None:
                    _kill(slot)
                    _discard(slot)
            raise
        return [TaskResult(run.items[i], run.attempts[i], run.dropped[i]) for i in range(len(tasks))]

    def close(self) -> None:
        """Stop and join every worker; idempotent."""
        self._finalizer()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- processes

    def _start(self, slot: _Slot) -> None:
        parent_conn, child_conn = self._ctx.Pipe(duplex=True)
        on_main_thread = threading.current_thread() is threading.main_thread()
        process = self._ctx.Process(
            target=_worker_main, args=(child_conn, self.worker_env, os.getpid() if on_main_thread else None),
            name=f"uamp-worker-{self._slots.index(slot)}",
            daemon=True,  # so multiprocessing's own exit handler terminates it too, never waits for it
        )
        start_ignoring_sigint(process)
        child_conn.close()  # else this end stays open and the worker's death never reads as EOF
        slot.process, slot.conn, slot.task = process, parent_conn, None

    # -- the loop

    def _serve(self, run: _Run) -> None:
        while run.unfinished:
            self._hand_out(run)
            busy = [s for s in self._slots if s.task is not None]
            assert busy, "unfinished tasks but no worker busy"
            timeout_s = max(0.0, min(s.last_heard_s for s in busy) + self.hang_timeout_s - time.monotonic())
            ready = set(wait([s.conn for s in busy] + [s.process.sentinel for s in busy], timeout_s))
            for slot in busy:
                if slot.conn in ready or slot.process.sentinel in ready:
                    if self._receive(slot, run) and slot.process.is_alive():
                        continue
                    self._recover(slot, run, _death_reason(_kill(slot)))
                elif time.monotonic() - slot.last_heard_s >= self.hang_timeout_s:
                    self._recover(slot, run, f"sent nothing for {self.hang_timeout_s:g} s (hang_timeout_s)")

    def _hand_out(self, run: _Run) -> None:
        for slot in self._slots:
            if not run.pending:
                return
            if slot.task is not None:
                continue
            if slot.process is None:  # killed when an earlier run was aborted
                self._start(slot)
            elif not slot.process.is_alive():  # died while idle
                reason = _death_reason(_kill(slot))
                _discard(slot)
                self._count_death(run, f"idle worker {reason}")
                self._start(slot)
            i = run.pending.popleft()
            task = run.tasks[i]
            skip = len(run.items[i])
            run.attempts[i] += 1
            slot.task, slot.last_heard_s = i, time.monotonic()
            try:
                slot.conn.send_bytes(_dumps((task.fn, task.args, run.attempts[i] - 1, skip, task.units - skip)))
            except OSError:
                pass  # it died since the check: its sentinel is ready, and the loop recovers it

    def _receive(self, slot: _Slot, run: _Run) -> bool:
        """Handle the messages waiting from ``slot``; False once its connection is at EOF."""
        while slot.task is not None and slot.conn.poll():
            try:
                message = pickle.loads(slot.conn.recv_bytes())
            except (EOFError, OSError):
                return False
            slot.last_heard_s = time.monotonic()
            kind = message[0]
            i = slot.task
            if kind == "item":
                run.items[i].append(message[1])
                if run.on_item is not None:
                    run.on_item(i, message[1])
            elif kind == "done":
                slot.task = None
                run.unfinished -= 1
            elif kind == "error":
                slot.task = None  # the worker survived its task's exception and is idle again
                summary, text = message[1], message[2]
                raise WorkerError(f"task {i} ({run.tasks[i].fn}, attempt {run.attempts[i] - 1}) raised "
                                  f"{summary}\n--- worker traceback ---\n{text}",
                                  task_index=i, worker_traceback=text)
        return True

    def _recover(self, slot: _Slot, run: _Run, reason: str) -> None:
        """Replace the dead or hung worker of ``slot``; re-queue its task after the units it delivered."""
        pid = slot.process.pid
        if slot.process.is_alive():
            _kill(slot)
        self._receive(slot, run)  # units it finished before it died still count
        i = slot.task
        _discard(slot)
        if i is not None:
            task = run.tasks[i]
            if len(run.items[i]) == task.units:  # died between its last unit and "done"
                run.unfinished -= 1
            else:
                run.dropped[i] += 1
                self.dropped_units += 1
                run.pending.appendleft(i)
            reason = (f"worker {pid} running task {i} ({task.fn}, attempt {run.attempts[i] - 1}, "
                      f"{len(run.items[i])} of {task.units} units delivered) {reason}")
        else:
            reason = f"worker {pid} {reason}"
        self._count_death(run, reason)
        self._start(slot)

    def _count_death(self, run: _Run, reason: str) -> None:
        run.deaths += 1
        if run.deaths > self.max_restarts:
            raise WorkerError(f"worker kept dying: {run.deaths} deaths in this run, more than "
                              f"max_restarts={self.max_restarts}; the last: {reason}")
        self.restarts += 1
        log.warning("restarting a worker (%d/%d in this run): %s", run.deaths, self.max_restarts, reason)
