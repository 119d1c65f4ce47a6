"""One writer of Markdown tables over episode records, for every command that reports them.

``paper``, ``compare`` and ``sweep`` all report the records of
:meth:`agents.evaluate.EpisodeRecord.summary` (with the run's labels beside them), grouped
and pooled in their own way. :func:`markdown_table` groups the records by one or more keys
(each group a row, in the order the keys first appear, nested in the order given) and
writes one cell per :class:`Column`; the commands differ only in their key and column
lists, and the cells that several share are defined once here.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Record = Mapping[str, Any]


@dataclass(frozen=True)
class Column:
    """One column: its header and the cell it writes for a group of records."""

    header: str
    cell: Callable[[Sequence[Record]], str]


def markdown_table(
    records: Sequence[Record],
    by: Sequence[Callable[[Record], Hashable]],
    columns: Sequence[Column],
) -> str:
    """A Markdown table with a row per group of ``records`` (the combinations of the ``by``
    keys that occur, outer key first) and a cell per column."""
    keys = [list(dict.fromkeys(key(r) for r in records)) for key in by]
    lines = [
        "| " + " | ".join(c.header for c in columns) + " |",
        "|" + "---|" * len(columns),
    ]
    for combination in itertools.product(*keys):
        group = [
            r for r in records if all(key(r) == k for key, k in zip(by, combination, strict=True))
        ]
        if group:
            lines.append("| " + " | ".join(c.cell(group) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def field(name: str) -> Callable[[Record], Hashable]:
    """The key (or a label cell) of one field of a record."""
    return lambda r: r[name]


def label(header: str, name: str) -> Column:
    """A column that repeats a group's key ``name``."""
    return Column(header, lambda rs: str(rs[0][name]))


def count(header: str = "runs") -> Column:
    return Column(header, lambda rs: str(len(rs)))


def fraction(header: str, name: str) -> Column:
    """``k/n``: the group's records where ``name`` is true."""
    return Column(header, lambda rs: f"{sum(bool(r[name]) for r in rs)}/{len(rs)}")


def rate(header: str, name: str) -> Column:
    """The share of the group's records where ``name`` is true, as a percentage."""
    return Column(header, lambda rs: f"{np.mean([bool(r[name]) for r in rs]):.0%}")


def total(header: str, name: str) -> Column:
    """The sum of an integer field over the group (0 where a record lacks it)."""
    return Column(header, lambda rs: str(int(sum(r.get(name, 0) or 0 for r in rs))))


def mean(header: str, name: str, fmt: str = ".1f") -> Column:
    return Column(header, lambda rs: format(float(np.mean([r[name] for r in rs])), fmt))


def solver_failures() -> Column:
    return total("solver failures", "solver_failures")


def rows_not_held() -> Column:
    """Steps whose CBF rows could not hold (``cbf_slack_steps``)."""
    return total("steps the CBF rows could not hold", "cbf_slack_steps")


def warnings() -> Column:
    """Steps the safety layer warned of rows it foresaw failing (``warning_steps``), and the
    median lead of those warnings before the first step whose rows failed (``warning_lead``;
    "-" where no rows failed)."""

    def cell(rs: Sequence[Record]) -> str:
        steps = int(sum(r.get("warning_steps", 0) or 0 for r in rs))
        leads = [v for v in known(rs, "warning_lead") if not np.isnan(v)]
        return f"{steps} / {np.median(leads):.2f}" if leads else f"{steps} / -"

    return Column("early warnings: steps / lead (s) before rows failed, median", cell)


def known(rs: Sequence[Record], name: str) -> list[float]:
    """The group's values of ``name`` that are not missing (``None``)."""
    return [float(r[name]) for r in rs if r.get(name) is not None]
