"""Configs in, validated settings out: the only place where keys, values and the rules between them
are checked.

* :mod:`.errors`: :class:`ConfigError` and the one message shape (key, value, what is allowed);
* :mod:`.scenario`: scenario files and ``--set`` overrides -> ``(Params, SimConfig)``, the rules
  between keys (:func:`check_consistency`, :func:`check_delay`);
* :mod:`.sweep`: sweep configs -> :class:`~mfsmc_jax.config.sweep.Sweep` (imported on use: it
  reads the control laws, which imports JAX);
* :mod:`.margin`: margin-search options -> :class:`~mfsmc_jax.config.margin.MarginSearch`.
"""

from mfsmc_jax.config.errors import ConfigError, show_value, unknown_key_error
from mfsmc_jax.config.scenario import (
    DELAY_PATHS,
    check_consistency,
    check_delay,
    load_scenario,
    parse_override,
    read_toml,
    scenario_dict,
    scenario_from_table,
    setting_names,
    validate_value,
)

__all__ = [
    "DELAY_PATHS",
    "ConfigError",
    "check_consistency",
    "check_delay",
    "load_scenario",
    "parse_override",
    "read_toml",
    "scenario_dict",
    "scenario_from_table",
    "setting_names",
    "show_value",
    "unknown_key_error",
    "validate_value",
]
