"""WorkerPool: exact items in task order, crashes and hangs restarted without losing or duplicating a
unit, task errors surfaced with the worker's traceback, and no worker outliving its pool or its parent.

The task generators are module-level functions of this very module: a spawned
worker imports it by its file's stem (``test_workers``) from ``sys.path``,
which the ``importable`` fixture makes sure holds this folder, whatever
pytest's import mode (``prepend`` already puts it there; ``importlib`` does
not). Workers take ``sys.path`` from the parent when they start.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any, Iterator

import psutil
import pytest

from uamp.experiments.workers import ALIVE, Task, WorkerError, WorkerPool

HERE = Path(__file__).resolve().parent
MODULE = Path(__file__).stem


# ---------------------------------------------------------------- generators run in the workers


def tagged_units(args: dict[str, Any], attempt: int, skip: int) -> Iterator[tuple[int, int, int, int]]:
    """(task, attempt, unit index, pid) for index = skip, skip + 1, ...; each unit takes ``delay_s``.

    ``hang_at`` / ``die_at``: on attempt 0, hang forever or SIGKILL itself while
    producing that unit; ``die_always``: SIGKILL itself on every attempt;
    ``raise_at``: raise ValueError while producing that unit.
    """
    for index in itertools.count(skip):
        time.sleep(args.get("delay_s", 0.0))
        if index == args.get("raise_at"):
            raise ValueError(f"bad unit {index} of task {args['task']}")
        if attempt == 0 and index == args.get("hang_at"):
            while True:
                time.sleep(3600)
        if args.get("die_always") or (attempt == 0 and index == args.get("die_at")):
            os.kill(os.getpid(), signal.SIGKILL)
        yield (args["task"], attempt, index, os.getpid())


def slow_unit_with_heartbeats(args: dict[str, Any], attempt: int, skip: int) -> Iterator[Any]:
    """One unit that takes ``beats`` x ``beat_s`` seconds, saying ALIVE along the way."""
    for _ in range(args["beats"]):
        time.sleep(args["beat_s"])
        yield ALIVE
    yield ("slow", attempt)


def two_units_only(args: Any, attempt: int, skip: int) -> Iterator[int]:
    yield from range(skip, 2)


def environment(args: list[str], attempt: int, skip: int) -> Iterator[dict[str, str | None]]:
    yield {name: os.environ.get(name) for name in args}


def fn(name: str) -> str:
    return f"{MODULE}:{name}"


def tagged(task: int, units: int, **args: Any) -> Task:
    return Task(fn("tagged_units"), {"task": task, **args}, units)


def tags(items: list[tuple]) -> list[tuple[int, int, int]]:
    """(task, attempt, index) of each item, without the pid."""
    return [item[:3] for item in items]


@pytest.fixture(autouse=True)
def importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(HERE))


def alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


# ---------------------------------------------------------------- tests


def doubled_tensor(args: dict[str, Any], attempt: int, skip: int) -> Iterator[Any]:
    """Yields ``2 * args["x"]`` (a torch tensor) once."""
    yield 2 * args["x"]


def test_tensors_travel_by_value_without_multiprocessings_resource_sharer():
    # Connection.send would share a tensor's storage through a file descriptor served by a
    # helper thread of the sender (multiprocessing.resource_sharer); a worker killed before it
    # collects one leaves that thread printing a traceback (a Ctrl-C in the middle of a task).
    import torch
    from multiprocessing import resource_sharer

    x = torch.arange(6, dtype=torch.float32)
    with WorkerPool(1) as pool:
        [result] = pool.run([Task("test_workers:doubled_tensor", {"x": x}, 1)])
    assert torch.equal(result.items[0], 2 * x)
    assert resource_sharer._resource_sharer._listener is None  # no descriptor was ever served


def test_two_workers_return_every_item_in_task_order_and_reproduce():
    # Task 0 is the slowest, so units arrive in another order than the tasks'.
    tasks = [tagged(0, 3, delay_s=0.1), tagged(1, 1), tagged(2, 2, delay_s=0.02), tagged(3, 4)]
    expected = [[(t, 0, k) for k in range(task.units)] for t, task in enumerate(tasks)]
    with WorkerPool(2) as pool:
        pids = pool.pids
        first = pool.run(tasks)
        second = pool.run(tasks)
        assert pool.pids == pids  # workers persist across runs
        assert pool.restarts == 0 and pool.dropped_units == 0
    for results in (first, second):
        assert [tags(r.items) for r in results] == expected
        assert [(r.attempts, r.dropped) for r in results] == [(1, 0)] * 4
    # Tasks 0 and 1 start together, one on each worker.
    assert {item[3] for r in first for item in r.items} == set(pids)
    with WorkerPool(2) as fresh:
        assert [tags(r.items) for r in fresh.run(tasks)] == expected


def test_sigkilled_worker_is_replaced_and_only_its_unit_in_progress_is_lost():
    tasks = [tagged(0, 3, delay_s=0.2)] + [tagged(t, 3, delay_s=0.05) for t in (1, 2, 3)]
    seen: list[tuple[int, tuple]] = []
    killed: list[int] = []

    def kill_task_0_after_its_first_unit(task: int, item: tuple) -> None:
        seen.append((task, item))
        if item[:3] == (0, 0, 0):
            os.kill(item[3], signal.SIGKILL)  # while it sleeps on unit 1
            killed.append(item[3])

    with WorkerPool(2) as pool:
        results = pool.run(tasks, on_item=kill_task_0_after_its_first_unit)
        assert pool.restarts == 1 and pool.dropped_units == 1
        assert len(pool.pids) == 2 and killed[0] not in pool.pids and all(alive(p) for p in pool.pids)
    assert not alive(killed[0])
    # Unit 1 of attempt 0 was in progress: absent; attempt 1 resumed at unit 1.
    assert tags(results[0].items) == [(0, 0, 0), (0, 1, 1), (0, 1, 2)]
    assert (results[0].attempts, results[0].dropped) == (2, 1)
    assert results[0].items[1][3] != killed[0]
    for t in (1, 2, 3):
        assert tags(results[t].items) == [(t, 0, 0), (t, 0, 1), (t, 0, 2)]
        assert (results[t].attempts, results[t].dropped) == (1, 0)
    # Every unit the hook saw is in the results once, and nothing else.
    assert sorted(seen) == sorted((t, item) for t, r in enumerate(results) for item in r.items)
    assert len(seen) == 12 == len({(t, item[2]) for t, item in seen})


def test_hung_worker_is_killed_after_hang_timeout_and_its_task_completes():
    tasks = [
        tagged(0, 3, hang_at=1),
        tagged(1, 10, delay_s=0.25),  # 2.5 s in all, but a unit every 0.25 s: not hung
        Task(fn("slow_unit_with_heartbeats"), {"beats": 6, "beat_s": 0.4}, 1),  # 2.4 s for one unit
    ]
    with WorkerPool(3, hang_timeout_s=2.0) as pool:
        pool.run([tagged(9, 1)] * 3)  # start-up and the first import count as task time: get them done
        start = time.monotonic()
        results = pool.run(tasks)
        elapsed_s = time.monotonic() - start
        assert pool.restarts == 1 and pool.dropped_units == 1
    hung_pid = results[0].items[0][3]
    assert not alive(hung_pid)
    assert tags(results[0].items) == [(0, 0, 0), (0, 1, 1), (0, 1, 2)]
    assert (results[0].attempts, results[0].dropped) == (2, 1)
    assert tags(results[1].items) == [(1, 0, k) for k in range(10)] and results[1].attempts == 1
    assert results[2].items == [("slow", 0)] and results[2].attempts == 1
    assert 2.0 <= elapsed_s < 15.0


def test_task_exception_surfaces_with_the_worker_traceback_and_the_pool_stays_usable():
    tasks = [tagged(0, 3, delay_s=0.05, raise_at=1), tagged(1, 100, delay_s=0.1)]
    with WorkerPool(2) as pool:
        pids = pool.pids
        with pytest.raises(WorkerError, match=r"task 0 \(test_workers:tagged_units, attempt 0\) raised "
                                              r"ValueError: bad unit 1 of task 0") as caught:
            pool.run(tasks)
        err = caught.value
        assert err.task_index == 0
        assert "Traceback (most recent call last)" in err.worker_traceback
        assert "in tagged_units" in err.worker_traceback and "test_workers.py" in err.worker_traceback
        assert err.worker_traceback.rstrip().endswith("ValueError: bad unit 1 of task 0")
        assert pool.restarts == 0 and pool.dropped_units == 0  # an exception is a bug, not a crash
        assert pool.pids[0] == pids[0]  # the raising worker lives on...
        assert not alive(pids[1])  # ...the one busy with task 1 was stopped, so its units cannot leak
        again = pool.run([tagged(5, 2), tagged(6, 1)])
        assert [tags(r.items) for r in again] == [[(5, 0, 0), (5, 0, 1)], [(6, 0, 0)]]
        assert pool.restarts == 0


@pytest.mark.parametrize("task, message", [
    (Task(fn("two_units_only"), None, 3), r"RuntimeError: test_workers:two_units_only stopped after 2 of 3 units"),
    (Task("no_such_module_xyz:gen", None, 1), r"ModuleNotFoundError: No module named 'no_such_module_xyz'"),
    (Task(fn("no_such_function"), None, 1), r"AttributeError: .*no_such_function"),
])
def test_broken_tasks_raise_worker_error_naming_the_cause(task, message):
    with WorkerPool(1) as pool:
        with pytest.raises(WorkerError, match=message):
            pool.run([task])
        assert pool.restarts == 0


def test_worker_that_keeps_dying_raises_after_max_restarts():
    with WorkerPool(1, max_restarts=2) as pool:
        with pytest.raises(WorkerError, match=r"worker kept dying: 3 deaths in this run, more than "
                                              r"max_restarts=2; the last: worker \d+ running task 0 "
                                              r"\(test_workers:tagged_units, attempt 2, 0 of 2 units "
                                              r"delivered\) killed by SIGKILL"):
            pool.run([tagged(0, 2, die_always=True)])
        assert pool.restarts == 2 and pool.dropped_units == 3
        assert [tags(r.items) for r in pool.run([tagged(1, 2)])] == [[(1, 0, 0), (1, 0, 1)]]


def test_close_stops_every_worker_and_is_idempotent():
    pool = WorkerPool(3)
    pids = pool.pids
    assert len(set(pids)) == 3 and all(alive(p) for p in pids)
    pool.run([tagged(0, 1)])
    pool.close()
    pool.close()
    assert pool.closed and pool.pids == []
    children = {p.pid for p in psutil.Process().children(recursive=True)}
    assert not children & set(pids) and not any(alive(p) for p in pids)
    with pytest.raises(RuntimeError, match="WorkerPool is closed"):
        pool.run([tagged(0, 1)])
    with WorkerPool(1) as scoped:
        pid = scoped.pids[0]
    assert not alive(pid)


def test_workers_get_one_thread_env_and_extra_vars():
    with WorkerPool(1, worker_env={"UAMP_WORKER_FLAG": "on", "MKL_NUM_THREADS": "2"}) as pool:
        [result] = pool.run([Task(fn("environment"), ["OMP_NUM_THREADS", "MKL_NUM_THREADS", "UAMP_WORKER_FLAG"], 1)])
    assert result.items == [{"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "2", "UAMP_WORKER_FLAG": "on"}]


@pytest.mark.parametrize("bad, message", [
    (lambda: Task("no_colon", None, 1), r"Task.fn is 'no_colon'; expected 'package.module:function'"),
    (lambda: Task("m:f", None, 0), r"Task.units is 0; expected an int >= 1"),
    (lambda: WorkerPool(0), r"n_workers is 0; expected an int >= 1"),
    (lambda: WorkerPool(1, hang_timeout_s=0), r"hang_timeout_s is 0; expected a number of seconds > 0"),
    (lambda: WorkerPool(1, max_restarts=-1), r"max_restarts is -1; expected an int >= 0"),
])
def test_bad_arguments_name_the_field(bad, message):
    with pytest.raises(ValueError, match=message):
        bad()


PARENT = textwrap.dedent("""
    import sys, threading
    from uamp.experiments.workers import Task, WorkerPool

    def main():
        pool = WorkerPool(2)
        # Each worker hangs after its first unit, so it never finds its parent gone by writing to it.
        tasks = [Task("test_workers:tagged_units", {"task": t, "hang_at": 1}, 2) for t in (0, 1)]
        delivered = set()
        def report(task, item):
            delivered.add(task)
            if len(delivered) == 2:
                print(" ".join(map(str, pool.pids)), flush=True)
        pool.run(tasks, on_item=report)

    if sys.argv[1] == "thread":  # the pool lives in a thread other than the main one
        t = threading.Thread(target=main)
        t.start()
        t.join()
    else:
        main()
""")


@pytest.mark.parametrize("signum, where", [(signal.SIGINT, "main"), (signal.SIGKILL, "main"),
                                           (signal.SIGKILL, "thread")])
def test_no_worker_outlives_an_interrupted_or_killed_parent(signum, where, sigint_default):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    parent = subprocess.Popen([sys.executable, "-c", PARENT, where], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env, preexec_fn=sigint_default)
    try:
        line = parent.stdout.readline()
        assert line, f"the parent ended before its workers ran: {parent.stderr.read()}"
        pids = [int(p) for p in line.split()]
        assert len(pids) == 2 and all(alive(p) for p in pids)
        parent.send_signal(signum)
        parent.wait(timeout=20)
        assert parent.returncode != 0
        if signum == signal.SIGINT:
            assert "KeyboardInterrupt" in parent.stderr.read()
        # Orphans are reparented; a zombie nobody reaps (PID 1 in a container) counts as gone.
        deadline = time.monotonic() + 10.0
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [p for p in pids if alive(p)]
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def _sigint_ignored(pid: int) -> bool:
    """Is SIGINT in the ignored set of process ``pid`` (Linux: /proc/PID/status, SigIgn)?"""
    with open(f"/proc/{pid}/status") as f:
        mask = int(next(line for line in f if line.startswith("SigIgn")).split()[1], 16)
    return bool(mask & (1 << (signal.SIGINT - 1)))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_child_started_ignoring_sigint_ignores_it_from_its_start_and_the_starter_keeps_its_handler():
    # a Ctrl-C during a spawned child's bootstrap printed a KeyboardInterrupt traceback from it; the
    # target here (time.sleep) never touches signals, so the child's SigIgn shows what it inherited
    import multiprocessing as mp

    from uamp.experiments.workers import start_ignoring_sigint

    ctx = mp.get_context("spawn")
    # as in a terminal: Ctrl-C raises KeyboardInterrupt here (a suite started in the background, as
    # `cmd &` in a script, inherits SIGINT ignored, and so would the control child below)
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    plain, ignoring = ctx.Process(target=time.sleep, args=(3,)), ctx.Process(target=time.sleep, args=(3,))
    try:
        plain.start()
        start_ignoring_sigint(ignoring)
        assert not _sigint_ignored(plain.pid)  # the control: a plain start inherits the default
        assert _sigint_ignored(ignoring.pid)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the starter's, back
    finally:
        signal.signal(signal.SIGINT, outer)
        for p in (plain, ignoring):
            if p.pid is not None:
                p.kill()
                p.join()
