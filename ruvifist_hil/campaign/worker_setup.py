"""Dask preload of the local cluster's workers (``LocalCluster(preload=[this module])``).

Ctrl-C in a terminal sends SIGINT to the whole foreground process group, workers included. The
sweep process handles it (the chunks in flight are cancelled, the finished ones kept, the
cluster closed, :mod:`ruvifist_hil.signals`); a worker that took it too would die with a
traceback first. Workers therefore ignore SIGINT and end when the cluster closes them.
"""
from __future__ import annotations

import signal
import threading


def dask_setup(worker) -> None:  # the hook Dask calls in the worker process
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
