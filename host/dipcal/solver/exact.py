"""``exact``: Eq. 13 of the paper solved as a constrained problem, by Levenberg-Marquardt.

Problem (data already scaled to |y| ~ 1, see ``dipcal.solver.fit``)::

    minimise  sum_k  la_k |f_k - H_a y_a,k + v_a|^2
                   + lm_k |m_k - H_m y_m,k + v_m|^2
                   + ll_k (d - f_k^T R m_k)^2
    over      |f_k| = |m_k| = 1,  R in SO(3),  d = -sin(dip)

Constraints are enforced by the parameterisation, not by penalties:

* f_k, m_k move on the unit sphere: f <- normalise(f + t1 a + t2 b) with (t1, t2) an
  orthonormal basis of the tangent plane (2 unknowns per vector, 4 per sample);
* R <- exp([w]x) R (3 unknowns), d (1 unknown);
* gauge fixed: H_a symmetric (6), H_m = P G with G symmetric (6) and P the detected
  signed-permutation axis map; plus v_a, v_m (3 + 3).  22 global unknowns in all,
  exactly the number the data determine.

Each LM step solves the normal equations by the Schur complement of the 4x4 per-sample
blocks (each diagonal + rank one, inverted by Sherman-Morrison): O(N) work per iteration,
then a 22 x 22 solve.  Damping: mu * diag(J^T J) on the globals and mu * U_k on the locals
of sample k (its own 4x4 block of J^T J; see ``schur_solve``); mu adapted by the gain ratio against the decrease
the linear model predicts (Nielsen's rule).  Both paths run the one driver
``lm.levenberg_marquardt`` (``FastModel``, ``ReferenceModel`` adapt them to it): it stops
when the relative decrease of the cost is below ``ftol`` and the step is small (``xtol``),
or after ``max_iter`` iterations, each reason with its status and message
(``lm.TERMINATION_MESSAGES``).

``solve_reference`` is the plain batched-4x4 version (checked against the dense Jacobian
in the tests); ``solve`` (= ``fast_solve``) takes the same steps in tangent-space form
(see the comment above ``Problem``).
"""

import numpy as np

from dipcal.solver import gauge, init, lm
from dipcal.solver.result import FitResult

NG = 22          # global unknowns
CHUNK = 1 << 12  # samples per block of the fast path's O(N) loops (stays in cache)
SLICE_A = slice(0, 9)
SLICE_M = slice(9, 18)
SLICE_L = slice(18, 22)
# symmetric basis: (i, j) pairs in parameter order
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


_SYM_FULL = np.array([0, 3, 4, 3, 1, 5, 4, 5, 2])      # row-major 3x3 -> index in _SYM


def sym_from(p):
    """Symmetric 3x3 matrix from its 6 parameters (order _SYM)."""
    return np.asarray(p, float)[_SYM_FULL].reshape(3, 3)


def sym_to(H):
    return np.array([(H[i, j] + H[j, i]) / 2.0 for (i, j) in _SYM])


def sym_basis_apply(Y):
    """E_j y for the 6 symmetric basis matrices: (N, 3, 6)."""
    N = len(Y)
    out = np.zeros((N, 3, 6))
    for t, (i, j) in enumerate(_SYM):
        if i == j:
            out[:, i, t] = Y[:, i]
        else:
            out[:, i, t] = Y[:, j]
            out[:, j, t] = Y[:, i]
    return out


def tangent_basis(F):
    """Two orthonormal tangent vectors (N,3) each, perpendicular to unit rows of F."""
    a = np.zeros_like(F)
    use_x = np.abs(F[:, 0]) < 0.9
    a[use_x, 0] = 1.0
    a[~use_x, 1] = 1.0
    t1 = a - F * dot3(a, F)[:, None]
    t1 /= np.sqrt(dot3(t1, t1))[:, None]
    t2 = np.empty_like(F)
    t2[:, 0] = F[:, 1] * t1[:, 2] - F[:, 2] * t1[:, 1]
    t2[:, 1] = F[:, 2] * t1[:, 0] - F[:, 0] * t1[:, 2]
    t2[:, 2] = F[:, 0] * t1[:, 1] - F[:, 1] * t1[:, 0]
    return t1, t2


def mul3(Y, A):
    """Y @ A.T for Y (N,3), A (3,3).  (A BLAS product: ~25x faster than broadcasting the
    three columns, which this used to do on the belief that matmul is slow here.)"""
    return np.asarray(Y, float) @ np.asarray(A, float).T


def dot3(X, Y):
    return X[:, 0] * Y[:, 0] + X[:, 1] * Y[:, 1] + X[:, 2] * Y[:, 2]


class State:
    """Parameters of the normalised problem."""

    def __init__(self, Ha, va, G, P, vm, R, d, F, M, copy=True):
        self.Ha = np.array(Ha, float)
        self.va = np.array(va, float)
        self.G = np.array(G, float)
        self.P = np.array(P, float)
        self.vm = np.array(vm, float)
        self.R = np.array(R, float)
        self.d = float(d)
        # copy=False: the directions are taken over (the caller gives them up), not copied
        self.F = np.array(F, float) if copy else np.asarray(F, float)
        self.M = np.array(M, float) if copy else np.asarray(M, float)

    @property
    def Hm(self):
        return self.P @ self.G

    def copy(self):
        return State(self.Ha, self.va, self.G, self.P, self.vm, self.R, self.d, self.F, self.M)

    def global_vector(self):
        return np.concatenate([sym_to(self.Ha), self.va, sym_to(self.G), self.vm, np.zeros(3), [self.d]])


def residuals(st, Ya, Ym, wa, wm, wl):
    """Weighted residuals ra (N,3), rm (N,3), rl (N,) of Eq. 12 (w = sqrt(lambda))."""
    ea = st.F - mul3(Ya, st.Ha) + st.va
    em = st.M - mul3(Ym, st.Hm) + st.vm
    RM = mul3(st.M, st.R)
    s = st.d - dot3(st.F, RM)
    return wa[:, None] * ea, wm[:, None] * em, wl * s


def cost(st, Ya, Ym, wa, wm, wl):
    ra, rm, rl = residuals(st, Ya, Ym, wa, wm, wl)
    return float(np.sum(ra * ra) + np.sum(rm * rm) + np.sum(rl * rl))


def jacobian_blocks(st, Ya, Ym, wa, wm, wl):
    """The Jacobian of the stacked residual [ra; rm; rl] per sample, split into
    local (4 unknowns: tangent steps of f_k, m_k) and global (22 unknowns) parts.

    Returns a dict: Tf (N,3,2), Tm (N,3,2) tangent bases; Al (N,4) d rl/d local;
    Ba (N,3,9), Bm (N,3,9) d ra/d accel globals, d rm/d mag globals; Bl (N,4)
    d rl/d (w, d).  (ra depends on f only through +wa*Tf, rm on m through +wm*Tm.)"""
    N = len(Ya)
    t1, t2 = tangent_basis(st.F)
    s1, s2 = tangent_basis(st.M)
    RM = st.M @ st.R.T
    RtF = st.F @ st.R
    Al = np.empty((N, 4))
    Al[:, 0] = -np.sum(RM * t1, 1)
    Al[:, 1] = -np.sum(RM * t2, 1)
    Al[:, 2] = -np.sum(RtF * s1, 1)
    Al[:, 3] = -np.sum(RtF * s2, 1)
    Al *= wl[:, None]
    Ba = np.empty((N, 3, 9))
    Ba[:, :, :6] = -sym_basis_apply(Ya)
    Ba[:, :, 6:] = np.eye(3)
    Ba *= wa[:, None, None]
    Bm = np.empty((N, 3, 9))
    Bm[:, :, :6] = -np.einsum("ij,njt->nit", st.P, sym_basis_apply(Ym))
    Bm[:, :, 6:] = np.eye(3)
    Bm *= wm[:, None, None]
    Bl = np.empty((N, 4))
    Bl[:, :3] = -np.cross(RM, st.F)
    Bl[:, 3] = 1.0
    Bl *= wl[:, None]
    Tf = np.stack([t1, t2], 2)
    Tm = np.stack([s1, s2], 2)
    return {"Tf": Tf, "Tm": Tm, "Al": Al, "Ba": Ba, "Bm": Bm, "Bl": Bl}


def dense_jacobian(st, Ya, Ym, wa, wm, wl):
    """Full Jacobian (7N x (4N + 22)) in the order [ra_1..N (3 each), rm, rl] x
    [local f_k (2 each), local m_k (2 each), globals]; for tests on small N."""
    N = len(Ya)
    J = jacobian_blocks(st, Ya, Ym, wa, wm, wl)
    out = np.zeros((7 * N, 4 * N + NG))
    for k in range(N):
        ra = slice(3 * k, 3 * k + 3)
        rm = slice(3 * N + 3 * k, 3 * N + 3 * k + 3)
        rl = 6 * N + k
        out[ra, 2 * k:2 * k + 2] = wa[k] * J["Tf"][k]
        out[rm, 2 * N + 2 * k:2 * N + 2 * k + 2] = wm[k] * J["Tm"][k]
        out[rl, 2 * k:2 * k + 2] = J["Al"][k, :2]
        out[rl, 2 * N + 2 * k:2 * N + 2 * k + 2] = J["Al"][k, 2:]
        out[ra, 4 * N + 0:4 * N + 9] = J["Ba"][k]
        out[rm, 4 * N + 9:4 * N + 18] = J["Bm"][k]
        out[rl, 4 * N + 18:4 * N + 22] = J["Bl"][k]
    return out


def stacked_residual(st, Ya, Ym, wa, wm, wl):
    ra, rm, rl = residuals(st, Ya, Ym, wa, wm, wl)
    return np.concatenate([ra.ravel(), rm.ravel(), rl])


def apply_step(st, dloc, dglob, bases=None):
    """New state after a step: dloc (N,4), dglob (22,)."""
    new = st.copy()
    if bases is None:
        t1, t2 = tangent_basis(st.F)
        s1, s2 = tangent_basis(st.M)
    else:
        t1, t2, s1, s2 = bases
    new.F = init.unit_rows(st.F + t1 * dloc[:, 0:1] + t2 * dloc[:, 1:2])
    new.M = init.unit_rows(st.M + s1 * dloc[:, 2:3] + s2 * dloc[:, 3:4])
    new.Ha = st.Ha + sym_from(dglob[0:6])
    new.va = st.va + dglob[6:9]
    new.G = st.G + sym_from(dglob[9:15])
    new.vm = st.vm + dglob[15:18]
    new.R = gauge.expm_so3(dglob[18:21]) @ st.R
    new.d = float(np.clip(st.d + dglob[21], -1.0, 1.0))
    return new


def normal_equations(st, Ya, Ym, wa, wm, wl):
    """Blocks of J^T J and J^T r: U (N,4,4), W (N,4,22), V (22,22), gl (N,4), gg (22,)."""
    N = len(Ya)
    J = jacobian_blocks(st, Ya, Ym, wa, wm, wl)
    ra, rm, rl = residuals(st, Ya, Ym, wa, wm, wl)
    Al, Ba, Bm, Bl = J["Al"], J["Ba"], J["Bm"], J["Bl"]
    # local block
    U = Al[:, :, None] * Al[:, None, :]
    U[:, 0, 0] += wa * wa
    U[:, 1, 1] += wa * wa
    U[:, 2, 2] += wm * wm
    U[:, 3, 3] += wm * wm
    # A_a = wa*Tf, A_m = wm*Tm
    AaT = wa[:, None, None] * np.transpose(J["Tf"], (0, 2, 1))     # (N,2,3)
    AmT = wm[:, None, None] * np.transpose(J["Tm"], (0, 2, 1))
    W = np.zeros((N, 4, NG))
    W[:, 0:2, SLICE_A] = AaT @ Ba
    W[:, 2:4, SLICE_M] = AmT @ Bm
    W[:, :, SLICE_L] = Al[:, :, None] * Bl[:, None, :]
    V = np.zeros((NG, NG))
    Ba2 = Ba.reshape(3 * N, 9)
    Bm2 = Bm.reshape(3 * N, 9)
    V[SLICE_A, SLICE_A] = Ba2.T @ Ba2
    V[SLICE_M, SLICE_M] = Bm2.T @ Bm2
    V[SLICE_L, SLICE_L] = Bl.T @ Bl
    gl = np.empty((N, 4))
    gl[:, 0:2] = np.einsum("nij,nj->ni", AaT, ra)
    gl[:, 2:4] = np.einsum("nij,nj->ni", AmT, rm)
    gl += Al * rl[:, None]
    gg = np.zeros(NG)
    gg[SLICE_A] = Ba2.T @ ra.ravel()
    gg[SLICE_M] = Bm2.T @ rm.ravel()
    gg[SLICE_L] = Bl.T @ rl
    return U, W, V, gl, gg


def schur_solve(U, W, V, gl, gg, mu, local="block"):
    """Damped step (J^T J + mu Delta) delta = -J^T r by the Schur complement.  Delta is
    diag(J^T J) (floored) on the globals; on the locals of each sample it is the sample's own
    4x4 block U_k (``local="block"``, the solvers' choice: an SPD scaling like Marquardt's,
    which makes the damped block (1 + mu) U_k) or diag(U_k) (``local="diag"``, Marquardt)."""
    N = len(U)
    dV = np.maximum(np.diag(V), 1e-12 * max(1.0, np.max(np.diag(V))))
    if local == "block":
        Ud = (1.0 + mu) * U
    else:
        dU = np.maximum(np.einsum("nii->ni", U), 1e-12)
        Ud = U.copy()
        idx = np.arange(4)
        Ud[:, idx, idx] += mu * dU
    Ui = np.linalg.inv(Ud)
    Z = Ui @ W                                   # (N,4,22)
    zg = np.einsum("nij,nj->ni", Ui, gl)         # (N,4)
    W2 = W.reshape(4 * N, NG)
    S = V + np.diag(mu * dV) - W2.T @ Z.reshape(4 * N, NG)
    rhs = -gg + W2.T @ zg.reshape(4 * N)
    S = (S + S.T) / 2.0
    try:
        dg = np.linalg.solve(S, rhs)
    except np.linalg.LinAlgError:
        dg = np.linalg.lstsq(S, rhs, rcond=None)[0]
    dl = -(zg + np.einsum("nij,j->ni", Z, dg))
    return dl, dg, S


def reduced_hessian(st, Ya, Ym, wa, wm, wl):
    """Schur complement S of J^T J for the 22 globals at mu = 0 (Fisher information of the
    globals with the per-sample unknowns profiled out)."""
    U, W, V, gl, gg = normal_equations(st, Ya, Ym, wa, wm, wl)
    N = len(U)
    Ui = np.linalg.inv(U)
    Z = Ui @ W
    S = V - W.reshape(4 * N, NG).T @ Z.reshape(4 * N, NG)
    return (S + S.T) / 2.0


class ReferenceModel:
    """``lm.levenberg_marquardt``'s model for the reference path (batched 4x4 algebra)."""

    def __init__(self, Ya, Ym, wa, wm, wl):
        self.args = (Ya, Ym, wa, wm, wl)

    def evaluate(self, st):
        return cost(st, *self.args), None

    def linearize(self, st, _r):
        U, W, V, gl, gg = normal_equations(st, *self.args)
        dV = np.maximum(np.diag(V), 1e-12 * max(1.0, np.max(np.diag(V))))
        return U, W, V, gl, gg, dV

    def gradient_norm(self, sysd):
        gl, gg = sysd[3], sysd[4]
        return max(np.max(np.abs(gg)), np.max(np.abs(gl)) if len(gl) else 0.0)

    def step(self, sysd, mu):
        U, W, V, gl, gg, dV = sysd
        dl, dg, _S = schur_solve(U, W, V, gl, gg, mu)
        # decrease predicted by the linear model: -h.g + mu h^T Delta h
        pred = -(np.sum(dl * gl) + dg @ gg) + mu * (np.einsum("ni,nij,nj->", dl, U, dl) + dV @ (dg * dg))
        return (dl, dg), pred

    def apply(self, st, step):
        return apply_step(st, step[0], step[1])

    def step_norm(self, step):
        dl, dg = step
        return max(np.max(np.abs(dg)), np.max(np.hypot(dl[:, 0], dl[:, 1])), np.max(np.hypot(dl[:, 2], dl[:, 3])))


def solve_reference(st, Ya, Ym, wa, wm, wl, max_iter=100, ftol=1e-12, xtol=1e-10, mu0=1e-4, callback=None):
    """Reference LM (batched 4x4 algebra, easy to check against the dense Jacobian);
    ``solve`` (= ``fast_solve``) takes the same steps faster.  Both run
    ``lm.levenberg_marquardt``; ``callback(iteration, cost)``."""
    st, info = lm.levenberg_marquardt(ReferenceModel(Ya, Ym, wa, wm, wl), st, max_iter=max_iter, ftol=ftol,
                                      xtol=xtol, mu0=mu0, callback=callback)
    return st, _result(st, info)


def _result(st, info):
    return FitResult(method="exact", state=st, cost=info["cost"], cost_history=info["history"], nit=info["nit"],
                     nfev=info["nfev"], status=info["status"], message=info["message"], success=info["status"] > 0,
                     time_s=info["time_s"])


# ----------------------------------------------------------------------------- fast path
# The same Levenberg-Marquardt iterations as ``solve_reference``, in tangent-space (3-vector)
# form and laid out component-major for numpy.
#
# Per sample, the local unknowns are the tangent steps of f and m.  Let B_a = [-E(y_a) | I]
# (3 x 9: d(f - H_a y_a + v_a)/d accel globals, E the symmetric basis), B_m = [-P E(y_m) | I],
# Pi_f = I - f f^T, a_f = -wl Pi_f R m and a_m = -wl Pi_m R^T f (the dip row's local Jacobian
# as tangent 3-vectors).  The sample's 4x4 block is U = D + a a^T, D = diag(wa^2 I, wm^2 I),
# so by Sherman-Morrison (c = 1 / (1 + ag), ag = |a_f|^2 / wa^2 + |a_m|^2 / wm^2)
#
#   sum_k W^T U^-1 W = [ VA - sum wa^2 p_a p_a^T,  0,  sum q_a Bl^T ]
#                      [ 0,  VM - sum wm^2 p_m p_m^T,  sum q_m Bl^T ]  -  sum c Y Y^T,
#                      [ sym,  sym,  sum ag Bl Bl^T                  ]
#
# with p_a = B_a^T f, q_a = B_a^T a_f (9-vectors), Y = [q_a; q_m; ag Bl] (22-vector) and
# VA = sum wa^2 B_a^T B_a from the data's second moments (once per solve).  Sums of B^T v
# over samples (gradient, right-hand side) are closed forms in the 3x3 moment sum y v^T; the
# back-substitution needs B dtheta = -dH y + dv, one 3x3 product.  No tangent bases are
# formed: local steps are tangent 3-vectors and f <- normalise(f + df).
#
# The locals are damped with their own block (mu U_k), so the damped block is (1 + mu) U_k,
# S(mu) = V + mu diag(V) - sum W^T U^-1 W / (1 + mu) and the right-hand side scales the same
# way: all O(N) work of an iteration is done once, a rejected trial step costs one 22 x 22
# solve and one back-substitution.  Every O(N) operation is a (3,3) @ (3,N) product, a 9- or
# 22-row BLAS product (A @ A.T: syrk), or element-wise on contiguous (k, N) arrays.


def _bt_rows(out, y, ve, vv):
    """Per-sample rows of B^T v into out (9, N): rows 0..5 -(E_p y).ve, rows 6..8 vv
    (ve = v for the accelerometer, P^T v for the magnetometer; vv = v)."""
    np.multiply(y[0], ve[0], out=out[0])
    np.multiply(y[1], ve[1], out=out[1])
    np.multiply(y[2], ve[2], out=out[2])
    np.multiply(y[1], ve[0], out=out[3])
    out[3] += y[0] * ve[1]
    np.multiply(y[2], ve[0], out=out[4])
    out[4] += y[0] * ve[2]
    np.multiply(y[2], ve[1], out=out[5])
    out[5] += y[1] * ve[2]
    np.negative(out[0:6], out=out[0:6])
    out[6:9] = vv
    return out


def _bt_sum(y, ve, vv):
    """sum over samples of B^T v (9,), from the 3x3 moment sum y ve^T."""
    Y2 = y @ ve.T
    out = np.empty(9)
    for t, (i, j) in enumerate(_SYM):
        out[t] = -Y2[i, i] if i == j else -(Y2[i, j] + Y2[j, i])
    out[6:9] = vv.sum(1)
    return out


def _sym_basis():
    E = np.zeros((6, 3, 3))
    for t, (i, j) in enumerate(_SYM):
        E[t, i, j] = E[t, j, i] = 1.0
    return E


_E = _sym_basis()
_EE = np.einsum("pij,qjk->pqik", _E, _E)        # E_p E_q


def _v_block(w2, y, P):
    """sum_k w_k^2 B_k^T B_k (9 x 9) from the weighted moments of y (B = [-P E(y) | I]):
    (P E_p y).(P E_q y) = y^T E_p E_q y, so the block is tr(E_p E_q M2), -(P E_p M1), M0 I."""
    M2 = (y * w2) @ y.T
    M1 = y @ w2
    V = np.zeros((9, 9))
    V[:6, :6] = np.einsum("pqik,ki->pq", _EE, M2)
    V[:6, 6:9] = -np.einsum("ij,pjk,k->pi", P, _E, M1)
    V[6:9, :6] = V[:6, 6:9].T
    V[6:9, 6:9] = float(w2.sum()) * np.eye(3)
    return V


def _cross_cm(a, b):
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _dot_cm(a, b):
    return np.einsum("in,in->n", a, b)


class Problem:
    """One weighted problem (normalised readings Ya, Ym (N, 3), square-root weights wa, wm,
    wl (N,), axis map P), component-major, with its data-only blocks."""

    def __init__(self, Ya, Ym, wa, wm, wl, P, prior=None):
        self.N = len(Ya)
        # an optional Gaussian prior on the globals p = [sym(H_a), v_a, sym(G), v_m, 0, d]
        # (the rotation's entries carry weight 0): the cost gains sum w2 (p - p0)^2
        # (``stream_prior``)
        self.prior = None if prior is None else (np.asarray(prior[0], float), np.asarray(prior[1], float))
        self.ya = np.ascontiguousarray(np.asarray(Ya, float).T)
        self.ym = np.ascontiguousarray(np.asarray(Ym, float).T)
        self.wa = np.ascontiguousarray(wa, float)
        self.wm = np.ascontiguousarray(wm, float)
        self.wl = np.ascontiguousarray(wl, float)
        self.P = np.asarray(P, float)
        self.wa2 = self.wa * self.wa
        self.wm2 = self.wm * self.wm
        self.wl2 = self.wl * self.wl
        self.VA = _v_block(self.wa2, self.ya, np.eye(3))
        self.VM = _v_block(self.wm2, self.ym, self.P)

    # state x = [Ha, va, G, vm, R, d, F (3,N), M (3,N)]
    def pack(self, st):
        return [np.array(st.Ha, float), np.array(st.va, float), np.array(st.G, float), np.array(st.vm, float),
                np.array(st.R, float), float(st.d), np.ascontiguousarray(np.asarray(st.F, float).T),
                np.ascontiguousarray(np.asarray(st.M, float).T)]

    def unpack(self, x):
        Ha, va, G, vm, R, d, F, M = x
        return State(Ha, va, G, self.P, vm, R, d, F.T, M.T, copy=False)

    def residuals(self, x, sl=slice(None)):
        """Unweighted ea, em (3,n), s (n,) and R m (3,n) at x, for the samples sl (all)."""
        Ha, va, G, vm, R, d, F, M = x
        F = F[:, sl]
        M = M[:, sl]
        ea = F - Ha @ self.ya[:, sl]
        ea += va[:, None]
        em = M - (self.P @ G) @ self.ym[:, sl]
        em += vm[:, None]
        RM = R @ M
        s = d - _dot_cm(F, RM)
        return ea, em, s, RM

    def cost_of(self, res, sl=slice(None)):
        ea, em, s, _ = res
        return float(self.wa2[sl] @ _dot_cm(ea, ea) + self.wm2[sl] @ _dot_cm(em, em) + self.wl2[sl] @ (s * s))

    def prior_residual(self, x):
        """p - p0 of the globals (22,), or None without a prior."""
        if self.prior is None:
            return None
        # R's entries: its rotation vector (a global step w turns R into exp(w) R, so
        # d rotvec / d w = I for the small rotations a prior is about)
        return np.concatenate([sym_to(x[0]), x[1], sym_to(x[2]), x[3], gauge.logm_so3(x[4]), [x[5]]]) \
            - self.prior[0]

    def cost(self, x):
        """The cost at x, block by block (no (3,N) residual arrays are kept)."""
        e = self.prior_residual(x)
        total = 0.0 if e is None else float(self.prior[1] @ (e * e))
        for lo in range(0, self.N, CHUNK):
            sl = slice(lo, min(self.N, lo + CHUNK))
            total += self.cost_of(self.residuals(x, sl), sl)
        return total

    def system(self, x, res=None):
        """Everything of the step at x (with its residuals res, or None: recomputed block by
        block) that does not depend on mu.
        The O(N) work runs over blocks of ``CHUNK`` samples (temporaries stay in cache and
        memory stays O(CHUNK)); the per-sample parts are written into (3,N)/(N,) arrays."""
        N = self.N
        gmax = np.zeros(2)
        gg = np.zeros(NG)
        SW = np.zeros((NG, NG))
        VL = np.zeros((4, 4))
        X = np.zeros((NG, 4))
        r0 = np.zeros(NG)
        for lo in range(0, N, CHUNK):
            sl = slice(lo, min(N, lo + CHUNK))
            parts = self._system_chunk(sl, x, res, gmax, gg, SW, X, VL, r0)
        SW[SLICE_A, SLICE_A] += self.VA
        SW[SLICE_M, SLICE_M] += self.VM
        SW[SLICE_A, SLICE_L] += X[SLICE_A]
        SW[SLICE_L, SLICE_A] += X[SLICE_A].T
        SW[SLICE_M, SLICE_L] += X[SLICE_M]
        SW[SLICE_L, SLICE_M] += X[SLICE_M].T
        SW[SLICE_L, SLICE_L] += X[SLICE_L]
        V = np.zeros((NG, NG))
        V[SLICE_A, SLICE_A] = self.VA
        V[SLICE_M, SLICE_M] = self.VM
        V[SLICE_L, SLICE_L] = VL
        e = self.prior_residual(x)
        if e is not None:
            # the prior's residual w (p - p0) has Jacobian diag(w) in the globals: J^T r and
            # J^T J gain w2 (p - p0) and diag(w2); the locals do not see it
            gg += self.prior[1] * e
            V[np.diag_indices(NG)] += self.prior[1]
        dV = np.maximum(np.diag(V), 1e-12 * max(1.0, float(np.max(np.diag(V)))))
        # one block (small N): its per-sample parts are kept for the trial steps (no recompute)
        return {"x": x, "gmax": gmax, "gg": gg, "V": V, "SW": SW, "dV": dV, "r0": r0,
                "parts": parts if N <= CHUNK else None}

    def _local_jacobian(self, sl, F, M, R):
        """For the samples sl at directions F, M (3,n): R m, a_f = -wl Pi_f R m,
        a_m = -wl Pi_m R^T f (3,n) and Bl (4,n), d rl / d (w, d) -- recomputed by ``step``
        rather than kept as (3,N) arrays."""
        wl = self.wl[sl]
        RM = R @ M
        RtF = R.T @ F
        fr = _dot_cm(F, RM)                          # f . R m
        af = F * fr
        af -= RM
        af *= wl
        am = M * fr
        am -= RtF
        am *= wl
        Bl = np.empty((4, F.shape[1]))
        Bl[0:3] = _cross_cm(RM, F)
        Bl[0:3] *= -wl
        Bl[3] = wl
        return RM, af, am, Bl

    def _local_parts(self, sl, x, res=None):
        """Per-sample parts of the samples sl at x, recomputed wherever needed rather than
        kept as (3,N) arrays: F, M, ea, em (3,n), rl = wl s (n,), a_f, a_m (3,n), Bl (4,n),
        the local gradient gf, gm as tangent vectors (3,n), ag and c = 1 / (1 + ag) (n,)."""
        R = x[4]
        F = x[6][:, sl]
        M = x[7][:, sl]
        if res is None:
            ea, em, s, _ = self.residuals(x, sl)
        else:
            ea, em, s, _ = (a[..., sl] for a in res)
        wa2, wm2 = self.wa2[sl], self.wm2[sl]
        _, af, am, Bl = self._local_jacobian(sl, F, M, R)
        rl = self.wl[sl] * s
        # local gradient as tangent vectors: wa^2 Pi_f ea + a_f rl (and the same for m)
        gf = F * _dot_cm(F, ea)
        np.subtract(ea, gf, out=gf)
        gf *= wa2
        gf += af * rl
        gm = M * _dot_cm(M, em)
        np.subtract(em, gm, out=gm)
        gm *= wm2
        gm += am * rl
        ag = _dot_cm(af, af) / wa2 + _dot_cm(am, am) / wm2
        c = ag + 1.0
        np.reciprocal(c, out=c)
        return F, M, ea, em, rl, af, am, Bl, gf, gm, ag, c

    def _system_chunk(self, sl, x, res, gmax, gg, SW, X, VL, r0):
        """``system`` for the samples sl: sums added to gg, SW (-sum Yc Yc^T and -PA, -PM),
        X (sum Yc (Bl / sc)^T), VL, r0; the largest |local gradient| to gmax."""
        F, M, ea, em, rl, af, am, Bl, gf, gm, ag, c = self._local_parts(sl, x, res)
        ya, ym = self.ya[:, sl], self.ym[:, sl]
        wa2, wm2 = self.wa2[sl], self.wm2[sl]
        wa, wm = self.wa[sl], self.wm[sl]
        n = F.shape[1]
        PT = self.P.T
        gmax[0] = max(gmax[0], float(np.max(np.abs(gf))))
        gmax[1] = max(gmax[1], float(np.max(np.abs(gm))))
        rwa = ea * wa2
        rwm = em * wm2
        gg[SLICE_A] += _bt_sum(ya, rwa, rwa)
        gg[SLICE_M] += _bt_sum(ym, PT @ rwm, rwm)
        gg[SLICE_L] += Bl @ rl
        # sum W^T U^-1 W
        buf = np.empty((9, n))
        Fw = F * wa
        _bt_rows(buf, ya, Fw, Fw)
        SW[SLICE_A, SLICE_A] -= buf @ buf.T
        Mw = M * wm
        _bt_rows(buf, ym, PT @ Mw, Mw)
        SW[SLICE_M, SLICE_M] -= buf @ buf.T
        sc = np.sqrt(c)
        Yc = np.empty((NG, n))                       # sqrt(c) Y
        afc = af * sc
        amc = am * sc
        _bt_rows(Yc[SLICE_A], ya, afc, afc)
        _bt_rows(Yc[SLICE_M], ym, PT @ amc, amc)
        np.multiply(Bl, ag * sc, out=Yc[SLICE_L])
        X += Yc @ (Bl / sc).T                        # (22, 4)
        SW -= Yc @ Yc.T
        VL += Bl @ Bl.T
        # sum W^T U^-1 gl
        gam = c * (_dot_cm(af, gf) / wa2 + _dot_cm(am, gm) / wm2)
        ua = gf - af * gam                           # wa^2 (U^-1 gl)_f
        um = gm - am * gam
        r0[SLICE_A] += _bt_sum(ya, ua, ua)
        r0[SLICE_M] += _bt_sum(ym, PT @ um, um)
        r0[SLICE_L] += Bl @ (_dot_cm(af, ua) / wa2 + _dot_cm(am, um) / wm2)
        return F, M, ea, em, rl, af, am, Bl, gf, gm, ag, c

    @staticmethod
    def schur(sysd, mu):
        """S(mu), the damped Schur complement for the globals (22 x 22)."""
        k = 1.0 / (1.0 + mu)
        S = sysd["V"] - k * sysd["SW"]
        if mu:
            S[np.diag_indices(NG)] += mu * sysd["dV"]
        return (S + S.T) / 2.0

    def _global_step(self, sysd, mu):
        gg, r0 = sysd["gg"], sysd["r0"]
        S = self.schur(sysd, mu)
        rhs = r0 / (1.0 + mu) - gg
        try:
            dg = np.linalg.solve(S, rhs)
        except np.linalg.LinAlgError:
            dg = np.linalg.lstsq(S, rhs, rcond=None)[0]
        return S, dg

    def _locals(self, sysd, mu, dg, df, dm, Fn=None, Mn=None):
        """Local steps into df, dm (3,N), or (``df is None``) straight into the new unit
        directions Fn, Mn; returns (h.g of the locals, their damping term, max |df|^2, max |dm|^2)."""
        acc = np.zeros(4)
        dHa = sym_from(dg[0:6])
        dHm = self.P @ sym_from(dg[9:15])
        for lo in range(0, self.N, CHUNK):
            sl = slice(lo, min(self.N, lo + CHUNK))
            self._step_chunk(sl, sysd, dg, dHa, dHm, 1.0 / (1.0 + mu), mu, df, dm, acc, Fn, Mn)
        return acc

    def step(self, sysd, mu):
        """Damped GN step: (df, dm (3,N) tangent steps, dg (22,), S, predicted decrease)."""
        S, dg = self._global_step(sysd, mu)
        df = np.empty((3, self.N))
        dm = np.empty((3, self.N))
        acc = self._locals(sysd, mu, dg, df, dm)
        hg = float(acc[0] + dg @ sysd["gg"])
        damp = float(acc[1] + sysd["dV"] @ (dg * dg)) if mu else 0.0
        return df, dm, dg, S, mu * damp - hg

    def trial(self, x, sysd, mu):
        """``step`` and ``apply`` in one pass (no (3,N) step arrays): (new x, step size
        (max of |dg|, |df|, |dm|), predicted decrease)."""
        S, dg = self._global_step(sysd, mu)
        Fn = np.empty((3, self.N))
        Mn = np.empty((3, self.N))
        acc = self._locals(sysd, mu, dg, None, None, Fn, Mn)
        hg = float(acc[0] + dg @ sysd["gg"])
        damp = float(acc[1] + sysd["dV"] @ (dg * dg)) if mu else 0.0
        size = max(float(np.max(np.abs(dg))), float(np.sqrt(acc[2])), float(np.sqrt(acc[3])))
        return self._globals_after(x, dg) + [Fn, Mn], size, mu * damp - hg

    def _step_chunk(self, sl, sysd, dg, dHa, dHm, k, mu, df_out, dm_out, acc, Fn_out=None, Mn_out=None):
        """Local steps of the samples sl: -(1 + mu)^-1 U^-1 (gl + W dg), as tangent vectors
        (into df_out, dm_out; or, when they are None, f + df and m + dm normalised into
        Fn_out, Mn_out)."""
        parts = sysd.get("parts")
        F, M, _, _, _, af, am, Bl, gf, gm, _, c = parts if parts is not None else self._local_parts(sl, sysd["x"])
        wa2, wm2 = self.wa2[sl], self.wm2[sl]
        bl = dg[SLICE_L] @ Bl
        va = dg[6:9][:, None] - dHa @ self.ya[:, sl]                # B_a dtheta_a
        qf = va - F * _dot_cm(F, va)
        qf *= wa2
        qf += gf
        qf += af * bl
        vm = dg[15:18][:, None] - dHm @ self.ym[:, sl]
        qm = vm - M * _dot_cm(M, vm)
        qm *= wm2
        qm += gm
        qm += am * bl
        gq = c * (_dot_cm(af, qf) / wa2 + _dot_cm(am, qm) / wm2)
        df = np.empty_like(F) if df_out is None else df_out[:, sl]
        np.multiply(af, gq, out=df)
        df -= qf
        df *= k / wa2
        dm = np.empty_like(M) if dm_out is None else dm_out[:, sl]
        np.multiply(am, gq, out=dm)
        dm -= qm
        dm *= k / wm2
        acc[0] += float(np.einsum("in,in->", df, gf) + np.einsum("in,in->", dm, gm))
        df2 = _dot_cm(df, df)
        dm2 = _dot_cm(dm, dm)
        if mu:
            ad = _dot_cm(af, df) + _dot_cm(am, dm)
            acc[1] += float(wa2 @ df2 + wm2 @ dm2 + ad @ ad)
        if Fn_out is not None:
            acc[2] = max(acc[2], float(np.max(df2)))
            acc[3] = max(acc[3], float(np.max(dm2)))
            Fn = Fn_out[:, sl]
            np.add(F, df, out=Fn)
            Fn /= np.sqrt(_dot_cm(Fn, Fn))
            Mn = Mn_out[:, sl]
            np.add(M, dm, out=Mn)
            Mn /= np.sqrt(_dot_cm(Mn, Mn))

    def apply(self, x, df, dm, dg):
        """New state after a step."""
        Ha, va, G, vm, R, d, F, M = x
        Fn = F + df
        Fn /= np.sqrt(_dot_cm(Fn, Fn))
        Mn = M + dm
        Mn /= np.sqrt(_dot_cm(Mn, Mn))
        return self._globals_after(x, dg) + [Fn, Mn]

    @staticmethod
    def _globals_after(x, dg):
        Ha, va, G, vm, R, d = x[:6]
        return [Ha + sym_from(dg[0:6]), va + dg[6:9], G + sym_from(dg[9:15]), vm + dg[15:18],
                gauge.expm_so3(dg[18:21]) @ R, float(np.clip(d + dg[21], -1.0, 1.0))]


class FastModel:
    """``lm.levenberg_marquardt``'s model for the fast path (a ``Problem``; x = Problem.pack)."""

    def __init__(self, prob):
        self.prob = prob

    def evaluate(self, x):
        return self.prob.cost(x), None          # residuals are recomputed by blocks in system

    def linearize(self, x, r):
        return self.prob.system(x, r)

    def gradient_norm(self, sysd):
        return max(float(np.max(np.abs(sysd["gg"]))), float(np.max(sysd["gmax"])))

    # the driver's x is fixed between linearize and its trial steps: a step is the new
    # state itself (``Problem.trial``), with its size
    def step(self, sysd, mu):
        xn, size, pred = self.prob.trial(sysd["x"], sysd, mu)
        return (xn, size), pred

    def apply(self, x, step):
        return step[0]

    def step_norm(self, step):
        return step[1]


def fast_solve(st, Ya, Ym, wa, wm, wl, max_iter=100, ftol=1e-12, xtol=1e-10, mu0=1e-4, callback=None, prior=None):
    """``solve_reference``'s iterations on the fast path (O(N), BLAS products); ``prior``
    = (p0, w2) on the globals (``stream_prior``), or None."""
    prob = Problem(Ya, Ym, wa, wm, wl, st.P, prior)
    x, info = lm.levenberg_marquardt(FastModel(prob), prob.pack(st), max_iter=max_iter, ftol=ftol, xtol=xtol,
                                     mu0=mu0, callback=callback)
    st = prob.unpack(x)
    return st, _result(st, info)


def fast_reduced_hessian(st, Ya, Ym, wa, wm, wl, prior=None):
    """Schur complement of J^T J for the 22 globals (mu = 0) at st."""
    return fast_information(st, Ya, Ym, wa, wm, wl, prior)[0]


def fast_information(st, Ya, Ym, wa, wm, wl, prior=None):
    """(``fast_reduced_hessian``, ``cost``) at st from one ``Problem`` (blocks, no (3,N)
    residual arrays); the prior's information included when given."""
    prob = Problem(Ya, Ym, wa, wm, wl, st.P, prior)
    x = prob.pack(st)
    return prob.schur(prob.system(x), 0.0), prob.cost(x)


def stream_prior(scale_sd, offset_sd, d0=None, d_sd=None, R_sd=None):
    """A weak prior for what a hand-held stream leaves open.  In normalised units (readings
    over their median size): H_a = I within ``scale_sd`` per entry (scale and cross-axis
    terms of a nominal accelerometer) and v_a = 0 within ``offset_sd`` (its offsets, in g);
    and, when given, the dip's d = -sin(dip) at d0 within d_sd (the expected dip).  The
    magnetometer and R are left to the data.  Returns (p0, w2) for ``solve``."""
    p0 = np.zeros(NG)
    w2 = np.zeros(NG)
    p0[0:6] = sym_to(np.eye(3))
    w2[0:6] = 1.0 / scale_sd ** 2
    w2[6:9] = 1.0 / offset_sd ** 2
    if d0 is not None:
        p0[21] = d0
        w2[21] = 1.0 / d_sd ** 2
    if R_sd is not None:
        w2[18:21] = 1.0 / R_sd ** 2            # R = I (one package: the dies nearly aligned)
    return p0, w2


solve = fast_solve
