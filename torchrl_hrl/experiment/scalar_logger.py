"""Per-batch scalars through torchrl's loggers (csv by default)."""

from __future__ import annotations

import importlib.util
import os
import re
import stat
import tempfile
from pathlib import Path

from torchrl.record.loggers import get_logger

from torchrl_hrl.experiment.checkpoint import remove_stale_temp_files
from torchrl_hrl.experiment.config import LoggerConfig

#: The Python package each non-csv backend needs.
BACKEND_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
EXPERIMENT = "logs"
#: A row of torchrl's csv logger: ``str(step)``, a comma, ``str(float(value))``.
_ROW = re.compile(rb"(-?[0-9]{1,19}),-?(?:[0-9]+(?:\.[0-9]*)?(?:e[+-]?[0-9]+)?|inf|nan)")


class ScalarLogger:
    """Writes a dict of scalars per collected batch, keyed by env steps.

    ``csv`` writes ``<run_dir>/logs/scalars/<name>.csv``; ``tensorboard`` and ``wandb`` need their
    package (a clear error says which is missing); ``none`` logs nothing.
    """

    def __init__(self, config: LoggerConfig, run_dir: Path) -> None:
        self.backend = config.backend
        self.run_dir = Path(run_dir)
        package = BACKEND_PACKAGES.get(self.backend)
        if package is not None and importlib.util.find_spec(package) is None:
            raise ImportError(
                f"logger.backend={self.backend!r} needs the {package!r} package: "
                f"pip install {package} (or use logger.backend=csv)"
            )
        self._logger = None
        if self.backend != "none":
            kwargs = (
                {"wandb_kwargs": {"project": config.project}} if self.backend == "wandb" else {}
            )
            self._logger = get_logger(self.backend, str(self.run_dir), EXPERIMENT, **kwargs)

    def log(self, scalars: dict[str, float], *, step: int) -> None:
        if self._logger is None:
            return
        for name, value in scalars.items():
            self._logger.log_scalar(name, float(value), step=step)

    def truncate(self, *, step: int) -> None:
        """Keep, in each csv file, only the well-formed rows logged at or before ``step``.

        A run that died after its last checkpoint may have logged rows past it, and a killed
        process may leave a half-written last line or NUL bytes: all of them are dropped, as
        is any line that is not ``<int step>,<float value>`` ended by a newline (torchrl's csv
        logger writes no header). Each file is rewritten atomically (temporary file and
        rename); file handles this logger holds are closed first and reopen on the next
        :meth:`log`. Never raises on a file's content.
        """
        if self.backend != "csv":
            return
        open_files = getattr(getattr(self._logger, "experiment", None), "files", {})
        for path in sorted((self.run_dir / EXPERIMENT / "scalars").glob("*.csv")):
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

    def close(self) -> None:
        experiment = getattr(self._logger, "experiment", None)
        for handle in getattr(experiment, "files", {}).values():
            handle.close()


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
