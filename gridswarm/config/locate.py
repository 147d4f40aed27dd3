"""Where each field of a scenario sits in its TOML text: dotted field path → (line, column).

`tomllib` gives values but no positions, and tomlkit keeps formatting but no offsets either, so this is a small
scanner over text that `tomllib` has already accepted. It knows table headers (``[a.b]``), arrays of tables
(``[[timeline]]`` → ``timeline.0``, ``timeline.1`` …), dotted keys, inline tables, arrays (``down.1``), comments
and the four string forms — enough to find every key; it never raises (a surprise ends the scan with what it has).

A field path is the one pydantic reports, joined with dots (``net.links.0.loss``). A path with no entry of its
own (a missing field) is placed at its nearest ancestor: the header of its table, or line 1 for the root table.
"""

from __future__ import annotations

import bisect
import contextlib
import re
import tomllib
from collections.abc import Sequence
from typing import NamedTuple

from gridswarm.errors import ConfigError

__all__ = ["Spot", "locate", "nearest", "placed"]

_BARE = re.compile(r"[A-Za-z0-9_-]+")
_SPACE = " \t"


class Spot(NamedTuple):
    line: int  # 1-based
    col: int  # 1-based


def locate(text: str) -> dict[str, Spot]:
    """Every table, key and array element of ``text`` (valid TOML) → where it starts."""
    scanner = _Scanner(text)
    with contextlib.suppress(IndexError, ValueError, tomllib.TOMLDecodeError):  # not TOML tomllib accepts: keep
        scanner.document()  # what was found
    return scanner.spots


def nearest(spots: dict[str, Spot], path: str) -> Spot:
    """The spot of ``path``, else of its nearest located ancestor (the root table is line 1)."""
    while path:
        if path in spots:
            return spots[path]
        path = path.rpartition(".")[0]
    return Spot(1, 1)


def placed(error: ConfigError, text: str, overrides: Sequence[str] = ()) -> ConfigError:
    """The same error with each problem placed: the ``--set`` that wrote the field (the last one wins, as when
    they were applied), else ``file:line:col`` of the field in ``text``."""
    spots = locate(text)
    problems = []
    for path, what, where in error.problems:
        if not where:
            where = _override_of(path, overrides) or "{}:{}:{}".format(error.source, *nearest(spots, path))
        problems.append((path, what, where))
    return ConfigError(error.source, problems)


def _override_of(path: str, overrides: Sequence[str]) -> str | None:
    for assignment in reversed(overrides):
        key = assignment.partition("=")[0].strip()
        if path == key or path.startswith(key + ".") or key.startswith(path + "."):  # it wrote the field or into it
            return f"--set {assignment}"
    return None


class _Scanner:
    def __init__(self, text: str) -> None:
        self.text = text
        self.i = 0
        self.spots: dict[str, Spot] = {}
        self._line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self._aot: dict[str, int] = {}  # array-of-tables path → index of its newest element

    # positions ---------------------------------------------------------------------------------------------
    def spot(self, offset: int) -> Spot:
        line = bisect.bisect_right(self._line_starts, offset)
        return Spot(line, offset - self._line_starts[line - 1] + 1)

    def mark(self, path: str, offset: int) -> None:
        self.spots.setdefault(path, self.spot(offset))  # the first mention wins (a header before its subtables)

    # grammar ------------------------------------------------------------------------------------------------
    def peek(self, n: int = 1) -> str:
        return self.text[self.i : self.i + n]

    def skip(self, newlines: bool) -> None:
        """Whitespace and comments (and newlines, inside arrays and between statements)."""
        chars = _SPACE + ("\r\n" if newlines else "")
        while self.i < len(self.text):
            c = self.text[self.i]
            if c in chars:
                self.i += 1
            elif c == "#":
                end = self.text.find("\n", self.i)
                self.i = len(self.text) if end < 0 else end
            else:
                return

    def document(self) -> None:
        table = ""
        while True:
            self.skip(newlines=True)
            if self.i >= len(self.text):
                return
            start = self.i
            if self.peek(2) == "[[":
                self.i += 2
                table = self.header(self.keys(), start, array=True)
                self.expect("]]")
            elif self.peek() == "[":
                self.i += 1
                table = self.header(self.keys(), start, array=False)
                self.expect("]")
            else:
                self.keyval(table)

    def header(self, keys: list[str], start: int, array: bool) -> str:
        """Resolve a header's keys through the arrays of tables it passes (their newest element)."""
        path = ""
        for n, k in enumerate(keys):
            path = f"{path}.{k}" if path else k
            if array and n == len(keys) - 1:
                self.mark(path, start)  # the array itself: its first element's header
                self._aot[path] = self._aot.get(path, -1) + 1
            if path in self._aot:
                path = f"{path}.{self._aot[path]}"
            self.mark(path, start)
        return path

    def keyval(self, table: str) -> None:
        start = self.i
        path = table
        for k in self.keys():
            path = f"{path}.{k}" if path else k
            self.mark(path, start)
        self.skip(newlines=False)
        self.expect("=")
        self.skip(newlines=False)
        self.value(path)

    def keys(self) -> list[str]:
        """A dotted key: bare or quoted parts separated by dots, whitespace allowed around the dots."""
        keys = []
        while True:
            self.skip(newlines=False)
            c = self.peek()
            if c in ('"', "'"):
                raw = self.string()
                keys.append(tomllib.loads(f"k = {raw}")["k"])
            else:
                m = _BARE.match(self.text, self.i)
                if m is None:
                    raise ValueError(f"no key at offset {self.i}")
                keys.append(m.group())
                self.i = m.end()
            self.skip(newlines=False)
            if self.peek() != ".":
                return keys
            self.i += 1

    def value(self, path: str) -> None:
        c = self.peek()
        if c in ('"', "'"):
            self.string()
        elif c == "{":
            self.inline_table(path)
        elif c == "[":
            self.array(path)
        else:  # number, bool, date-time: up to the next delimiter
            m = re.compile(r"[^,\]}#\r\n]*").match(self.text, self.i)
            assert m is not None  # the pattern matches the empty string
            self.i = m.end()

    def inline_table(self, path: str) -> None:
        self.i += 1
        while True:
            self.skip(newlines=False)
            if self.peek() == "}":
                self.i += 1
                return
            self.keyval(path)
            self.skip(newlines=False)
            if self.peek() == ",":
                self.i += 1

    def array(self, path: str) -> None:
        self.i += 1
        n = 0
        while True:
            self.skip(newlines=True)
            if self.peek() == "]":
                self.i += 1
                return
            self.mark(f"{path}.{n}", self.i)
            self.value(f"{path}.{n}")
            n += 1
            self.skip(newlines=True)
            if self.peek() == ",":
                self.i += 1

    def string(self) -> str:
        """Consume one string of any of the four kinds; returns its raw text."""
        start = self.i
        quote = self.peek()
        if self.peek(3) == quote * 3:
            end = self.i + 3
            while True:
                end = self.text.index(quote * 3, end)
                if quote == "'" or not _escaped(self.text, end):
                    break
                end += 1
            end += 3
            while self.text[end : end + 1] == quote:  # up to two quotes may close the content: """a"""""
                end += 1
        else:
            end = self.i + 1
            while self.text[end] != quote or (quote == '"' and _escaped(self.text, end)):
                end += 1
            end += 1
        self.i = end
        return self.text[start:end]

    def expect(self, token: str) -> None:
        self.skip(newlines=False)
        if self.peek(len(token)) != token:
            raise ValueError(f"expected {token!r} at offset {self.i}")
        self.i += len(token)


def _escaped(text: str, at: int) -> bool:
    """Whether ``text[at]`` is escaped: an odd run of backslashes before it."""
    n = 0
    while at - n - 1 >= 0 and text[at - n - 1] == "\\":
        n += 1
    return n % 2 == 1
