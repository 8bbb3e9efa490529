"""Config dataclasses <-> plain dicts (checkpoints, JSON) <-> command-line flags (DESIGN §9).

Supported field types: bool, int, float, str, ``X | None`` of those, tuples of them
(``tuple[int, ...]`` or fixed length) and nested config dataclasses (flattened to
``--outer-inner`` flags).
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from typing import Any, TypeVar

from learning.errors import LearningError

T = TypeVar("T")
_SCALARS = (bool, int, float, str)


def to_dict(cfg: Any) -> dict[str, Any]:
    """A config dataclass as a JSON-ready dict (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            v = to_dict(v)
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return rest[0], True
    return tp, False


def _coerce(tp: Any, value: Any, where: str) -> Any:
    tp, optional = _strip_optional(tp)
    if value is None:
        if optional:
            return None
        raise LearningError(f"{where} must not be None")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise LearningError(f"{where} must be a dict for {tp.__name__}, got {type(value).__name__}")
        return from_dict(tp, value, where)
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise LearningError(f"{where} must be a list, got {value!r}")
        elem = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        if len(elem) != len(value):
            raise LearningError(f"{where} must have {len(elem)} items, got {len(value)}: {value!r}")
        return tuple(_coerce(t, v, f"{where}[{i}]") for i, (t, v) in enumerate(zip(elem, value)))
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp in _SCALARS and not isinstance(value, tp):
        raise LearningError(f"{where} must be {tp.__name__}, got {value!r}")
    return value


def from_dict(cls: type[T], d: dict[str, Any], where: str | None = None) -> T:
    """Builds ``cls`` from ``to_dict`` output; unknown keys are an error (naming the valid ones)."""
    where = where or cls.__name__
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise LearningError(f"{where}: unknown fields {unknown}; valid fields are {names}")
    kwargs = {k: _coerce(hints[k], v, f"{where}.{k}") for k, v in d.items()}
    return cls(**kwargs)


def add_arguments(parser: argparse.ArgumentParser, cls: type, prefix: str = "", base: Any = None) -> None:
    """Adds one ``--flag`` per field of ``cls``, its help from the field's ``help`` metadata, its
    valid values from ``choices``, the default of ``base`` (default: ``cls()``) shown. Flags not
    given stay None, so ``from_args`` keeps the dataclass defaults."""
    hints = typing.get_type_hints(cls)
    base = base if base is not None else cls()
    for f in dataclasses.fields(cls):
        tp, _ = _strip_optional(hints[f.name])
        name = f"{prefix}{f.name}".replace("_", "-")
        default = getattr(base, f.name)
        if dataclasses.is_dataclass(tp):
            add_arguments(parser, tp, prefix=f"{prefix}{f.name}_", base=default)
            continue
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        helptext = f.metadata.get("help", "") + ("" if shown in (None, "") else f" (default: {shown})")
        kwargs: dict[str, Any] = {"default": None, "help": helptext.strip().replace("%", "%%")}  # argparse % format
        if "choices" in f.metadata:
            kwargs["choices"] = list(f.metadata["choices"])
        elif tp is not bool:  # the field's own name, not the prefixed flag's, for each value
            kwargs["metavar"] = f.name.upper()
        if tp is bool:
            parser.add_argument(f"--{name}", action=argparse.BooleanOptionalAction, **kwargs)
        elif typing.get_origin(tp) is tuple:
            args = typing.get_args(tp)
            nargs: int | str = "+" if len(args) == 2 and args[1] is Ellipsis else len(args)
            parser.add_argument(f"--{name}", type=args[0], nargs=nargs, **kwargs)
        else:
            parser.add_argument(f"--{name}", type=tp, **kwargs)


def from_args(cls: type[T], ns: argparse.Namespace, base: T | None = None, prefix: str = "") -> T:
    """``cls`` from parsed ``add_arguments`` flags, over ``base`` (default: ``cls()``)."""
    base = base if base is not None else cls()
    hints = typing.get_type_hints(cls)
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        tp, _ = _strip_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            changes[f.name] = from_args(tp, ns, getattr(base, f.name), prefix=f"{prefix}{f.name}_")
            continue
        v = getattr(ns, f"{prefix}{f.name}", None)
        if v is not None:
            changes[f.name] = tuple(v) if isinstance(v, list) else v
    return dataclasses.replace(base, **changes)  # type: ignore[type-var]
