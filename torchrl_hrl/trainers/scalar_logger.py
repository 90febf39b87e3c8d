"""Per-batch scalars through torchrl's loggers (csv by default)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from torchrl.record.loggers import get_logger

from torchrl_hrl.trainers.config import LoggerConfig

#: The Python package each non-csv backend needs.
BACKEND_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
EXPERIMENT = "logs"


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
        """Drop csv rows logged after ``step`` (by a run that died after its last checkpoint)."""
        if self.backend != "csv":
            return
        for path in (self.run_dir / EXPERIMENT / "scalars").glob("*.csv"):
            lines = path.read_text().splitlines()
            kept = [line for line in lines if line and int(line.split(",")[0]) <= step]
            path.write_text("".join(f"{line}\n" for line in kept))

    def close(self) -> None:
        experiment = getattr(self._logger, "experiment", None)
        for handle in getattr(experiment, "files", {}).values():
            handle.close()
