"""Property-based tests (Hypothesis): random shapes, dtypes, NaN / inf, huge and empty arrays at the
public API and the command line. The only outcomes allowed are a correct result (the right shape,
finite) or a wrenchtab error (a ValueError subclass with a message) -- never a crash, an exception
from inside a kernel, or garbage. The plain suite runs a bounded number of examples per property;
``-m slow`` runs many more."""
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings, strategies as st
import hypothesis.extra.numpy as hnp
import numpy as np
import pytest

import wrenchtab
from wrenchtab.cli.main import main
from wrenchtab.tables.spec import spec_from_dict

FAST = settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
LONG = settings(max_examples=600, deadline=None, suppress_health_check=list(HealthCheck))

finite = st.floats(-0.5, 0.5, allow_nan=False)
anyfloat = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(1e300), st.just(-1e300))
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex128, object, "U3"])


@st.composite
def arrays(draw, min_dims=0, max_dims=3, max_side=7):
    """Arrays of random shape (empty sides included) and dtype, with any float values."""
    dt = draw(dtypes)
    shape = draw(hnp.array_shapes(min_dims=min_dims, max_dims=max_dims, min_side=0, max_side=max_side))
    if dt in (object, "U3"):
        n = int(np.prod(shape))
        items = draw(st.lists(st.one_of(st.text(max_size=3), anyfloat), min_size=n, max_size=n))
        out = np.empty(n, dtype=dt)
        for i, v in enumerate(items):
            out[i] = v if dt is object else str(v)[:3]
        return out.reshape(shape)
    return draw(hnp.arrays(dt, shape, elements=anyfloat if np.dtype(dt).kind == "f" else None))


def poses_like():
    """Mostly near-valid poses (so that results are exercised too), sometimes anything."""
    near = st.lists(finite, min_size=6, max_size=6).map(
        lambda v: [0.2 * v[0], 0.2 * v[1], 0.02 + 0.02 * abs(v[2]), 0.3 * v[3], 0.3 * v[4], 6 * v[5]])
    return st.one_of(near, arrays(), st.lists(anyfloat, max_size=8), st.text(max_size=5), st.none())


def _allowed(fn, *a, **k):
    """Call fn; a wrenchtab error with a message is an allowed outcome (returns None)."""
    try:
        return fn(*a, **k)
    except wrenchtab.WrenchtabError as exc:
        assert str(exc).strip(), "an error without a message"
        return None


def _check_wrench_matrix(pose, coils):
    K = _allowed(wrenchtab.wrench_matrix, "four_disc", "proto64", pose, coils)
    if K is not None:
        assert K.shape[-2] == 6 and np.all(np.isfinite(K))


def _check_decouple(table, pose, clamp):
    d = _allowed(table.decouple, pose, clamp)
    if d is not None:
        assert d.K.shape == (6, table.n_coils) and np.all(np.isfinite(d.K)) and np.all(np.isfinite(d.K_pinv))


def _check_many(table, poses, clamp):
    out = _allowed(table.decouple_many, poses, clamp)
    if out is not None:
        ok = out["status"] == 0
        assert np.all(np.isfinite(out["K"][ok]))


def _check_currents(table, wrench, limit, method):
    d = table.decouple([0.01, 0.02, 0.025, 0.0, 0.0, 0.3])
    i = _allowed(d.currents, wrench, limit, method)
    if i is not None:
        assert i.shape == (table.n_coils,) and np.all(np.isfinite(i))


def _check_allocate(K, wrench, limit, method):
    a = _allowed(wrenchtab.allocate_currents, K, wrench, None, limit, method)
    if a is not None:
        assert np.all(np.isfinite(a.currents))


def _check_unwrap(yaw, period):
    y = _allowed(wrenchtab.unwrap_yaw, yaw, period)
    if y is not None:
        assert np.shape(y) == np.shape(np.asarray(yaw, dtype=float)) and np.all(np.isfinite(y))


def _check_spec(d):
    s = _allowed(spec_from_dict, d)
    if s is not None:
        assert s.n_poses >= 1


AX = st.fixed_dictionaries({"start": st.one_of(finite, anyfloat), "stop": st.one_of(finite, anyfloat),
                            "step": st.one_of(finite, anyfloat, st.just(0)),
                            "units": st.sampled_from(["mm", "m", "deg", "rad", "inch", 3])})
SPECS = st.fixed_dictionaries(
    {"name": st.one_of(st.just("p"), st.text(max_size=6)), "mover": st.sampled_from(["four_disc", "single_disc", "nope", 1]),
     "stator": st.sampled_from(["proto64", "x"]),
     "axes": st.dictionaries(st.sampled_from(["x", "y", "z", "roll", "pitch", "yaw", "w"]), AX, max_size=7)},
    optional={"array_size": st.one_of(st.integers(-2, 9), st.booleans(), st.text(max_size=2)),
              "dtype": st.sampled_from(["float32", "float64", "int8"]),
              "model": st.one_of(st.text(max_size=4), st.dictionaries(st.sampled_from(["field", "quadrature_order", "x"]),
                                                                      st.one_of(st.text(max_size=5), st.lists(st.integers(-1, 70), max_size=4)),
                                                                      max_size=3))})

CLI_WORDS = st.sampled_from(["--pose", "0.01,0,0.02,0,0,0", "1,2", "nan,0,0,0,0,0", "--json", "--mover", "four_disc",
                             "--stator", "proto64", "magfloor", "--coils", "3,4", "-1", "x", "--wrench", "0,0,9.7",
                             "--field", "exact", "auto", "--clamp", "1e400", ""])


def _check_cli(command, words):
    r = CliRunner().invoke(main, [command, *words])
    assert r.exit_code in (0, 1, 2), (words, r.output)
    assert r.exception is None or isinstance(r.exception, SystemExit), (words, repr(r.exception))


@pytest.fixture(scope="module")
def four(tables):
    return tables["four_disc"]


def _properties(cfg):
    @cfg
    @given(pose=poses_like(), coils=st.one_of(st.none(), st.lists(st.integers(-3, 70), max_size=5), arrays(max_dims=2)))
    def wrench_matrix_inputs(pose, coils):
        _check_wrench_matrix(pose, coils)

    @cfg
    @given(pose=poses_like(), clamp=st.booleans())
    def decouple_inputs(table, pose, clamp):
        _check_decouple(table, pose, clamp)

    @cfg
    @given(poses=st.one_of(arrays(), st.lists(st.lists(finite, min_size=6, max_size=6), max_size=4)), clamp=st.booleans())
    def decouple_many_inputs(table, poses, clamp):
        _check_many(table, poses, clamp)

    @cfg
    @given(wrench=st.one_of(arrays(max_dims=2), st.lists(anyfloat, max_size=7)),
           limit=st.one_of(st.none(), anyfloat, arrays(max_dims=1, max_side=17)),
           method=st.sampled_from(["pinv", "recalc", "optimal", "fast", ""]))
    def currents_inputs(table, wrench, limit, method):
        _check_currents(table, wrench, limit, method)

    @cfg
    @given(K=st.one_of(arrays(max_dims=3, max_side=6), hnp.arrays(np.float64, (6, 8), elements=finite)),
           wrench=st.one_of(arrays(max_dims=1), st.lists(finite, min_size=6, max_size=6)),
           limit=st.one_of(anyfloat, st.just(9.0)), method=st.sampled_from(["pinv", "recalc", "optimal", "x"]))
    def allocate_inputs(K, wrench, limit, method):
        _check_allocate(K, wrench, limit, method)

    @cfg
    @given(yaw=st.one_of(arrays(), st.lists(anyfloat, max_size=6)), period=st.one_of(anyfloat, st.just(6.283185307179586)))
    def unwrap_inputs(yaw, period):
        _check_unwrap(yaw, period)

    @cfg
    @given(d=SPECS)
    def spec_inputs(d):
        _check_spec(d)

    @cfg
    @given(command=st.sampled_from(["wrench", "describe", "decouple", "info"]), words=st.lists(CLI_WORDS, max_size=7))
    def cli_inputs(command, words):
        _check_cli(command, words)

    return locals()


_FAST, _LONG = _properties(FAST), _properties(LONG)


def test_wrench_matrix_takes_anything():
    _FAST["wrench_matrix_inputs"]()


def test_decouple_takes_anything(four):
    _FAST["decouple_inputs"](four)


def test_decouple_many_takes_anything(four):
    _FAST["decouple_many_inputs"](four)


def test_currents_take_anything(four):
    _FAST["currents_inputs"](four)


def test_allocate_currents_takes_anything():
    _FAST["allocate_inputs"]()


def test_unwrap_yaw_takes_anything():
    _FAST["unwrap_inputs"]()


def test_spec_from_dict_takes_anything():
    _FAST["spec_inputs"]()


def test_cli_takes_anything():
    _FAST["cli_inputs"]()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(k for k in _LONG if k.endswith("_inputs")))
def test_long_property_runs(name, four):
    fn = _LONG[name]
    if name in ("decouple_inputs", "decouple_many_inputs", "currents_inputs"):
        fn(four)
    else:
        fn()
