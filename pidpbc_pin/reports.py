"""The shared form of the library's check reports: results that carry their evidence.

:class:`~pidpbc_pin.AssumptionReport` (:func:`~pidpbc_pin.check_assumptions`, A1-A4, A6,
A8, A9) and :class:`~pidpbc_pin.GainReport` (:meth:`~pidpbc_pin.PIDPBC.check_gains`, A5,
A7, Lemma 1) are frozen dataclasses built on :class:`CheckReport`: a tuple of
:class:`AssumptionResult` (verdict, relative residual, tolerance, worst sampled
configuration, message) and the seeded samples of the box they rest on. The mixin writes,
once for both, the look-up by name (``report["A2"]``), iteration, the text table
(``print(report)``), the notebook table (``_repr_html_``), the JSON summary (``to_dict``,
keys ``robot``, ``coordinate_names``, ``samples``, ``seed``, ``domain``, ``results`` plus
each report's own) and ``raise_if_failed``.

A numerical check is evidence on samples, not a proof: every rendering says which domain
and how many samples it rests on.
"""

from __future__ import annotations

import html
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .errors import ConfigurationError, PidPbcError

__all__ = ["AssumptionResult", "CheckReport", "check_fields", "domain_text"]

#: Colours of a verdict in the notebook table (holds, fails).
_COLOURS = ("#1a7f37", "#cf222e")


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
        """JSON-serialisable dict (``worst_q`` as a list or ``None``)."""
        return {
            "name": self.name,
            "description": self.description,
            "holds": bool(self.holds),
            "residual": float(self.residual),
            "tolerance": float(self.tolerance),
            "sense": self.sense,
            "structural": bool(self.structural),
            "worst_q": None if self.worst_q is None else [float(x) for x in self.worst_q],
            "message": self.message,
        }


def domain_text(
    names: Sequence[str], domain: tuple[np.ndarray, np.ndarray], limit: int | None = None
) -> str:
    """``"q1 in [lo, hi], ..."`` for a sampling box; at most ``limit`` coordinates listed."""
    lo, hi = domain
    parts = [f"{c} in [{a:.4g}, {b:.4g}]" for c, a, b in zip(names, lo, hi, strict=False)]
    if limit is not None and len(parts) > limit:
        parts = parts[:limit] + [f"... ({len(names)} coordinates)"]
    return ", ".join(parts)


def _fmt_vec(x: np.ndarray | None, width: int | None = None) -> str:
    if x is None:
        return "-"
    text = "[" + ", ".join(f"{v:.3g}" for v in x) + "]"
    if width is not None and len(text) > width:
        text = text[: width - 4] + " ...]"
    return text


def _fail(cls: str, field: str, expected: str, value: Any) -> ConfigurationError:
    return ConfigurationError(
        f"{cls}({field}=...) must be {expected}, got {type(value).__name__} {value!r:.60}"
    )


def check_fields(report: Any) -> None:
    """The common fields of a report, or a ConfigurationError naming the first bad one."""
    cls = type(report).__name__
    results = report.results
    if not isinstance(results, tuple) or not all(isinstance(r, AssumptionResult) for r in results):
        raise _fail(cls, "results", "a tuple of AssumptionResult", results)
    for name in ("samples", "seed"):
        value = getattr(report, name)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise _fail(cls, name, "an integer", value)
    names = report.coordinate_names
    if not isinstance(names, tuple) or not all(isinstance(c, str) for c in names):
        raise _fail(cls, "coordinate_names", "a tuple of joint names (str)", names)
    dom = report.domain
    ok = isinstance(dom, tuple) and len(dom) == 2
    ok = ok and all(isinstance(b, np.ndarray) and b.shape == (len(names),) for b in dom)
    if not ok:
        raise _fail(cls, "domain", f"a pair (lower, upper) of arrays ({len(names)},)", dom)
    if not isinstance(report.robot_name, str):
        raise _fail(cls, "robot_name", "a str", report.robot_name)


@dataclass(frozen=True, repr=False)
class CheckReport:
    """Base of the check reports (frozen dataclasses that add their own fields after these).

    Attributes:
        results: one :class:`AssumptionResult` per condition, in the order checked.
        samples: number of sampled configurations.
        seed: seed of the generator (``numpy.random.default_rng``).
        domain: sampling box ``(lower, upper)``, arrays of size n [rad] or [m].
        robot_name: name of the robot.
        coordinate_names: joint of each coordinate, order ``q = (q_u, q_a)``.

    Hooks:
    :meth:`_title` (the heading), :meth:`_verdict` (the overall verdict's name and value),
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
        missing = [c for c in self._required if c not in {r.name for r in self.results}]
        if missing:
            raise ConfigurationError(
                f"{type(self).__name__}(results=...) must hold a result for each of "
                f"{', '.join(self._required)}; missing {', '.join(missing)}"
            )

    def _title(self) -> str:  # pragma: no cover - every report overrides it
        return f"Checks for robot {self.robot_name!r}"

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
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(
            f"no {self._what} {name!r} in the report; checked: "
            + ", ".join(r.name for r in self.results)
        )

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
        for name in [r.name for r in self.results] if names is None else names:
            r = self[name]
            if not r.holds:
                raise self._failure(r)

    # ------------------------------------------------------------------ rendering
    def __repr__(self) -> str:
        key, value, _ = self._verdict()
        verdicts = " ".join(f"{r.name}={'yes' if r.holds else 'no'}" for r in self.results)
        return (
            f"{type(self).__name__}({self.robot_name!r}, {key}={value}, {verdicts}, "
            f"samples={self.samples}, seed={self.seed})"
        )

    def _footer(self) -> str:
        box = domain_text(self.coordinate_names, self.domain, 6)
        lines = [
            self._verdict()[2],
            f"Evidence on {self.samples} seeded samples (seed {self.seed}) of the domain "
            f"{box}; not a proof.",
        ]
        return "\n".join(lines + self._notes())

    def __str__(self) -> str:
        cols = ("assumption", "holds", "residual", "tolerance", "worst q", "message")
        rows = [
            (
                r.name,
                "yes" if r.holds else "NO",
                f"{r.residual:.3g}",
                f"{r.sense} {r.tolerance:.0e}",
                _fmt_vec(r.worst_q, 36),
                r.message,
            )
            for r in self.results
        ]
        widths = [max(len(cols[i]), *(len(row[i]) for row in rows)) for i in range(5)]
        fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
        lines = [
            self._title(),
            fmt.format(*cols),
            "  ".join("-" * w for w in widths) + "  " + "-" * 7,
        ]
        lines += [fmt.format(*row) for row in rows]
        return "\n".join(lines + ["", self._footer()])

    def _repr_html_(self) -> str:
        esc = html.escape
        out = [
            f"<div class='{self._css}'>",
            f"<p>{esc(self._title())}</p>",
            "<table>",
            "<thead><tr><th>assumption</th><th>holds</th><th>residual</th><th>tolerance</th>"
            "<th>worst q</th><th>message</th></tr></thead>",
            "<tbody>",
        ]
        for r in self.results:
            out.append(
                "<tr>"
                f"<td title='{esc(r.description)}'>{esc(r.name)}</td>"
                f"<td style='color:{_COLOURS[0] if r.holds else _COLOURS[1]}'>"
                f"{'yes' if r.holds else 'no'}</td>"
                f"<td>{r.residual:.3g}</td>"
                f"<td>{esc(r.sense)} {r.tolerance:.0e}</td>"
                f"<td>{esc(_fmt_vec(r.worst_q))}</td>"
                f"<td>{esc(r.message)}</td>"
                "</tr>"
            )
        out += ["</tbody>", "</table>"]
        out += [f"<p>{esc(line)}</p>" for line in self._footer().split("\n")]
        out.append("</div>")
        return "\n".join(out)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary (``json.dumps(report.to_dict())``)."""
        lo, hi = self.domain
        key, value, _ = self._verdict()
        return {
            "robot": self.robot_name,
            "coordinate_names": list(self.coordinate_names),
            "samples": int(self.samples),
            "seed": int(self.seed),
            "domain": {"lower": [float(x) for x in lo], "upper": [float(x) for x in hi]},
            **self._extra_dict(),
            key: bool(value),
            "results": [r.to_dict() for r in self.results],
        }
