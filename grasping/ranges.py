"""The values a config's numbers may take, declared once beside the config (``RANGES``, a class variable of
the dataclass) and checked where the config is built (:func:`check_ranges`) and where a file is read
(``pickplace.scenario.check_ranges``, which names the file)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """The values a number (or each number of a list) may take: ``lo`` .. ``hi`` in ``unit``, ``lo``
    excluded when ``open_lo``."""
    lo: float
    hi: float
    unit: str = ""
    open_lo: bool = False

    def admits(self, value: float) -> bool:
        return (self.lo < value if self.open_lo else self.lo <= value) and value <= self.hi

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{'>' if self.open_lo else '>='} {_number(self.lo)} and <= {_number(self.hi)}{unit}"


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"


def check_ranges(config, where: str = "") -> None:
    """Each field of the dataclass ``config`` that its class's ``RANGES`` names (None is left alone): a finite
    real number, or a list of them, within its range; ValueError names the field, the value and the range."""
    ranges = getattr(type(config), "RANGES", {})
    for f in dataclasses.fields(config):
        value, rng = getattr(config, f.name), ranges.get(f.name)
        if rng is None or value is None:
            continue
        items = list(value) if isinstance(value, (list, tuple)) else [value]
        for i, item in enumerate(items):
            at = f"{where}{f.name}" + (f"[{i}]" if isinstance(value, (list, tuple)) else "")
            if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
                raise ValueError(f"{at}: expected a finite number, got {item!r}")
            if not rng.admits(item):
                raise ValueError(f"{at}: expected {rng.describe()}, got {item!r}")


def non_finite(value, where: str = "", limit: int = 200_000) -> list[str]:
    """One message per NaN or infinite number in the nested mappings and lists of ``value`` (as a YAML or
    JSON file reads), each naming its key (``where`` prefixes them); a Drake ``_tag`` key is skipped. Past
    ``limit`` values (YAML aliases can expand a short file into billions) it stops with a message saying so."""
    errors, stack, seen = [], [(value, where)], 0
    while stack:
        item, at = stack.pop()
        seen += 1
        if seen > limit:
            errors.append(f"more than {limit} values once YAML aliases are expanded; write the values out")
            break
        if isinstance(item, float) and not math.isfinite(item):
            errors.append(f"{at or 'value'}: expected a finite number, got {item!r}")
        elif isinstance(item, dict):
            stack.extend((v, f"{at + '.' if at else ''}{k}") for k, v in reversed(item.items()) if k != "_tag")
        elif isinstance(item, (list, tuple)):
            stack.extend((v, f"{at}[{i}]") for i, v in reversed(list(enumerate(item))))
    return errors
