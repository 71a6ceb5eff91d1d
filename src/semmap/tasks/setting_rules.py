"""The kinds of rule a setting can have (numbers with bounds, choices, text, lists, devices ...) and the one-line
message each gives: `key=value: must be <what is allowed>`."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass


# --- rules ------------------------------------------------------------------------------------------------------


def show(value) -> str:
    """A value as it is written on the command line: null, true, [1, 2], {a: 1}, text unquoted."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}: {show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, Sequence) and not isinstance(value, str):
        return "[" + ", ".join(show(v) for v in value) + "]"
    return str(value)


@dataclass(frozen=True, kw_only=True)
class Rule:
    """What one key may hold. null: None is allowed; required: None means the key must be set (for `why`);
    note: said after what is allowed."""

    null: bool = False
    required: str = ""
    note: str = ""

    def allows(self, value) -> bool:
        return self.null if value is None else self.accepts(value)

    def accepts(self, value) -> bool:  # value is not None
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def what(self) -> str:
        text = self.describe() + (", or null" if self.null else "")
        return f"{text} ({self.note})" if self.note else text

    def message(self, key: str, value) -> str:
        if value is None and self.required:
            return f"{key} must be set, e.g. on the command line: {key}=... ({self.required})"
        return f"{key}={show(value)}: must be {self.what()}"


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True, kw_only=True)
class Number(Rule):
    """A finite number (an int where integer); lo/hi are inclusive bounds, above/below exclusive ones."""

    integer: bool = False
    lo: float | None = None
    hi: float | None = None
    above: float | None = None
    below: float | None = None
    inf: bool = False  # +inf is allowed too
    finite: bool = True  # False: any number, NaN included (for values checked later against data)

    def accepts(self, value) -> bool:
        if not _is_number(value) or (self.integer and not isinstance(value, int)):
            return False
        if self.finite and (math.isnan(value) or (math.isinf(value) and not (self.inf and value > 0))):
            return False
        return ((self.lo is None or value >= self.lo) and (self.hi is None or value <= self.hi)
                and (self.above is None or value > self.above) and (self.below is None or value < self.below))

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a number"
        low = (f"[{self.lo:g}" if self.lo is not None else f"({self.above:g}" if self.above is not None else None)
        high = (f"{self.hi:g}]" if self.hi is not None else f"{self.below:g})" if self.below is not None else None)
        if low and high:
            if self.integer and self.lo is not None and self.hi is not None:
                text = f"{kind} in {self.lo:g}..{self.hi:g}"
            else:
                text = f"{kind} in {low}, {high}"
        elif low:
            text = f"{kind} >= {self.lo:g}" if self.lo is not None else f"{kind} > {self.above:g}"
        elif high:
            text = f"{kind} <= {self.hi:g}" if self.hi is not None else f"{kind} < {self.below:g}"
        else:
            text = kind
        return text + (" or inf" if self.inf else "")


def integer(lo=None, hi=None, **kw) -> Number:
    return Number(integer=True, lo=lo, hi=hi, **kw)


def number(lo=None, hi=None, **kw) -> Number:
    return Number(lo=lo, hi=hi, **kw)


@dataclass(frozen=True, kw_only=True)
class Bool(Rule):
    def accepts(self, value) -> bool:
        return isinstance(value, bool)

    def describe(self) -> str:
        return "true or false"


@dataclass(frozen=True, kw_only=True)
class Choice(Rule):
    options: tuple = ()

    def accepts(self, value) -> bool:  # 2 is not 2.0 nor true, but -1 is -1.0
        return any(value == o and (type(value) is type(o) or (type(o) is float and type(value) is int))
                   for o in self.options)

    def describe(self) -> str:
        shown = [show(o) for o in self.options]
        return shown[0] if len(shown) == 1 else "one of " + ", ".join(shown)


def choice(*options, **kw) -> Choice:
    return Choice(options=options, **kw)


@dataclass(frozen=True, kw_only=True)
class Text(Rule):
    """A string (a bare number on the command line, e.g. a folder named 2024, counts as its text)."""

    kind: str = "a text"
    pattern: str | None = None

    def accepts(self, value) -> bool:
        if not isinstance(value, (str, int)) or isinstance(value, bool):
            return False
        return self.pattern is None or re.fullmatch(self.pattern, str(value)) is not None

    def describe(self) -> str:
        return self.kind


def text(**kw) -> Text:
    return Text(**kw)


def path(**kw) -> Text:
    return Text(kind="a path", **kw)


@dataclass(frozen=True, kw_only=True)
class ListOf(Rule):
    item: Rule
    length: int | None = None
    min_len: int = 0
    kind: str = ""  # e.g. "[H, W]", said first
    said: str = ""  # what is allowed, said instead of the list's rules
    ordered: bool = False  # [low, high]: low <= high

    def accepts(self, value) -> bool:
        if not isinstance(value, Sequence) or isinstance(value, (str, bytes)):
            return False
        if (self.length is not None and len(value) != self.length) or len(value) < self.min_len:
            return False
        if not all(self.item.allows(v) for v in value):
            return False
        return not self.ordered or all(a <= b for a, b in zip(value, value[1:]))

    def describe(self) -> str:
        if self.said:
            return self.said
        if self.length is not None:
            count = f"a list of {self.length} values"
        elif self.min_len:
            count = f"a list of {self.min_len} or more values"
        else:
            count = "a list of values"
        text = f"{count}, each {self.item.what()}" + (", with low <= high" if self.ordered else "")
        return f"{self.kind}: {text}" if self.kind else text


def list_of(item: Rule, **kw) -> ListOf:
    return ListOf(item=item, **kw)


def pair(item: Rule, **kw) -> ListOf:
    return ListOf(item=item, length=2, ordered=True, kind="[low, high]", **kw)


@dataclass(frozen=True, kw_only=True)
class Dict(Rule):
    """A mapping whose entries are not keys of their own (free names); keys: the only names allowed."""

    value: Rule | None = None
    keys: tuple = ()
    kind: str = "a mapping"

    def accepts(self, value) -> bool:
        if not isinstance(value, Mapping):
            return False
        if self.keys and not set(value) <= set(self.keys):
            return False
        return self.value is None or all(self.value.allows(v) for v in value.values())

    def describe(self) -> str:
        text = self.kind + (f" of {', '.join(self.keys)}" if self.keys else "")
        return text + (f", each {self.value.what()}" if self.value is not None else "")


@dataclass(frozen=True, kw_only=True)
class Section(Rule):
    """A group of keys, each with its own rule (or null where null)."""

    def accepts(self, value) -> bool:
        return isinstance(value, Mapping)

    def describe(self) -> str:
        return "a group of settings"


@dataclass(frozen=True, kw_only=True)
class AnyValue(Rule):
    """Anything: a config node copied by interpolation (its own keys are checked where it is defined)."""

    def allows(self, value) -> bool:
        return True

    def describe(self) -> str:
        return "anything"


@dataclass(frozen=True, kw_only=True)
class OneOf(Rule):
    rules: tuple = ()

    def accepts(self, value) -> bool:
        return any(r.allows(value) for r in self.rules)

    def describe(self) -> str:
        parts = [r.what() for r in self.rules]
        return ", ".join(parts[:-1]) + f", or {parts[-1]}" if len(parts) > 2 else " or ".join(parts)


def one_of(*rules: Rule, **kw) -> OneOf:
    return OneOf(rules=rules, **kw)


def _cuda_count() -> int:
    import torch

    return torch.cuda.device_count() if torch.cuda.is_available() else 0


@dataclass(frozen=True, kw_only=True)
class Device(Rule):
    """cpu, or a CUDA device this machine has: cuda, cuda:N (names: the other plain names allowed)."""

    names: tuple = ("cpu",)
    gpu_names: tuple = ("cuda",)
    indexed: bool = True

    def accepts(self, value) -> bool:
        if not isinstance(value, str):
            return False
        if value in self.names:
            return True
        match = re.fullmatch(r"(\w+)(?::(\d+))?", value)
        if not match or match[1] not in self.gpu_names or (match[2] is not None and not self.indexed):
            return False
        return int(match[2] or 0) < _cuda_count()

    def describe(self) -> str:
        gpus = " or ".join(self.gpu_names) + ("[:N]" if self.indexed else "")
        count = _cuda_count()
        have = f"this machine has {count}" if count else "this machine has none"
        return f"{', '.join(self.names)}, or {gpus} on a machine with a CUDA GPU ({have})"
