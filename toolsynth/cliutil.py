"""CLI flags generated from config dataclasses (DESIGN §9: no hand-written parsers).

Each field becomes ``--field-name``; nested config dataclasses flatten to ``--outer-inner``
flags. A field's help text is its ``help`` metadata or else its line in the class docstring's
``Attributes:`` section, its valid values its ``choices`` metadata or the ``choices`` given;
types come from the annotations (bool fields become on/off switches, tuples take several
values). Flags that are not given parse to None, so ``dataclass_from_args`` keeps the defaults
of the class, or of a ``base`` instance (``toolsynth train --tiny``).
Also the checks and the lock of ``--out``, JSON-object flags (``json_object``), the command line that results record (``command_line``)
and a Ctrl-C that stops a command wherever it lands (``reliable_interrupts``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import os
import re
import shlex
import signal
import sys
import tempfile
import threading
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


def _field_docs(cls: type) -> dict[str, str]:
    doc = cls.__doc__ or ""
    fields = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else None
    out: dict[str, str] = {}
    current = None
    for line in doc.splitlines():
        m = re.match(r"\s+(\w+(?:, \w+)*): (.*)", line)
        if m and fields is not None and not set(map(str.strip, m.group(1).split(","))) <= fields:
            m = None  # a continuation line that reads "word: ..." ("given: the checkpoints' own")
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


def _without_none(tp: Any) -> Any:
    """``X`` of ``X | None``; other types unchanged."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return tp


def _default(f: dataclasses.Field, base: Any) -> Any:
    """The value a flag not given keeps: ``base``'s, else the field's default (MISSING: required)."""
    if base is not None:
        return getattr(base, f.name)
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


_VALUE_TYPES = (int, float, str, Path)


def _values(tp: Any, where: str) -> tuple[Any, int | str | None]:
    """The type of each value of a flag of field type ``tp`` and its argparse ``nargs`` (None: one)."""
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        several = len(args) == 2 and args[1] is Ellipsis  # tuple[X, ...]
        elems = args[:1] if several else args
        if len(set(elems)) == 1 and elems[0] in _VALUE_TYPES:
            return elems[0], "+" if several else len(args)
    elif tp in _VALUE_TYPES:
        return tp, None
    raise TypeError(f"{where}: no command-line flag for a field of type {tp}; flags take bool, "
                    f"{', '.join(t.__name__ for t in _VALUE_TYPES)}, an optional one of those or a tuple of one of them")


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type, choices: dict[str, list] | None = None,
                       base: Any = None, prefix: str = "") -> None:
    """Adds one flag per init field of ``cls`` (of nested configs too), the defaults of ``base``
    (default: the class's) shown in its help; fields without a default are required flags. A
    field's valid values come from its ``choices`` metadata or from ``choices``, not both."""
    docs = _field_docs(cls)
    hints = typing.get_type_hints(cls)
    choices = choices or {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        where = f"{cls.__name__}.{f.name}"
        tp = _without_none(hints[f.name])
        default = _default(f, base)
        if dataclasses.is_dataclass(tp):
            if tp is not hints[f.name] or default is dataclasses.MISSING:
                raise TypeError(f"{where}: a nested config needs a default instance (not None) to take flags")
            add_dataclass_args(parser, tp, base=default, prefix=f"{prefix}{f.name}_")
            continue
        required = default is dataclasses.MISSING
        help_ = f.metadata.get("help") or docs.get(f.name, "")
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        if not required and shown not in (None, ""):
            help_ += f" (default: {shown})"
        kwargs: dict[str, Any] = {"default": None, "dest": f"{prefix}{f.name}", "required": required,
                                  "help": help_.strip().replace("%", "%%")}  # argparse formats help with %
        if "choices" in f.metadata and f.name in choices:
            raise TypeError(f"{where}: valid values given twice, in the field's metadata and as choices")
        valid = f.metadata.get("choices", choices.get(f.name))
        if valid is not None:
            kwargs["choices"] = list(valid)
        flag = "--" + f"{prefix}{f.name}".replace("_", "-")
        if tp is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
            continue
        value, nargs = _values(tp, where)
        # each value is named after the field, not the prefixed flag; several values not after
        # their choices, which the usage line would repeat
        if valid is None:
            kwargs["metavar"] = f.name.upper()
        elif nargs is not None:
            kwargs["metavar"] = f.name.upper().removesuffix("S")
        parser.add_argument(flag, type=value, nargs=nargs, **kwargs)


def dataclass_from_args(cls: type[T], args: argparse.Namespace, base: T | None = None, prefix: str = "") -> T:
    """``cls`` from the flags ``add_dataclass_args`` added, over ``base`` (default: the class's
    defaults): the flags given replace its values (lists become tuples)."""
    hints = typing.get_type_hints(cls)
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not f.init:
            continue
        tp = _without_none(hints[f.name])
        if dataclasses.is_dataclass(tp):
            nested = _default(f, base)
            changes[f.name] = dataclass_from_args(tp, args, nested, prefix=f"{prefix}{f.name}_")
            continue
        v = getattr(args, f"{prefix}{f.name}", None)
        if v is not None:
            changes[f.name] = tuple(v) if isinstance(v, list) else v
    return dataclasses.replace(base, **changes) if base is not None else cls(**changes)  # type: ignore[type-var]


class OutPathError(ValueError):
    """An ``--out`` path that cannot take the command's output."""


def check_out(path: Path, kind: str, flag: str = "--out") -> None:
    """Raises ``OutPathError`` before any work when the path of ``flag`` cannot be written: ``kind``
    ``dir`` (a folder the command creates or fills) or ``file`` (one file, its folder created if missing)."""
    path = Path(path)
    if kind == "dir" and path.exists() and not path.is_dir():
        raise OutPathError(f"{flag} {path}: exists and is not a directory; give a new or existing folder")
    if kind == "file" and path.is_dir():
        raise OutPathError(f"{flag} {path}: is a directory; give the path of the file to write")
    for parent in [path, *path.parents] if kind == "dir" else path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutPathError(f"{flag} {path}: {parent} is a file, not a directory")
            try:  # the folder the output goes in, or would be created in, takes files
                tempfile.TemporaryFile(dir=parent).close()
            except OSError as exc:
                raise OutPathError(f"{flag} {path}: cannot write in {parent} ({exc.strerror or exc})") from None
            break


#: The file in an output folder whose lock a command holds while it writes there (``lock_out``).
LOCK_FILE = ".toolsynth.lock"
_held: dict[Path, int] = {}
_created: dict[Path, Path] = {}  # a locked folder: the highest folder lock_out created for it


def lock_out(path: Path, command: str, flag: str = "--out") -> None:
    """Takes the lock of output folder ``path`` (created if missing) until ``release_out_locks``.

    A second command given the same folder stops at once with ``OutPathError`` instead of
    interleaving its writes (shards, checkpoints, a resumable evaluation) with the first's. The
    lock is the OS's (``flock``), so it ends with the process however that ends, a kill included,
    and never outlives it. On a file system without ``flock`` the command runs unlocked, with a
    warning. Taking a lock already held here does nothing.
    """
    import fcntl

    path = Path(path).resolve()
    if path in _held:
        return
    top = next((p for p in reversed([path, *path.parents]) if not p.exists()), None)
    path.mkdir(parents=True, exist_ok=True)
    fd = os.open(path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 300, 0).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise OutPathError(f"{flag} {path}: {holder} is writing there; wait for it to end or give another "
                           f"folder") from None
    except OSError as exc:
        os.close(fd)
        logging.getLogger(__name__).warning("%s %s: cannot lock it (%s); a second command writing there would "
                                            "not be stopped", flag, path, exc.strerror or exc)
        return
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{command} (pid {os.getpid()})".encode(), 0)
    _held[path] = fd
    if top is not None:
        _created[path] = top


def release_out_locks(keep: frozenset[Path] = frozenset()) -> None:
    """Ends the locks ``lock_out`` took in this process, but those in ``keep``. A folder it
    created, with the folders above it that it created, is removed when nothing else was
    written there: a command refused before any work leaves nothing. Elsewhere the lock file
    stays, emptied (removing it would race a command waiting to open it)."""
    for path in [p for p in _held if p not in keep]:
        fd, top = _held.pop(path), _created.pop(path, None)
        try:
            if top is not None and [p.name for p in path.iterdir()] == [LOCK_FILE]:
                (path / LOCK_FILE).unlink()
                folder = path
                while True:  # up to the highest folder it made; rmdir keeps one written to since
                    folder.rmdir()
                    if folder == top:
                        break
                    folder = folder.parent
        except OSError:
            pass  # the folder was moved, filled or removed meanwhile: nothing of it to tidy
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)  # a lock file left behind names no process that has ended
            os.close(fd)


@contextlib.contextmanager
def out_locks():
    """The scope of a command: the locks ``lock_out`` takes inside it end when it ends."""
    before = frozenset(_held)
    try:
        yield
    finally:
        release_out_locks(keep=before)


#: [s] How long a Ctrl-C that could not stop the command where it landed waits to be sent again.
INTERRUPT_RETRY = 0.05


def _interrupt_again() -> None:
    retry = threading.Timer(INTERRUPT_RETRY, signal.raise_signal, (signal.SIGINT,))
    retry.daemon = True
    retry.start()


def _inside_import(frame: types.FrameType | None) -> bool:
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _sigint(signum: int, frame: types.FrameType | None) -> None:
    if _inside_import(frame):
        _interrupt_again()
        return
    raise KeyboardInterrupt


@contextlib.contextmanager
def reliable_interrupts():
    """Within it a Ctrl-C stops the command wherever it lands.

    Python's own handler raises KeyboardInterrupt in whatever code runs, and some code drops it:
    trimesh imports its optional parts inside ``except BaseException``, a pybind11 module (mujoco's)
    turns it into an ImportError with a traceback, and Python itself only prints one raised in a
    weakref callback or a finaliser ("Exception ignored in ..."). The command then ran on. Here a
    Ctrl-C inside an import, or one dropped as unraisable, is sent again ``INTERRUPT_RETRY``
    later; anywhere else it raises KeyboardInterrupt at once. Outside the main thread, and where
    SIGINT is ignored (a job a script started in the background), it does nothing.
    """
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        yield
        return
    previous_hook = sys.unraisablehook

    def unraisable(info) -> None:
        if issubclass(info.exc_type, KeyboardInterrupt):
            _interrupt_again()
        else:
            previous_hook(info)

    previous = signal.signal(signal.SIGINT, _sigint)
    sys.unraisablehook = unraisable
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = previous_hook


def json_object(value: str, flag: str, error: type[Exception] = ValueError, forms: str = "") -> dict[str, Any]:
    """The JSON object of a flag given as a ``.json`` file or as the object itself; anything else
    raises ``error`` naming the flag, the value and the forms it takes (``forms``: more of them)."""
    expected = f"a .json file or an inline JSON object{forms}"
    is_file = os.path.isfile(value)  # False, not an error, for inline JSON longer than a file name may be
    if os.path.isdir(value):
        raise error(f"{flag} {value}: a folder; give {expected}")
    if value.endswith(".json") and not is_file:
        raise error(f"{flag} {value}: no such file; give {expected}")
    try:
        data = json.loads(Path(value).read_text() if is_file else value)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{flag} {value[:80]!r}: not valid JSON ({exc}); give {expected}") from exc
    if not isinstance(data, dict):
        raise error(f"{flag} must hold a JSON object of the spec's fields, got {type(data).__name__} {value[:60]!r}")
    return data


def spec_from_json(cls: type, value: str, flag: str, error: type[Exception] = ValueError, forms: str = ""):
    """``cls.from_dict`` of ``json_object(value, flag, ...)``; a spec it refuses raises ``error``
    naming the flag and its file (or "inline JSON") before what is wrong."""
    data = json_object(value, flag, error, forms)
    try:
        return cls.from_dict(data)
    except ValueError as exc:  # sim.specs.SpecError
        source = value if os.path.isfile(value) else "inline JSON"
        raise error(f"{flag} {source}: {exc}") from None


def command_line(argv: list[str] | None = None) -> str:
    """``python`` and ``argv`` (default ``sys.argv``) as one shell-quoted line, the command a
    result file records: pasted back into a shell it runs the same, empty arguments included."""
    return shlex.join(["python", *(sys.argv if argv is None else argv)])
