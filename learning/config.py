"""Config dataclasses <-> plain dicts (checkpoints, JSON; DESIGN §9). Their command-line flags
are ``toolsynth.cliutil``'s.

Supported field types: bool, int, float, str, ``X | None`` of those, tuples of them
(``tuple[int, ...]`` or fixed length) and nested config dataclasses.
"""

from __future__ import annotations

import dataclasses
import json
import re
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


def field_defaults(cls: type) -> dict[str, Any]:
    """The defaults of ``cls``'s fields that have one, in JSON form (tuples as lists, paths as
    text): what a run recorded before a field existed stands for, when it is resumed."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    out = {k: to_dict(v) if dataclasses.is_dataclass(v) else v for k, v in out.items()}
    return json.loads(json.dumps(out, default=str))


def _flag_prefixes(cls: type, prefix: str = "") -> dict[str, str]:
    """{config class name: the prefix of its fields' flags} for ``cls`` and the configs nested in
    it, as ``toolsynth.cliutil`` names them (``TrainConfig.model.task_encoder.norm`` is
    ``--model-task-encoder-norm``)."""
    out = {cls.__name__: prefix}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out |= _flag_prefixes(hints[f.name], f"{prefix}{f.name}_")
    return out


def as_flags(exc: LearningError, config: str | type = "ImagineConfig") -> LearningError:
    """``exc`` with the ``<config>.field`` names in its message said as the command-line flags
    (``--field``) that set them, for commands that check their settings up front. ``config``, a
    class name, or a config dataclass whose nested configs' fields are named too."""
    prefixes = {config: ""} if isinstance(config, str) else _flag_prefixes(config)
    names = "|".join(map(re.escape, prefixes))
    return LearningError(re.sub(rf"\b({names})\.(\w+)",
                                lambda m: "--" + (prefixes[m[1]] + m[2]).replace("_", "-"), str(exc)))
