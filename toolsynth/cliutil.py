"""CLI flags generated from config dataclasses (DESIGN §9: no hand-written parsers).

Each field becomes ``--field-name``; its help text is the field's ``help`` metadata or else its
line in the class docstring's ``Attributes:`` section; types come from the annotations (bool
fields become on/off switches). Nested configs with an overlay of given flags are
``learning.config``'s (``toolsynth train``).
Also the command line that results record (``command_line``).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import shlex
import sys
import typing
from pathlib import Path
from typing import Any


def _field_docs(cls: type) -> dict[str, str]:
    doc = cls.__doc__ or ""
    out: dict[str, str] = {}
    current = None
    for line in doc.splitlines():
        m = re.match(r"\s+(\w+(?:, \w+)*): (.*)", line)
        if m:
            names = [n.strip() for n in m.group(1).split(",")]
            for n in names:
                out[n] = m.group(2).strip()
            current = names
        elif current and line.strip() and line.startswith(" " * 8):
            for n in current:
                out[n] += " " + line.strip()
        else:
            current = None
    # "a: ...; b: ..." documents two fields on one line ("; default: ..." is part of a text); the
    # docstrings' ``code`` marks are plain text in --help
    for k, v in list(out.items()):
        ends = [m.start() for m in re.finditer(r";\s*(\w+): ", v) if m.group(1) in out]
        out[k] = v[:ends[0] if ends else None].replace("``", "")
    return out


def _scalar_type(tp: Any) -> Any:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, getattr(__import__("types"), "UnionType", None)) and args:
        return _scalar_type(args[0])
    if typing.get_origin(tp) is tuple:
        return typing.get_args(tp)[0]
    return tp


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type, choices: dict[str, list] | None = None) -> None:
    """Adds one flag per dataclass field of ``cls``, its help from the class docstring's ``Attributes``."""
    docs = _field_docs(cls)
    hints = typing.get_type_hints(cls)
    choices = choices or {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp = _scalar_type(hints[f.name])
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        default = None if required else (f.default if f.default is not dataclasses.MISSING else f.default_factory())
        help_ = f.metadata.get("help") or docs.get(f.name, "")
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        if not required and shown not in (None, ""):
            help_ += f" (default: {shown})"
        kwargs: dict[str, Any] = {"help": help_}
        if f.name in choices:
            kwargs["choices"] = choices[f.name]
        flag = "--" + f.name.replace("_", "-")
        if tp is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, **kwargs)
        elif tuple in (typing.get_origin(a) for a in (hints[f.name], *typing.get_args(hints[f.name]))):
            if f.name in choices:  # not the choices, repeated for every value in the usage line
                kwargs["metavar"] = f.name.upper().removesuffix("S")
            parser.add_argument(flag, type=tp, nargs="+", default=default, required=required, **kwargs)
        else:
            conv = tp if tp in (int, float, str, Path) else str
            parser.add_argument(flag, type=conv, default=default, required=required, dest=f.name, **kwargs)


def dataclass_from_args(cls: type, args: argparse.Namespace) -> Any:
    """``cls`` from the flags ``add_dataclass_args`` added (lists become tuples)."""
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if f.init and hasattr(args, f.name)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


class OutPathError(ValueError):
    """An ``--out`` path that cannot take the command's output."""


def check_out(path: Path, kind: str) -> None:
    """Raises ``OutPathError`` before any work when ``--out`` cannot be written: ``kind`` ``dir`` (a
    folder the command creates or fills) or ``file`` (one file, its folder created if missing)."""
    path = Path(path)
    if kind == "dir" and path.exists() and not path.is_dir():
        raise OutPathError(f"--out {path}: exists and is not a directory; give a new or existing folder")
    if kind == "file" and path.is_dir():
        raise OutPathError(f"--out {path}: is a directory; give the path of the file to write")
    for parent in [path, *path.parents] if kind == "dir" else path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutPathError(f"--out {path}: {parent} is a file, not a directory")
            break


def command_line(argv: list[str] | None = None) -> str:
    """``python`` and ``argv`` (default ``sys.argv``) as one shell-quoted line, the command a
    result file records: pasted back into a shell it runs the same, empty arguments included."""
    return shlex.join(["python", *(sys.argv if argv is None else argv)])
