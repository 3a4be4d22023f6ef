"""Typed parameter records shared by both models (``common.records``).

A record is a frozen dataclass whose fields carry their meaning, units and
admissible range in ``metadata``.  ``from_dict`` refuses unknown keys and
out-of-range values with one message naming every problem, so a typo in a
case file is an error before anything is computed or written.

    @dataclasses.dataclass(frozen=True)
    class Physics(Record):
        delta: float = param(1.5, "control parameter δ0", range=(0, 2))
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
import warnings
from collections.abc import Mapping
from typing import Any, ClassVar


class ConfigError(ValueError):
    """Bad input: unknown keys, wrong types or out-of-range values."""


def param(default, doc: str, *, units: str = "", range=None, choices=None, open_low=False):
    """A record field with its documentation and admissible values.

    ``range=(lo, hi)`` bounds a number (``None`` for an open side; ``open_low``
    excludes ``lo`` itself); ``choices`` lists the admissible strings.
    """
    meta = {"doc": doc, "units": units, "range": range, "choices": choices, "open_low": open_low}
    if isinstance(default, (list, dict, Record)):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _check_value(name: str, value, f: dataclasses.Field, hint) -> tuple[Any, list[str]]:
    meta = f.metadata
    errors: list[str] = []
    origin = typing.get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, [f"{name}: expected a number, got {value!r}"]
        value = float(value)
        if not math.isfinite(value):
            return value, [f"{name}: must be finite, got {value!r}"]
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return value, [f"{name}: expected an integer, got {value!r}"]
    elif hint is bool:
        if not isinstance(value, bool):
            return value, [f"{name}: expected true or false, got {value!r}"]
    elif hint is str:
        if not isinstance(value, str):
            return value, [f"{name}: expected a string, got {value!r}"]
    elif origin is tuple:
        if not isinstance(value, (list, tuple)):
            return value, [f"{name}: expected a list, got {value!r}"]
        value = tuple(value)
    rng = meta.get("range")
    if rng is not None and isinstance(value, (int, float)):
        lo, hi = rng
        if lo is not None and (value < lo or (meta.get("open_low") and value == lo)):
            bound = ">" if meta.get("open_low") else "≥"
            errors.append(f"{name}: {value!r} is below its range ({bound} {lo})")
        if hi is not None and value > hi:
            errors.append(f"{name}: {value!r} is above its range (≤ {hi})")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        errors.append(f"{name}: {value!r} is not one of {list(choices)}")
    return value, errors


class Record:
    """Base of the frozen parameter dataclasses.

    ``renamed`` (a class attribute, old key → new key) keeps a renamed field readable
    under its old key, with a deprecation warning (``FutureWarning``: shown by default).
    """

    renamed: ClassVar[dict[str, str]] = {}

    @classmethod
    def _collect(cls, data: Mapping, where: str) -> tuple[dict, list[str]]:
        if not isinstance(data, Mapping):
            return {}, [f"{where or 'input'}: expected a table, got {data!r}"]
        old = [k for k in cls.renamed if k in data]
        for key in old:
            new = cls.renamed[key]
            name = f"{where}." if where else ""
            if new in data:
                return {}, [f"{name}{key} and {name}{new} both given ({key} is the old "
                            f"name of {new})"]
            warnings.warn(f"{name}{key} is deprecated; write {name}{new}", FutureWarning,
                          stacklevel=4)
        if old:
            data = {cls.renamed.get(k, k): v for k, v in data.items()}
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        errors = []
        unknown = sorted(set(data) - set(fields))
        if unknown:
            errors.append(
                f"{where or 'input'}: unknown key(s) {unknown}; allowed: {sorted(fields)}"
            )
        kwargs = {}
        for key, value in data.items():
            if key not in fields:
                continue
            name = f"{where}.{key}" if where else key
            hint = hints[key]
            if isinstance(hint, type) and issubclass(hint, Record):
                sub, errs = hint._collect(value, name)
                errors += errs
                if not errs:
                    kwargs[key] = hint(**sub)
                    try:  # a nested record's own cross-field checks
                        kwargs[key].validate()
                    except ConfigError as exc:
                        errors.append(f"{name}: {exc}")
                continue
            value, errs = _check_value(name, value, fields[key], hint)
            errors += errs
            kwargs[key] = value
        # Defaults are checked too: a record must never hold an inadmissible value.
        for key, f in fields.items():
            if key in data or isinstance(hints[key], type) and issubclass(hints[key], Record):
                continue
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            _, errs = _check_value(f"{where}.{key}" if where else key, default, f, hints[key])
            errors += errs
        return kwargs, errors

    @classmethod
    def from_dict(cls, data: Mapping, where: str = ""):
        kwargs, errors = cls._collect(data, where)
        if errors:
            raise ConfigError("invalid parameters:\n  " + "\n  ".join(errors))
        obj = cls(**kwargs)
        obj.validate()
        return obj

    @classmethod
    def from_toml(cls, path):
        with open(path, "rb") as fh:
            try:
                data = tomllib.load(fh)
            except tomllib.TOMLDecodeError as exc:
                raise ConfigError(f"{path}: not valid TOML: {exc}") from None
        return cls.from_dict(data)

    def validate(self) -> None:
        """Cross-field checks; subclasses raise ConfigError."""

    def replace(self, **changes):
        """A copy with some fields changed, validated like ``from_dict``."""
        changes = {k: v.to_dict() if isinstance(v, Record) else v for k, v in changes.items()}
        return type(self).from_dict({**self.to_dict(), **changes})

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if isinstance(value, Record) else (
                list(value) if isinstance(value, tuple) else value)
        return out

    def flat(self, prefix: str = "") -> dict:
        """Dotted keys to scalars, for HDF5 attributes and JSON headers."""
        out = {}
        for key, value in self.to_dict().items():
            sub = getattr(self, key)
            if isinstance(sub, Record):
                out.update(sub.flat(f"{prefix}{key}."))
            else:
                out[f"{prefix}{key}"] = value
        return out

    @classmethod
    def describe(cls, prefix: str = "") -> str:
        """Markdown table of the fields: key, default, units, range, meaning."""
        hints = typing.get_type_hints(cls)
        rows = []
        for f in dataclasses.fields(cls):
            hint = hints[f.name]
            if isinstance(hint, type) and issubclass(hint, Record):
                rows.append(hint.describe(f"{prefix}{f.name}.").strip().split("\n", 2)[-1])
                continue
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            m = f.metadata
            rng = m.get("range")
            admissible = (str(list(m["choices"])) if m.get("choices")
                          else f"[{rng[0]}, {rng[1]}]" if rng else "")
            rows.append(f"| `{prefix}{f.name}` | `{default!r}` | {m.get('units', '')} | "
                        f"{admissible} | {m.get('doc', '')} |")
        head = "| key | default | units | admissible | meaning |\n|---|---|---|---|---|"
        return head + "\n" + "\n".join(rows)
