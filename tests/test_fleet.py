"""Several movers on one stator (``wrenchtab.Fleet``): separate where they are apart, one joint
minimum-norm problem where their coils meet, refused when they come too close."""
import numpy as np
import pytest

from wrenchtab import Fleet
from wrenchtab.errors import InputError, PoseError
from wrenchtab.runtime.fleet import edge_clearance, footprint

Z = 0.0192   # the thesis' 6.5 mm levitation height


def test_movers_far_apart_are_their_own_decouplings_bit_for_bit(halbach_coil_table):
    t = halbach_coil_table
    poses = np.array([[-0.8, 0.3, Z, 0.01, -0.01, 0.2], [0.7, -0.4, Z, 0.0, 0.005, -0.6]])
    d = Fleet([t, t]).decouple(poses)
    assert d.groups == ((0,), (1,))
    w = np.array([[1.0, -2.0, 64.0, 0.1, -0.2, 0.05], [-3.0, 1.0, 60.0, 0.0, 0.3, -0.1]])
    i = d.currents(w)
    for k in range(2):
        own = t.decouple(poses[k])
        use = own.coils >= 0
        sl = d.columns[k]
        assert np.array_equal(d.coils[sl], own.coils[use])
        assert np.array_equal(d.K[6 * k:6 * k + 6, sl], own.K[:, use])
        assert np.array_equal(d.K_pinv[sl][:, 6 * k:6 * k + 6], own.K_pinv[use])
        # the currents are K_pinv @ w over the used slots only: equal to the last bits BLAS keeps
        np.testing.assert_allclose(i[sl], own.currents(w[k])[use], rtol=1e-14, atol=1e-14)
        other = d.K[6 * (1 - k):6 * (1 - k) + 6, sl]
        assert not other.any()                     # no coil of one reaches the other


def _shared_poses(t, gap):
    """Two level movers side by side in x, ``gap`` m between their magnets."""
    x0, x1, _, _ = t.mover.xy_bounds()
    half = 0.5 * (x1 - x0)
    return np.array([[-half - 0.5 * gap + 0.0381, 0.02, Z, 0.0, 0.004, 0.02],
                     [half + 0.5 * gap + 0.0381, 0.01, Z, 0.003, 0.0, -0.015]])


def test_overlapping_movers_solve_one_joint_minimum_norm_problem(halbach_coil_table):
    t = halbach_coil_table
    poses = _shared_poses(t, 0.03)
    d = Fleet([t, t]).decouple(poses)
    own = [t.decouple(p) for p in poses]
    sets = [set(o.coils[o.coils >= 0].tolist()) for o in own]
    shared = sets[0] & sets[1]
    assert len(shared) >= 3, f"the poses share {len(shared)} coils; the test needs some"
    assert d.groups == ((0, 1),)
    union = sorted(sets[0] | sets[1])
    assert d.coils.tolist() == union
    # the stacked matrix, built here from each mover's own decoupling
    A = np.zeros((12, len(union)))
    for k, o in enumerate(own):
        for c, col in zip(o.coils.tolist(), o.K.T):
            if c >= 0:
                A[6 * k:6 * k + 6, union.index(c)] = col
    assert np.array_equal(d.K, A)
    Ap = np.linalg.pinv(A)
    scale = np.abs(Ap).max()
    assert np.abs(d.K_pinv - Ap).max() <= 1e-10 * scale
    w = np.array([[2.0, -1.0, 64.7, 0.2, -0.1, 0.03], [-4.0, 0.5, 64.7, 0.0, 0.1, -0.2]])
    i = d.currents(w)
    ref = np.linalg.lstsq(A, w.ravel(), rcond=None)[0]
    assert np.abs(i - ref).max() <= 1e-10 * np.abs(ref).max()
    np.testing.assert_allclose(A @ i, w.ravel(), atol=1e-9 * np.abs(w).max())
    # summing each mover's own request on the shared coils misses the wrenches
    naive = np.zeros(len(union))
    for k, o in enumerate(own):
        for c, ik in zip(o.coils.tolist(), o.currents(w[k]).tolist()):
            if c >= 0:
                naive[union.index(c)] += ik
    assert np.abs(A @ naive - w.ravel()).max() > 1e3 * np.abs(A @ i - w.ravel()).max()


def test_limits_allocate_each_group_on_its_stacked_rows(halbach_coil_table):
    t = halbach_coil_table
    poses = np.vstack([_shared_poses(t, 0.03), [[0.0, 0.6, Z, 0, 0, 0.3]]])
    d = Fleet([t, t, t]).decouple(poses)
    assert d.groups == ((0, 1), (2,))
    w = np.array([[0, 0, 64.7, 0, 0, 0], [30.0, 0, 64.7, 0, 0, 0], [0, 0, 64.7, 0, 0, 0]])
    free = d.currents(w)
    lim = 0.9 * np.abs(free).max()
    clipped = d.currents(w, limit=lim, method="pinv")
    np.testing.assert_allclose(clipped, np.clip(free, -lim, lim), rtol=1e-12, atol=1e-12 * lim)
    opt, allocs = d.allocate(w, limit=lim, method="optimal")
    assert np.abs(opt).max() <= lim + 1e-12 and len(allocs) == 2
    assert allocs[0].status in ("saturated", "infeasible", "clipped")
    np.testing.assert_allclose(d.K[12:18] @ opt, w[2], atol=1e-8 * 64.7)     # the lone mover is met


def test_overlap_and_clearance_are_refused_with_the_movers_and_distance(halbach_coil_table):
    t = halbach_coil_table
    fleet = Fleet([t, t], clearance=0.02)
    with pytest.raises(PoseError, match=r"movers 0 and 1 overlap"):
        fleet.decouple([[0.0, 0.0, Z, 0, 0, 0], [0.3, 0.0, Z, 0, 0, 0.3]])
    with pytest.raises(PoseError, match=r"movers 0 and 1 are 15\.0 mm apart edge to edge; expected at least 20 mm"):
        fleet.decouple([[-0.1726, 0.0, Z, 0, 0, 0], [0.1726, 0.0, Z, 0, 0, 0]])   # 330.2 mm movers
    with pytest.raises(PoseError, match=r"poses have shape \(1, 6\); expected \(2, 6\)"):
        fleet.decouple([[0.0, 0.0, Z, 0, 0, 0]])
    with pytest.raises(PoseError, match="mover 1: "):
        fleet.decouple([[0.0, 0.0, Z, 0, 0, 0], [0.5, 0.0, 0.5, 0, 0, 0]])
    with pytest.raises(InputError, match="expected a non-empty sequence of wrenchtab Tables"):
        Fleet([])
    with pytest.raises(InputError, match=r"wrenches have shape \(6,\)"):
        Fleet([t, t]).decouple(_shared_poses(t, 0.03)).currents(np.zeros(6))


def test_edge_clearance_of_squares_against_closed_forms():
    sq = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    assert edge_clearance(sq, sq + [2.5, 0.0]) == pytest.approx(0.5)
    assert edge_clearance(sq, sq + [3.0, 4.0]) == pytest.approx(np.hypot(1.0, 2.0))   # corner to corner
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    diamond = sq @ np.array([[c, s], [-s, c]])
    assert edge_clearance(sq, diamond + [3.0, 0.0]) == pytest.approx(3.0 - 1.0 - np.sqrt(2))
    assert edge_clearance(sq, sq + [1.9, 0.3]) == 0.0


def test_footprint_turns_with_yaw(halbach_coil_table):
    fp = footprint(halbach_coil_table.mover, [0.1, 0.2, Z, 0, 0, np.pi / 4])
    x0, x1, _, _ = halbach_coil_table.mover.xy_bounds()
    np.testing.assert_allclose(np.abs(fp - [0.1, 0.2]).max(axis=0), [x1 * np.sqrt(2)] * 2)


def test_interaction_is_fed_forward_and_obeys_newtons_third_law(halbach_coil_table):
    t = halbach_coil_table
    fleet = Fleet([t, t])
    poses = _shared_poses(t, 0.03)
    W = fleet.interaction(poses)
    np.testing.assert_allclose(W[0, :3], -W[1, :3], atol=1e-6 * np.abs(W).max())
    assert W[0, 0] > 50.0 and W[1, 0] < -50.0          # edges aligned, 30 mm apart: ~100 N of attraction
    # each pair once and the reaction by the third law (the plant's way): the same wrenches, torques
    # included, to the quadrature's error
    turned = poses.copy()
    turned[1, 1] += 0.08
    turned[1, 5] += 0.05     # 2.9 deg: the corners stay clear
    for P in (poses, turned):
        both, once = fleet.interaction(P), fleet.interaction(P, reaction=True)
        assert np.abs(once - both).max() <= 1e-5 * np.abs(both).max() and np.abs(both[0, 3:]).max() > 1.0
    d = fleet.decouple(poses)
    w = np.array([[0, 0, 64.7, 0, 0, 0]] * 2, dtype=float)
    np.testing.assert_allclose(d.currents(w, interaction=W), d.currents(w - W), rtol=0, atol=0)
    np.testing.assert_allclose(fleet.interaction([[-0.8, 0, Z, 0, 0, 0], [0.8, 0, Z, 0, 0, 0]]), 0.0)


def test_array_tables_of_two_movers_share_their_arrays(tables):
    """A four-disc and a (5-row) single-disc mover on the 64-coil prototype, 4 x 4 arrays overlapping."""
    fd, sd = tables["four_disc"], tables["single_disc"]
    poses = np.array([[-0.07, 0.01, 0.025, 0.0, 0.0, 0.2], [0.07, -0.02, 0.03, 0.05, -0.03, 0.0]])
    d = Fleet([fd, sd]).decouple(poses)
    own = [fd.decouple(poses[0]), sd.decouple(poses[1])]
    shared = set(own[0].coils.tolist()) & set(own[1].coils.tolist())
    assert len(shared) >= 4 and d.groups == ((0, 1),)
    union = sorted(set(own[0].coils.tolist()) | set(own[1].coils.tolist()))
    assert d.coils.tolist() == union
    A = np.zeros((12, len(union)))
    for k, o in enumerate(own):
        A[6 * k:6 * k + 6, [union.index(c) for c in o.coils.tolist()]] = o.K
    assert np.array_equal(d.K, A)
    rows = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]          # the single disc's yaw (row 11) is not controlled
    Ap = np.linalg.pinv(A[rows])
    assert np.abs(d.K_pinv[:, rows] - Ap).max() <= 1e-10 * np.abs(Ap).max()
    assert not d.K_pinv[:, 11].any()


def test_one_table_for_all_and_a_table_each_give_the_same_bits(halbach_coil_table, tmp_path):
    """The one-kernel path (one Table object for every mover) and the per-table path (a second
    load of the same file) agree bit for bit; a refused pose names its mover on both."""
    import wrenchtab
    t = halbach_coil_table
    t2 = wrenchtab.load(t.path)
    poses = np.vstack([_shared_poses(t, 0.03), [[0.0, 0.6, Z, 0, 0, 0.3]]])
    a = Fleet([t, t, t]).decouple(poses)
    b = Fleet([t, t2, t]).decouple(poses)
    for f in ("coils", "K", "K_pinv"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert a.groups == b.groups and a.columns == b.columns
    bad = poses.copy()
    bad[2, 2] = 0.5
    for fleet in (Fleet([t, t, t]), Fleet([t, t2, t])):
        with pytest.raises(PoseError, match="mover 2: "):
            fleet.decouple(bad)


def test_a_wider_table_gives_each_mover_the_other_movers_coils_within_its_reach(wide_coil_table):
    """Mover k's rows hold its wrench of every coil of the union within its table's reach (the
    table's x, y range, 300 mm), its own activation square or not: against the stacked matrix built
    here from an independent implementation of the coil table (scipy), and its minimum-norm inverse
    against numpy's; a third mover far away stays its own decoupling, bit for bit."""
    from test_coiltable import CoilReference
    import wrenchtab
    t = wide_coil_table
    assert t.reach == pytest.approx(0.3) and t.activation[0] == pytest.approx(0.2032)
    ref = CoilReference(t)
    poses = np.vstack([_shared_poses(t, 0.10), [[0.1, 0.62, Z, 0.0, 0.0, 0.3]]])
    own = [t.decouple(p) for p in poses]
    sets = [set(o.coils[o.coils >= 0].tolist()) for o in own]
    assert not sets[0] & sets[1], "the test wants movers that share no active coil"
    d = Fleet([t, t, t]).decouple(poses)
    assert d.groups == ((0, 1), (2,))
    union = sorted(sets[0] | sets[1])
    assert d.coils[d.columns[0]].tolist() == union
    A = np.zeros((12, len(union)))
    links = 0
    for k in range(2):
        c, R = ref.mover_frame(poses[k])
        for m, j in enumerate(union):
            if abs(c[j, 0]) <= t.reach and abs(c[j, 1]) <= t.reach:
                A[6 * k:6 * k + 6, m] = ref.column(c[j], R)
                links += j not in sets[k]
    assert links >= 6, f"{links} coils of one mover within the other's reach; the test needs some"
    K = d.K[:12, d.columns[0]]
    assert np.abs(K - A).max() <= 1e-12 * np.abs(A).max()
    Ap = np.linalg.pinv(A)
    assert np.abs(d.K_pinv[d.columns[0]][:, :12] - Ap).max() <= 1e-10 * np.abs(Ap).max()
    w = np.array([[2.0, -1.0, 64.7, 0.2, -0.1, 0.03], [-4.0, 0.5, 64.7, 0.0, 0.1, -0.2], [0, 0, 64.7, 0, 0, 0]])
    i = d.currents(w)
    np.testing.assert_allclose(A @ i[d.columns[0]], w[:2].ravel(), atol=1e-9 * 64.7)
    sl = d.columns[1]
    use = own[2].coils >= 0
    assert np.array_equal(d.K[12:, sl], own[2].K[:, use]) and np.array_equal(d.K_pinv[sl][:, 12:], own[2].K_pinv[use])
    # the per-table path (a second load of the file) gives the same bits
    b = Fleet([t, wrenchtab.load(t.path), t]).decouple(poses)
    for f in ("coils", "K", "K_pinv"):
        assert np.array_equal(getattr(d, f), getattr(b, f))
