"""The Newton system of the sparse rows' dual (:mod:`.rows_kernel`), compiled.

A Newton step of the dual solves ``(H + shift I) step = g`` over ``B``'s ``m`` rows and
the inequality rows that bind, ``H = C_R W_F^-1 C_R'``. Most of a large swarm's binding
rows are grip and speed rows on one member's forces, and ``H`` restricted to them is
block diagonal (rows of two members share no force): :func:`newton_step` eliminates them
member by member (a Schur complement) and leaves one dense system over ``B``'s rows and
the rows that couple members (the barriers between two of them). The step is the dense
system's to rounding; the work grows with the members, not with the cube of the rows
that bind. numba compiles the functions on first use (cached on disk); without numba
they are plain Python (:mod:`.rows_kernel` is then not used).
"""

from __future__ import annotations

import numpy as np

from swarm_env.allocation.box_kernel import _gram as _box_gram

__all__ = ["newton_step", "system_trace"]

try:  # pragma: no cover - import guard
    from numba import njit
except ImportError:  # pragma: no cover - numba missing
    njit = None


def _system(B, winv, z, lo, hi, ptr, idx, val, rows, grad, ws):
    """The Newton system over ``B``'s ``m`` rows and the inequality rows listed in
    ``rows``: ``H = C_R W_F^-1 C_R'`` (``C = [B; G]``), the gradient ``g`` on those rows
    and the trace of ``H``. ``ws`` is workspace for the column incidence (three integer
    arrays of length ``k + 1``, an integer and a float array of length ``nnz``)."""
    cnt, start, fill, entry_row, entry_val = ws
    m, k = B.shape
    nr = rows.shape[0]
    q = m + nr
    H, g = np.empty((q, q)), np.empty(q)
    for i in range(m):
        g[i] = grad[i]
    for loc in range(nr):
        g[m + loc] = grad[m + rows[loc]]
    _box_gram(B, winv, z, lo, hi, H)  # zeroes H, fills B's block (both triangles)
    # the inequality rows by column: for every free component, the rows touching it
    for j in range(k + 1):
        cnt[j] = 0
    for loc in range(rows.shape[0]):
        p = rows[loc]
        for e in range(ptr[p], ptr[p + 1]):
            cnt[idx[e]] += 1
    start[0] = 0
    for j in range(k):
        start[j + 1] = start[j] + cnt[j]
        fill[j] = start[j]
    for loc in range(rows.shape[0]):
        p = rows[loc]
        for e in range(ptr[p], ptr[p + 1]):
            j = idx[e]
            entry_row[fill[j]] = m + loc
            entry_val[fill[j]] = val[e]
            fill[j] += 1
    for j in range(k):
        if not (lo[j] < z[j] < hi[j]) or start[j] == start[j + 1]:
            continue
        wj = winv[j]
        for e in range(start[j], start[j + 1]):
            a, ga = entry_row[e], entry_val[e] * wj
            for i in range(m):
                H[i, a] += B[i, j] * ga
            for f in range(start[j], start[j + 1]):
                b = entry_row[f]
                if b >= a:
                    H[a, b] += ga * entry_val[f]
    trace = 0.0
    for a in range(q):
        trace += H[a, a]
        for b in range(a):
            H[a, b] = H[b, a]
    return H, g, trace


def _factor(H, shift, L, q):
    """``L L' = H + shift I`` over the leading ``q`` rows and columns (Cholesky, ``H``
    symmetric positive semi-definite); False if a pivot is not positive."""
    for j in range(q):
        s = H[j, j] + shift
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 1e-300:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, q):
            t = H[i, j]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / d
    return True


def _back(L, g, out, q):
    """``out = (L L')^-1 g`` over the leading ``q`` entries."""
    for i in range(q):
        t = g[i]
        for p in range(i):
            t -= L[i, p] * out[p]
        out[i] = t / L[i, i]
    for i in range(q - 1, -1, -1):
        t = out[i]
        for p in range(i + 1, q):
            t -= L[p, i] * out[p]
        out[i] = t / L[i, i]


def _solve(H, shift, g, out, L):
    """``(H + shift I) out = g`` by Cholesky; False if ``H + shift I`` is not positive
    definite (singular without a large enough ridge)."""
    q = g.shape[0]
    if not _factor(H, shift, L, q):
        return False
    _back(L, g, out, q)
    return True


def system_trace(B, winv, z, lo, hi, ptr, idx, val, rows):
    """The trace of the Newton system's matrix (its ridge's scale)."""
    m, k = B.shape
    t = 0.0
    for j in range(k):
        if lo[j] < z[j] < hi[j]:
            for i in range(m):
                t += B[i, j] * B[i, j] * winv[j]
    for loc in range(rows.shape[0]):
        p = rows[loc]
        for e in range(ptr[p], ptr[p + 1]):
            j = idx[e]
            if lo[j] < z[j] < hi[j]:
                t += val[e] * val[e] * winv[j]
    return t


def _group_block(B, winv, z, lo, hi, ptr, idx, val, a, block, sel, s, near, t0, grad, shift, buf):
    """Group ``a``'s part of the Newton system, into the buffers ``buf``: ``Hs = G_S W^-1
    G_S' + shift I`` over its ``s`` single-group rows ``sel``, ``Hst`` their coupling to
    ``B``'s rows and to the ``t0`` multi-group rows ``near`` touching it, and ``gs`` their
    gradient; returns the number of rows coupled (``m + t0``)."""
    local, dw, Gs, Ct, Hs, Hst, gs = buf
    m, k = B.shape
    c0 = a * block
    c1 = min(k, c0 + block)
    nf = 0
    for j in range(c0, c1):
        local[j - c0] = -1
        if lo[j] < z[j] < hi[j]:
            local[j - c0] = nf
            dw[nf] = winv[j]
            nf += 1
    t = m + t0
    for i in range(s):
        for c in range(nf):
            Gs[i, c] = 0.0
    for i in range(t):
        for c in range(nf):
            Ct[i, c] = 0.0
    for j in range(c0, c1):
        c = local[j - c0]
        if c >= 0:
            for i in range(m):
                Ct[i, c] = B[i, j]
    for loc in range(s):
        p = sel[loc]
        gs[loc] = grad[m + p]
        for e in range(ptr[p], ptr[p + 1]):
            c = local[idx[e] - c0]
            if c >= 0:
                Gs[loc, c] += val[e]
    for loc in range(t0):
        p = near[loc]
        for e in range(ptr[p], ptr[p + 1]):
            j = idx[e]
            if c0 <= j < c1 and local[j - c0] >= 0:
                Ct[m + loc, local[j - c0]] += val[e]
    for a_ in range(s):
        for b_ in range(s):
            Hs[a_, b_] = 0.0
        for b_ in range(t):
            Hst[a_, b_] = 0.0
        for c in range(nf):
            ga = Gs[a_, c] * dw[c]
            if ga != 0.0:
                for b_ in range(s):
                    Hs[a_, b_] += ga * Gs[b_, c]
                for b_ in range(t):
                    Hst[a_, b_] += ga * Ct[b_, c]
        Hs[a_, a_] += shift
    return t


def newton_step(B, winv, z, lo, hi, ptr, idx, val, rows, grad, shift, block, ws, step):
    """The Newton step ``(H + shift I) step = g`` over ``B``'s rows and ``rows``, with the
    rows that touch one group of ``block`` columns (a member's grip and speed rows)
    eliminated group by group: ``H`` restricted to them is block diagonal, so only the
    rows that couple groups (barriers between two members) and ``B``'s rows are left in
    one dense system, whatever the number of members at their grip limit. False if a
    block or the reduced system is not positive definite."""
    m, k = B.shape
    nr = rows.shape[0]
    ngroups = (k + block - 1) // block
    group = np.empty(nr, np.int64)
    npair = 0
    for loc in range(nr):
        p = rows[loc]
        g0 = idx[ptr[p]] // block if ptr[p + 1] > ptr[p] else -1
        for e in range(ptr[p], ptr[p + 1]):
            if idx[e] // block != g0:
                g0 = -1
                break
        group[loc] = g0
        if g0 < 0:
            npair += 1
    pair_rows, pair_loc = np.empty(npair, np.int64), np.empty(npair, np.int64)
    count = np.zeros(ngroups + 1, np.int64)  # single rows per group
    tcount = np.zeros(ngroups + 1, np.int64)  # multi-group rows touching each group
    c = 0
    for loc in range(nr):
        if group[loc] >= 0:
            count[group[loc] + 1] += 1
        else:
            p = rows[loc]
            pair_rows[c], pair_loc[c] = p, loc
            c += 1
            last = -1
            for e in range(ptr[p], ptr[p + 1]):  # columns sorted: groups in order
                a = idx[e] // block
                if a != last:
                    tcount[a + 1] += 1
                    last = a
    for a in range(ngroups):
        count[a + 1] += count[a]
        tcount[a + 1] += tcount[a]
    singles, fill = np.empty(nr - npair, np.int64), count[:-1].copy()
    for loc in range(nr):
        if group[loc] >= 0:
            singles[fill[group[loc]]] = loc
            fill[group[loc]] += 1
    touch, tfill = np.empty(tcount[ngroups], np.int64), tcount[:-1].copy()
    for c in range(npair):
        p = pair_rows[c]
        last = -1
        for e in range(ptr[p], ptr[p + 1]):
            a = idx[e] // block
            if a != last:
                touch[tfill[a]] = c
                tfill[a] += 1
                last = a
    H, g, _ = _system(B, winv, z, lo, hi, ptr, idx, val, pair_rows, grad, ws)
    q = m + npair
    s_max, t_max = 1, m
    for a in range(ngroups):
        s_max = max(s_max, count[a + 1] - count[a])
        t_max = max(t_max, m + tcount[a + 1] - tcount[a])
    buf = (np.empty(block, np.int64), np.empty(block), np.empty((s_max, block)),
           np.empty((t_max, block)), np.empty((s_max, s_max)), np.empty((s_max, t_max)),
           np.empty(s_max))  # fmt: skip
    Hs, Hst, gs = buf[4], buf[5], buf[6]
    sel, near_rows, T = (
        np.empty(s_max, np.int64),
        np.empty(t_max, np.int64),
        np.empty(t_max, np.int64),
    )
    X, Ls = np.empty((s_max, t_max + 1)), np.empty((s_max, s_max))
    col, x = np.empty(s_max), np.empty(s_max)
    dT = np.empty(q)
    for sweep in range(2):  # the Schur complement, then the eliminated rows' steps
        if sweep == 1:
            if not _solve(H, shift, g, dT, np.empty((q, q))):
                return False
            for i in range(m):
                step[i] = dT[i]
            for c in range(npair):
                step[m + pair_loc[c]] = dT[m + c]
        for a in range(ngroups):
            s = count[a + 1] - count[a]
            if s == 0:
                continue
            for i in range(s):
                sel[i] = rows[singles[count[a] + i]]
            t0 = tcount[a + 1] - tcount[a]
            for i in range(t0):
                near_rows[i] = pair_rows[touch[tcount[a] + i]]
            t = _group_block(
                B, winv, z, lo, hi, ptr, idx, val, a, block, sel, s, near_rows, t0, grad,
                shift, buf,
            )  # fmt: skip
            for i in range(m):  # the block's coupled rows in the reduced system
                T[i] = i
            for i in range(t0):
                T[m + i] = m + touch[tcount[a] + i]
            if not _factor(Hs, 0.0, Ls, s):
                return False
            if sweep == 0:  # H_TT -= Hst' Hs^-1 Hst, g_T -= Hst' Hs^-1 gs
                for b_ in range(t + 1):
                    for i in range(s):
                        col[i] = Hst[i, b_] if b_ < t else gs[i]
                    _back(Ls, col, x, s)
                    for i in range(s):
                        X[i, b_] = x[i]
                for a_ in range(t):
                    for b_ in range(t + 1):
                        acc = 0.0
                        for i in range(s):
                            acc += Hst[i, a_] * X[i, b_]
                        if b_ < t:
                            H[T[a_], T[b_]] -= acc
                        else:
                            g[T[a_]] -= acc
            else:  # the eliminated rows: Hs step_S = gs - Hst step_T
                for i in range(s):
                    acc = gs[i]
                    for b_ in range(t):
                        acc -= Hst[i, b_] * dT[T[b_]]
                    col[i] = acc
                _back(Ls, col, x, s)
                for i in range(s):
                    step[m + singles[count[a] + i]] = x[i]
    return True


if njit is not None:
    _system = njit(cache=True, nogil=True)(_system)
    _factor = njit(cache=True, nogil=True)(_factor)
    _back = njit(cache=True, nogil=True)(_back)
    _solve = njit(cache=True, nogil=True)(_solve)
    _group_block = njit(cache=True, nogil=True)(_group_block)
    system_trace = njit(cache=True, nogil=True)(system_trace)
    newton_step = njit(cache=True, nogil=True)(newton_step)
