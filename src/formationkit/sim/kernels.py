"""Compiled kernels of the fused RK4 step (numba): protocol, linear plant and relative sums in one loop.

What :mod:`.compiled` hands these kernels is plain arrays: the members' flat states
``Xs (M, size)`` in the reference layout of :mod:`.runtime`, their small matrices as
*triplets* (the nonzero entries of each member's matrix, row by row, see :func:`matvec`),
their graphs as CSR in-edge lists, and the references ``h``, ``h'``, ``u_0`` at every stage time
of a chunk of steps.  A kernel integrates member after member, step after step, writes the saved
states and inputs into preallocated record arrays and stops a member at its first non-finite or
exploded state.

**Arithmetic.**  Every product runs over one member's own columns, entry after entry of its
matrix, and every per-agent sum is accumulated in a fixed order (a matrix row's nonzeros from the
left, a follower's in-edges in the graph's order).  So an agent's arithmetic does not depend on how
many agents, or members, share the call: an ensemble's member equals its run alone bit for bit.  It
is not the NumPy reference's order (BLAS, dense products with the Laplacian), which it matches to
rounding (``tests/test_compiled.py`` states the tolerance).  Exact zeros of a matrix are skipped:
adding ``0 * x`` changes no finite result.

**Cache.**  ``cache=True`` keeps the machine code beside this file (``__pycache__``), so only the
first run on a machine compiles (a few seconds).  numba checks only this file's time stamp: every
kernel lives in this one module, so editing any of them recompiles all.

Protocol modes (``mode``): 0 is (4.34) with the local observer (4.53); 1 is (4.56) (the switching
function (4.58) or its boundary layer, ``eps > 0``); 2 is (4.25); 3 is the edge-based (4.11).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["TILE", "matvec", "relative_sums", "run_chunk", "unit_columns"]

OBSERVER, LEADER_INPUT, FULL_ACCESS, EDGE = 0, 1, 2, 3


#: Columns (agents) per tile: a tile's operands stay in the first-level caches whatever the fleet size.
TILE = 256


@njit(cache=True)
def matvec(mats, k, m, x, out, lo, hi):
    """``out[:, lo:hi] = M @ x[:, lo:hi]`` for matrix ``k`` of block ``m`` in the triplet store ``mats``.

    ``mats = (ptr (kinds, blocks + 1), rows, cols, vals)``: matrix ``k`` of block ``m`` is the entries
    ``ptr[k, m]:ptr[k, m + 1]``, its nonzeros row-major, so each output entry sums its row's nonzeros
    from the left.  ``out`` has exactly the matrix's rows.  The loops run over 1-D row slices from
    index 0, which LLVM vectorizes across agents (a loop from ``lo`` keeps NumPy's negative-index
    wraparound test and stays scalar: four times slower, measured).
    """
    ptr, rows, cols, vals = mats
    L = hi - lo
    for r in range(out.shape[0]):
        o = out[r, lo:hi]
        for i in range(L):
            o[i] = 0.0
    for t in range(ptr[k, m], ptr[k, m + 1]):
        v = vals[t]
        o = out[rows[t], lo:hi]
        xc = x[cols[t], lo:hi]
        for i in range(L):
            o[i] += v * xc[i]


@njit(cache=True)
def relative_sums(indptr, src, w, s, out, lo, hi):
    """The network's relative sums ``sum_j a_ij (s_i - s_j)`` of every message at once, nodes ``lo..hi-1``.

    ``s (k, N+1)`` stacks all messages (column 0 the leader); ``indptr (N+2,)`` indexes the in-edges
    ``src``, ``w`` of node ``i`` (``indptr[i]:indptr[i+1]``; none for the leader); ``out (k, N+1)``.
    """
    k = s.shape[0]
    for i in range(lo, hi):
        for r in range(k):
            acc = 0.0
            si = s[r, i]
            for e in range(indptr[i], indptr[i + 1]):
                acc += w[e] * (si - s[r, src[e]])
            out[r, i] = acc


@njit(cache=True)
def unit_columns(zv, eps, out, lo, hi, acc):
    """(4.58) per column ``lo..hi-1``: ``z / ||z||`` (0 at 0), or ``z / (||z|| + eps)`` for ``eps > 0``.

    ``acc (N+1,)`` is scratch.  Row by row (vectorized across agents), each column's sum of squares
    accumulated from its first entry, as :func:`formationkit.protocols.base.switching_unit`'s.
    """
    k = zv.shape[0]
    L = hi - lo
    a = acc[lo:hi]
    for i in range(L):
        a[i] = 0.0
    for r in range(k):
        zr = zv[r, lo:hi]
        for i in range(L):
            a[i] += zr[i] * zr[i]
    for i in range(L):
        a[i] = np.sqrt(a[i])
    for r in range(k):
        zr = zv[r, lo:hi]
        o = out[r, lo:hi]
        if eps > 0:
            for i in range(L):
                o[i] = zr[i] / (a[i] + eps)
        else:
            for i in range(L):
                o[i] = zr[i] / a[i] if a[i] > 0 else 0.0


@njit(cache=True)
def _messages(mode, m, n, q, x, z, h, mats, work, lo, hi):
    """What nodes ``lo..hi-1`` transmit, stacked in the protocol's message order, into ``work``'s ``msg``."""
    C = 0
    tmp_n, y, cv, msg = work[0], work[1], work[2], work[3]
    matvec(mats, C, m, x, y, lo, hi)
    if mode == FULL_ACCESS:
        # "v": v_j (n floats), "yh": y_j - C h_j (q floats)
        matvec(mats, C, m, h, cv, lo, hi)
        for c in range(n):
            for i in range(lo, hi):
                msg[c, i] = z[c, i]
        for r in range(q):
            for i in range(lo, hi):
                msg[n + r, i] = y[r, i] - cv[r, i]
    else:
        # "s": C(v_j + h_j) - y_j; (4.56) also "xh": x_j - h_j
        L = hi - lo
        for c in range(n):
            o, a, b = tmp_n[c, lo:hi], z[c, lo:hi], h[c, lo:hi]
            for i in range(L):
                o[i] = a[i] + b[i]
        matvec(mats, C, m, tmp_n, cv, lo, hi)
        for r in range(q):
            o, a, b = msg[r, lo:hi], cv[r, lo:hi], y[r, lo:hi]
            for i in range(L):
                o[i] = a[i] - b[i]
        if mode == LEADER_INPUT:
            for c in range(n):
                o, a, b = msg[q + c, lo:hi], x[c, lo:hi], h[c, lo:hi]
                for i in range(L):
                    o[i] = a[i] - b[i]


@njit(cache=True)
def _protocol(mode, m, n, p, q, z, dz, U, ce, dce, h, hd, use_hold, save_hold, held_z, held_w,
              mats, indptr, src, w, eidx, alpha, eps, kgain, work, lo, hi, N1m):
    """The protocol's inputs ``U`` and state rates ``dz`` of nodes ``lo..hi-1``.

    Node-indexed throughout (every array ``(rows, N+1)``, contiguous rows): the leader's column, when
    in the tile, is computed like a follower's (its protocol state, offset and sums are zero) and
    overwritten by the caller.  ``N1m`` is the nodes of one run: node ``i``'s leader is column
    ``(i // N1m) N1m`` (several runs stacked in one block, see :func:`_evaluate`).
    """
    C, A, B, K, Q, Mz, FF, Bp, BtS, BtQ = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
    (tmp_n, _, cv, msg, rel, qw, rates, drive, kv, ah, ur, bz, xz, xw, bu, bx, _) = work
    L = hi - lo
    accs = work[16]
    if mode != EDGE:
        relative_sums(indptr, src, w, msg, rel, lo, hi)
    # u_r = B^+ (h' - A h) (4.5)
    matvec(mats, A, m, h, ah, lo, hi)
    for c in range(n):
        o, a = ah[c, lo:hi], hd[c, lo:hi]
        for i in range(L):
            o[i] = a[i] - o[i]
    matvec(mats, Bp, m, ah, ur, lo, hi)
    matvec(mats, K, m, z[:n], kv, lo, hi)
    if mode == OBSERVER or mode == LEADER_INPUT:
        pi = rel[:q]
        matvec(mats, Q, m, z[n: 2 * n], qw, lo, hi)
        matvec(mats, Mz, m, z[: 2 * n], rates, lo, hi)
        matvec(mats, FF, m, pi, drive, lo, hi)
        gain = accs[0, lo:hi]
        for i in range(L):
            gain[i] = 0.0
        for c in range(n):
            a, b = qw[c, lo:hi], z[n + c, lo:hi]
            for i in range(L):
                gain[i] += a[i] * b[i]
        cz = z[2 * n, lo:hi]
        for i in range(L):
            gain[i] = cz[i] + gain[i]                  # c_i + mu_i
        for c in range(n):
            o = drive[c, lo:hi]
            for i in range(L):
                o[i] *= gain[i]
        dc = dz[2 * n, lo:hi]                          # c_i' = pi_i^T pi_i
        for i in range(L):
            dc[i] = 0.0
        for r in range(q):
            a = pi[r, lo:hi]
            for i in range(L):
                dc[i] += a[i] * a[i]
        for c in range(2 * n):
            o, a = rates[c, lo:hi], drive[c, lo:hi]
            for i in range(L):
                o[i] += a[i]
        for r in range(p):
            o, a, b = U[r, lo:hi], ur[r, lo:hi], kv[r, lo:hi]
            for i in range(L):
                o[i] = a[i] + b[i]
        if mode == LEADER_INPUT:
            bp = bz[:p]
            if not use_hold:
                matvec(mats, BtS, m, rel[q: q + n], bp, lo, hi)      # B^T S zeta_i (4.57)
                unit_columns(bp, eps, xz, lo, hi, accs[1])
                matvec(mats, BtQ, m, z[n: 2 * n], bp, lo, hi)        # B^T Q w_i
                unit_columns(bp, eps, xw, lo, hi, accs[1])
                if save_hold:
                    held_z[:, lo:hi] = xz[:, lo:hi]
                    held_w[:, lo:hi] = xw[:, lo:hi]
            else:
                xz[:, lo:hi] = held_z[:, lo:hi]
                xw[:, lo:hi] = held_w[:, lo:hi]
            for r in range(p):
                o, a = bp[r, lo:hi], xz[r, lo:hi]
                for i in range(L):
                    o[i] = alpha * a[i]
            matvec(mats, B, m, bp, bu, lo, hi)                       # alpha B X(zeta)
            for r in range(p):
                o, a = bp[r, lo:hi], xw[r, lo:hi]
                for i in range(L):
                    o[i] = alpha * a[i]
            matvec(mats, B, m, bp, bx, lo, hi)                       # alpha B X(w)
            for c in range(n):
                o1, o2, a, b = rates[c, lo:hi], rates[n + c, lo:hi], bu[c, lo:hi], bx[c, lo:hi]
                for i in range(L):
                    o1[i] -= a[i] + b[i]
                    o2[i] -= a[i]
            for r in range(p):
                o, a = U[r, lo:hi], xz[r, lo:hi]
                for i in range(L):
                    o[i] -= alpha * a[i]
        for c in range(2 * n):
            o, a = dz[c, lo:hi], rates[c, lo:hi]
            for i in range(L):
                o[i] = a[i]
    elif mode == FULL_ACCESS:
        # pi = C rel(v) - rel(yh); mu = (xhat - v)^T Q (xhat - v)
        v = z[:n]
        xhat = z[n: 2 * n]
        rv = rates[:n]
        dv = drive[:n]
        matvec(mats, C, m, rel[:n], cv, lo, hi)
        pi = qw[:q]
        for r in range(q):
            for i in range(lo, hi):
                pi[r, i] = cv[r, i] - rel[n + r, i]
        for c in range(n):
            for i in range(lo, hi):
                tmp_n[c, i] = xhat[c, i] - v[c, i]
        matvec(mats, Q, m, tmp_n, ah, lo, hi)                        # Q (xhat - v); ah is free after u_r
        gp = bz[:q]
        for i in range(lo, hi):
            acc = 0.0
            for c in range(n):
                acc += ah[c, i] * tmp_n[c, i]
            gain = z[2 * n, i] + acc
            for r in range(q):
                gp[r, i] = gain * pi[r, i]
        # v' = (A + BK) v + F ((c + mu) pi): Mz holds A + BK, FF holds F
        matvec(mats, Mz, m, v, rv, lo, hi)
        matvec(mats, FF, m, gp, dv, lo, hi)
        for c in range(n):
            for i in range(lo, hi):
                dz[c, i] = rv[c, i] + dv[c, i]
        # xhat' = A xhat + B K v + F (C xhat - (yh_i - yh_0)) (every follower hears the leader)
        matvec(mats, A, m, xhat, rv, lo, hi)
        matvec(mats, B, m, kv, bu, lo, hi)
        matvec(mats, C, m, xhat, cv, lo, hi)
        for r in range(q):
            for i in range(lo, hi):
                gp[r, i] = cv[r, i] - (msg[n + r, i] - msg[n + r, (i // N1m) * N1m])
        matvec(mats, FF, m, gp, dv, lo, hi)
        for c in range(n):
            for i in range(lo, hi):
                dz[n + c, i] = rv[c, i] + bu[c, i] + dv[c, i]
        matvec(mats, C, m, v, cv, lo, hi)
        for i in range(lo, hi):
            acc = 0.0
            for r in range(q):
                d = cv[r, i] - (msg[n + r, i] - msg[n + r, (i // N1m) * N1m])
                acc += d * d
            dz[2 * n, i] = acc
        for r in range(p):
            for i in range(lo, hi):
                U[r, i] = ur[r, i] + kv[r, i]
    else:
        # (4.11): per in-edge weights c_ij, drive_i = sum_e (s_i - s_j) a_e c_e
        dr = rel[:q]
        for i in range(lo, hi):
            for r in range(q):
                acc = 0.0
                for e in range(indptr[i], indptr[i + 1]):
                    acc += (msg[r, i] - msg[r, src[e]]) * (w[e] * ce[eidx[e]])
                dr[r, i] = acc
            for e in range(indptr[i], indptr[i + 1]):
                acc = 0.0
                for r in range(q):
                    d = msg[r, i] - msg[r, src[e]]
                    acc += d * d
                dce[eidx[e]] = kgain * w[e] * acc
        rv = rates[:n]
        dv = drive[:n]
        matvec(mats, Mz, m, z[:n], rv, lo, hi)
        matvec(mats, FF, m, dr, dv, lo, hi)
        for c in range(n):
            for i in range(lo, hi):
                dz[c, i] = rv[c, i] + dv[c, i]
        for r in range(p):
            for i in range(lo, hi):
                U[r, i] = ur[r, i] + kv[r, i]


@njit(cache=True)
def _evaluate(mode, m, n, p, q, N1, X, dX, U, h, hd, u0, N1m, active, use_hold, save_hold, held_z, held_w,
              mats, indptr, src, w, eidx, alpha, eps, kgain, work):
    """The closed-loop derivative of block ``m`` at one stage: writes ``dX`` and the node inputs ``U (p, N1)``.

    A block is one run or several stacked on the node axis (block-diagonal graph), ``N1m`` nodes
    each, leaders at columns ``0, N1m, 2 N1m, ...``.  ``h``, ``hd`` ``(n, N1)`` (leader columns zero),
    ``u0 (runs, p)`` at the stage time; ``active``: the protocol has started.  With ``use_hold`` the switching terms (4.58) are ``held_z``, ``held_w``;
    with ``save_hold`` they are computed and stored there.  The messages of every node come first
    (the sums need them all); then tile after tile of nodes, protocol and plant together.
    """
    A, B = 1, 2
    nN = n * N1
    wz = 2 * n + 1 if mode != EDGE else n
    x = X[:nN].reshape((n, N1))
    z = X[nN: nN + wz * N1].reshape((wz, N1))
    dx = dX[:nN].reshape((n, N1))
    dz = dX[nN: nN + wz * N1].reshape((wz, N1))
    ce = X[nN + wz * N1:]
    dce = dX[nN + wz * N1:]
    bu = work[14]
    for lo in range(0, N1, TILE):
        _messages(mode, m, n, q, x, z, h, mats, work, lo, min(N1, lo + TILE))
    for lo in range(0, N1, TILE):
        hi = min(N1, lo + TILE)
        if active:
            _protocol(mode, m, n, p, q, z, dz, U, ce, dce, h, hd, use_hold, save_hold, held_z, held_w,
                      mats, indptr, src, w, eidx, alpha, eps, kgain, work, lo, hi, N1m)
        else:                                          # before protocol.start: no input, the protocol at rest
            for c in range(wz):
                for i in range(lo, hi):
                    dz[c, i] = 0.0
            for r in range(p):
                for i in range(lo, hi):
                    U[r, i] = 0.0
            if mode == EDGE:
                for i in range(lo, hi):
                    for e in range(indptr[i], indptr[i + 1]):
                        dce[eidx[e]] = 0.0
        for b in range((lo + N1m - 1) // N1m, (hi + N1m - 1) // N1m):    # the leaders: u_0, protocol rows at rest
            col = b * N1m
            for r in range(p):
                U[r, col] = u0[b, r]
            for c in range(wz):
                dz[c, col] = 0.0
        # the linear plant (4.4) of the tile's nodes: x' = A x + B u
        matvec(mats, A, m, x, dx, lo, hi)
        matvec(mats, B, m, U, bu, lo, hi)
        for c in range(n):
            o, a = dx[c, lo:hi], bu[c, lo:hi]
            for i in range(hi - lo):
                o[i] += a[i]


@njit(cache=True)
def _stack(Xb, Xm, b, n, wz, N1m, nb, E, size, to_block):
    """Copy run ``b``'s flat state between its own layout ``Xm (size,)`` and the block's ``Xb``.

    The block's layout is the run layout of ``nb * N1m`` nodes: ``[x (n, nb N1m) | z (wz, nb N1m) |
    edges (nb E)]``, run ``b`` on columns ``b N1m ...`` and edges ``b E ...``.
    """
    Nb = nb * N1m
    for c in range(n + wz):
        rb = c * Nb + b * N1m
        rm = c * N1m
        for i in range(N1m):
            if to_block:
                Xb[rb + i] = Xm[rm + i]
            else:
                Xm[rm + i] = Xb[rb + i]
    eb = (n + wz) * Nb + b * E
    em = (n + wz) * N1m
    for e in range(E):
        if to_block:
            Xb[eb + e] = Xm[em + e]
        else:
            Xm[em + e] = Xb[eb + e]


@njit(cache=True)
def _bad_runs(X, bad, n, wz, N1m, nb, E, limit):
    """``bad[b]`` = run ``b`` of the block has a non-finite state or one beyond ``limit``."""
    Nb = nb * N1m
    for b in range(nb):
        bad[b] = False
    for c in range(n + wz):
        for b in range(nb):
            base = c * Nb + b * N1m
            for i in range(N1m):
                a = X[base + i]
                if not (a < limit and a > -limit):         # NaN fails both
                    bad[b] = True
    eb = (n + wz) * Nb
    for b in range(nb):
        for e in range(E):
            a = X[eb + b * E + e]
            if not (a < limit and a > -limit):
                bad[b] = True


@njit(cache=True)
def run_chunk(mode, n, p, q, N1m, E, Xall, xoff, runs_ptr, runs, tt, hstep, n_steps, final, slot, H, Hd, refidx,
              U0, u0idx, start, alpha, eps, kgain, smooth, limit, mats, indptr_all, iptr, src, w, eidx,
              rec_X, rec_u, bad_step, bad_X, k0):
    """Integrate every block over one chunk of ``n_steps`` RK4 steps (plus, with ``final``, the
    evaluation at the run's last time that is only recorded).

    Parameters
    ----------
    N1m, E : int
        Nodes and (for (4.11)) in-edges of one run.
    Xall : (sum of block sizes,) array
        Blocks' states in block layout (see :func:`_stack`), block ``g`` at ``xoff[g]:xoff[g+1]``;
        updated in place.
    runs_ptr, runs : int arrays
        Block ``g`` stacks the runs ``runs[runs_ptr[g]:runs_ptr[g+1]]`` (indices into the per-run arrays).
    tt : (2 n_steps + 1,) array
        Stage times: ``tt[2j]`` the start of local step ``j``, ``tt[2j+1]`` its midpoint.
    hstep : (n_steps,) array
        ``t_{k+1} - t_k`` of each step.
    slot : (n_steps + 1,) int array
        Record slot of the state at the start of each local step, or -1.
    H, Hd : (R, 2 n_steps + 1, n, N1m) arrays
        ``h`` and ``h'`` (leader columns zero) of the distinct formations; ``refidx[run]`` picks one.
    U0 : (R0, 2 n_steps + 1, p) array
        ``u_0`` of the distinct leader inputs; ``u0idx[run]`` picks one.
    start, alpha, eps, kgain : (G,) arrays
        Per block: ``protocol.start``, the switching gain and boundary layer of (4.56), ``k`` of (4.11).
    mats : triplet store (see :func:`matvec`)
        Matrices ``C, A, B, K, Q, Mz, FF, B^+, B^T S, B^T Q`` (kinds 0-9) of every block (its runs share them).
    indptr_all, iptr : int arrays
        Block ``g``'s node-indexed CSR pointers are ``indptr_all[iptr[g]:iptr[g+1]]``.
    rec_X, rec_u : (runs, S, size), (runs, S, p, N1m) arrays
        Saved states (each run in its own layout) and node inputs (leader column 0).
    bad_step : (runs,) int array
        -1 while a run is fine; the global step after which its state was bad, and ``bad_X`` that state.
    k0 : int
        Global index of the chunk's first step.
    """
    G = xoff.size - 1
    kmsg = q + n if mode == LEADER_INPUT else (n + q if mode == FULL_ACCESS else q)
    wz = 2 * n + 1 if mode != EDGE else n
    size = rec_X.shape[2]
    for g in range(G):
        r_lo = runs_ptr[g]
        nb = runs_ptr[g + 1] - r_lo
        alive = 0
        for b in range(nb):
            if bad_step[runs[r_lo + b]] < 0:
                alive += 1
        if alive == 0:
            continue
        N1 = nb * N1m
        work = (np.empty((n, N1)), np.empty((q, N1)), np.empty((q, N1)), np.empty((kmsg, N1)),
                np.empty((kmsg, N1)), np.empty((n, N1)), np.empty((2 * n, N1)), np.empty((2 * n, N1)),
                np.empty((p, N1)), np.empty((n, N1)), np.empty((p, N1)), np.empty((max(p, q), N1)),
                np.empty((p, N1)), np.empty((p, N1)), np.empty((n, N1)), np.empty((n, N1)), np.empty((2, N1)))
        held_z = np.zeros((p, N1))
        held_w = np.zeros((p, N1))
        X = Xall[xoff[g]: xoff[g + 1]].copy()
        bsize = X.size
        Xt = np.empty(bsize)
        k1 = np.zeros(bsize)
        k2 = np.zeros(bsize)
        k3 = np.zeros(bsize)
        k4 = np.zeros(bsize)
        U = np.empty((p, N1))
        Uj = np.empty((p, N1))
        hs = np.zeros((3, n, N1))
        hds = np.zeros((3, n, N1))
        u0s = np.zeros((3, nb, p))
        bad = np.zeros(nb, dtype=np.bool_)
        Xm = np.empty(size)
        ip = indptr_all[iptr[g]: iptr[g + 1]]
        for j in range(n_steps + 1):
            if j == n_steps and not final:
                break
            last = 1 if j == n_steps else 3
            for a in range(last):                         # this step's references, each run's columns
                ti = 2 * j + a
                for b in range(nb):
                    run = runs[r_lo + b]
                    hr = H[refidx[run], ti]
                    hdr = Hd[refidx[run], ti]
                    for c in range(n):
                        for i in range(N1m):
                            hs[a, c, b * N1m + i] = hr[c, i]
                            hds[a, c, b * N1m + i] = hdr[c, i]
                    for r in range(p):
                        u0s[a, b, r] = U0[u0idx[run], ti, r]
            t = tt[2 * j]
            active = t >= start[g]
            _evaluate(mode, g, n, p, q, N1, X, k1, U, hs[0], hds[0], u0s[0], N1m, active, False,
                      (not smooth) and active, held_z, held_w, mats, ip, src, w, eidx, alpha[g], eps[g],
                      kgain[g], work)
            hold = (not smooth) and active
            s = slot[j]
            if s >= 0:
                for b in range(nb):
                    run = runs[r_lo + b]
                    if bad_step[run] >= 0:
                        continue
                    _stack(X, Xm, b, n, wz, N1m, nb, E, size, False)
                    rec_X[run, s] = Xm
                    for r in range(p):
                        for i in range(N1m):
                            rec_u[run, s, r, i] = U[r, b * N1m + i]
            if j == n_steps:
                break
            dt = hstep[j]
            half = 0.5 * dt
            active = tt[2 * j + 1] >= start[g]
            for e in range(bsize):
                Xt[e] = X[e] + half * k1[e]
            _evaluate(mode, g, n, p, q, N1, Xt, k2, Uj, hs[1], hds[1], u0s[1], N1m, active, hold, False,
                      held_z, held_w, mats, ip, src, w, eidx, alpha[g], eps[g], kgain[g], work)
            for e in range(bsize):
                Xt[e] = X[e] + half * k2[e]
            _evaluate(mode, g, n, p, q, N1, Xt, k3, Uj, hs[1], hds[1], u0s[1], N1m, active, hold, False,
                      held_z, held_w, mats, ip, src, w, eidx, alpha[g], eps[g], kgain[g], work)
            active = tt[2 * j + 2] >= start[g]
            for e in range(bsize):
                Xt[e] = X[e] + dt * k3[e]
            _evaluate(mode, g, n, p, q, N1, Xt, k4, Uj, hs[2], hds[2], u0s[2], N1m, active, hold, False,
                      held_z, held_w, mats, ip, src, w, eidx, alpha[g], eps[g], kgain[g], work)
            sixth = dt / 6.0
            for e in range(bsize):
                a = k2[e] + k3[e]
                a *= 2.0
                a += k1[e]
                a += k4[e]
                a *= sixth
                a += X[e]
                X[e] = a
            _bad_runs(X, bad, n, wz, N1m, nb, E, limit)
            for b in range(nb):
                run = runs[r_lo + b]
                if bad[b] and bad_step[run] < 0:
                    bad_step[run] = k0 + j
                    _stack(X, Xm, b, n, wz, N1m, nb, E, size, False)
                    bad_X[run] = Xm
                    alive -= 1
            if alive == 0:
                break
        Xall[xoff[g]: xoff[g + 1]] = X
