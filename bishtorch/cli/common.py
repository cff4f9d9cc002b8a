"""The one ``main`` skeleton of the commands: help, overrides, compose, typed settings, one library call, print,
exit code (Hydra stays in :mod:`bishtorch.cli`)."""

import os
import sys
from collections.abc import Callable, Sequence

from bishtorch.config.convert import ConfigError
from bishtorch.errors import BishtorchError

__all__ = ["HELP", "recording_args", "is_config_error", "is_input_error", "debug", "fail", "run_command"]

HELP = ("-h", "--help")


def recording_args(argv: list[str], command: str, usage: str) -> tuple[str, list[str]] | None:
    """``(recording, overrides)`` of ``bishtorch COMMAND REC.mcap key=value ...``; prints the error and returns
    ``None`` unless exactly one recording is given."""
    positional = [a for a in argv if "=" not in a]
    if len(positional) != 1:
        print(f"bishtorch {command}: expected one recording, got {len(positional)} "
              f"({' '.join(positional) or 'none'}); usage: bishtorch {command} {usage} (--help)", file=sys.stderr)
        return None
    return positional[0], [a for a in argv if "=" in a]


def is_config_error(e: BaseException) -> bool:
    """A bad setting: :class:`ConfigError`, or an error of Hydra / OmegaConf (a bad override)."""
    return isinstance(e, ConfigError) or type(e).__module__.split(".")[0] in ("hydra", "omegaconf")


def is_input_error(e: BaseException, errors: Sequence[type[BaseException]] = ()) -> bool:
    """An error of the input, reported in one line: a bad setting (:func:`is_config_error`), any project error
    (:class:`~bishtorch.errors.BishtorchError`), a missing file or one of ``errors``."""
    return is_config_error(e) or isinstance(e, (BishtorchError, FileNotFoundError, *errors))


def debug() -> bool:
    """Tracebacks wanted: ``bishtorch --debug ...`` (sets ``BISHTORCH_DEBUG=1``) or ``HYDRA_FULL_ERROR=1``."""
    return any(os.environ.get(k, "") not in ("", "0") for k in ("BISHTORCH_DEBUG", "HYDRA_FULL_ERROR"))


def fail(prog: str, e: BaseException) -> int:
    """Print ``prog: message`` (one line) on stderr; the exit code 2."""
    print(f"{prog}: {' '.join(str(e).split()) or type(e).__name__}", file=sys.stderr)
    return 2


def run_command(prog: str, argv: list[str], usage: str, config: str, make: Callable[[dict], object],
                call: Callable[[object], object], show: Callable[[object], int], *,
                errors: Sequence[type[BaseException]] = (), help_flags: Sequence[str] = HELP,
                recording: str | None = None) -> int:
    """The commands' ``main``: ``usage`` on a help flag (exit 0); else compose ``configs/<config>.yaml`` with the
    ``key=value`` overrides of ``argv`` (with ``recording`` set: the one positional argument is the recording,
    ``recording`` the usage shown when it is missing), ``make`` the typed settings, ``call`` the library, ``show``
    the result (its return value is the exit code). A bad setting, a bad override, a project error or one of
    ``errors``: one line ``prog: message`` on stderr, exit code 2 (raised as it is with :func:`debug`)."""
    from bishtorch.cli.hydra_compose import compose

    if argv and argv[0] in help_flags or (help_flags is HELP and any(a in HELP for a in argv)):
        print(usage)
        return 0
    overrides = list(argv)
    rec = None
    if recording is not None:
        args = recording_args(argv, prog.split()[-1], recording)
        if args is None:
            return 2
        rec, overrides = args
    try:
        d = compose(config, overrides)
        if rec is not None:
            d["recording"] = rec
        result = call(make(d))
    except Exception as e:  # noqa: BLE001 - bad settings and the command's input errors: one line, exit 2
        if debug() or not is_input_error(e, errors):
            raise
        return fail(prog, e)
    return int(show(result) or 0)
