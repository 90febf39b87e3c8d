"""Per-batch scalars through torchrl's loggers (csv by default): the logger a
:class:`~torchrl_hrl.experiment.LoggerConfig` names, and the truncation of a csv logger's files
on resume. The hook that logs is :class:`~torchrl_hrl.experiment.hooks.ScalarLogger`."""

from __future__ import annotations

import importlib.util
import os
import re
import stat
import tempfile
from pathlib import Path

from torchrl.record.loggers import get_logger
from torchrl.record.loggers.csv import CSVExperiment

from torchrl_hrl.experiment.checkpoint import remove_stale_temp_files
from torchrl_hrl.experiment.config import LoggerConfig

#: The Python package each non-csv backend needs.
BACKEND_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
EXPERIMENT = "logs"
#: A row of torchrl's csv logger: ``str(step)``, a comma, ``str(float(value))``.
_ROW = re.compile(rb"(-?[0-9]{1,19}),-?(?:[0-9]+(?:\.[0-9]*)?(?:e[+-]?[0-9]+)?|inf|nan)")


def make_logger(config: LoggerConfig, run_dir: Path):
    """The torchrl logger ``config.backend`` names, writing under ``run_dir`` (``csv``:
    ``<run_dir>/logs/scalars/<name>.csv``); ``None`` for ``none``. ``tensorboard`` and ``wandb``
    need their package: a clear error says which is missing."""
    backend = config.backend
    package = BACKEND_PACKAGES.get(backend)
    if package is not None and importlib.util.find_spec(package) is None:
        raise ImportError(
            f"logger.backend={backend!r} needs the {package!r} package: "
            f"pip install {package} (or use logger.backend=csv)"
        )
    if backend == "none":
        return None
    kwargs = {"wandb_kwargs": {"project": config.project}} if backend == "wandb" else {}
    return get_logger(backend, str(run_dir), EXPERIMENT, **kwargs)


def truncate_scalars(logger, *, step: int) -> None:
    """Keep, in each csv file of a torchrl csv ``logger``, only the well-formed rows logged at
    or before ``step``; other loggers (and ``None``) are left as they are.

    A run that died after its last checkpoint may have logged rows past it, and a killed
    process may leave a half-written last line or NUL bytes: all of them are dropped, as is
    any line that is not ``<int step>,<float value>`` ended by a newline (torchrl's csv logger
    writes no header). Each file is rewritten atomically (temporary file and rename); file
    handles the logger holds are closed first and reopen on its next ``log_scalar``. Never
    raises on a file's content.
    """
    experiment = getattr(logger, "experiment", None)
    if not isinstance(experiment, CSVExperiment):
        return
    open_files = experiment.files
    for path in sorted((Path(experiment.log_dir) / "scalars").glob("*.csv")):
        remove_stale_temp_files(path.parent, path.name)
        data = path.read_bytes()
        # what follows the last newline is a half-written line
        rows = [line + b"\n" for line in data.split(b"\n")[:-1] if _kept_row(line, step)]
        kept = b"".join(rows)
        if kept == data:
            continue
        for name in [name for name in open_files if Path(name) == path]:
            open_files.pop(name).close()
        _replace_contents(path, kept)


def __getattr__(name: str):
    # the hook that used to live here (torchrl_hrl.experiment.hooks imports this module)
    if name == "ScalarLogger":
        from torchrl_hrl.experiment.hooks import ScalarLogger

        return ScalarLogger
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _kept_row(line: bytes, step: int) -> bool:
    """Whether ``line`` is a well-formed csv row logged at or before ``step``."""
    match = _ROW.fullmatch(line)
    return match is not None and int(match.group(1)) <= step


def _replace_contents(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, keeping the file's permissions."""
    mode = stat.S_IMODE(path.stat().st_mode)
    handle, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as tmp:
            tmp.write(data)
            tmp.flush()
            os.fsync(tmp.fileno())
        os.chmod(tmp_name, mode)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
