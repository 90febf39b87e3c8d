"""How a recipe's process ends: its work written, without the interpreter's own clean-up.

Python's finalization frees every object and module a process holds before it exits. After
torch, tensordict and torchrl are imported that alone takes about a second on the 2-core
machine: ``import torch, tensordict, torchrl`` exits 0.8-1.5 s after its last line, and a
training command 1.05-1.22 s after it wrote its last file (docs/BENCHMARKS.md, "A recipe's
exit"). None of it is work a run needs, so a recipe leaves through :func:`leave`: the
``atexit`` handlers run (logging flushes its handlers, multiprocessing joins its children)
and the standard streams are flushed, then ``os._exit`` ends the process with the same code
``sys.exit`` would have given.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
from collections.abc import Callable
from typing import NoReturn


def exit_code(code: object) -> int:
    """The status ``sys.exit(code)`` ends a process with: 0 for ``None``, an int as it is, 1
    for anything else (which ``sys.exit`` prints to stderr, as :func:`leave` does)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    return 1


def leave(code: object = 0) -> NoReturn:
    """End the process with ``code`` (as ``sys.exit(code)``) once its work is done: the
    ``atexit`` handlers, the standard streams flushed, then ``os._exit``. It exits through
    ``sys.exit``, as usual, while a thread other than the main one and not a daemon is alive
    (one whose end the interpreter would wait for), and under a profiler or a tracer
    (``python -m cProfile -o ...``, ``pdb``, ``trace``), which writes its results after the
    program ends."""
    waited_for = [
        thread
        for thread in threading.enumerate()
        if thread is not threading.main_thread() and not thread.daemon and thread.is_alive()
    ]
    if waited_for or sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(code)
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed stream or a reader gone: nothing to keep
            pass
    os._exit(exit_code(code))


def leave_after(main: Callable[[], object]) -> NoReturn:
    """Run a recipe's ``main``, then :func:`leave` with the code it exits with (0 when it
    returns). An exception other than ``SystemExit`` goes on as usual: a traceback, exit 1."""
    try:
        main()
    except SystemExit as stop:
        leave(stop.code)
    leave(0)
