"""Error types and the small validators that produce their messages."""

from __future__ import annotations

import dataclasses
import decimal
import functools
import math
import numbers
import types
import typing
from collections.abc import Callable

import numpy as np


class ConfigError(ValueError):
    """A configuration value is out of range; the message names the field."""


class ActionError(ValueError):
    """An action is malformed (wrong shape, NaN or inf); the message names the agent."""


def real_array(values: object, copy: bool = False) -> np.ndarray:
    """``values`` as a float array (a new one if ``copy``), or ``TypeError``
    (``ValueError`` if ragged) for what is not real numbers: numpy's float conversion
    would parse text ("1"), drop an imaginary part, or take bools and objects."""
    arr = np.asarray(values)
    if arr.dtype.kind == "O" and all(_is_real(v) for v in arr.flat):  # Fraction, Decimal, ...
        return arr.astype(float)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"not real numbers (dtype {arr.dtype})")
    return arr.astype(float, copy=copy)


def _is_real(value: object) -> bool:
    return isinstance(value, (numbers.Real, decimal.Decimal)) and not isinstance(value, bool)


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


def check_above(name: str, value: object, low: float, high: float) -> float:
    """Check ``low < value <= high`` and finiteness: a range open at ``low``."""
    v = check_finite(name, value)
    if not low < v <= high:
        raise ConfigError(f"{name} must be in ({low}, {high}], got {value!r}")
    return v


def check_positive(name: str, value: object) -> float:
    v = check_finite(name, value)
    if v <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return v


def check_body(name: str, value: object, floor: float) -> float:
    """A positive mass or inertia, and at least ``floor``: far below any payload here, but
    above what MuJoCo compiles (it refuses bodies lighter than mjMINVAL, 1e-15)."""
    v = check_positive(name, value)
    if v < floor:
        raise ConfigError(f"{name} must be > 0 and at least {floor:g}, got {value!r}")
    return v


def check_int_range(name: str, value: object, low: int, high: int | None = None) -> int:
    """An integer in ``[low, high]``; ``high`` None: no upper bound."""
    allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be an integer {allowed}, got {value!r}")
    if int(value) < low or (high is not None and int(value) > high):
        raise ConfigError(f"{name} must be an integer {allowed}, got {value!r}")
    return int(value)


def check_multiple(name: str, value: float, base_name: str, base: float) -> float:
    """``value`` a whole multiple of ``base`` (to 1e-9 of the ratio: floats such as 0.01 / 0.002)."""
    ratio = value / base
    if abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(f"{name} must be a whole multiple of {base_name}={base}, got {value}")
    return value


def check_bool(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{name} must be true or false, got {value!r}")
    return value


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
    unknown = sorted(set(data) - known, key=repr)  # repr: keys of mixed types still sort
    if unknown:
        raise ConfigError(f"unknown {what} key(s) {unknown}; allowed keys: {sorted(known)}")
    missing = [f.name for f in fields if f.name not in data and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{what} is missing the key(s) {missing}")


def valid(check: Callable[..., object], *bounds: object) -> dict:
    """Field metadata: ``coerce_fields`` calls ``check(name, value, *bounds)`` on the field."""
    return {"check": lambda name, value: check(name, value, *bounds)}


@functools.cache
def _hints(cls: type) -> dict[str, object]:
    return typing.get_type_hints(cls)


def checked(prefix: str) -> Callable[[type], type]:
    """Class decorator: a frozen dataclass whose ``__post_init__`` is ``coerce_fields``,
    naming its fields ``prefix + field`` (e.g. "schedule[]." for a leg of the schedule)."""
    def wrap(cls: type) -> type:
        cls.__post_init__ = lambda self: coerce_fields(self, prefix)
        return dataclasses.dataclass(frozen=True)(cls)
    return wrap


def coerce_fields(obj: object, prefix: str = "", skip: tuple[str, ...] = ()) -> None:
    """Give each field of the frozen dataclass ``obj`` (but those in ``skip``) its annotated
    type, then run the field's ``valid(...)`` check, naming it ``prefix + field``.

    Nested dataclasses may come as dicts of their fields and tuples as lists (JSON,
    keyword arguments); anything else of the wrong kind is a ``ConfigError``. A scalar
    field without a ``valid`` check gets its type checked here.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        if f.name in skip:
            continue
        name = prefix + f.name
        value = convert(hints[f.name], getattr(obj, f.name), name, scalars="check" not in f.metadata)
        object.__setattr__(obj, f.name, value)
        if "check" in f.metadata:
            f.metadata["check"](name, value)


def _scalar(tp: object, value: object, name: str) -> object:
    if tp is float:
        check_finite(name, value)
    elif tp is int and (isinstance(value, bool) or not isinstance(value, numbers.Integral)):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    elif tp is bool:
        check_bool(name, value)
    elif tp is str and not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {value!r}")
    return value


def convert(tp: object, value: object, name: str, scalars: bool = False) -> object:
    """``value`` as the type ``tp``: a dataclass (from a dict of its fields), ``X | None``,
    a tuple (from a list) of numbers, of integers or of dataclasses. ``scalars``: also
    check a float, int, bool or str; otherwise they pass through, for the field's check."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (types.UnionType, typing.Union):
        if value is None:
            return None
        tp = next(a for a in args if a is not type(None))
        args = typing.get_args(tp)
    if tp in (float, int, bool, str):
        return _scalar(tp, value, name) if scalars else value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        keys = [f.name for f in dataclasses.fields(tp)]
        if not isinstance(value, dict):
            raise ConfigError(f"{name} must be an object with keys {keys}, got {value!r}")
        check_fields(name, value, tp)
        return tp(**value)
    if typing.get_origin(tp) is not tuple:
        return value
    each = args[0] if args[-1] is Ellipsis else None
    if dataclasses.is_dataclass(each):
        what = f"a list of objects with keys {[f.name for f in dataclasses.fields(each)]}"
    elif each is None:
        what = f"a list of {len(args)} {'numbers' if set(args) <= {float, int} else 'items'}"
    else:
        what = "a list of numbers" if each in (float, int) else "a list"
    if isinstance(value, str | bytes | dict) or not isinstance(value, typing.Iterable):
        raise ConfigError(f"{name} must be {what}, got {value!r}")
    items = tuple(value)
    if each is None:
        if len(items) != len(args):
            raise ConfigError(f"{name} must be {what}, got {value!r}")
        return tuple(_item(t, v, name) for t, v in zip(args, items, strict=True))
    return tuple(_item(each, v, f"{name}[]" if each not in (float, int) else name) for v in items)


def _item(tp: object, value: object, name: str) -> object:
    """One entry of a tuple: a float or an integer (checked; 2.0 is the integer 2), or
    anything ``convert`` takes."""
    if tp is float:
        return check_finite(name, value)
    if tp is int:
        if check_finite(name, value) != int(value):  # a float like 2.0 passes, as int()
            raise ConfigError(f"{name} must be a list of integers, got {value!r}")
        return int(value)
    return convert(tp, value, name, scalars=True)
