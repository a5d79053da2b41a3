"""What a maglev engineer meets on day one: units typed at the CLI, errors that name units, the
verify picture between nodes, progress in logs, one activation rule per stator, messages that
say what to do, and a coil that fails."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import wrenchtab
from wrenchtab import PoseError
from wrenchtab.base import progress as P
from wrenchtab.cli.main import main
from wrenchtab.physics.presets import get_stator
from wrenchtab.physics.wrench_model import FieldModel

DEG = math.pi / 180
COARSE = FieldModel("exact", quadrature_order=(2, 2, 2))


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


# ---- units at the edges ---------------------------------------------------------------------------

def _wrench_json(*args):
    r = run("wrench", "--mover", "four_disc", "--stator", "proto64", "--field", "exact", "--json", *args)
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


def test_cli_poses_take_units_per_value_and_by_option():
    si = _wrench_json("--pose", "0.01,0.005,0.025,0.01745329252,0,0.5")
    typed = _wrench_json("--pose", "10mm,5mm,2.5cm,1deg,0,0.5rad")
    opt = _wrench_json("--pose", "10,5,25,1,0,28.6478897565", "--units", "mm,deg")
    np.testing.assert_allclose(typed["pose"], si["pose"], rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(opt["pose"], si["pose"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(typed["K"], si["K"], rtol=1e-8, atol=1e-12)
    assert typed["coils"] == si["coils"]


@pytest.mark.parametrize("pose, words", [
    ("10deg,0,20mm,0,0,0", ["x", "'deg' is an angle", "length"]),
    ("0,0,20mm,5mm,0,0", ["roll", "'mm' is a length", "angle"]),
    ("0,0,20parsecs,0,0,0", ["z", "not a unit"]),
    ("0,0,20mm,0,0", ["5 values", "expected 6"]),
])
def test_cli_unit_slips_are_refused_with_the_axis_and_the_kind(pose, words):
    r = run("wrench", "--mover", "four_disc", "--stator", "proto64", "--pose", pose)
    assert r.exit_code == 2
    for w in words:
        assert w in r.output, r.output


def test_bad_units_option_lists_what_it_takes():
    r = run("wrench", "--mover", "four_disc", "--pose", "0,0,20,0,0,0", "--units", "mm")
    assert r.exit_code == 2 and "LENGTH,ANGLE" in r.output and "deg" in r.output


def test_a_pose_off_the_stator_is_an_error_in_wrench_matrix_and_the_cli():
    # millimetres typed as metres: 10 m away from a 0.3 m stator
    with pytest.raises(PoseError, match="metres"):
        wrenchtab.wrench_matrix("four_disc", "proto64", [10, 0, 20, 0, 0, 0], model=COARSE)
    r = run("wrench", "--mover", "four_disc", "--stator", "proto64", "--pose", "0.5,0,0.02,0,0,0")
    assert r.exit_code != 0 and "stator" in r.output and "0.5" in r.output
    # explicit coils far away are still a computation the user asked for (K is then tiny, not refused)
    K = wrenchtab.wrench_matrix("four_disc", "proto64", [0.06, 0.06, 0.02, 0, 0, 0], coils=[0], model=COARSE)
    assert K.shape == (6, 1)


def test_out_of_range_angle_names_radians_and_degrees(tables):
    t = tables["four_disc"]
    with pytest.raises(PoseError) as e:
        t.decouple([0.0381, 0.0, 0.025, 5.0, 0.0, 0.0])  # 5 degrees meant
    msg = str(e.value)
    assert "roll = 5 rad" in msg and "286.5 deg" in msg and "10 deg" in msg and "radians" in msg
    assert "first quadrant" not in msg


def test_verify_cli_region_and_at_take_units(tables, tmp_path):
    path = tables["four_disc"].path
    a = run("verify", path, "--samples", "3", "--json", "-q", "--region", "z=21mm:24mm,roll=-2deg:2deg")
    b = run("verify", path, "--samples", "3", "--json", "-q", "--region", "z=0.021:0.024,roll=-0.034906585:0.034906585")
    assert a.exit_code == 0 and b.exit_code == 0, a.output + b.output
    ja, jb = json.loads(a.output), json.loads(b.output)
    assert ja["K_relative_error"]["overall"] == pytest.approx(jb["K_relative_error"]["overall"], rel=1e-9)


# ---- pictures that show the error ---------------------------------------------------------------

def test_default_cut_lies_between_nodes_on_every_angle_axis_and_the_title_says_so(tables):
    from wrenchtab.analysis.verify import cut_text, default_cut
    for t in tables.values():
        cut = default_cut(t)
        for name in ("roll", "pitch", "yaw"):
            if name in t.axes and len(t.axes[name]) > 1:
                nodes = np.asarray(t.axes[name])
                assert np.min(np.abs(nodes - cut[name])) > 0.25 * np.min(np.diff(nodes)), (name, cut[name])
        assert "between nodes" in cut_text(t, cut)
        on = dict(cut, roll=0.0, pitch=0.0)
        assert "on a node" in cut_text(t, on)


def test_map_between_nodes_shows_more_error_than_on_nodes(tables):
    """The reason for the default: an x-y map at node angles shows the interpolation error of the
    x-y axes only; between nodes it shows the error the summary's median counts."""
    from wrenchtab.analysis.verify import default_cut, xy_maps
    t = tables["four_disc"]
    cut = default_cut(t)
    mid = xy_maps(t, cut, n=5, progress=False)[2]["error"]
    node = xy_maps(t, dict(cut, roll=0.0, pitch=0.0, yaw=0.0), n=5, progress=False)[2]["error"]
    assert np.nanmedian(mid) > 2 * np.nanmedian(node)


def test_decoupling_error_is_reported_per_block_with_units():
    from wrenchtab.analysis.verify import decoupling_blocks
    rng = np.random.default_rng(3)
    E = rng.standard_normal((6, 6))
    F, T = [0, 1, 2], [3, 4, 5]
    b = decoupling_blocks(E, F, T)
    for k, (r, c) in enumerate(((F, F), (F, T), (T, F), (T, T))):
        assert b[k] == pytest.approx(np.linalg.svd(E[np.ix_(r, c)], compute_uv=False)[0], rel=1e-12)
    # a mover without a Tz row: blocks over the rows it controls
    b5 = decoupling_blocks(E[:5, :5], F, [3, 4])
    assert b5[3] == pytest.approx(np.linalg.svd(E[3:5, 3:5], compute_uv=False)[0], rel=1e-12)


def test_verify_text_names_the_blocks_and_their_units(tables):
    r = run("verify", tables["four_disc"].path, "--samples", "4", "-q")
    assert r.exit_code == 0, r.output
    assert "force from force" in r.output and "N/N" in r.output and "N m" in r.output
    assert "||K K+ - I|| 1." not in r.output


# ---- progress everywhere ------------------------------------------------------------------------

def test_line_progress_writes_a_line_per_tenth_when_not_a_terminal(capsys, monkeypatch):
    monkeypatch.setattr(P, "LINE_DELAY", 0.0)
    bar = P.reporter(True, "job", "step", total=50)
    for _ in range(50):
        bar.update(1)
    bar.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert 10 <= len(err) <= 12, err
    assert err[-1].startswith("job") and "50/50" in err[-1] and "100 %" in err[-1]


def test_progress_is_opt_out_in_the_api_and_a_callable_gets_done_and_total(tables, capsys, monkeypatch):
    monkeypatch.setattr(P, "LINE_DELAY", 0.0)
    seen = []
    wrenchtab.simulate("paper-four-translation", tables["four_disc"], duration=0.04,
                       progress=lambda done, total: seen.append((done, total)))
    assert seen and seen[-1] == (40, 40)
    capsys.readouterr()
    wrenchtab.simulate("paper-four-translation", tables["four_disc"], duration=0.04, progress=False)
    assert capsys.readouterr().err == ""
    wrenchtab.simulate("paper-four-translation", tables["four_disc"], duration=0.04)
    assert "simulate paper-four-translation" in capsys.readouterr().err


def test_cli_progress_lines_in_a_log_and_q_silences(tables, tmp_path):
    """The CLI run as a CI job runs it: stderr a pipe, not a terminal."""
    code = ("import wrenchtab.base.progress as P; P.LINE_DELAY = 0.0; from wrenchtab.cli.main import main; "
            "main()")
    args = ["simulate", "--experiment", "paper-four-translation", "--table", tables["four_disc"].path,
            "--duration", "0.05"]
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("simulate")]
    assert len(lines) >= 3 and "%" in lines[-1]
    q = subprocess.run([sys.executable, "-c", code, *args, "-q"], capture_output=True, text=True, timeout=300)
    assert q.returncode == 0 and "simulate" not in q.stderr


# ---- one activation rule per stator -------------------------------------------------------------

def test_magfloor_activation_is_the_thesis_square_everywhere(halbach_coil_table):
    st = get_stator("magfloor")
    d = wrenchtab.describe("halbach", "magfloor")
    assert d["stator"]["activation"]["rule"] == "square"
    assert d["stator"]["activation"]["side_m"] == pytest.approx(0.4064)
    r = run("describe", "--mover", "halbach", "--stator", "magfloor")
    assert "406.4 mm" in r.output and "4 x 4" not in r.output
    rng = np.random.default_rng(5)
    n = 0
    for _ in range(6):
        pose = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.5, 0.5), 0.02, 0.0, 0.0, rng.uniform(0, 2 * np.pi)])
        want = halbach_coil_table.decouple(pose, clamp=True).coils
        want = np.sort(want[want >= 0])
        got = st.active_coils_at(pose)
        np.testing.assert_array_equal(np.sort(got), want)
        assert 24 <= len(got) <= 36
        n += 1
    assert n == 6
    # the n x n array stays selectable
    arr = st.with_activation("array")
    assert len(arr.active_coils_at(np.array([0.1, 0.05, 0.02, 0, 0, 0]))) == arr.array_size ** 2


def test_wrench_matrix_returns_its_coils_by_the_stators_rule():
    pose = [0.0381, 0.0, 0.025, 0.0, 0.0, 0.2]
    K, coils = wrenchtab.wrench_matrix("four_disc", "proto64", pose, model=COARSE, return_coils=True)
    st = get_stator("proto64")
    np.testing.assert_array_equal(coils, st.active_coils_at(np.array(pose)))
    K2 = wrenchtab.wrench_matrix("four_disc", "proto64", pose, coils=coils, model=COARSE)
    np.testing.assert_array_equal(K, K2)
    assert K.shape == (6, len(coils))


# ---- messages -----------------------------------------------------------------------------------

def test_currents_names_the_rows_and_units(tables):
    d = tables["four_disc"].decouple([0.0381, 0.0, 0.025, 0.0, 0.0, 0.0])
    with pytest.raises(wrenchtab.InputError) as e:
        d.currents([0, 0, 9.71])
    assert "has 3 values" in str(e.value) and "Fx, Fy, Fz, Tx, Ty, Tz" in str(e.value) and "N m" in str(e.value)
    assert "or 6" not in str(e.value)


def test_simulate_messages_name_flags_and_parameters(tables):
    r = run("simulate", "--experiment", "paper-four-yaw", "--param", "z=nan", "--exact", "-q")
    assert r.exit_code != 0 and "takes no parameters" in r.output and "expected some of none" not in r.output
    r = run("simulate", "--experiment", "paper-four-translation", "--param", "z=20mm", "--exact", "-q")
    assert r.exit_code != 0 and "has no parameter z" in r.output and "stroke (m, default 0.075)" in r.output
    r = run("simulate", "--experiment", "paper-four-translation", "-q")
    assert r.exit_code == 2 and "--table" in r.output and "--exact" in r.output and "decoupling =" not in r.output


def test_build_messages(tmp_path):
    r = run("build", "--mover", "fourdisc", "--out", tmp_path / "x.h5")
    assert r.exit_code != 0 and "four_disc" in r.output
    looked = r.output.split("looked for", 1)[-1]
    folders = [w for w in looked.replace(",", " ").split() if "/" in w]
    assert len(folders) == len(set(folders)), r.output
    existing = tmp_path / "exists.h5"
    existing.write_bytes(b"x")
    r = run("build", "--mover", "four_disc", "--out", existing)
    assert r.exit_code != 0 and "exists" in r.output and "building" not in r.output


def test_help_wrenchtab_is_a_quick_start():
    doc = wrenchtab.__doc__
    assert len(doc.splitlines()) > 15
    for word in ("wrenchtab build", "wrenchtab.load", "decouple", "currents", "set_disabled_coils", "simulate"):
        assert word in doc, word


def test_c_export_doc_states_one_format_version():
    import re
    from pathlib import Path
    from wrenchtab.export.c_export import BINARY_VERSION
    text = (Path(__file__).parents[1] / "docs" / "c-export.md").read_text()
    versions = set(re.findall(r"format v(\d+)", text)) | set(re.findall(r"format version = (\d+)", text))
    assert versions == {str(BINARY_VERSION)}, versions


# ---- a failed coil ------------------------------------------------------------------------------

def _biggest_coil(d):
    i = d.currents([0, 0, 9.81 * 0.5, 0, 0, 0][:len(d.rows)] if len(d.rows) < 6 else [0, 0, 5.0, 0, 0, 0])
    return int(d.coils[np.argmax(np.abs(i))])


@pytest.mark.parametrize("which", ["four_disc", "coil"])
def test_disabled_coils_zero_their_column_and_pinv_spreads_over_the_rest(which, tables, halbach_coil_table):
    t = tables["four_disc"] if which == "four_disc" else halbach_coil_table
    pose = (np.array([0.0381, 0.0, 0.025, 0.0, 0.0, 0.1]) if which == "four_disc"
            else np.array([0.1, 0.05, 0.02, 0.0, 0.0, 0.3]))
    d0 = t.decouple(pose)
    fail = [int(d0.coils[d0.active][1]), int(d0.coils[d0.active][4])]
    try:
        t.set_disabled_coils(fail)
        assert t.disabled_coils == tuple(sorted(fail))
        d = t.decouple(pose)
        dead = np.isin(d.coils, fail)
        assert dead.sum() == 2 and np.array_equal(d.disabled, dead)
        assert np.all(d.K[:, dead] == 0) and np.all(d.K_pinv[dead] == 0)
        np.testing.assert_array_equal(d.K[:, ~dead], d0.K[:, ~dead])
        rows = [wrenchtab.ROW_NAMES.index(r) for r in d.rows]
        keep = d.active & ~dead
        ref = np.linalg.pinv(d0.K[np.ix_(rows, np.flatnonzero(keep))])
        scale = np.abs(ref).max()
        assert np.abs(d.K_pinv[keep] - ref).max() <= 1e-10 * scale
        assert d.condition_number > d0.condition_number
        # the other entry points agree
        buf, ibuf = t.buffers()
        buf[:6] = pose
        assert t.decouple_into(buf, ibuf) == 0
        lay = t.layout
        np.testing.assert_array_equal(buf[lay["K"]].reshape(6, -1), d.K)
        many = t.decouple_many(pose[None])
        np.testing.assert_array_equal(many["K"][0], d.K)
        np.testing.assert_array_equal(many["K_pinv"][0], d.K_pinv)
    finally:
        t.set_disabled_coils(())
    d1 = t.decouple(pose)
    np.testing.assert_array_equal(d1.K, d0.K)
    np.testing.assert_array_equal(d1.K_pinv, d0.K_pinv)
    assert d1.disabled is None and t.disabled_coils == ()


def test_too_many_disabled_coils_is_refused_as_singular_and_bad_indices_are_refused(tables):
    t = tables["four_disc"]
    pose = [0.0381, 0.0, 0.025, 0.0, 0.0, 0.1]
    d0 = t.decouple(pose)
    try:
        t.set_disabled_coils(d0.coils[:-3])  # three coils cannot control five rows
        with pytest.raises(PoseError, match="singular") as e:
            t.decouple(pose)
        assert "disabled" in str(e.value)
    finally:
        t.set_disabled_coils(None)
    for bad in ([-1], [10 ** 6], [1.5]):
        with pytest.raises(wrenchtab.WrenchtabError):
            t.set_disabled_coils(bad)
    assert t.disabled_coils == ()


@pytest.mark.parametrize("which", ["four_disc", "coil"])
def test_c_decoupler_drops_the_same_coils_bit_identically(which, tables, halbach_coil_table, tmp_path):
    import shutil
    from wrenchtab.export.c_export import TABLE_FILE, compile_check_tool, export_c, run_check_tool
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    t = tables["four_disc"] if which == "four_disc" else halbach_coil_table
    pose = (np.array([0.0381, 0.0, 0.025, 0.0, 0.0, 0.1]) if which == "four_disc"
            else np.array([0.1, 0.05, 0.02, 0.0, 0.0, 0.3]))
    d0 = t.decouple(pose)
    fail = [int(d0.coils[d0.active][0]), int(d0.coils[d0.active][5])]
    export_c(t.path, tmp_path / "c", table=t)
    exe = compile_check_tool(tmp_path / "c")
    rng = np.random.default_rng(11)
    poses = pose + rng.uniform(-1, 1, (40, 6)) * [0.003, 0.003, 0.0005, 0.002, 0.002, 0.05]
    try:
        t.set_disabled_coils(fail)
        py = t.decouple_many(poses)
        c = run_check_tool(exe, tmp_path / "c" / TABLE_FILE, poses, disabled=fail)
    finally:
        t.set_disabled_coils(())
    ok = py["status"] == 0
    assert ok.sum() >= 30
    np.testing.assert_array_equal(c["status"], py["status"])
    np.testing.assert_array_equal(c["K"][ok], py["K"][ok])
    np.testing.assert_array_equal(c["K_pinv"][ok], py["K_pinv"][ok])
    dead = np.isin(py["coils"], fail) & ok[:, None]
    assert dead.sum() >= 30 and np.all(c["K"].transpose(0, 2, 1)[dead] == 0)


def test_simulate_fail_coil_mid_flight(tables):
    t = tables["four_disc"]
    base = wrenchtab.simulate("paper-four-translation", t, duration=0.12, progress=False)
    k = 60
    coil = int(base.coils[np.argmax(np.abs(base.currents[k]))])
    r = wrenchtab.simulate("paper-four-translation", t, duration=0.12, faults=[(coil, 0.06)], progress=False)
    s = r.summary
    assert s["faults"] == [{"coil": coil, "time_s": 0.06}] and s["fault_aware"] and not s["lost"]
    col = list(r.coils).index(coil)
    assert np.all(r.currents[k:, col] == 0) and np.all(r.commands[k:, col] == 0)
    assert np.any(r.currents[:k, col] != 0)
    assert t.disabled_coils == ()  # the table is handed back as it came
    blind = wrenchtab.simulate("paper-four-translation", t, duration=0.12, faults=[(coil, 0.06)],
                               fault_aware=False, progress=False)
    e = lambda res: np.abs(res.error[k:, :3]).max()
    assert e(blind) > e(r)  # telling the controller helps
    with pytest.raises(wrenchtab.InputError, match="coil index"):
        wrenchtab.simulate("paper-four-translation", t, duration=0.05, faults=[(999, 0.01)], progress=False)
    with pytest.raises(wrenchtab.InputError, match="after the run ends"):
        wrenchtab.simulate("paper-four-translation", t, duration=0.05, faults=[(coil, 1.0)], progress=False)


def test_cli_fail_coil(tables):
    r = run("simulate", "--experiment", "paper-four-translation", "--table", tables["four_disc"].path,
            "--duration", "0.05", "--fail-coil", "20@0.02", "-q")
    assert r.exit_code == 0, r.output
    assert "coil 20 failed at t = 0.02 s" in r.output and "dropped it" in r.output
    r = run("simulate", "--experiment", "paper-four-translation", "--table", tables["four_disc"].path,
            "--duration", "0.05", "--fail-coil", "twenty", "-q")
    assert r.exit_code == 2 and "IDX@T" in r.output
