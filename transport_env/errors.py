"""Error types and the small validators that produce their messages."""

from __future__ import annotations

import dataclasses
import math
import numbers


class ConfigError(ValueError):
    """A configuration value is out of range; the message names the field."""


class ActionError(ValueError):
    """An action is malformed (wrong shape, NaN or inf); the message names the agent."""


def check_finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return v


def check_range(name: str, value: object, low: float, high: float) -> float:
    """Check ``low <= value <= high`` and finiteness; ``high`` may be inf."""
    v = check_finite(name, value)
    if not low <= v <= high:
        raise ConfigError(f"{name} must be in [{low}, {high}], got {value!r}")
    return v


def check_positive(name: str, value: object) -> float:
    v = check_finite(name, value)
    if v <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return v


def check_int_range(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    if not low <= int(value) <= high:
        raise ConfigError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ConfigError(f"{name} must be one of {list(choices)}, got {value!r}")
    return str(value)


def check_fields(what: str, data: dict, cls: type) -> None:
    """Refuse keys of ``data`` that are not fields of the dataclass ``cls``, and missing
    keys of fields without a default, naming them and the allowed ones (``what``: how the
    message names the object, e.g. "config")."""
    fields = dataclasses.fields(cls)
    known = {f.name for f in fields}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown {what} key(s) {unknown}; allowed keys: {sorted(known)}")
    missing = [f.name for f in fields if f.name not in data and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{what} is missing the key(s) {missing}")
