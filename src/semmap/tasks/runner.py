"""The shared body of the Hydra entry points: output folder, resolved config, seeding, clean user errors."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Callable

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

from semmap.errors import ConfigError, SemmapError, error_chain
from semmap.tasks.setting_checks import check_settings
from semmap.utils.allocator import keep_freed_memory
from semmap.utils.io import write_text_atomic

log = logging.getLogger(__name__)
USER_ERROR = 2
_task_started = False
_checked = False  # CheckSettings validated the job about to run
_job_error: BaseException | None = None  # ... or found this user error in a multirun job's settings


def output_dir() -> Path:
    """The folder of this run (of this job, in a multirun)."""
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def user_error_message(error: BaseException) -> str | None:
    """The one-line message for an error that is the user's, or None for a bug."""
    for error in error_chain(error):
        if isinstance(error, SemmapError):
            return str(error)
        if isinstance(error, MissingMandatoryValue):
            key = getattr(error, "full_key", None) or "a value"
            return f"{key} must be set, e.g. on the command line: {key}=..."
        if isinstance(error, OmegaConfBaseException):
            return str(error).splitlines()[0]
    return None


def exit_on_user_error(error: BaseException) -> None:
    """A user's error becomes one line on stderr and exit status 2; anything else (a bug) is raised again."""
    message = user_error_message(error)
    if message is None:
        raise error
    print(f"error: {message}", file=sys.stderr)
    sys.exit(USER_ERROR)


class CheckSettings(Callback):
    """The one validation of a run's settings (semmap.tasks.settings), before Hydra makes the run folder or writes
    anything in it. Named in configs/{train,evaluate}.yaml under hydra.callbacks."""

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        self._check(config)

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        self._check(config)  # the settings every job shares, before the sweep folder is made

    def on_job_start(self, config: DictConfig, **kwargs) -> None:
        global _checked, _job_error
        from hydra.types import RunMode

        if OmegaConf.select(config, "hydra.mode") == RunMode.MULTIRUN:  # each job's own values (the swept ones)
            _job_error = None
            try:
                check_settings(config)
                _checked = True
            except Exception as error:  # noqa: BLE001 - a job's bad setting fails that job, not the sweep
                if user_error_message(error) is None:
                    raise
                _job_error = error

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        """A sweep whose every job failed with a user error exits with status 2 (one line naming the folders),
        not 0: a script running the sweep must see it."""
        sweep = Path(str(OmegaConf.select(config, "hydra.sweep.dir")))
        jobs = [d for d in sweep.iterdir() if d.is_dir() and d.name.isdigit()] if sweep.is_dir() else []
        started = [d for d in jobs if (d / "config.yaml").exists() or (d / FAILED).exists()]
        failed = [d for d in started if (d / FAILED).exists()]
        if started and len(failed) == len(started):
            print(f"error: all {len(failed)} jobs of the sweep failed (their reasons: {sweep}/<job>/{FAILED})",
                  file=sys.stderr)
            sys.exit(USER_ERROR)

    @staticmethod
    def _check(config: DictConfig) -> None:
        global _checked
        try:
            check_settings(config)
        except Exception as error:  # noqa: BLE001 - user errors become one line; bugs keep their traceback
            exit_on_user_error(error)
        _checked = True


def config_tree(cfg: DictConfig) -> str:
    """The resolved config as a tree: one branch per top-level section (hydra's own left out), YAML below it."""
    keys = [k for k in cfg if k != "hydra"]
    lines = ["config"]
    for n, key in enumerate(keys):
        last = n == len(keys) - 1
        value = cfg[key]
        if OmegaConf.is_config(value):
            lines.append(("└── " if last else "├── ") + str(key))
            body = OmegaConf.to_yaml(value).rstrip("\n").split("\n")
            lines += [("    " if last else "│   ") + line for line in body]
        else:
            lines.append(("└── " if last else "├── ") + f"{key}: {value}")
    return "\n".join(lines)


def run_task(cfg: DictConfig):
    """Resolve and save the config, then call cfg.task.run(cfg, output_dir)."""
    global _task_started, _checked, _job_error
    _task_started = True
    from hydra.utils import instantiate

    try:
        if _job_error is not None:  # a multirun job whose own settings are wrong: that job fails, the sweep goes on
            error, _job_error = _job_error, None
            raise error
        if not _checked:  # called without the CheckSettings callback: validate here, before anything is written
            check_settings(cfg)
        _checked = False
        out = output_dir()
        out.mkdir(parents=True, exist_ok=True)
        OmegaConf.resolve(cfg)
        # a new folder gets its config.yaml at the start; a rerun into a folder that has one replaces it only once
        # the run succeeds, so a rerun that is refused or fails leaves the folder described as it was
        config_path, config_text = out / "config.yaml", OmegaConf.to_yaml(cfg)
        rerun = config_path.exists()
        if not rerun:
            write_text_atomic(config_path, config_text)
        if OmegaConf.select(cfg, "extras.print_config", default=False):
            print(config_tree(cfg), flush=True)
        if "seed" in cfg and cfg.seed is not None:
            import lightning

            lightning.seed_everything(int(cfg.seed), workers=True, verbose=False)
        task: Callable = instantiate(cfg.task.run)
        report = task(cfg, out)
        if rerun:
            write_text_atomic(config_path, config_text)
        metric = OmegaConf.select(cfg, "optimized_metric", default=None)
        return report if metric is None else metric_value(report, str(metric))
    except Exception as error:  # noqa: BLE001 - user errors become one line; bugs keep their traceback
        if in_multirun() and user_error_message(error) is not None:
            return failed_trial(error, output_dir())
        exit_on_user_error(error)


def in_multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


FAILED = "failed.txt"  # a multirun job's user error, in its folder


def failed_trial(error: BaseException, out: Path) -> float:
    """A multirun job stopped by a user error: one line on stderr and in DIR/failed.txt, and NaN as its result
    (Optuna records the trial as failed), so the sweep goes on with the next job."""
    message = user_error_message(error)
    print(f"error: {message} (job {out}; the sweep goes on)", file=sys.stderr)
    write_text_atomic(out / FAILED, message + "\n")
    return float("nan")


def metric_value(report: dict, name: str) -> float:
    """The optimised metric of a run's report (Hydra sweepers read it): `val/mean_class_acc` is the best validation
    score (best_val_mean_class_acc) where the report has one, else a/b is report[a][b], or a top-level key."""
    best = "best_" + name.replace("/", "_")
    if isinstance(report.get(best), (int, float)):
        return float(report[best])
    value = report
    for part in name.split("/"):
        value = value.get(part) if isinstance(value, dict) else None
    if not isinstance(value, (int, float)):
        value = report.get(name)
    if not isinstance(value, (int, float)):
        raise ConfigError(f"optimized_metric={name} is not a number in this run's report (it has: "
                          f"{', '.join(k for k in report if not isinstance(report[k], (dict, list)))})")
    return float(value)


def _caused_by_semmap(error: BaseException | None) -> bool:
    return any(isinstance(e, SemmapError) for e in error_chain(error))


def hydra_error_message(error: BaseException) -> str | None:
    """One line for Hydra's own errors before a task starts (an unknown group option, a bad override), or None."""
    from hydra.errors import HydraException, MissingConfigException

    if not isinstance(error, (HydraException, OmegaConfBaseException)):
        return None
    lines = []
    for line in str(error).splitlines():
        line = line.strip()
        if line.startswith(("Available options", "Config search path", "full_key:", "object_type=", "reference_type=")):
            break
        if line:
            lines.append(line.rstrip("."))
    message = "; ".join(lines) or type(error).__name__
    override = getattr(error, "override", None)
    if override:
        message = f"cannot parse the override {override}: {message}"
    options = getattr(error, "options", None)
    if isinstance(error, MissingConfigException) and options:
        message += f" (available: {', '.join(options)})"
    return message


def check_arguments(argv: list[str]) -> None:
    """Hydra's command-line flags, parsed as Hydra will: an unknown flag is a ConfigError, not a usage dump."""
    try:
        from hydra._internal.utils import get_args_parser
    except ImportError:  # another Hydra: it parses (and reports) its flags itself
        return
    parser = get_args_parser()

    def refuse(message: str):
        raise ConfigError(f"{message} (python {Path(sys.argv[0]).name} --help lists the flags)")

    parser.error = refuse
    parser.parse_args(argv)


def guarded_main(hydra_main: Callable[[], object]) -> None:
    """Run a @hydra.main function; Hydra's own errors (bad override, unknown key) also exit with status 2, in one
    line: HYDRA_FULL_ERROR makes Hydra raise them here rather than print them over several lines."""
    global _task_started, _checked
    _task_started = _checked = False
    keep_freed_memory()  # utils/allocator.py: a fifth less wall time on a Sem-SLAM run here
    before = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        check_arguments(sys.argv[1:])
        hydra_main()
    except SystemExit as stop:
        if stop.code not in (0, None) and not _task_started:
            sys.exit(USER_ERROR)
        raise
    except Exception as error:  # noqa: BLE001 - Hydra's errors become one line; bugs keep their traceback
        ours = user_error_message(error) if _caused_by_semmap(error) else None
        message = None if _task_started else ours or hydra_error_message(error) or user_error_message(error)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        sys.exit(USER_ERROR)
    finally:
        if before is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = before
