"""Scenario configuration: frozen dataclasses read from TOML, units, launch geometry."""
from symascent.config.scenario import BUILTIN, ConfigError, Scenario, load, parse_value

__all__ = ["BUILTIN", "ConfigError", "Scenario", "load", "parse_value"]
