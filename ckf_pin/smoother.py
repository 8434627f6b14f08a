"""Offline estimation (spec 9): the forward constrained filter, then a Rauch-Tung-Striebel backward pass.

The forward pass is the causal filter of :mod:`ckf_pin.ckf`. Its constrained
state ``x̃_k`` (with ``P⁺_k``) is what it propagates, so the backward pass is

    x^s_k = x̃_k + C_k (x^s_{k+1} - x⁻_{k+1}),   C_k = P⁺_k Fᵀ (P⁻_{k+1})⁻¹,

and each smoothed state is then projected onto the constraints (thigh length,
hinge knee, knee range of motion; iterated projection with ``P⁺_k`` to 1e-10,
so every output is a valid pose) before it is used for the sample before it.
Only the mean is smoothed: the recursion needs ``P⁺_k`` and ``P⁻_{k+1}``, not the
smoothed covariance, so ``C_k δ`` costs one Cholesky solve per sample.

**Bounded memory.** Storing ``P⁻`` and ``P⁺`` of every sample would take 5.2 kB a
sample (1.9 GB an hour at 100 Hz). Instead the forward pass keeps a checkpoint
of the filter state ``(x, P, gate streak)`` at the start of every window of
``window`` samples; the backward pass then goes window by window from the end,
recomputes that window's priors and posteriors from its checkpoint (the filter
is deterministic, so they are bitwise the first pass's) and runs the recursion
through it, continuing from the next window's first smoothed state. The result
is the full-interval smoother exactly, at the cost of a second forward pass;
memory is O(window) plus the per-sample outputs.
"""

from __future__ import annotations

import math

import numpy as np

from .ckf import (
    N_STATE,
    SOLVER_PROJECTION,
    ConstrainedKalmanFilter,
    CoreSettings,
    Workspace,
    _cholesky,
    _cholesky_solve,
    constrain,
    new_counters,
    new_workspace,
    run_filter,
)
from .kernels import kernel

DEFAULT_WINDOW = 6000
"""Samples per recomputed window (60 s at 100 Hz: 62 MB of priors and posteriors)."""


@kernel
def rts_window(k0: int, k1: int, states: np.ndarray, P_post: np.ndarray, x_prior: np.ndarray, P_prior: np.ndarray,
               x_prior_next: np.ndarray, P_prior_next: np.ndarray, smoothed_next: np.ndarray, has_next: bool,
               dt: float, geo: np.ndarray, knee_limits: np.ndarray, st: CoreSettings, ws: Workspace,
               counters: np.ndarray, out: np.ndarray, chol: np.ndarray) -> None:
    """Backward recursion over samples k1-1 .. k0 of one window (window-local history arrays).

    ``states`` (N, 18) are the forward constrained states; ``P_post``, ``x_prior``,
    ``P_prior`` the window's history (indexed from k0); ``*_next`` the prior of
    sample k1 and its smoothed state (``has_next`` False at the end of the
    trial). ``out`` (N, 18) receives the smoothed, re-constrained states.
    """
    delta = np.empty(N_STATE)
    z = np.empty(N_STATE)
    for k in range(k1 - 1, k0 - 1, -1):
        i = k - k0
        if k == k1 - 1:
            if not has_next:
                for a in range(N_STATE):
                    out[k, a] = states[k, a]
                continue
            xs_next, xp_next, pp_next = smoothed_next, x_prior_next, P_prior_next
        else:
            xs_next, xp_next, pp_next = out[k + 1], x_prior[i + 1], P_prior[i + 1]
        for a in range(N_STATE):
            delta[a] = xs_next[a] - xp_next[a]
        x = out[k]
        for a in range(N_STATE):
            x[a] = states[k, a]
        if _cholesky(pp_next, N_STATE, chol):
            for a in range(N_STATE):
                z[a] = delta[a]
            _cholesky_solve(chol, N_STATE, z)
            # F^T z: positions receive nothing from velocities; velocities receive dt times positions
            for a in range(9):
                z[9 + a] += dt * z[a]
            pk = P_post[i]
            for a in range(N_STATE):
                v = 0.0
                for b in range(N_STATE):
                    v += pk[a, b] * z[b]
                x[a] += v
        constrain(ws, x, P_post[i], geo[k], knee_limits, st, counters)
        for a in range(N_STATE):
            if not math.isfinite(x[a]):
                x[a] = states[k, a]


def smoother_settings(core: CoreSettings) -> CoreSettings:
    """The constraint settings of the backward pass: projection to convergence, the model's knee range."""
    return core._replace(solver=SOLVER_PROJECTION, cap_knee_at_update=False,
                         projection_iterations=max(core.projection_iterations, 50))


def smooth(kf: ConstrainedKalmanFilter, u: np.ndarray, foot_stationary: np.ndarray, distances_m: np.ndarray,
           geo: np.ndarray, window: int = DEFAULT_WINDOW, progress: bool = False
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Forward filter and RTS backward pass over a whole trial, in windows.

    Parameters
    ----------
    kf : ConstrainedKalmanFilter
        Initialised, at its first sample.
    u, foot_stationary, distances_m, geo : ndarray
        The filter's per-sample inputs (N, ...), as for :meth:`ConstrainedKalmanFilter.run`.
    window : int
        Samples per recomputed window (any value gives the same result; a
        window of N or more is the textbook full-interval smoother).

    Returns
    -------
    smoothed, causal, covariance_diagonal : ndarray, shape (N, 18)
        Smoothed (re-constrained) states, the forward filter's states and the diagonal of P⁺.
    backward_counters : ndarray
        What the backward pass's constraint projections counted (indexed by :data:`ckf_pin.ckf.C`).
    """
    n = len(u)
    window = max(2, int(window))
    u = np.ascontiguousarray(u, dtype=float)
    flags = np.ascontiguousarray(foot_stationary, dtype=np.int8)
    dist = np.ascontiguousarray(distances_m, dtype=float)
    geo = np.ascontiguousarray(geo, dtype=float)
    starts = list(range(0, n, window))
    checkpoints = []
    states, pdiag = np.empty((n, N_STATE)), np.empty((n, N_STATE))
    empty_x, empty_p = np.empty((0, N_STATE)), np.empty((0, N_STATE, N_STATE))
    from .progress import progress_bar

    bar = progress_bar(progress, n, 2 * n, "smoother")
    try:
        for k0 in starts:
            k1 = min(n, k0 + window)
            checkpoints.append((kf.x.copy(), kf.P.copy(), kf.workspace.rejected_streak.copy()))
            done = run_filter(k0, k1, kf.x, kf.P, u, flags, dist, geo, kf.knee_limits_rad, kf.core, kf.dt,
                              kf.floor_z, kf.pelvis_z0, kf.workspace, kf.counters, states, pdiag, empty_x, empty_p,
                              empty_x, empty_p, 0)
            if done != k1:
                raise FloatingPointError(f"state became non-finite at sample {done}")
            bar.update(k1 - k0)
        kf.k += n
        smoothed = np.empty((n, N_STATE))
        st_back = smoother_settings(kf.core)
        ws, scratch, back_counters = new_workspace(), new_counters(), new_counters()
        x_prior = np.empty((window, N_STATE))
        P_prior = np.empty((window, N_STATE, N_STATE))
        x_post = np.empty((window, N_STATE))
        P_post = np.empty((window, N_STATE, N_STATE))
        x_prior_next, P_prior_next = np.zeros(N_STATE), np.eye(N_STATE)
        chol = np.zeros((N_STATE, N_STATE))
        for w in range(len(starts) - 1, -1, -1):
            k0 = starts[w]
            k1 = min(n, k0 + window)
            x, P, streak = (c.copy() for c in checkpoints[w])
            rws = new_workspace()
            rws.rejected_streak[:] = streak
            # the recomputation is bitwise the first pass, so it may write the same states again
            run_filter(k0, k1, x, P, u, flags, dist, geo, kf.knee_limits_rad, kf.core, kf.dt, kf.floor_z, kf.pelvis_z0,
                       rws, scratch, states, pdiag, x_prior, P_prior, x_post, P_post, 0)
            has_next = k1 < n
            rts_window(k0, k1, states, P_post, x_prior, P_prior, x_prior_next, P_prior_next,
                       smoothed[k1] if has_next else np.zeros(N_STATE), has_next, kf.dt, geo, kf.knee_limits_rad,
                       st_back, ws, back_counters, smoothed, chol)
            x_prior_next, P_prior_next = x_prior[0].copy(), P_prior[0].copy()
            bar.update(k1 - k0)
    finally:
        bar.close()
    return smoothed, states, pdiag, back_counters
