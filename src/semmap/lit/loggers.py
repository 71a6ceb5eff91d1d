"""Lightning loggers from the logger config: one logger node, or a mapping of named ones (logger=many)."""

from __future__ import annotations

from pathlib import Path

from hydra.utils import instantiate


def build_loggers(spec, output_dir: Path):
    """The logger config -> what Trainer(logger=...) takes, each saving under output_dir: one logger for a node
    with a _target_, a list for a mapping of named nodes (null entries left out), False for none."""
    if not spec:
        return False
    if "_target_" in spec:
        return instantiate(spec, save_dir=str(output_dir))
    loggers = [instantiate(node, save_dir=str(output_dir)) for node in spec.values() if node]
    return loggers or False


def log_dirs(logger) -> list[Path]:
    """The folders the logger(s) write into."""
    loggers = logger if isinstance(logger, (list, tuple)) else [logger] if logger else []
    return [Path(lg.log_dir) for lg in loggers if getattr(lg, "log_dir", None)]


def image_writer(loggers):
    """The first logger's experiment that takes images (TensorBoard's SummaryWriter), or None."""
    for lg in loggers or []:
        writer = getattr(lg, "experiment", None)
        if hasattr(writer, "add_image"):
            return writer
    return None
