"""The shared body of the Hydra entry points: output folder, resolved config, seeding, clean user errors."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Callable

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

from semmap.errors import ConfigError, SemmapError
from semmap.utils.io import write_text_atomic

log = logging.getLogger(__name__)
USER_ERROR = 2
_task_started = False


def output_dir() -> Path:
    """The folder of this run (of this job, in a multirun)."""
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def user_error_message(error: BaseException) -> str | None:
    """The one-line message for an error that is the user's, or None for a bug."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, SemmapError):
            return str(error)
        if isinstance(error, MissingMandatoryValue):
            key = getattr(error, "full_key", None) or "a value"
            return f"{key} must be set, e.g. on the command line: {key}=..."
        if isinstance(error, OmegaConfBaseException):
            return str(error).splitlines()[0]
        error = error.__cause__ or error.__context__
    return None


def missing_keys(cfg, prefix: str = "") -> list[str]:
    """Dotted keys whose value is ??? (not through interpolations, which point at them)."""
    found = []
    for key in cfg.keys() if isinstance(cfg, DictConfig) else range(len(cfg)):
        path = f"{prefix}{key}"
        if OmegaConf.is_missing(cfg, key):
            found.append(path)
            continue
        node = cfg._get_node(key)
        if not OmegaConf.is_interpolation(cfg, key) and OmegaConf.is_config(node):
            found += missing_keys(node, path + ".")
    return found


def run_task(cfg: DictConfig):
    """Resolve and save the config, then call cfg.task.run(cfg, output_dir)."""
    global _task_started
    _task_started = True
    from hydra.utils import instantiate

    try:
        missing = missing_keys(cfg)
        if missing:
            raise ConfigError(f"{', '.join(missing)} must be set, e.g. on the command line: {missing[0]}=...")
        out = output_dir()
        out.mkdir(parents=True, exist_ok=True)
        OmegaConf.resolve(cfg)
        write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(cfg))
        if "seed" in cfg and cfg.seed is not None:
            import lightning

            lightning.seed_everything(int(cfg.seed), workers=True, verbose=False)
        task: Callable = instantiate(cfg.task.run)
        return task(cfg, out)
    except Exception as error:  # noqa: BLE001 - user errors become one line; bugs keep their traceback
        message = user_error_message(error)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        sys.exit(USER_ERROR)


def guarded_main(hydra_main: Callable[[], object]) -> None:
    """Run a @hydra.main function; Hydra's own errors (bad override, unknown key) also exit with status 2."""
    try:
        hydra_main()
    except SystemExit as stop:
        if stop.code not in (0, None) and not _task_started:
            sys.exit(USER_ERROR)
        raise
