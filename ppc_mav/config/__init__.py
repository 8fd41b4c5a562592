"""Configuration: strict TOML loading and the scenario schema."""

from .loader import ConfigError
from .scenario import Scenario, load_scenario

__all__ = ["ConfigError", "Scenario", "load_scenario"]
