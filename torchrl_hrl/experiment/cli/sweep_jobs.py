"""The recipes' jobs under any Hydra launcher: importable in a fresh process, named when they
fail, and the sweep's wall time written down.

A launcher other than the basic one runs each job in another process, from a pickle of the
recipe's job function, which imports only the installed package. A job that stops with a
one-line message names itself with :func:`job_label` and raises :class:`JobFailed`, so that
every launcher runs the sweep's other jobs to the end and the sweep then exits non-zero with
that line. :class:`SweepClock` writes ``sweep.json`` into the sweep directory once every job is
done.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.errors import CompactHydraException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

#: Written by :class:`SweepClock` into a finished sweep's directory; read by recipes/plot.py.
SWEEP_JSON = "sweep.json"


def job_label() -> str:
    """``"job #3 (seed=3 worker=multihead): "`` inside a job of a sweep, ``""`` elsewhere."""
    if not HydraConfig.initialized():
        return ""
    hydra = HydraConfig.get()
    if hydra.mode != RunMode.MULTIRUN:
        return ""
    return f"job #{hydra.job.num} ({' '.join(hydra.overrides.task)}): "


class JobFailed(CompactHydraException):
    """A job of a sweep refused or stopped, with its one-line message. Hydra's launchers keep
    a job's exception in its result instead of ending the sweep (joblib would kill the jobs
    running beside it); once all have run, Hydra prints this line and exits with code 1."""


class SweepClock(Callback):
    """``<sweep dir>/sweep.json``: the launcher, the start time and the wall time of a sweep
    whose jobs all finished (a sweep that stopped part-way writes none).

    >>> import json, tempfile
    >>> from pathlib import Path
    >>> from omegaconf import OmegaConf
    >>> from torchrl_hrl.experiment.cli.sweep_jobs import SWEEP_JSON, SweepClock
    >>> sweep = tempfile.mkdtemp()
    >>> runtime = {"choices": {"hydra/launcher": "joblib"}}
    >>> config = OmegaConf.create({"hydra": {"sweep": {"dir": sweep}, "runtime": runtime}})
    >>> clock = SweepClock()
    >>> clock.on_multirun_start(config)
    >>> clock.on_multirun_end(config)
    >>> record = json.loads((Path(sweep) / SWEEP_JSON).read_text())
    >>> record["launcher"], record["wall_s"] >= 0
    ('joblib', True)
    """

    def __init__(self) -> None:
        self.started: float | None = None  # time.time() at the sweep's start

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self.started = time.time()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        record = {
            "launcher": str(config.hydra.runtime.choices["hydra/launcher"]),
            "started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started)),
            "wall_s": round(time.time() - self.started, 3),
        }
        sweep_dir.mkdir(parents=True, exist_ok=True)
        tmp = sweep_dir / f".{SWEEP_JSON}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(record, indent=2) + "\n")
        os.replace(tmp, sweep_dir / SWEEP_JSON)
