"""Grid cells as Ray tasks: the same :func:`uamp.experiments.grid.run_cell`, scheduled by Ray.

Each cell is one task that asks for ``workers`` CPUs (its rollout worker
processes; the task itself waits while they play, then runs the update). On
one machine Ray runs as many cells side by side as the CPUs allow; on a
cluster (``--address``) every node takes cells. The store must be a path
every node can read and write (a shared file system) for a stopped cell to
resume from its checkpoint on another node; the driver also writes each
returned result into the store, so the tables are complete either way.

On a cluster of your own (``--address``), start the nodes with Ray's system
setting ``worker_niceness`` at 0 for the same reason (Ray's default is 15).
An address where nothing answers is refused within :data:`CONNECT_TIMEOUT_S`
(Ray itself retries for minutes, printing a warning every few seconds).

Ray is an optional extra (``pip install 'uamp[ray]'``): nothing imports it
until this backend runs, and without it :func:`require_ray` refuses the
backend with that command.

Results do not depend on the backend: a cell's training and evaluation are
seeded by the cell alone, and the update uses ``workers`` threads in both.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Any, Callable, Iterable

from uamp.atomic import write_json
from uamp.config import ConfigError, to_dict

CONNECT_TIMEOUT_S = 10.0
"""how long the head of a cluster named by ``--address`` may take to accept a connection [s]"""
DEFAULT_PORTS = {"": 6379, "ray://": 10001}
"""the ports of a Ray head started with ``ray start --head``: its GCS, and Ray Client's (``ray://``)"""


RAY_EXTRA = "pip install 'uamp[ray]'"
"""how to install the optional Ray backend"""


class RayNotInstalled(ImportError):
    """``--backend ray`` was asked for, but Ray (an optional extra) is not installed."""


def require_ray() -> None:
    """Refuse the Ray backend, with how to install it, before anything runs when Ray is missing."""
    try:
        import ray  # noqa: F401  # optional dependency: imported only when the Ray backend is asked for
    except ImportError:
        raise RayNotInstalled(f"the ray backend needs Ray, which is not installed: {RAY_EXTRA}") from None


RunCell = Callable[[dict[str, Any], str, int], dict[str, Any]]
"""a cell's work: (the cell as a plain dict, the store, rollout workers) -> its result"""


def run_cells_on_ray(cells: Iterable[Any], store: Path, run_cell: RunCell, cell_dir: Callable[[Path, Any], Path], *,
                     workers: int, address: str | None, on_cell: Callable[[Any, BaseException | None], None]) -> None:
    """Run ``run_cell`` of each of ``cells`` as a Ray task; ``on_cell(cell, None)`` as each finishes,
    ``on_cell(cell, exception)`` with the task's own exception (unwrapped from Ray's) as each fails;
    ``cell_dir(store, cell)`` is where a cell's result goes. The grid passes its own functions and
    sorts the exceptions (a cell another grid holds is not a failure), so this module imports
    nothing of it."""
    require_ray()
    if address is not None:
        check_reachable(address)  # before importing Ray, which would retry for minutes
    import ray  # optional dependency: imported only when the Ray backend runs

    cells = list(cells)
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address is None:
            kwargs["num_cpus"] = max(os.cpu_count() or 1, workers)
            # Ray runs its workers at nice 15: beside any other work on the machine a cell then
            # got a fraction of its cores (a smoke cell took 90-250 s instead of 6-9 s). The
            # cells are the work here, so they run at the driver's priority.
            kwargs["_system_config"] = {"worker_niceness": 0}
        ray.init(address=address, **kwargs)
    try:
        remote = ray.remote(num_cpus=workers, max_retries=1)(run_cell)
        store = Path(store).resolve()
        pending = {remote.remote(to_dict(c), str(store), workers): c for c in cells}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                cell = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a failed cell is reported; the others go on
                    on_cell(cell, getattr(exc, "cause", None) or exc)  # a RayTaskError wraps the task's exception
                    continue
                path = cell_dir(store, cell) / "result.json"
                if not path.is_file():  # a node without the shared store: keep the result here
                    write_json(path, result)
                on_cell(cell, None)
    finally:
        if started_here:
            ray.shutdown()


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Refuse a cluster ``address`` (``HOST[:PORT]`` or ``ray://HOST[:PORT]``) where nothing accepts
    a connection within ``timeout_s``, with a :class:`ConfigError` naming it. ``auto`` and
    ``local`` name no host and are left to Ray."""
    if address in ("auto", "local"):
        return
    scheme = "ray://" if address.startswith("ray://") else ""
    rest = address.removeprefix(scheme)
    host, colon, port_text = rest.rpartition(":")
    if not colon:  # no port given
        host, port_text = rest, str(DEFAULT_PORTS[scheme])
    allowed = ("the address of a running Ray cluster's head, HOST:PORT (`ray start --head` prints it; "
               "without --address a local Ray is started)")
    if not port_text.isdigit() or not 0 < int(port_text) < 65536 or not host:
        raise ConfigError("address", address, allowed)
    try:
        with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout_s):
            pass
    except OSError as exc:  # refused, unreachable, unknown host, or silent past the timeout
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ConfigError("address", address, f"{allowed}; nothing accepted a connection there within "
                          f"{timeout_s:g} s ({reason})") from None
