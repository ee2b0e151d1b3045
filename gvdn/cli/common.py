"""Shared CLI plumbing: config dataclasses as flags, and one-line errors for user mistakes."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import os
import signal
import sys
import types
import typing
import warnings
from collections.abc import Callable
from typing import Any

from tqdm import tqdm

from gvdn.errors import GvdnError


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a bad argument is one ``error:`` line (with a pointer to ``--help``), not the usage block,
    and a description taken from a docstring is shown without its markup."""

    def __init__(self, *args: Any, description: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, description=description.replace("``", "") if description else description, **kwargs)

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def progress_bar(**kwargs: Any) -> tqdm:
    """``tqdm(**kwargs)``, drawn only on a terminal (redirected to a log, a bar is a flood of carriage
    returns) and built with Ctrl-C held off: pressed while tqdm builds itself, it would leave a
    half-made bar whose finalizer prints a traceback; held, it arrives as soon as the bar exists."""
    stream = kwargs.get("file") or sys.stderr
    kwargs["disable"] = bool(kwargs.get("disable")) or not _is_terminal(stream)
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        return tqdm(**kwargs)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def _is_terminal(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def field_docs(cls: type) -> dict[str, str]:
    """The docstring written under each field of a dataclass (the CleanRL/tyro convention)."""
    try:
        tree = ast.parse(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    docs, body = {}, tree.body[0].body  # type: ignore[attr-defined]
    for node, nxt in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.replace("``", "").split())  # help has no markup
    return docs


def optional_float(text: str) -> float | None:
    """A number, or ``none``/``off`` for None (the flag's default behaviour)."""
    if text.lower() in ("none", "off"):
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or none, got {text!r}") from None


def add_dataclass_flags(parser: argparse.ArgumentParser, cls: type, *, skip: tuple[str, ...] = (),
                        only: tuple[str, ...] | None = None, choices: dict[str, list[str]] | None = None) -> None:
    """One ``--kebab-case`` flag per field (or per field in ``only``), typed from the annotation, help
    from its docstring; ``choices`` lists a string field's allowed values.

    Defaults are suppressed, so ``dataclass_overrides`` sees only what the user typed.
    """
    docs, hints = field_docs(cls), typing.get_type_hints(cls)
    group = parser.add_argument_group(f"{cls.__name__} (defaults shown)")
    for f in dataclasses.fields(cls):
        if f.name in skip or (only is not None and f.name not in only):
            continue
        hint, flag = hints[f.name], "--" + f.name.replace("_", "-")
        kwargs: dict[str, Any] = {"default": argparse.SUPPRESS, "dest": f.name,
                                  "help": f"{docs.get(f.name, '')} [default: {f.default}]".replace("%", "%%")}
        origin = typing.get_origin(hint)
        if choices and f.name in choices:
            kwargs["choices"] = list(choices[f.name])
        elif hint is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif origin is typing.Literal:
            kwargs["choices"] = list(typing.get_args(hint))
        elif origin in (typing.Union, types.UnionType):
            kwargs["type"] = optional_float
            kwargs["metavar"] = "FLOAT|none"
        else:
            kwargs["type"] = hint
        group.add_argument(flag, **kwargs)


def dataclass_overrides(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in vars(args).items() if k in names}


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def run_cli(run: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """A CLI's ``main``: call its ``run``; a ``GvdnError`` or an OS error becomes ``error: ...`` on stderr and exit 2,
    warnings print as ``warning: ...`` lines, and an abort by Ctrl-C exits 130 without a traceback."""
    previous = warnings.showwarning
    warnings.showwarning = _one_line_warning
    try:
        return run(argv)
    except KeyboardInterrupt:
        print("error: aborted by Ctrl-C", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (``... | head``): stop quietly, as a Unix tool does
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except GvdnError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("error: out of memory: train fewer runs at once or use smaller sizes", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = previous
