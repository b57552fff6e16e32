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

Plant kinds (``plant``): :data:`LINEAR` agents (4.4), whose state is the protocol's ``x``; or
quadrotors flown by the cascade of Fig. 2.10 in acceleration mode (Example-2): the thesis model
:data:`QUAD_THESIS` (2.8)-(2.9) or the rigid body :data:`QUAD_RIGID` (2.6)-(2.7), one vehicle per
column (:func:`_cascade_column`, scalar code: its branches are the mixer's saturation).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit, prange

from ..dynamics.quadrotor import QUATERNION_RESTORING_RATE as QUATERNION_RATE

__all__ = [
    "LINEAR",
    "QP_SIZE",
    "QUAD_RIGID",
    "QUAD_THESIS",
    "TILE",
    "matvec",
    "relative_sums",
    "chunk_kernel",
    "unit_columns",
]

OBSERVER, LEADER_INPUT, FULL_ACCESS, EDGE = 0, 1, 2, 3


#: Columns (agents) per tile: a tile's operands stay in the first-level caches whatever the fleet size.
TILE = 256
#: Nodes of a block from which a threaded :func:`chunk_kernel` runs its tiles on numba's threads (``NUMBA_NUM_THREADS``,
#: default one per core); below it a parallel launch would cost more than it saves.
PARALLEL_NODES = 2048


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
    start, stop = ptr[k, m], ptr[k, m + 1]
    t = start
    for r in range(out.shape[0]):
        o = out[r, lo:hi]
        if t < stop and rows[t] == r:  # the row's first nonzero sets it (0 + v x would add nothing)
            v = vals[t]
            xc = x[cols[t], lo:hi]
            for i in range(L):
                o[i] = v * xc[i]
            t += 1
            while t < stop and rows[t] == r:
                v = vals[t]
                xc = x[cols[t], lo:hi]
                for i in range(L):
                    o[i] += v * xc[i]
                t += 1
        else:
            for i in range(L):
                o[i] = 0.0


@njit(cache=True)
def relative_sums(indptr, src, w, s, out, lo, hi):
    """The network's relative sums ``sum_j a_ij (s_i - s_j)`` of every message at once, nodes ``lo..hi-1``.

    ``s (k, N+1)`` stacks all messages (column 0 the leader); ``indptr (N+2,)`` indexes the in-edges
    ``src``, ``w`` of node ``i`` (``indptr[i]:indptr[i+1]``; none for the leader); ``out (k, N+1)``.
    Unsigned ``indptr`` and ``src`` (as :mod:`.compiled` packs them) spare the gathers numba's
    negative-index test: a third faster, measured.  Each sum runs over the in-edges in order.
    """
    k = s.shape[0]
    for r in range(k):
        row = s[r]
        o = out[r]
        for i in range(lo, hi):
            acc = 0.0
            si = row[i]
            for e in range(indptr[i], indptr[i + 1]):
                acc += w[e] * (si - row[src[e]])
            o[i] = acc


@njit(cache=True)
def delayed_relative_sums(indptr, src, w, deg, s, d, out, lo, hi):
    """The relative sums under an output delay, ``s_i deg_i - sum_j a_ij d_j`` of every message, nodes ``lo..hi-1``.

    ``s (k, N+1)`` are the messages as sent now (a node's own), ``d (k, N+1)`` as they arrive delayed
    (the neighbours'), ``deg (N+1,)`` the in-degrees ``sum_j a_ij``: the arithmetic of
    :class:`~formationkit.network.channel.NetworkChannel` when messages are delayed (each sum over the
    in-edges in order).
    """
    k = s.shape[0]
    for r in range(k):
        row = d[r]
        o = out[r]
        for i in range(lo, hi):
            acc = 0.0
            for e in range(indptr[i], indptr[i + 1]):
                acc += w[e] * row[src[e]]
            o[i] = s[r, i] * deg[i] - acc


@njit(cache=True)
def history_plan(times, count, t_query, t_now):
    """Where :meth:`formationkit.network.history.History.at` finds ``t_query`` among the ``count`` samples
    committed at ``times`` (a ring of ``times.size``), ``t_now`` being the current time: ``(case, a, b, w)``.

    Cases: 0 the current value; 1 sample ``a``; 2 from sample ``a`` towards the current value by ``w``;
    3 sample ``a`` (before the first sample kept); 4 from sample ``a`` to sample ``b`` by ``w``.  The same
    comparisons, search and weight as the NumPy history, so the same doubles.
    """
    cap = times.size
    if count == 0 or t_query >= t_now:
        return 0, 0, 0, 0.0
    last = count - 1
    t_last = times[last % cap]
    if t_query >= t_last:
        if t_now == t_last:
            return 1, last % cap, 0, 0.0
        return 2, last % cap, 0, (t_query - t_last) / (t_now - t_last)
    first = max(0, count - cap)
    if t_query <= times[first % cap]:
        return 3, first % cap, 0, 0.0
    lo, hi = first, last
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if times[mid % cap] <= t_query:
            lo = mid
        else:
            hi = mid
    t0 = times[lo % cap]
    t1 = times[hi % cap]
    return 4, lo % cap, hi % cap, (t_query - t0) / (t1 - t0)


@njit(cache=True)
def history_values(plan, values, current, out, lo, hi):
    """The values :func:`history_plan`'s ``plan`` finds, columns ``lo..hi-1`` of ``current (rows, N+1)`` into ``out``
    (``values (cap, rows, N+1)`` the committed samples); elementwise as the NumPy history interpolates."""
    case, a, b, w = plan
    for r in range(current.shape[0]):
        for i in range(lo, hi):
            c = current[r, i]
            if case == 0:
                out[r, i] = c
            elif case == 1 or case == 3:
                out[r, i] = values[a, r, i]
            elif case == 2:
                v = values[a, r, i]
                out[r, i] = v + w * (c - v)
            else:
                v = values[a, r, i]
                out[r, i] = v + w * (values[b, r, i] - v)


@njit(cache=True)
def history_commit(values, slot, current, lo, hi):
    """Commit columns ``lo..hi-1`` of ``current (rows, N+1)`` into sample ``slot`` of ``values``."""
    for r in range(current.shape[0]):
        for i in range(lo, hi):
            values[slot, r, i] = current[r, i]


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


@njit(cache=True, inline="always")
def _protocol(
    mode,
    m,
    n,
    p,
    q,
    z,
    dz,
    U,
    ce,
    dce,
    h,
    hd,
    use_hold,
    save_hold,
    held_z,
    held_w,
    mats,
    indptr,
    src,
    w,
    eidx,
    alpha,
    eps,
    kgain,
    work,
    lo,
    hi,
    N1m,
    delays,
    out_delay,
):
    """The protocol's inputs ``U`` and state rates ``dz`` of nodes ``lo..hi-1``.

    ``out_delay = (on, deg, delayed messages)``, read where ``delays`` (a kernel's constant) and ``on``.

    Node-indexed throughout (every array ``(rows, N+1)``, contiguous rows): the leader's column, when
    in the tile, is computed like a follower's (its protocol state, offset and sums are zero) and
    overwritten by the caller.  ``N1m`` is the nodes of one run: node ``i``'s leader is column
    ``(i // N1m) N1m`` (several runs stacked in one block, see :func:`chunk_kernel`).
    """
    A, K, Bp = 1, 3, 7  # the triplet store's matrices (see _observer_law for all ten)
    msg, rel, kv, ah, ur = work[3], work[4], work[8], work[9], work[10]
    L = hi - lo
    if mode != EDGE:
        if delays and out_delay[0]:  # the neighbours' messages as the delay delivers them
            delayed_relative_sums(indptr, src, w, out_delay[1], msg, out_delay[2], rel, lo, hi)
        else:
            relative_sums(indptr, src, w, msg, rel, lo, hi)
    # u_r = B^+ (h' - A h) (4.5)
    matvec(mats, A, m, h, ah, lo, hi)
    for c in range(n):
        o, a = ah[c, lo:hi], hd[c, lo:hi]
        for i in range(L):
            o[i] = a[i] - o[i]
    matvec(mats, Bp, m, ah, ur, lo, hi)
    matvec(mats, K, m, z[:n], kv, lo, hi)
    if mode == OBSERVER or mode == LEADER_INPUT:  # noqa: SIM109 (an equality with a constant is pruned; `in` is not)
        _observer_law(mode, m, n, p, q, z, dz, U, use_hold, save_hold, held_z, held_w, mats, alpha, eps, work, lo, hi)
    elif mode == FULL_ACCESS:
        _full_access_law(m, n, p, q, z, dz, U, mats, work, lo, hi, N1m)
    else:
        _edge_law(m, n, p, q, z, dz, U, ce, dce, mats, indptr, src, w, eidx, kgain, work, lo, hi)


@njit(cache=True)
def _observer_law(mode, m, n, p, q, z, dz, U, use_hold, save_hold, held_z, held_w, mats, alpha, eps, work, lo, hi):
    """(4.34) with the observer (4.53), and for ``mode`` :data:`LEADER_INPUT` the switching terms of (4.56)."""
    B, Q, Mz, FF, BtS, BtQ = 2, 4, 5, 6, 8, 9  # of C, A, B, K, Q, Mz, FF, B^+, B^T S, B^T Q
    rel, qw, drive, kv, ur, bz = work[4], work[5], work[7], work[8], work[10], work[11]
    xz, xw, bu, bx = work[12], work[13], work[14], work[15]
    L = hi - lo
    accs = work[16]
    pi = rel[:q]
    dvw = dz[: 2 * n]  # the rates of v and w, built in place
    matvec(mats, Q, m, z[n : 2 * n], qw, lo, hi)
    matvec(mats, Mz, m, z[: 2 * n], dvw, lo, hi)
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
        gain[i] = cz[i] + gain[i]  # c_i + mu_i
    dc = dz[2 * n, lo:hi]  # c_i' = pi_i^T pi_i
    for i in range(L):
        dc[i] = 0.0
    for r in range(q):
        a = pi[r, lo:hi]
        for i in range(L):
            dc[i] += a[i] * a[i]
    for c in range(n):  # v' += (c_i + mu_i) F pi_i
        o, a = dvw[c, lo:hi], drive[c, lo:hi]
        for i in range(L):
            o[i] += a[i] * gain[i]
    for c in range(n, 2 * n):
        o, a = dvw[c, lo:hi], drive[c, lo:hi]
        for i in range(L):
            o[i] += a[i]
    for r in range(p):
        o, a, b = U[r, lo:hi], ur[r, lo:hi], kv[r, lo:hi]
        for i in range(L):
            o[i] = a[i] + b[i]
    if mode == LEADER_INPUT:
        bp = bz[:p]
        if not use_hold:
            matvec(mats, BtS, m, rel[q : q + n], bp, lo, hi)  # B^T S zeta_i (4.57)
            unit_columns(bp, eps, xz, lo, hi, accs[1])
            matvec(mats, BtQ, m, z[n : 2 * n], bp, lo, hi)  # B^T Q w_i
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
        matvec(mats, B, m, bp, bu, lo, hi)  # alpha B X(zeta)
        for r in range(p):
            o, a = bp[r, lo:hi], xw[r, lo:hi]
            for i in range(L):
                o[i] = alpha * a[i]
        matvec(mats, B, m, bp, bx, lo, hi)  # alpha B X(w)
        for c in range(n):
            o1, o2, a, b = dvw[c, lo:hi], dvw[n + c, lo:hi], bu[c, lo:hi], bx[c, lo:hi]
            for i in range(L):
                o1[i] -= a[i] + b[i]
                o2[i] -= a[i]
        for r in range(p):
            o, a = U[r, lo:hi], xz[r, lo:hi]
            for i in range(L):
                o[i] -= alpha * a[i]


@njit(cache=True)
def _full_access_law(m, n, p, q, z, dz, U, mats, work, lo, hi, N1m):
    """(4.25): the protocol with full access to the leader's output."""
    C, A, B, Q, Mz, FF = 0, 1, 2, 4, 5, 6
    tmp_n, cv, msg, rel, qw, rates, drive = work[0], work[2], work[3], work[4], work[5], work[6], work[7]
    kv, ah, ur, bz, bu = work[8], work[9], work[10], work[11], work[14]
    # pi = C rel(v) - rel(yh); mu = (xhat - v)^T Q (xhat - v)
    v = z[:n]
    xhat = z[n : 2 * n]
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
    matvec(mats, Q, m, tmp_n, ah, lo, hi)  # Q (xhat - v); ah is free after u_r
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


@njit(cache=True)
def _edge_law(m, n, p, q, z, dz, U, ce, dce, mats, indptr, src, w, eidx, kgain, work, lo, hi):
    """The edge-based adaptive protocol (4.11)."""
    Mz, FF = 5, 6
    msg, rel, rates, drive, kv, ur = work[3], work[4], work[6], work[7], work[8], work[10]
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


# ------------------------------------------------------------------------------------- quadrotor plants
#: Plant kinds of a block: linear agents (4.4), or quadrotors with their cascade in acceleration mode
#: (Example-2, (4.74)-(4.77)) on the thesis model (2.9) or on the rigid body (2.6)-(2.7).
LINEAR, QUAD_THESIS, QUAD_RIGID = 0, 1, 2

#: Entries of a quadrotor block's parameter vector (see :func:`formationkit.sim.compiled.quadrotor_parameters`):
#: the vehicle, the reference tilt bound (the half-angle of the thrust-direction cone of
#: :func:`~formationkit.controllers.quadrotor_cascade.limit_tilt`), then the altitude, yaw and attitude PIDs,
#: :data:`PID_SIZE` each.
(
    QP_MASS,
    QP_G,
    QP_IX,
    QP_IY,
    QP_IZ,
    QP_B,
    QP_BL,
    QP_SIGMA,
    QP_KFX,
    QP_KFY,
    QP_KFZ,
    QP_WMIN,
    QP_WMAX,
    QP_WMIN2,
    QP_WMAX2,
    QP_TILT,
    QP_ROLL_C,
    QP_PITCH_C,
    QP_YAW_C,
    QP_JR_X,
    QP_JR_Y,
    QP_JR,
    QP_ALT,
) = range(23)
#: Per PID: ``kp, ki, kd, tau, u_min, u_max, 1 / (ki T_t)`` (0 without integral), ``1 / tau`` (0 without filter),
#: then 1.0 where the output is limited (0.0 for ``(-inf, inf)``).
PID_SIZE = 9
QP_YAW = QP_ALT + PID_SIZE
QP_ATT = QP_YAW + PID_SIZE
QP_SIZE = QP_ATT + PID_SIZE
#: Plant rows of the formation state ``[X, Y, Xd, Yd]`` (:data:`formationkit.plants.quadrotor.FORMATION_ROWS`).
FORMATION_ROWS = (0, 1, 3, 4)


@njit(cache=True, inline="always")
def _pid_output(qp, o, e, xi, xf, rate):
    """:meth:`PidGains.output` with the derivative on a measured ``rate`` (every cascade loop's case)."""
    kd = qp[o + 2]
    u = qp[o] * e + qp[o + 1] * xi
    if kd == 0.0:
        return u + 0.0
    if qp[o + 3] == 0.0:
        return u + kd * rate
    return u + kd * xf


@njit(cache=True, inline="always")
def _pid_saturate(qp, o, u):
    """:meth:`PidGains.saturate`."""
    if qp[o + 8] == 0.0:
        return u
    return min(max(u, qp[o + 4]), qp[o + 5])


@njit(cache=True, inline="always")
def _pid_rates(qp, o, e, xf, u, u_sat, rate):
    """:meth:`PidGains.state_derivative` with a measured ``rate``: ``(xi', xf')``."""
    dxi = e + (u_sat - u) * qp[o + 6] if qp[o + 1] > 0.0 else 0.0
    dxf = (rate - xf) * qp[o + 7] if qp[o + 3] > 0.0 else 0.0
    return dxi, dxf


@njit(cache=True, inline="always")
def _forces(b, bl, sigma, w1, w2, w3, w4):
    """:meth:`QuadrotorBase.forces` of one vehicle's rotor speeds: ``(u_z, u_phi, u_theta, u_psi)``."""
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    return b * (s1 + s2 + s3 + s4), bl * (s3 - s4), bl * (s1 - s2), sigma * ((s1 + s2) - (s3 + s4))


@njit(cache=True)
def _cascade_column(kind, qp, P, dP, i, ux, uy, zr, zdr, zddr):
    """Closed-loop derivative of quadrotor column ``i``: plant rows ``P[:, i]`` into ``dP[:, i]``.

    The kernel form of :meth:`CascadeController.closed_loop_derivative` in acceleration mode with the
    feedback-linearizing map (4.76), references ``[u_x, u_y, Z_r, psi_r = 0, Zd_r, Zdd_r]``, on the
    thesis model (2.8)-(2.9) (``kind`` :data:`QUAD_THESIS`, rows ``[X..psid | controller]``) or the
    rigid body (2.6)-(2.7) (:data:`QUAD_RIGID`, rows ``[X..Zd, q, w_B | controller]``).  Operation
    for operation the NumPy reference's, so the two agree to the last bits of the elementary
    functions (``tests/test_compiled_quadrotor.py`` states the tolerance).
    """
    g = qp[QP_G]
    mass = qp[QP_MASS]
    nv = 12 if kind == QUAD_THESIS else 13
    # ---- the Euler view (2.7) of the vehicle
    if kind == QUAD_THESIS:
        phi, theta, psi = P[6, i], P[7, i], P[8, i]
        phid, thetad, psid = P[9, i], P[10, i], P[11, i]
    else:
        qw0, qx0, qy0, qz0 = P[6, i], P[7, i], P[8, i], P[9, i]
        qn = math.sqrt(qw0 * qw0 + qx0 * qx0 + qy0 * qy0 + qz0 * qz0)
        qw, qx, qy, qz = qw0 / qn, qx0 / qn, qy0 / qn, qz0 / qn
        phi = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        sa = 2.0 * (qw * qy - qz * qx)
        theta = math.asin(min(max(sa, -1.0), 1.0))
        psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        wp, wq, wr = P[10, i], P[11, i], P[12, i]
        sphi0, cphi0 = math.sin(phi), math.cos(phi)
        a0 = wq * sphi0 + wr * cphi0
        phid = wp + a0 * math.tan(theta)
        thetad = wq * cphi0 - wr * sphi0
        psid = a0 / math.cos(theta)
    c = nv  # first controller row
    # ---- altitude: a_z, then the thrust with gravity compensation
    ez = zr - P[2, i]
    rz = zdr - P[5, i]
    az_u = _pid_output(qp, QP_ALT, ez, P[c + 4, i], P[c + 5, i], rz)
    az_pid = _pid_saturate(qp, QP_ALT, az_u)
    az = az_pid + zddr
    # ---- the thrust direction [u_x, u_y, g] clipped to the reference tilt cone (limit_tilt), then (4.76)
    # in the yaw frame
    hxy = math.sqrt(ux * ux + uy * uy)
    bound = g * math.tan(qp[QP_TILT])
    if hxy > bound:
        s_tilt = bound / hxy
        ux = ux * s_tilt
        uy = uy * s_tilt
    cpsi, spsi = math.cos(psi), math.sin(psi)
    uxb = cpsi * ux + spsi * uy
    uyb = cpsi * uy - spsi * ux
    theta_r = math.atan(uxb / g)
    phi_r = math.atan(-uyb * math.cos(theta_r) / g)
    # ---- yaw (psi_r = 0) and attitude loops
    epsi = np.remainder(0.0 - psi + math.pi, 2.0 * math.pi) - math.pi
    rpsi = -psid
    apsi_u = _pid_output(qp, QP_YAW, epsi, P[c + 6, i], P[c + 7, i], rpsi)
    apsi = _pid_saturate(qp, QP_YAW, apsi_u)
    e_phi = phi_r - phi
    e_theta = theta_r - theta
    r_phi, r_theta = -phid, -thetad
    a_phi_u = _pid_output(qp, QP_ATT, e_phi, P[c + 8, i], P[c + 10, i], r_phi)
    a_theta_u = _pid_output(qp, QP_ATT, e_theta, P[c + 9, i], P[c + 11, i], r_theta)
    a_phi = _pid_saturate(qp, QP_ATT, a_phi_u)
    a_theta = _pid_saturate(qp, QP_ATT, a_theta_u)
    # ---- thrust and torques (QuadrotorBase.torques)
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    tiltcos = max(cphi * cth, 0.2)
    uz = mass * (g + az) / tiltcos
    Ix, Iy, Iz = qp[QP_IX], qp[QP_IY], qp[QP_IZ]
    if kind == QUAD_THESIS:
        t_phi = Ix * a_phi
        t_theta = Iy * a_theta
        t_psi = Iz * apsi
    else:
        # tilt first (RigidBodyQuadrotor.torques), on the body rates of the Euler view
        tth = math.tan(theta)
        bq = thetad * cphi + psid * cth * sphi
        br = -thetad * sphi + psid * cth * cphi
        A = bq * sphi + br * cphi
        dr = apsi
        dq = (a_theta + dr * sphi + phid * A) / cphi
        dA = dq * sphi + dr * cphi + phid * thetad
        dp = a_phi - dA * tth - A * thetad / (cth * cth)
        t_phi = Ix * dp
        t_theta = Iy * dq
        t_psi = Iz * dr
    # ---- mixer (QuadrotorBase.mix) and what the rotors achieve (QuadrotorBase.forces)
    b, bl, sigma = qp[QP_B], qp[QP_BL], qp[QP_SIGMA]
    thrust = uz / b
    yaw = t_psi / sigma
    s12 = 0.5 * (thrust + yaw)
    s34 = 0.5 * (thrust - yaw)
    d12 = t_theta / bl
    d34 = t_phi / bl
    sq1 = 0.5 * (s12 + d12)
    sq2 = 0.5 * (s12 - d12)
    sq3 = 0.5 * (s34 + d34)
    sq4 = 0.5 * (s34 - d34)
    lo2, hi2 = qp[QP_WMIN2], qp[QP_WMAX2]
    c1 = min(max(sq1, lo2), hi2)
    c2 = min(max(sq2, lo2), hi2)
    c3 = min(max(sq3, lo2), hi2)
    c4 = min(max(sq4, lo2), hi2)
    sat = c1 != sq1 or c2 != sq2 or c3 != sq3 or c4 != sq4
    v1, v2, v3, v4 = math.sqrt(c1), math.sqrt(c2), math.sqrt(c3), math.sqrt(c4)
    a_z, a_phi_f, a_theta_f, a_psi_f = _forces(b, bl, sigma, v1, v2, v3, v4)  # achieved
    # the model clips the speeds again (QuadrotorBase.derivative): idempotent up to sqrt's rounding
    wlo, whi = qp[QP_WMIN], qp[QP_WMAX]
    w1, w2, w3, w4 = min(max(v1, wlo), whi), min(max(v2, wlo), whi), min(max(v3, wlo), whi), min(max(v4, wlo), whi)
    if w1 == v1 and w2 == v2 and w3 == v3 and w4 == v4:
        f_z, f_phi, f_theta, f_psi = a_z, a_phi_f, a_theta_f, a_psi_f
    else:
        f_z, f_phi, f_theta, f_psi = _forces(b, bl, sigma, w1, w2, w3, w4)
    omega_r = (w2 + w4) - (w1 + w3)
    # ---- back-calculation with what the rotors achieved
    if sat:
        az_ach = a_z * tiltcos / mass - g - zddr
        if kind == QUAD_THESIS:
            aphi_ach = a_phi_f / Ix
            atheta_ach = a_theta_f / Iy
            apsi_ach = a_psi_f / Iz
        else:
            ddp, ddq, ddr = a_phi_f / Ix, a_theta_f / Iy, a_psi_f / Iz
            dA2 = ddq * sphi + ddr * cphi + phid * thetad
            aphi_ach = ddp + dA2 * tth + A * thetad / (cth * cth)
            atheta_ach = ddq * cphi - ddr * sphi - phid * A
            apsi_ach = ddr
    else:
        az_ach = az_pid
        aphi_ach, atheta_ach, apsi_ach = a_phi, a_theta, apsi
    for r in range(4):
        dP[c + r, i] = 0.0  # the position PID rests in acceleration mode
    dP[c + 4, i], dP[c + 5, i] = _pid_rates(qp, QP_ALT, ez, P[c + 5, i], az_u, az_ach, rz)
    dP[c + 6, i], dP[c + 7, i] = _pid_rates(qp, QP_YAW, epsi, P[c + 7, i], apsi_u, apsi_ach, rpsi)
    dP[c + 8, i], dP[c + 10, i] = _pid_rates(qp, QP_ATT, e_phi, P[c + 10, i], a_phi_u, aphi_ach, r_phi)
    dP[c + 9, i], dP[c + 11, i] = _pid_rates(qp, QP_ATT, e_theta, P[c + 11, i], a_theta_u, atheta_ach, r_theta)
    dP[c + 12, i] = 1.0 if sat else 0.0  # the saturation clock
    # ---- the vehicle model, driven by the clipped rotor speeds
    xd, yd, zd = P[3, i], P[4, i], P[5, i]
    if kind == QUAD_THESIS:
        # R e_z of the Euler angles (Quadrotor.thrust_direction) and (2.8)-(2.9)
        dx_ = cphi * cpsi * sth + sphi * spsi
        dy_ = cphi * spsi * sth - sphi * cpsi
        dz_ = cphi * cth
        for r in range(3):
            dP[r, i] = P[3 + r, i]
            dP[6 + r, i] = P[9 + r, i]
        roll = thetad * psid * qp[QP_ROLL_C] + f_phi / Ix
        pitch = phid * psid * qp[QP_PITCH_C] + f_theta / Iy
        if qp[QP_JR] != 0.0:
            roll = roll - qp[QP_JR_X] * thetad * omega_r
            pitch = pitch + qp[QP_JR_Y] * phid * omega_r
        dP[9, i] = roll
        dP[10, i] = pitch
        dP[11, i] = phid * thetad * qp[QP_YAW_C] + f_psi / Iz
    else:
        # R(q) e_z (RigidBodyQuadrotor.thrust_direction) and (2.6) with the quaternion kinematics
        dx_ = 2.0 * (qx * qz + qw * qy)
        dy_ = 2.0 * (qy * qz - qw * qx)
        dz_ = 1.0 - 2.0 * (qx * qx + qy * qy)
        for r in range(3):
            dP[r, i] = P[3 + r, i]
        restore = QUATERNION_RATE * (1.0 - (qw0 * qw0 + qx0 * qx0 + qy0 * qy0 + qz0 * qz0))
        dP[6, i] = -0.5 * (qx0 * wp + qy0 * wq + qz0 * wr) + restore * qw0
        dP[7, i] = 0.5 * (qw0 * wp + qy0 * wr - qz0 * wq) + restore * qx0
        dP[8, i] = 0.5 * (qw0 * wq + qz0 * wp - qx0 * wr) + restore * qy0
        dP[9, i] = 0.5 * (qw0 * wr + qx0 * wq - qy0 * wp) + restore * qz0
        roll = wq * wr * qp[QP_ROLL_C] + f_phi / Ix
        pitch = wp * wr * qp[QP_PITCH_C] + f_theta / Iy
        if qp[QP_JR] != 0.0:
            roll = roll - qp[QP_JR_X] * wq * omega_r
            pitch = pitch + qp[QP_JR_Y] * wp * omega_r
        dP[10, i] = roll
        dP[11, i] = pitch
        dP[12, i] = wp * wq * qp[QP_YAW_C] + f_psi / Iz
    dP[3, i] = (f_z * dx_ - qp[QP_KFX] * xd) / mass
    dP[4, i] = (f_z * dy_ - qp[QP_KFY] * yd) / mass
    dP[5, i] = (f_z * dz_ - qp[QP_KFZ] * zd) / mass - g


@njit(cache=True)
def _gather_formation(P, x, lo, hi):
    """The protocol's ``x = [X, Y, Xd, Yd]`` of quadrotor columns ``lo..hi-1``."""
    for k in range(4):
        src = P[FORMATION_ROWS[k], lo:hi]
        dst = x[k, lo:hi]
        for i in range(hi - lo):
            dst[i] = src[i]


@njit(cache=True, inline="always")
def _tile(
    mode,
    m,
    n,
    p,
    q,
    x,
    P,
    z,
    dx,
    dz,
    U,
    ce,
    dce,
    h,
    hd,
    u0,
    N1m,
    active,
    holds,
    mats,
    graph,
    gains,
    work,
    plant,
    qp,
    alt,
    lo,
    hi,
    delays,
    delay,
):
    """Protocol, leaders and plant of the nodes ``lo..hi-1`` (one tile of a stage of :func:`chunk_kernel`, inlined there:
    a call would pass, and count references to, some forty arrays per tile).

    ``holds = (use_hold, save_hold, held_z, held_w)``, ``graph = (indptr, src, w, eidx)``,
    ``gains = (alpha, eps, kgain)``: bundled, so that the call stays short enough to inline.  Where
    ``delays`` (a kernel's constant), ``delay = (out_delay, in_delay)``: the output delay's ``(on, deg,
    delayed messages)`` and the input delay's ``(commit, slot, on, plan, samples, applied)``: the
    followers' commands are committed at a step's start, and the plants receive them as the input
    delay delivers them (:meth:`~formationkit.sim.tvf.TvfLoop._applied_input`).
    """
    A, B = 1, 2
    use_hold, save_hold, held_z, held_w = holds
    indptr, src, w, eidx = graph
    alpha, eps, kgain = gains
    out_delay, in_delay = delay
    wz = 2 * n + 1 if mode != EDGE else n
    if active:
        _protocol(
            mode,
            m,
            n,
            p,
            q,
            z,
            dz,
            U,
            ce,
            dce,
            h,
            hd,
            use_hold,
            save_hold,
            held_z,
            held_w,
            mats,
            indptr,
            src,
            w,
            eidx,
            alpha,
            eps,
            kgain,
            work,
            lo,
            hi,
            N1m,
            delays,
            out_delay,
        )
    else:  # before protocol.start: no input, the protocol at rest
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
    for b in range((lo + N1m - 1) // N1m, (hi + N1m - 1) // N1m):  # the leaders: u_0, protocol rows at rest
        col = b * N1m
        for r in range(p):
            U[r, col] = u0[b, r]
        for c in range(wz):
            dz[c, col] = 0.0
    Uin = U
    if delays:
        commit, slot, on, plan, samples, Ua = in_delay
        if commit:
            history_commit(samples, slot, U, lo, hi)
        if on:
            history_values(plan, samples, U, Ua, lo, hi)
            for b in range((lo + N1m - 1) // N1m, (hi + N1m - 1) // N1m):  # the leaders' u_0 is not delayed
                for r in range(p):
                    Ua[r, b * N1m] = U[r, b * N1m]
        else:
            for r in range(p):
                for i in range(lo, hi):
                    Ua[r, i] = U[r, i]
        Uin = Ua
    if plant == LINEAR:
        # the linear plant (4.4) of the tile's nodes: x' = A x + B u
        bu = work[14]
        matvec(mats, A, m, x, dx, lo, hi)
        matvec(mats, B, m, Uin, bu, lo, hi)
        for c in range(n):
            o, a = dx[c, lo:hi], bu[c, lo:hi]
            for i in range(hi - lo):
                o[i] += a[i]
    else:
        for i in range(lo, hi):
            r = i // N1m
            _cascade_column(plant, qp, P, dx, i, Uin[0, i], Uin[1, i], alt[r, 0], alt[r, 1], alt[r, 2])


@njit(cache=True)
def _rk4_update(stage, x, xs, k, acc, k2, dt):
    """:func:`_advance` on 1-D slices from index 0 (vectorized): the stage's update of ``xs``, ``acc``,
    ``k2`` or, at stage 4, ``x``."""
    L = x.size
    if stage == 1:
        half = 0.5 * dt
        for i in range(L):
            xs[i] = x[i] + half * k[i]
            acc[i] = k[i]
    elif stage == 2:
        half = 0.5 * dt
        for i in range(L):
            xs[i] = x[i] + half * k[i]
            k2[i] = k[i]
    elif stage == 3:
        for i in range(L):
            xs[i] = x[i] + dt * k[i]
            a = k2[i] + k[i]
            a *= 2.0
            a += acc[i]
            acc[i] = a
    else:
        sixth = dt / 6.0
        for i in range(L):
            a = acc[i] + k[i]
            a *= sixth
            a += x[i]
            x[i] = a


@njit(cache=True)
def _finite_within(x, limit):
    """Every entry of ``x`` finite and inside ``(-limit, limit)``."""
    ok = True
    for i in range(x.size):
        ok &= x[i] < limit and x[i] > -limit  # NaN fails both
    return ok


@njit(cache=True, inline="always")
def _advance(stage, X, Xs, K, A1, A2, dt, limit, bad, rows, N1, N1m, E, indptr, eidx, lo, hi):
    """RK4's bookkeeping for nodes ``lo..hi-1`` right after their stage-``stage`` derivative ``K``.

    Fused into the tile that computed ``K`` (still in cache), instead of passes over the whole
    state: stage 1 and 2 write ``Xs = X + dt/2 k`` (and keep ``k_1`` in ``A1``, ``k_2`` in ``A2``),
    stage 3 ``Xs = X + dt k_3`` and ``A1 = 2 (k_2 + k_3) + k_1``, stage 4 ``X = (A1 + k_4) dt/6 + X``
    and ``bad[run] = True`` for a non-finite entry or one beyond ``limit``.  The operations are
    those of :func:`formationkit.sim.integrators.rk4_step`, in its order.  The tile's nodes own
    their ``rows`` rows of columns ``lo..hi-1`` and their in-edges' entries (after the node rows;
    run ``b``'s edges are ``b E ...``), which no other tile reads at this stage.  A tile that holds
    the whole block (small fleets) updates the state as one range.
    """
    if lo == 0 and hi == N1:
        _rk4_update(stage, X, Xs, K, A1, A2, dt)
        if stage == 4 and not _finite_within(X, limit):
            for e in range(X.size):
                if not (X[e] < limit and X[e] > -limit):
                    bad[(e % N1) // N1m if e < rows * N1 else (e - rows * N1) // E] = True
        return
    L = hi - lo
    for r in range(rows):
        a0 = r * N1 + lo
        x = X[a0 : a0 + L]
        _rk4_update(stage, x, Xs[a0 : a0 + L], K[a0 : a0 + L], A1[a0 : a0 + L], A2[a0 : a0 + L], dt)
        if stage == 4 and not _finite_within(x, limit):
            for i in range(L):
                if not (x[i] < limit and x[i] > -limit):
                    bad[(lo + i) // N1m] = True
    if E == 0:  # no per-edge protocol states
        return
    half = 0.5 * dt
    sixth = dt / 6.0
    base = rows * N1
    for i in range(lo, hi):
        for e in range(indptr[i], indptr[i + 1]):
            d = base + eidx[e]
            if stage == 1:
                Xs[d] = X[d] + half * K[d]
                A1[d] = K[d]
            elif stage == 2:
                Xs[d] = X[d] + half * K[d]
                A2[d] = K[d]
            elif stage == 3:
                Xs[d] = X[d] + dt * K[d]
                a = A2[d] + K[d]
                a *= 2.0
                a += A1[d]
                A1[d] = a
            else:
                a = A1[d] + K[d]
                a *= sixth
                a += X[d]
                X[d] = a
                if not (a < limit and a > -limit):
                    bad[eidx[e] // E] = True


@njit(cache=True, inline="always")
def _first_pass(mode, m, n, q, plant, P, x, z, h, mats, work, t, N1, delays, out_history):
    """Tile ``t``'s first pass of a stage (:func:`chunk_kernel`): the quadrotors' formation state, then its messages;
    where ``delays``, ``out_history = (commit, slot, on, plan, samples, delayed)`` commits them at a step's start
    and finds them as the output delay delivers them (:class:`~formationkit.network.effects.OutputDelay`)."""
    lo = t * TILE
    hi = min(N1, lo + TILE)
    if plant != LINEAR:
        _gather_formation(P, x, lo, hi)
    _messages(mode, m, n, q, x, z, h, mats, work, lo, hi)
    if delays:
        commit, slot, on, plan, samples, delayed = out_history
        if commit:
            history_commit(samples, slot, work[3], lo, hi)
        if on:
            history_values(plan, samples, work[3], delayed, lo, hi)


@njit(cache=True, inline="always")
def _second_pass(
    mode,
    m,
    n,
    p,
    q,
    x,
    P,
    z,
    dx,
    dz,
    U,
    ce,
    dce,
    h,
    hd,
    u0,
    N1m,
    active,
    holds,
    mats,
    graph,
    gains,
    work,
    plant,
    qp,
    alt,
    rk,
    tile,
    delays,
    delay,
):
    """Tile ``t``'s second pass of a stage (:func:`chunk_kernel`, ``tile = (t, N1)``): :func:`_tile`, then its RK4
    update (``rk = (stage, Xb, Xs, dX, A1, A2, dt, limit, bad, rows, E)``, none at stage 0).  (At most 30
    arguments: a longer call compiles to ``CALL_FUNCTION_EX``, which numba does not inline.)"""
    t, N1 = tile
    lo = t * TILE
    hi = min(N1, lo + TILE)
    _tile(
        mode,
        m,
        n,
        p,
        q,
        x,
        P,
        z,
        dx,
        dz,
        U,
        ce,
        dce,
        h,
        hd,
        u0,
        N1m,
        active,
        holds,
        mats,
        graph,
        gains,
        work,
        plant,
        qp,
        alt,
        lo,
        hi,
        delays,
        delay,
    )
    stage, Xb, Xs, dX, A1, A2, dt, limit, bad, rows, E = rk
    if stage > 0:
        _advance(stage, Xb, Xs, dX, A1, A2, dt, limit, bad, rows, N1, N1m, E, graph[0], graph[3], lo, hi)


@njit(cache=True, inline="always")
def _stage_views(mode, plant, n, N1, ns, X, dX, xq):
    """Block views of one stage's state ``X`` and derivative ``dX``: ``(P, dx, x, z, dz, ce, dce)``.

    ``P``, ``dx`` are the first ``ns`` rows of every node, the plant's (``plant``: :data:`LINEAR`,
    :data:`QUAD_THESIS`, :data:`QUAD_RIGID`); ``x`` is the protocol's model state, ``P`` itself for linear
    agents (``ns = n``) or the quadrotors' formation state ``[X, Y, Xd, Yd]`` gathered into ``xq (n, N1)``;
    ``z``, ``dz`` the protocol rows; ``ce``, ``dce`` the per-edge states of (4.11).
    """
    nN = ns * N1
    wz = 2 * n + 1 if mode != EDGE else n
    P = X[:nN].reshape((ns, N1))
    dx = dX[:nN].reshape((ns, N1))
    x = P if plant == LINEAR else xq
    z = X[nN : nN + wz * N1].reshape((wz, N1))
    dz = dX[nN : nN + wz * N1].reshape((wz, N1))
    return P, dx, x, z, dz, X[nN + wz * N1 :], dX[nN + wz * N1 :]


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


@functools.cache
def chunk_kernel(mode: int, plant: int, threaded: bool, delays: bool = False):
    """The kernel of one protocol ``mode``, plant kind ``plant``, tile schedule and delays: ``run_chunk(n, p, q, ...)``.

    ``delays``: the run has an output or an input delay (``network.output_delay``, ``input_delay``; one
    run per call), whose histories the kernel keeps as the NumPy engine's do (see ``run_chunk``).

    Each triple is its own specialization: its values are constants of the closure, so numba prunes
    the other protocols' and plants' branches of the inlined helpers before it compiles, and a run
    compiles only the code it uses.  ``threaded`` kernels run the tiles of blocks of
    :data:`PARALLEL_NODES` nodes or more on numba's threads (``parallel=True``); the others run every
    tile on the calling thread and are compiled without numba's parallel passes, so a fleet below
    ``PARALLEL_NODES`` never compiles a threaded kernel.  numba caches a closure on disk per value of
    what it closes over: each triple compiles once per machine (``formationkit warmup`` compiles them
    up front).
    """

    @njit(cache=True, nogil=True, parallel=threaded)
    def run_chunk(
        n,
        p,
        q,
        N1m,
        E,
        Xall,
        xoff,
        runs_ptr,
        runs,
        tt,
        hstep,
        n_steps,
        final,
        slot,
        H,
        Hd,
        refidx,
        U0,
        u0idx,
        start,
        alpha,
        eps,
        kgain,
        smooth,
        limit,
        mats,
        indptr_all,
        iptr,
        src,
        w,
        eidx,
        rec_X,
        rec_u,
        bad_step,
        bad_X,
        k0,
        ns,
        QP,
        ALT,
        altidx,
        histories,
        rec_a,
    ):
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
            A time axis of length 1 holds time-invariant formations, the same at every stage.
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
        ns : int
            The plant's state rows per node (``n`` for linear agents).
        QP : (G, QP_SIZE) array
            Per block: the quadrotors' parameters (unused for linear plants).
        ALT : (RA, 2 n_steps + 1, 3) array
            ``Z_r, Zd_r, Zdd_r`` of the distinct altitude profiles; ``altidx[run]`` picks one.
        histories : tuple
            With ``delays`` (one run, one block): ``(tau_out, tau_in, deg, out_times, out_samples, in_times,
            in_samples, counts)``: the output and input delays at the stage times ``(2 n_steps + 1,)``, the
            in-degrees ``(N1m,)``, the two histories' rings of commit times and samples (messages
            ``(cap, k, N1m)``, commands ``(cap, p, N1m)``) and their commit counts ``(2,)``, carried from
            chunk to chunk.  A step's start commits the messages and commands of stage 1; every stage
            reads the neighbours' messages at ``t - tau_out(t)`` and applies the commands of ``t - tau_in(t)``,
            interpolated as :class:`~formationkit.network.history.History` does.
        rec_a : (runs, S, p, N1m) array
            The node inputs as the plants received them (with ``delays``; else unused).
        """
        G = xoff.size - 1
        hT = H.shape[1]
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
            work = (
                np.empty((n, N1)),
                np.empty((q, N1)),
                np.empty((q, N1)),
                np.empty((kmsg, N1)),
                np.empty((kmsg, N1)),
                np.empty((n, N1)),
                np.empty((2 * n, N1)),
                np.empty((2 * n, N1)),
                np.empty((p, N1)),
                np.empty((n, N1)),
                np.empty((p, N1)),
                np.empty((max(p, q), N1)),
                np.empty((p, N1)),
                np.empty((p, N1)),
                np.empty((n, N1)),
                np.empty((n, N1)),
                np.empty((2, N1)),
            )
            held_z = np.zeros((p, N1))
            held_w = np.zeros((p, N1))
            bsize = xoff[g + 1] - xoff[g]
            X = np.empty(bsize)
            for e in range(bsize):  # (element by element: parallel=True would launch threads for an array copy)
                X[e] = Xall[xoff[g] + e]
            tiles = (N1 + TILE - 1) // TILE
            Xt = np.empty(bsize)
            K = np.empty(bsize)
            A1 = np.empty(bsize)
            A2 = np.empty(bsize)
            U = np.empty((p, N1))
            Uj = np.empty((p, N1))
            hs = np.zeros((3, n, N1))
            hds = np.zeros((3, n, N1))
            u0s = np.zeros((3, nb, p))
            alts = np.zeros((3, nb, 3))
            xq = np.empty((n, N1))
            tau_out, tau_in, deg, oh_t, oh_v, ih_t, ih_v, counts = histories
            dmsg = np.empty((kmsg, N1))
            Ua = np.empty((p, N1))
            Uaj = np.empty((p, N1))
            bad = np.zeros(nb, dtype=np.bool_)
            Xm = np.empty(size)
            ip = indptr_all[iptr[g] : iptr[g + 1]]
            for j in range(n_steps + 1):
                if j == n_steps and not final:
                    break
                last = 1 if j == n_steps else 3
                for a in range(last):  # this step's references, each run's columns
                    ti = 2 * j + a
                    th = ti if hT > 1 else 0
                    for b in range(nb):
                        run = runs[r_lo + b]
                        if nb > 1 and (hT > 1 or j == 0):  # one run reads its references in place (below)
                            hr = H[refidx[run], th]
                            hdr = Hd[refidx[run], th]
                            for c in range(n):
                                for i in range(N1m):
                                    hs[a, c, b * N1m + i] = hr[c, i]
                                    hds[a, c, b * N1m + i] = hdr[c, i]
                        for r in range(p):
                            u0s[a, b, r] = U0[u0idx[run], ti, r]
                        for r in range(3):
                            alts[a, b, r] = ALT[altidx[run], ti, r]
                if nb == 1:
                    ri = refidx[runs[r_lo]]
                    if hT == 1:
                        h0, hd0 = H[ri, 0], Hd[ri, 0]
                        h1, hd1, h2, hd2 = h0, hd0, h0, hd0
                    else:
                        h0, hd0 = H[ri, 2 * j], Hd[ri, 2 * j]
                        if j < n_steps:
                            h1, hd1, h2, hd2 = H[ri, 2 * j + 1], Hd[ri, 2 * j + 1], H[ri, 2 * j + 2], Hd[ri, 2 * j + 2]
                        else:
                            h1, hd1, h2, hd2 = h0, hd0, h0, hd0
                elif hT == 1:
                    h0, hd0, h1, hd1, h2, hd2 = hs[0], hds[0], hs[0], hds[0], hs[0], hds[0]
                else:
                    h0, hd0, h1, hd1, h2, hd2 = hs[0], hds[0], hs[1], hds[1], hs[2], hds[2]
                dt = hstep[j] if j < n_steps else 0.0
                hold = (not smooth) and tt[2 * j] >= start[
                    g
                ]  # (a variable: numba takes no control flow in a long call)
                # one call site of the stage for the four stages (each call site would be compiled apart): stage 1
                # evaluates at the step's start (and, at the run's last time, stage 0 only records), 2 and 3 at its
                # midpoint, 4 at its end
                stages = 4 if j < n_steps else 1
                for si in range(stages):
                    if si == 0:
                        Xe, Ue, he, hde, u0e, alte = X, U, h0, hd0, u0s[0], alts[0]
                        active = tt[2 * j] >= start[g]
                        use_hold, save_hold = False, hold
                        stage = 1 if j < n_steps else 0  # the last evaluation is only recorded
                    elif si < 3:
                        Xe, Ue, he, hde, u0e, alte = Xt, Uj, h1, hd1, u0s[1], alts[1]
                        active = tt[2 * j + 1] >= start[g]
                        use_hold, save_hold = hold, False
                        stage = si + 1
                    else:
                        Xe, Ue, he, hde, u0e, alte = Xt, Uj, h2, hd2, u0s[2], alts[2]
                        active = tt[2 * j + 2] >= start[g]
                        use_hold, save_hold = hold, False
                        stage = 4
                        for b in range(nb):
                            bad[b] = False
                    no_plan = (0, 0, 0, 0.0)
                    out_history = (False, 0, False, no_plan, oh_v, dmsg)
                    delay = ((False, deg, dmsg), (False, 0, False, no_plan, ih_v, Ua))
                    if delays:
                        ti = 2 * j if si == 0 else (2 * j + 1 if si < 3 else 2 * j + 2)
                        ts = tt[ti]
                        commit = stage == 1
                        oslot = counts[0] % oh_t.size
                        islot = counts[1] % ih_t.size
                        if commit:
                            oh_t[oslot] = ts
                            ih_t[islot] = ts
                            counts[0] += 1
                            counts[1] += 1
                        otau = tau_out[ti]
                        itau = tau_in[ti]
                        oplan = history_plan(oh_t, counts[0], ts - otau, ts) if otau > 0 else no_plan
                        iplan = history_plan(ih_t, counts[1], ts - itau, ts) if itau > 0 else no_plan
                        Uae = Ua if si == 0 else Uaj
                        out_history = (commit, oslot, otau > 0, oplan, oh_v, dmsg)
                        delay = ((otau > 0, deg, dmsg), (commit, islot, itau > 0, iplan, ih_v, Uae))
                    P, dx, x, z, dz, ce, dce = _stage_views(mode, plant, n, N1, ns, Xe, K, xq)
                    holds = (use_hold, save_hold, held_z, held_w)
                    graph = (ip, src, w, eidx)
                    gains = (alpha[g], eps[g], kgain[g])
                    rk = (stage, X, Xt, K, A1, A2, dt, limit, bad, ns + wz, E)
                    # the messages of every node first (the sums need them all), then tile after tile of nodes,
                    # protocol, plant and RK4 update together; from PARALLEL_NODES nodes on, in a threaded kernel, the
                    # tiles run on numba's threads: a tile writes only its own columns, so the result is the same
                    # bit for bit whatever the number of threads
                    if threaded and N1 >= PARALLEL_NODES:
                        for t in prange(tiles):
                            _first_pass(mode, g, n, q, plant, P, x, z, he, mats, work, t, N1, delays, out_history)
                        for t in prange(tiles):
                            _second_pass(
                                mode, g, n, p, q, x, P, z, dx, dz, Ue, ce, dce, he, hde, u0e, N1m, active, holds,
                                mats, graph, gains, work, plant, QP[g], alte, rk, (t, N1), delays, delay,
                            )  # fmt: skip
                    else:
                        for t in range(tiles):
                            _first_pass(mode, g, n, q, plant, P, x, z, he, mats, work, t, N1, delays, out_history)
                        for t in range(tiles):
                            _second_pass(
                                mode, g, n, p, q, x, P, z, dx, dz, Ue, ce, dce, he, hde, u0e, N1m, active, holds,
                                mats, graph, gains, work, plant, QP[g], alte, rk, (t, N1), delays, delay,
                            )  # fmt: skip
                    if si == 0:
                        s = slot[j]
                        if s >= 0:
                            for b in range(nb):
                                run = runs[r_lo + b]
                                if bad_step[run] >= 0:
                                    continue
                                _stack(X, Xm, b, ns, wz, N1m, nb, E, size, False)
                                for e in range(size):
                                    rec_X[run, s, e] = Xm[e]
                                for r in range(p):
                                    for i in range(N1m):
                                        rec_u[run, s, r, i] = U[r, b * N1m + i]
                                if delays:
                                    for r in range(p):
                                        for i in range(N1m):
                                            rec_a[run, s, r, i] = Ua[r, b * N1m + i]
                if j == n_steps:
                    break
                for b in range(nb):
                    run = runs[r_lo + b]
                    if bad[b] and bad_step[run] < 0:
                        bad_step[run] = k0 + j
                        _stack(X, Xm, b, ns, wz, N1m, nb, E, size, False)
                        for e in range(size):
                            bad_X[run, e] = Xm[e]
                        alive -= 1
                if alive == 0:
                    break
            for e in range(bsize):
                Xall[xoff[g] + e] = X[e]

    return run_chunk
