"""Property: any YAML document fed to the loader gives a Problem or a ProblemError, never
another exception."""
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from fishocp.errors import ProblemError
from fishocp.spec.problem import Problem, parse_problem

KEYS = ["name", "horizon_s", "initial_state", "fish", "tail", "path", "tolerance_m", "method",
        "solver", "export", "output", "forward_only", "bogus", "stall_deg", "law", "type",
        "offset_deg", "amplitude_deg", "frequency_hz", "phase_deg", "radius", "speed", "center",
        "points", "file", "rate_hz", "calibration", "C_D", "m_b", "X", "psi_deg", "degree",
        "max_iter", "format", "clip", "circle", "sinusoid", "free", "rest"]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(KEYS),
                    st.text(max_size=8))
values = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=4),
                                                   st.dictionaries(st.sampled_from(KEYS), c,
                                                                   max_size=5)),
                      max_leaves=20)
near_valid = st.fixed_dictionaries(
    {"horizon_s": st.one_of(st.floats(-1, 100), st.just("x")),
     "tail": st.fixed_dictionaries({"stall_deg": values, "law": st.dictionaries(
         st.sampled_from(["type", "offset_deg", "amplitude_deg", "frequency_hz", "phase_deg",
                          "file"]), values, max_size=5)})},
    optional={"path": st.dictionaries(st.sampled_from(["type", "radius", "speed", "center",
                                                       "points", "size", "period_s"]),
                                      values, max_size=5),
              "initial_state": values, "fish": st.dictionaries(st.sampled_from(KEYS), values),
              "method": values, "solver": values, "export": values})


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=st.one_of(values, near_valid))
def test_loader_outcome_is_a_problem_or_a_problem_error(doc, tmp_path_factory):
    text = yaml.safe_dump(doc)
    f = tmp_path_factory.mktemp("p") / "p.yaml"
    try:
        p = parse_problem(text, f)
    except ProblemError:
        return
    assert isinstance(p, Problem)


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=200))
def test_loader_survives_garbage_text(text, tmp_path_factory):
    f = tmp_path_factory.mktemp("g") / "g.yaml"
    try:
        parse_problem(text, f)
    except ProblemError:
        pass
