"""The shared form of the library's results: objects that carry their evidence.

Every result of the checker, the gain checker, the analysis layer and the batch runner
derives from :class:`Result`, which writes once, for all of them:

* ``to_dict()``: a JSON-safe dict (``json.dumps`` takes it as is; NaN and infinities become
  ``None``, arrays become lists of floats). Its first keys are the same for every result
  (:data:`SHARED_KEYS`): ``result`` (the class name), ``robot`` (the robot's name) and
  ``coordinate_names`` (the coordinate order q = (q_u, q_a), or ``None`` for a table over
  several orders), except in :class:`~pidpbc_pin.Comparison`, keyed by controller, whose
  rows open with them; a result resting on seeded samples adds ``samples``, ``seed`` and
  ``domain`` (``{"lower": [...], "upper": [...]}``, :data:`EVIDENCE_KEYS`); the rest are the
  result's own;
* ``to_json()``: that dict as standard JSON text;
* ``summary()`` (and ``str(result)``, ``print(result)``): plain text with the numbers and
  their units; ``_repr_html_()``: the same content for notebooks;
* ``repr(result)``: one short line.

A result class supplies hooks only: :meth:`Result._title`, :meth:`Result._lines`,
:meth:`Result._table`, :meth:`Result._pre`, :meth:`Result._footer` (what the summary shows),
:meth:`Result._content` (its own ``to_dict`` entries), :meth:`Result._arrange` (their
layout) and :meth:`Result._repr_items`.

:class:`~pidpbc_pin.AssumptionReport` (:func:`~pidpbc_pin.check_assumptions`, A1-A4, A6,
A8, A9) and :class:`~pidpbc_pin.GainReport` (:meth:`~pidpbc_pin.PIDPBC.check_gains`, A5,
A7, Lemma 1) are frozen dataclasses built on :class:`CheckReport`, a :class:`Result` made of
a tuple of :class:`AssumptionResult` (verdict, relative residual, tolerance, worst sampled
configuration, message) and the seeded samples of the box they rest on; it adds the look-up
by name (``report["A2"]``), iteration and ``raise_if_failed``.

A numerical check is evidence on samples, not a proof: every rendering says which domain
and how many samples it rests on.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from . import validation
from .errors import ConfigurationError, PidPbcError

__all__ = [
    "EVIDENCE_KEYS",
    "SHARED_KEYS",
    "AssumptionResult",
    "CheckReport",
    "Result",
    "Table",
    "check_fields",
    "domain_text",
    "evidence",
    "evidence_text",
    "jsonable",
]

#: Keys that open every result's ``to_dict()``, in this order.
SHARED_KEYS = ("result", "robot", "coordinate_names")
#: Keys of the seeded samples a result rests on (when it rests on samples).
EVIDENCE_KEYS = ("samples", "seed", "domain")

#: Colours of a verdict in the notebook tables (holds, fails).
_COLOURS = ("#1a7f37", "#cf222e")


# ---------------------------------------------------------------------------- JSON
def jsonable(x: object) -> Any:
    """``x`` as plain JSON values: dicts with str keys, lists, str, bool, int, float, None.

    NumPy arrays and scalars become lists and Python numbers (float64 values exactly: JSON
    text written by ``json.dumps`` reads back to the same floats); non-finite floats (NaN,
    +-inf) become ``None``; tuples become lists; an object with a ``to_dict()`` method (a
    :class:`Result`, an :class:`AssumptionResult`) becomes that dict.

    Raises:
        TypeError: a value of another type (the message names it).
    """
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.ndarray, np.generic)):  # NumPy's bools, integers and strings too
        return jsonable(x.tolist())
    if x is None or isinstance(x, (str, bool)):
        return x
    if isinstance(x, int):
        return int(x)
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    to_dict = getattr(x, "to_dict", None)
    if callable(to_dict):
        return jsonable(to_dict())
    raise TypeError(f"cannot write a {type(x).__name__} as JSON: {x!r:.60}")


def evidence(
    samples: int, seed: int, domain: tuple[np.ndarray, np.ndarray] | None
) -> dict[str, object]:
    """The :data:`EVIDENCE_KEYS` entries of ``to_dict`` for a result resting on ``samples``
    seeded samples (seed ``seed``) of the box ``domain`` (lower, upper), the box as
    ``{"lower": [...], "upper": [...]}``."""
    rows = None if domain is None else jsonable(np.asarray(domain, dtype=float))
    box = None if rows is None else dict(zip(("lower", "upper"), rows, strict=True))
    return {"samples": int(samples), "seed": int(seed), "domain": box}


def domain_text(
    names: Sequence[str], domain: tuple[np.ndarray, np.ndarray], limit: int | None = None
) -> str:
    """``"q1 in [lo, hi], ..."`` for a sampling box; at most ``limit`` coordinates listed."""
    parts = [f"{c} in [{a:.4g}, {b:.4g}]" for c, a, b in zip(names, *domain, strict=False)]
    if limit is not None and len(parts) > limit:
        parts = parts[:limit] + [f"... ({len(names)} coordinates)"]
    return ", ".join(parts)


def _fmt_vec(x: np.ndarray | None, width: int = 36) -> str:
    """``[0.1, -2]`` (``-`` for none), cut to ``width`` characters."""
    text = "-" if x is None else "[" + ", ".join(f"{v:.3g}" for v in x) + "]"
    return text if len(text) <= width else text[: width - 4] + " ...]"


# ---------------------------------------------------------------------------- rendering
@dataclass(frozen=True)
class Table:
    """A table of a result's summary, rendered as aligned text and as an HTML table.

    Attributes:
        head: the column titles.
        rows: the cells, one tuple of str per row.
        verdict: index of the column whose cells are verdicts ("yes" in green, anything
            else in red in HTML), or ``None``.
        tips: a tooltip per row for its first cell in HTML (``()``: none).
    """

    head: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    verdict: int | None = None
    tips: tuple[str, ...] = ()

    def text(self) -> list[str]:
        """Aligned columns (the last one unpadded), a rule under the titles."""
        k = len(self.head) - 1
        widths = [max([len(self.head[i]), *(len(r[i]) for r in self.rows)]) for i in range(k)]

        def line(cells: Sequence[str]) -> str:  # the last column unpadded (width 0)
            return "  ".join(f"{c:<{w}}" for c, w in zip(cells, [*widths, 0], strict=True))

        rule = ["-" * w for w in widths] + ["-" * len(self.head[k])]
        return [line(self.head), line(rule), *(line(r) for r in self.rows)]

    def html(self) -> str:
        """An HTML ``<table>``: one header row, then one row per entry."""
        esc = html.escape
        head = "".join(f"<th>{esc(h)}</th>" for h in self.head)
        out = ["<table>", f"<thead><tr>{head}", "</tr></thead>", "<tbody>"]
        for j, row in enumerate(self.rows):
            cells = "".join(f"<td{self._attr(i, j, c)}>{esc(c)}</td>" for i, c in enumerate(row))
            out.append(f"<tr>{cells}</tr>")
        return "\n".join([*out, "</tbody>", "</table>"])

    def _attr(self, i: int, j: int, cell: str) -> str:
        """The HTML attributes of cell ``i`` of row ``j``: the row's tooltip on its first
        cell, a verdict's colour (holds: "yes") on the verdict column."""
        if i == 0 and self.tips:
            return f" title='{html.escape(self.tips[j])}'"
        return f" style='color:{_COLOURS[cell.lower() != 'yes']}'" if i == self.verdict else ""


class Result:
    """Root of every result: JSON export, text and notebook summaries, a short repr.

    Subclasses (frozen dataclasses with ``repr=False``) supply the hooks below; the public
    methods are written here only. The shared keys of :meth:`to_dict` come from the
    attributes ``robot_name`` and ``coordinate_names`` (override :meth:`_robot_name`,
    :meth:`_coordinate_names` where a result keeps them elsewhere).
    """

    #: CSS class of the notebook block
    _css: ClassVar[str] = "pidpbc-result"

    # ------------------------------------------------------------------ hooks
    def _robot_name(self) -> str:
        return str(getattr(self, "robot_name", ""))

    def _coordinate_names(self) -> tuple[str, ...] | None:
        return tuple(getattr(self, "coordinate_names", ()))

    def _content(self) -> dict[str, object]:
        """The result's own ``to_dict`` entries (NumPy values allowed: :func:`jsonable`
        converts them)."""
        return {}

    def _title(self) -> str:
        """First line of the summary ("" for none)."""
        return ""

    def _lines(self) -> list[str]:
        """Lines of the summary after the title (a list item each in HTML)."""
        return []

    def _table(self) -> Table | None:
        """The summary's table, after the lines."""
        return None

    def _pre(self) -> list[str]:
        """Preformatted lines after the table (``<pre>`` in HTML)."""
        return []

    def _footer(self) -> list[str]:
        """Closing lines: the evidence the result rests on (emphasised in HTML)."""
        return []

    def _repr_items(self) -> list[str]:
        """The parts of ``repr`` inside the parentheses."""
        return [repr(self._robot_name())]

    def _arrange(self, head: dict[str, object], content: dict[str, object]) -> dict[str, object]:
        """The ``to_dict`` layout: the shared keys ``head``, then ``content`` (a table keyed
        by row, :class:`~pidpbc_pin.Comparison`, puts ``head`` in every row instead)."""
        # a subclass bug, caught by the tests of every result
        if clash := sorted(set(head) & set(content)):  # pragma: no cover
            raise TypeError(f"{type(self).__name__}._content() redefines {clash}")
        return {**head, **content}

    # ------------------------------------------------------------------ export
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict: the :data:`SHARED_KEYS`, then the result's own entries
        (``json.dumps(result.to_dict())`` works; NaN and infinities are ``None``); a table
        keyed by row has the shared keys in each row (:meth:`_arrange`)."""
        values = (type(self).__name__, self._robot_name(), self._coordinate_names())
        head: dict[str, object] = dict(zip(SHARED_KEYS, values, strict=True))
        return jsonable(self._arrange(head, self._content()))

    def to_json(self, indent: int | None = None) -> str:
        """:meth:`to_dict` as standard JSON text (no NaN)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    # ------------------------------------------------------------------ rendering
    def summary(self) -> str:
        """Plain text: title, lines, table, preformatted block, then the evidence."""
        return self._render(self._lines())

    def _render(self, lines: list[str]) -> str:
        """The summary's text with ``lines`` after the title."""
        table, foot = self._table(), self._footer()
        out = [t for t in [self._title()] if t] + lines + (table.text() if table else [])
        return "\n".join(out + self._pre() + ([""] + foot if foot else []))

    def __str__(self) -> str:
        return self.summary()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self._repr_items())})"

    def _repr_html_(self) -> str:
        esc = html.escape
        title, lines, table, pre = self._title(), self._lines(), self._table(), self._pre()
        out = [f"<div class='{self._css}'>"] + [f"<p>{esc(t)}</p>" for t in [title] if t]
        if lines:
            out.append("<ul>" + "".join(f"<li>{esc(x.strip())}</li>" for x in lines) + "</ul>")
        out += [table.html()] if table is not None else []
        out += [f"<pre>{esc(chr(10).join(pre))}</pre>"] if pre else []
        out += [f"<p><em>{esc(x)}</em></p>" for x in self._footer()]
        return "\n".join([*out, "</div>"])


# ---------------------------------------------------------------------------- check reports
@dataclass(frozen=True)
class AssumptionResult:
    """Outcome of one assumption or condition.

    Attributes:
        name: label in the paper ("A2").
        description: the assumption in words.
        holds: verdict on the samples.
        residual: relative (dimensionless) residual, defined per assumption in
            :func:`~pidpbc_pin.check_assumptions` and :meth:`~pidpbc_pin.PIDPBC.check_gains`.
        tolerance: threshold it is compared with.
        worst_q: configuration (size n, order ``coordinate_names``) where the residual is
            worst, or ``None`` when the verdict is structural.
        message: the verdict in words, with numbers.
        sense: ``"<="`` when the assumption holds iff ``residual <= tolerance`` (a defect
            measure), ``">="`` when it holds iff ``residual >= tolerance`` (a margin, A9).
        structural: the verdict follows from the structure (sizes, joint types) rather than
            from the samples.
    """

    name: str
    description: str
    holds: bool
    residual: float
    tolerance: float
    worst_q: np.ndarray | None
    message: str
    sense: str = "<="
    structural: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict of the fields (``worst_q`` as a list or ``None``)."""
        return jsonable({f.name: getattr(self, f.name) for f in fields(self)})


def _fail(cls: str, field: str, expected: str, value: object) -> ConfigurationError:
    return ConfigurationError(
        f"{cls}({field}=...) must be {expected}, got {type(value).__name__} {value!r:.60}"
    )


def _tuple_of(value: object, kind: type) -> bool:
    return isinstance(value, tuple) and all(isinstance(x, kind) for x in value)


def check_fields(report: CheckReport) -> None:
    """The common fields of a report, or a ConfigurationError naming the first bad one."""
    cls, names, dom = type(report).__name__, report.coordinate_names, report.domain
    if not _tuple_of(report.results, AssumptionResult):
        raise _fail(cls, "results", "a tuple of AssumptionResult", report.results)
    for name in ("samples", "seed"):
        validation.integer(f"{cls}({name}=...)", getattr(report, name))
    if not _tuple_of(names, str):
        raise _fail(cls, "coordinate_names", "a tuple of joint names (str)", names)
    if not (_tuple_of(dom, np.ndarray) and [b.shape for b in dom] == [(len(names),)] * 2):
        raise _fail(cls, "domain", f"a pair (lower, upper) of arrays ({len(names)},)", dom)
    if not isinstance(report.robot_name, str):
        raise _fail(cls, "robot_name", "a str", report.robot_name)


def evidence_text(
    samples: int,
    seed: int,
    names: Sequence[str],
    domain: tuple[np.ndarray, np.ndarray] | None,
    *,
    also: str = "",
    limit: int | None = None,
) -> str:
    """``"Evidence on N seeded samples[ and also] (seed S) of the domain ...; not a proof."``,
    the closing line of every result that rests on samples (``domain`` ``None``: none
    named)."""
    box = "" if domain is None else f" of the domain {domain_text(names, domain, limit)}"
    return f"Evidence on {samples} seeded samples{also} (seed {seed}){box}; not a proof."


@dataclass(frozen=True, repr=False)
class CheckReport(Result):
    """Base of the check reports (frozen dataclasses that add their own fields after these).

    Attributes:
        results: one :class:`AssumptionResult` per condition, in the order checked.
        samples: number of sampled configurations.
        seed: seed of the generator (``numpy.random.default_rng``).
        domain: sampling box ``(lower, upper)``, arrays of size n [rad] or [m].
        robot_name: name of the robot.
        coordinate_names: joint of each coordinate, order ``q = (q_u, q_a)``.

    Hooks (besides those of :class:`Result`):
    :meth:`_verdict` (the overall verdict's name and value),
    :meth:`_notes` (extra footer lines), :meth:`_extra_dict` (extra ``to_dict`` keys),
    :meth:`_failure` (the exception for a failed result).
    """

    #: CSS class of the notebook table
    _css: ClassVar[str] = "pidpbc-report"
    #: what a result is called in messages ("assumption", "condition")
    _what: ClassVar[str] = "condition"
    #: the results a report must hold (its verdict is made of them)
    _required: ClassVar[tuple[str, ...]] = ()

    results: tuple[AssumptionResult, ...]
    samples: int
    seed: int
    domain: tuple[np.ndarray, np.ndarray]
    robot_name: str
    coordinate_names: tuple[str, ...]

    # ------------------------------------------------------------------ hooks
    def __post_init__(self) -> None:
        check_fields(self)
        if missing := [c for c in self._required if c not in {r.name for r in self.results}]:
            raise ConfigurationError(
                f"{type(self).__name__}(results=...) must hold a result for each of "
                f"{', '.join(self._required)}; missing {', '.join(missing)}"
            )

    def _verdict(self) -> tuple[str, bool, str]:
        """(attribute name, value, verdict line of the footer)."""
        raise NotImplementedError  # pragma: no cover

    def _notes(self) -> list[str]:
        return []

    def _extra_dict(self) -> dict[str, Any]:
        return {}

    def _failure(self, result: AssumptionResult) -> PidPbcError:
        raise NotImplementedError  # pragma: no cover

    # ------------------------------------------------------------------ access
    def __getitem__(self, name: str) -> AssumptionResult:
        names = [r.name for r in self.results]
        if name not in names:
            raise KeyError(f"no {self._what} {name!r} in the report; checked: {', '.join(names)}")
        return self.results[names.index(name)]

    def __iter__(self) -> Iterator[AssumptionResult]:
        return iter(self.results)

    def __len__(self) -> int:
        return len(self.results)

    def failed(self) -> list[AssumptionResult]:
        """The results that do not hold, in order."""
        return [r for r in self.results if not r.holds]

    def raise_if_failed(self, names: Iterable[str] | None = None) -> None:
        """Raise the report's error for the first result of ``names`` (default: all) that
        does not hold."""
        for r in self.results if names is None else (self[name] for name in names):
            if not r.holds:
                raise self._failure(r)

    # ------------------------------------------------------------------ Result hooks
    def _repr_items(self) -> list[str]:
        key, value, _ = self._verdict()
        verdicts = " ".join(f"{r.name}={'yes' if r.holds else 'no'}" for r in self.results)
        seeded = f"samples={self.samples}, seed={self.seed}"
        return [repr(self.robot_name), f"{key}={value}", verdicts, seeded]

    def _footer(self) -> list[str]:
        line = evidence_text(self.samples, self.seed, self.coordinate_names, self.domain, limit=6)
        return [self._verdict()[2], line, *self._notes()]

    def _table(self) -> Table:
        rows = tuple(
            (
                r.name,
                "yes" if r.holds else "NO",
                f"{r.residual:.3g}",
                f"{r.sense} {r.tolerance:.0e}",
                _fmt_vec(r.worst_q),
                r.message,
            )
            for r in self.results
        )
        head = ("assumption", "holds", "residual", "tolerance", "worst q", "message")
        return Table(head, rows, verdict=1, tips=tuple(r.description for r in self.results))

    def _content(self) -> dict[str, object]:
        key, value, _ = self._verdict()
        return {
            **evidence(self.samples, self.seed, self.domain),
            **self._extra_dict(),
            key: bool(value),
            "results": [r.to_dict() for r in self.results],
        }
