"""One result type: every public result derives from pidpbc_pin.reports.Result, which writes
to_dict / to_json / summary / repr / HTML once; per result type, to_dict is standard JSON with
the shared keys, gives back its numbers exactly, and the summary states its key figures."""

from __future__ import annotations

import html
import inspect
import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import pidpbc_pin as pp
import pidpbc_pin.analysis as analysis
import pidpbc_pin.batch as batch
import pidpbc_pin.reports as reports
from pidpbc_pin.reports import EVIDENCE_KEYS, SHARED_KEYS, CheckReport, Result, Table, jsonable

PAPER_GAINS = pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
DOMAIN = {"pendulum": (-0.3, 0.9)}

#: Public classes with a to_dict that are not results of their own, and why.
NOT_RESULTS = {
    "AssumptionResult": "a row of a CheckReport",
    "ActuationChoice": "a row of an ActuationTable",
    "Trajectory": "the engine's recording of one run (pidpbc_pin.simulation)",
    "LimitReport": "a part of a Trajectory (pidpbc_pin.simulation)",
}
#: The results of the checker, the gain checker, the analysis layer and the batch runner.
RESULTS = (
    "AssumptionReport",
    "GainReport",
    "RegionEstimate",
    "TuningResult",
    "NominalRun",
    "ActuationTable",
    "BasinMap",
    "Comparison",
    "BatchResult",
    "EquilibriumTable",
    "Equilibrium",
    "IdaReport",
)
#: The methods the base writes once: no result class may define its own.
WRITTEN_ONCE = ("to_dict", "to_json", "__repr__", "__str__", "_repr_html_", "_render")


def _public_classes() -> dict[str, type]:
    out = {}
    for mod in (pp, analysis, batch, reports):
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.isclass(obj) and hasattr(obj, "to_dict"):
                out[name] = obj
    return out


def test_every_public_result_class_derives_from_the_base():
    classes = _public_classes()
    assert set(RESULTS) <= set(classes), set(RESULTS) - set(classes)
    for name, cls in classes.items():
        if name in NOT_RESULTS or cls in (Result, CheckReport):
            continue
        assert issubclass(cls, Result), f"{name} has to_dict but is not a Result"
        assert name in RESULTS, f"{name} is a result this module does not test"
    assert issubclass(CheckReport, Result)


def test_the_base_methods_are_written_once():
    for name, cls in _public_classes().items():
        if name in NOT_RESULTS or not issubclass(cls, Result):
            continue
        for klass in cls.__mro__[: cls.__mro__.index(Result)]:
            twins = [m for m in WRITTEN_ONCE if m in vars(klass)]
            assert not twins, f"{klass.__name__} redefines {twins}"
            if klass is not pp.BatchResult:  # its summary(failures) only adds a parameter
                assert "summary" not in vars(klass), klass.__name__


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def incline():
    return pp.load_model("cart_pendulum_incline")


@pytest.fixture(scope="module")
def paper(incline):
    return pp.PIDPBC(incline, PAPER_GAINS, np.zeros(2))


@pytest.fixture(scope="module")
def lqr(incline):
    return pp.LQR(incline, np.zeros(2))


@pytest.fixture(scope="module")
def results(incline, paper, lqr):
    """One result of every type, small but real (seeded, deterministic)."""
    singular = brentq(lambda x: paper.det_gain(np.array([x, 0.0])), -0.5, 0.0)
    q0s = np.array([[0.1, 0.0], [0.2, -0.1], [singular, 0.0]])  # the last cannot start
    return {
        "AssumptionReport": pp.check_assumptions(incline, samples=16, seed=1),
        "GainReport": paper.check_gains(samples=16, seed=2),
        "RegionEstimate": pp.region_of_attraction(paper, DOMAIN, samples=128, seed=3),
        "RegionEstimate(LQR)": pp.region_of_attraction(lqr, DOMAIN, samples=64, seed=3),
        "TuningResult": pp.tune_gains(
            incline, np.zeros(2), DOMAIN, samples=32, maxiter=3, popsize=4, region_samples=64
        ),
        "NominalRun": analysis.nominal_run(paper, domain=DOMAIN),
        "ActuationTable": pp.find_actuations("cart_pole", samples=16),
        "BasinMap": pp.basin_map(paper, {"pendulum": np.linspace(-0.5, 0.5, 5)}, 3.0, n_jobs=1),
        "Comparison": pp.compare(
            [paper, lqr],
            pp.Scenarios(q0=[0.2, -0.3], t_final=3.0, domain=DOMAIN, region_samples=64, seed=1),
            labels=["PID-PBC", "LQR"],
        ),
        "BatchResult": pp.simulate_many(paper, q0s, t_final=2.0, n_jobs=1),
        "EquilibriumTable": pp.equilibria(incline),
        "Equilibrium": pp.nearest_equilibrium(incline, [3.0, 0.2]),
        "IdaReport": pp.check_idapbc(incline, samples=16, seed=4),
    }


def _kinds():
    return [*RESULTS[:3], "RegionEstimate(LQR)", *RESULTS[3:]]


def _same(written, value) -> bool:
    """A value of to_dict equals the attribute it came from: exactly, NaN and +-inf as
    None, arrays entry by entry."""
    if isinstance(value, np.ndarray):
        return (
            isinstance(written, list)
            and len(written) == len(value)
            and all(_same(w, v) for w, v in zip(written, value, strict=True))
        )
    if isinstance(value, (tuple, list)):
        return _same(written, np.array(value, dtype=object))
    if isinstance(value, (bool, np.bool_)):
        return written is bool(value)
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        return written is None
    return written == value and not isinstance(written, bool)


# ---------------------------------------------------------------------------- to_dict
@pytest.mark.parametrize("kind", _kinds())
def test_to_dict_is_json_with_the_shared_keys(results, kind, incline):
    res = results[kind]
    d = res.to_dict()
    text = json.dumps(d, allow_nan=False)  # standard JSON: no NaN, no Infinity
    assert json.loads(text) == d == json.loads(res.to_json())
    assert json.loads(res.to_json(indent=2)) == d
    # a table keyed by controller: the shared keys open every row
    heads = [d[r.label] for r in res.rows] if kind == "Comparison" else [d]
    if kind == "Comparison":
        assert list(d) == ["PID-PBC", "LQR"]
    for head in heads:
        assert tuple(head)[:3] == SHARED_KEYS, (kind, tuple(head)[:3])
        assert head["result"] == type(res).__name__
        robot = "cart_pole" if kind == "ActuationTable" else incline.name
        assert head["robot"] == robot, kind
        if kind == "ActuationTable":  # a table over several coordinate orders
            assert head["coordinate_names"] is None
            assert all("coordinate_names" in c for c in d["choices"])
        else:
            assert head["coordinate_names"] == list(incline.coordinate_names), kind
    if hasattr(res, "domain"):  # rests on seeded samples of a box
        assert set(EVIDENCE_KEYS) <= set(d), kind
        assert d["samples"] == res.samples and d["seed"] == res.seed, kind
        assert _same(d["domain"]["lower"], res.domain[0]), kind
        assert _same(d["domain"]["upper"], res.domain[1]), kind
    assert "coordinates" not in d, kind


#: Per result type: (key path in to_dict, attribute) pairs that must round-trip exactly.
ROUND_TRIPS = {
    "IdaReport": lambda r: [
        (("holds",), r.holds),
        (("q_r",), r.q_r),
        (("interval",), r.interval),
        (("results", 5, "residual"), r["M_d > 0"].residual),
        (("results", 5, "worst_q"), r["M_d > 0"].worst_q),
    ],
    "AssumptionReport": lambda r: [
        (("in_class",), r.in_class),
        (("energy_scale",), r.energy_scale),
        (("results", 2, "residual"), r["A3"].residual),
        (("results", 1, "worst_q"), r["A2"].worst_q),
    ],
    "GainReport": lambda r: [
        (("lyapunov_stable",), r.lyapunov_stable),
        (("results", 0, "residual"), r["A5"].residual),
        (("results", 0, "worst_q"), r["A5"].worst_q),
    ],
    "RegionEstimate": lambda r: [
        (("level",), r.level),
        (("minimum",), r.minimum),
        (("fraction",), r.fraction),
        (("binding_q",), r.binding_q),
        (("extent", "lower"), r.extent[0]),
        (("boundary_samples",), r.boundary_samples),
    ],
    "RegionEstimate(LQR)": lambda r: [
        (("level",), r.level),
        (("binding_state",), r.binding_state),
        (("extent", "upper"), r.extent[1]),
    ],
    "TuningResult": lambda r: [
        (("decay_rate",), r.decay_rate),
        (("gains", "ku"), r.gains.ku),
        (("gains", "KI"), r.gains.KI),
        (("poles", "real"), r.poles.real),
        (("poles", "imag"), r.poles.imag),
        (("q_star",), r.controller.q_star),
        (("region", "level"), r.region.level),
        (("nominal_run", "peak_torque"), r.nominal.peak_torque),
        (("gain_report", "lyapunov_stable"), r.report.lyapunov_stable),
    ],
    "NominalRun": lambda r: [
        (("q0",), r.q0),
        (("peak_torque",), r.peak_torque),
        (("final_error",), r.final_error),
        (("t_final",), r.t_final),
    ],
    "ActuationTable": lambda r: [
        (("choices", 1, "residual"), r.choices[1].residual),
        (("choices", 1, "worst_q"), r.choices[1].worst_q),
        (("choices", 0, "residual"), r.choices[0].residual),  # nan: in class
        (("max_actuated",), r.max_actuated),
    ],
    "BasinMap": lambda r: [
        (("fraction",), r.fraction),
        (("values", 0), r.values[0]),
        (("q_star",), r.q_star),
        (("tolerance",), r.tolerance),
        (("counts", "converged"), r.counts()["converged"]),
    ],
    "Comparison": lambda r: [
        (("PID-PBC", "settling_time"), r["PID-PBC"].settling_time),
        (("PID-PBC", "peak_torque"), r["PID-PBC"].peak_torque),
        (("LQR", "region_fraction"), r["LQR"].region_fraction),
        (("LQR", "robust_runs"), r["LQR"].robust_runs),
    ],
    "BatchResult": lambda r: [
        (("error_norm",), r.error_norm),
        (("final_error", 1), r.final_error[1]),
        (("settling_time",), r.settling_time),
        (("peak_torque", 0), r.peak_torque[0]),
        (("nfev",), r.nfev),
        (("q0", 2), r.q0[2]),
        (("status",), r.status),
    ],
    "EquilibriumTable": lambda r: [
        (("entries", 0, "q_star"), r[0].q_star),
        (("entries", 2, "residual"), r[2].residual),
        (("entries", 1, "eigenvalues"), r[1].eigenvalues),
        (("tolerance",), r.tolerance),
        (("box", "upper"), r.box[1]),
        (("evaluations",), r.evaluations),
    ],
    "Equilibrium": lambda r: [
        (("q_star",), r.q_star),
        (("residual",), r.residual),
        (("kind",), r.kind),
        (("eigenvalues",), r.eigenvalues),
    ],
}


@pytest.mark.parametrize("kind", _kinds())
def test_to_dict_round_trips_the_numbers(results, kind):
    res = results[kind]
    back = json.loads(res.to_json())
    for path, value in ROUND_TRIPS[kind](res):
        written = back
        for key in path:
            written = written[key]
        assert _same(written, value), (kind, path, written, value)


def test_non_finite_numbers_are_written_as_none(results):
    runs = results["BatchResult"]
    assert runs.status[2] == "error" and math.isnan(runs.error_norm[2])
    assert runs.to_dict()["error_norm"][2] is None
    lqr = results["Comparison"]["LQR"]
    if lqr.nominal_converged == 0:  # no transient measured: NaN columns
        assert math.isnan(lqr.settling_time)
        assert results["Comparison"].to_dict()["LQR"]["settling_time"] is None


# ---------------------------------------------------------------------------- text, repr
#: Per result type: the figures its summary must state (formatted as the summary does).
FIGURES = {
    "IdaReport": lambda r: [
        f"{r['M_d > 0'].residual:.3g}",
        f"IDA-PBC applies: yes (q_r = {r.q_r})",
        "16 seeded samples (seed 4)",
    ],
    "AssumptionReport": lambda r: [
        "In class (A1-A4, A6): yes",
        f"{r['A3'].residual:.3g}",
        "16 seeded samples (seed 1)",
        f"L = {r.length_scale:.3g} m",
    ],
    "GainReport": lambda r: [f"{r['A5'].residual:.3g}", "16 seeded samples (seed 2)"],
    "RegionEstimate": lambda r: [
        f"<= {r.level:.6g}",
        f"bound by {r.binding}",
        f"{r.fraction:.1%}",
        "128 seeded samples",
    ],
    "RegionEstimate(LQR)": lambda r: [f"<= {r.level:.6g}", "x^T P x", "closed form"],
    "TuningResult": lambda r: [
        f"{r.decay_rate:.4g} 1/s",
        f"ku={r.gains.ku:.4g}",
        f"level {r.region.level:.4g}",
        f"{r.wall_time:.2f} s",
    ],
    "NominalRun": lambda r: [
        f"{r.t_final:g} s",
        np.array2string(r.peak_torque, precision=4, separator=", "),
        f"{r.final_error:.3g} [rad]/[m]",
    ],
    "ActuationTable": lambda r: [
        "2 subsets checked, 1 in the class",
        f"{r.choices[1].residual:.3g}",
    ],
    "BasinMap": lambda r: [f"{r.fraction:.1%} converged", f"t_final = {r.t_final:g} s"],
    "Comparison": lambda r: [
        f"{r['PID-PBC'].settling_time:.3g}",
        f"{r['PID-PBC'].final_error:.2e}",
        "settling [s]",
    ],
    "BatchResult": lambda r: [
        "success 2",
        f"max {np.max(r.error_norm[r.success]):.3g}",
        "run 2 (error)",
        f"wall {np.median(r.wall_time) * 1e3:.3g} ms",
    ],
    "EquilibriumTable": lambda r: [
        "3 assignable q_u*",
        "maximum (upright)",
        f"{r[1].residual:.2g}",
        "64 starts (grid)",
    ],
    "Equilibrium": lambda r: [
        "a minimum (hanging) of V_u",
        f"{r.residual:.3g}",
        pp.errors.full_precision(r.q_star),
    ],
}


@pytest.mark.parametrize("kind", _kinds())
def test_summary_states_the_key_figures(results, kind):
    res = results[kind]
    text, page = res.summary(), res._repr_html_()
    assert str(res) == text
    for figure in FIGURES[kind](res):
        assert figure in text, (kind, figure, text)
        assert html.escape(figure) in page, (kind, figure)
    assert page.startswith(f"<div class='{type(res)._css}'>") and page.endswith("</div>")
    line = repr(res)
    assert line.startswith(f"{type(res).__name__}(") and line.endswith(")")
    assert "\n" not in line and len(line) < 400, line


def test_an_empty_batch_still_renders_and_exports(results):
    runs = results["BatchResult"]
    empty = runs[np.zeros(len(runs), dtype=bool)]
    d = json.loads(empty.to_json())
    assert d["runs"] == 0 and d["status"] == [] and d["result"] == "BatchResult"
    assert "runs: 0" in empty.summary() and "N=0" in repr(empty)
    # the summary lists as many failures as asked, never more
    assert runs.summary(failures=0).count("(error)") == 0
    assert runs.summary(failures=1).count("run 2 (error)") == 1


# ---------------------------------------------------------------------------- the parts
def test_jsonable_converts_numpy_and_non_finite_values():
    x = np.array([0.1 + 0.2, 1e-300, np.nan, -np.inf])
    out = jsonable({"a": x, 3: (np.int64(7), np.bool_(True)), "f": np.float32(0.5)})
    assert out == {"a": [0.1 + 0.2, 1e-300, None, None], "3": [7, True], "f": 0.5}
    assert type(out["3"][0]) is int and type(out["3"][1]) is bool
    # float64 values come back bit for bit from the JSON text
    assert json.loads(json.dumps(out))["a"][:2] == [0.30000000000000004, 1e-300]
    with pytest.raises(TypeError, match="cannot write a object as JSON"):
        jsonable(object())


def test_table_aligns_text_and_colours_verdicts():
    table = Table(("name", "holds", "note"), (("A1", "yes", "ok"), ("A22", "NO", "")), verdict=1)
    assert table.text() == [
        "name  holds  note",
        "----  -----  ----",
        "A1    yes    ok",
        "A22   NO     ",
    ]
    page = table.html()
    assert page.count("<tr>") == 3
    assert "style='color:#1a7f37'>yes" in page and "style='color:#cf222e'>NO" in page
    assert Table(("a", "b"), ()).text() == ["a  b", "-  -"]
