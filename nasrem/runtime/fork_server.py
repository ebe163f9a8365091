"""The fork server the supervisor starts its node processes from.

A node process started with ``spawn`` is a fresh interpreter that imports numpy, Pinocchio, MuJoCo,
filterpy and its node's modules again: 0.3-1 s of CPU each, 6 s for the demo's node set, 2-3 s of
start-up on two cores. ``multiprocessing``'s fork server is one fresh interpreter (so still no fork
of a supervisor that may hold Pinocchio/MuJoCo/Rerun threads or locks) that imports those modules
once and forks each node from itself: a node starts with them loaded, copy-on-write.

What ``spawn`` gave each node and a fork server does not is carried over by the node itself
(:class:`~nasrem.runtime.runner.ChildParams`: the supervisor's working directory, ``sys.path`` and
environment at the time of the start), and the death of the supervisor still ends every node:

- this module is the fork server's first preloaded import: it arms ``PR_SET_PDEATHSIG`` with SIGKILL
  in the fork server, whose parent is the supervisor (``multiprocessing``'s fork server itself only
  exits once no process holds its pipe, which its own children may outlive);
- each node arms ``PR_SET_PDEATHSIG`` (SIGTERM) on its parent, the fork server, and compares
  ``os.getppid()`` with the fork server's pid, as it did with the supervisor's.

The fork server is started once per supervisor process, with the environment of
:data:`SERVER_ENV` (one BLAS thread; ``PYTHONHASHSEED=0``, which lockstep runs need for identical
dictionaries and which every node gets).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import signal
from collections.abc import Sequence

#: The fork server's (and so every node's) environment besides the supervisor's own.
SERVER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
#: Set in the fork server's environment: the supervisor's pid, which its parent must be.
PARENT_VARIABLE = "NASREM_FORK_SERVER_PARENT"
#: Imported once by the fork server, before any node's own modules.
BASE_PRELOAD = ("nasrem.runtime.fork_server", "numpy", "nasrem.runtime.runner")


def _arm_in_fork_server() -> None:
    """In the fork server (its environment names the supervisor): die with the supervisor."""
    parent = os.environ.get(PARENT_VARIABLE)
    if parent is None:
        return
    os.environ.pop(PARENT_VARIABLE)
    from nasrem.runtime import rt

    rt.set_parent_death_signal(signal.SIGKILL)
    if os.getppid() != int(parent):  # the supervisor died before the signal was armed
        os._exit(0)


_arm_in_fork_server()


def fork_server_context(preload: Sequence[str]) -> tuple[multiprocessing.context.BaseContext, int]:
    """The ``forkserver`` context with the fork server running, ``preload`` imported in it (the node
    modules: a failing import is left to the node), and its pid. Started at the first call in this
    process with :data:`SERVER_ENV`; later calls reuse it (and its preloads)."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([*BASE_PRELOAD, *(m for m in preload if m not in BASE_PRELOAD)])
    saved = {k: os.environ.get(k) for k in (*SERVER_ENV, PARENT_VARIABLE)}
    for k, v in SERVER_ENV.items():  # (what the user set is kept)
        os.environ.setdefault(k, v)
    os.environ[PARENT_VARIABLE] = str(os.getpid())
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        for k, old in saved.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old
    pid = multiprocessing.forkserver._forkserver._forkserver_pid  # type: ignore[attr-defined]
    return ctx, int(pid)
