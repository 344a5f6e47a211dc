"""Command-line conventions shared by the absl scripts in ``experiments/``.

Settings come from a config file (``--config=experiments/configs/<name>.py[:arg]``, big_vision
style) with ``--config.<field>=`` overrides. A few user-facing flags (``--trials``) are
documented aliases of config fields: ``apply_aliases`` writes them into the config and
refuses an alias given together with the override of the same field, so nothing is
silently dropped.

``run(main)`` is ``app.run`` with the scripts' manners: WARNING and above only (orbax's and
absl's INFO lines come back with ``--verbosity=0``), no transformers torch notice, no JAX
TPU probe line, ``--help`` exiting 0, and a usage error as one line plus a pointer to
``--help`` instead of the whole help text.
"""

from __future__ import annotations

import importlib.util
import logging as py_logging
import os
import pathlib
import sys
from collections.abc import Callable, Mapping

import ml_collections
from absl import app, flags
from absl import logging as absl_logging


def load_config(path: str | pathlib.Path, arg: str | None = None) -> ml_collections.ConfigDict:
    """``get_config(arg)`` of a config file (what ``--config=<path>:<arg>`` loads)."""
    spec = importlib.util.spec_from_file_location(pathlib.Path(path).stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config(arg)


def overrides(config_flag: str = "config") -> dict[str, object]:
    """``{field path: value}`` of the ``--<config_flag>.<path>=`` flags on the command line."""
    prefix = f"{config_flag}."
    fv = flags.FLAGS
    return {
        name[len(prefix) :]: fv[name].value
        for name in fv
        if name.startswith(prefix) and fv[name].present
    }


def set_path(config: ml_collections.ConfigDict, path: str, value) -> None:
    """Sets the field at the dotted ``path`` (``"byovla.probe.num_samples"``) of ``config``."""
    *parents, leaf = path.split(".")
    node = config
    for p in parents:
        node = node[p]
    node[leaf] = value


def with_overrides(
    config: ml_collections.ConfigDict, config_flag: str = "config"
) -> ml_collections.ConfigDict:
    """``config`` with this command line's ``--<config_flag>.<path>=`` overrides applied."""
    for path, value in overrides(config_flag).items():
        set_path(config, path, value)
    return config


def apply_aliases(
    config: ml_collections.ConfigDict,
    aliases: Mapping[str, flags.FlagHolder],
    config_flag: str = "config",
) -> ml_collections.ConfigDict:
    """Writes the alias flags that were given (``--trials`` -> ``config.trials``) into ``config``.

    Raises:
      app.UsageError: an alias and ``--<config_flag>.<same field>`` were both given.
    """
    given = overrides(config_flag)
    for field, holder in aliases.items():
        if holder.value is None:
            continue
        if field in given:
            raise app.UsageError(
                f"--{holder.name} and --{config_flag}.{field} set the same field; give one"
            )
        config[field] = holder.value
    return config


def force_platform(platform: str | None) -> None:
    """``--platform=cpu`` forces a JAX platform; None leaves the choice to JAX."""
    if platform:
        import jax

        jax.config.update("jax_platforms", platform)


HELP_FLAGS = ("-h", "-?", "--help", "--helpshort", "--helpfull")


class _DropBackendProbe(py_logging.Filter):
    """Drops JAX's "Unable to initialize backend 'tpu'" (a probe, not a problem)."""

    def filter(self, record: py_logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Unable to initialize backend")


def quiet_logs() -> None:
    """Silences the notices a newcomer reads as trouble; call before the heavy imports."""
    # transformers says "PyTorch was not found" at import, though only tokenizers are used.
    os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    py_logging.getLogger("jax._src.xla_bridge").addFilter(_DropBackendProbe())


def usage_error(message: object, exitcode: int = 1) -> None:
    """Prints ``<script>: error: <message>`` and the pointer to ``--help``; exits."""
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "script"
    text = " ".join(str(message).split())  # one line
    print(f"{prog}: error: {text}", file=sys.stderr)
    script = sys.argv[0] if sys.argv else prog
    print(f"Run `python {script} --help` for the flags.", file=sys.stderr)
    sys.exit(exitcode)


def _parse_flags(argv: list[str]) -> list[str]:
    try:
        return flags.FLAGS(argv)
    except flags.Error as e:
        usage_error(e)
        raise  # unreachable


def run(main: Callable[[list[str]], object], argv: list[str] | None = None) -> None:
    """``app.run(main)`` with quiet logs, ``--help`` exiting 0 and one-line usage errors."""
    quiet_logs()
    argv = list(sys.argv if argv is None else argv)
    for a in argv[1:]:
        if a == "--":
            break
        if a in HELP_FLAGS:
            app.usage(shorthelp=a != "--helpfull", writeto_stdout=True)
            sys.exit(0)

    def wrapped(args: list[str]):
        if not flags.FLAGS["verbosity"].present:
            absl_logging.set_verbosity(absl_logging.WARNING)
        try:
            return main(args)
        except app.UsageError as e:
            usage_error(e, e.exitcode)

    app.run(wrapped, argv=argv, flags_parser=_parse_flags)
