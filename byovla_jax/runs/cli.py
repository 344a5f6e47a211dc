"""Command-line conventions shared by the absl scripts in ``experiments/``.

Settings come from a config file (``--config=experiments/configs/<name>.py[:arg]``, big_vision
style) with ``--config.<field>=`` overrides. A few user-facing flags (``--trials``) are
documented aliases of config fields: ``apply_aliases`` writes them into the config and
refuses an alias given together with the override of the same field, so nothing is
silently dropped.
"""

from __future__ import annotations

import importlib.util
import pathlib
from collections.abc import Mapping

import ml_collections
from absl import app, flags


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
