"""The implementations a user would pick instead of iapf_jax, doing the same work.

All three run the algorithm of ``iapf_jax.planner`` (the reading of the paper
in docs/reading.md, the one that reproduces Table III) with the same stop
rules, in this order at each visited point: REACHED (|q - q_g| < tol),
COLLIDED (clearance <= 0), TRAPPED (every ``trap_window`` moves, net
displacement below ``trap_ratio * trap_window * c``), MAX_STEPS; otherwise one
move of length c along (F_x, F_y + v). The repulsive force is the closed-form
gradient of eqs 13-14 with r_i, eta_i of eqs 20-21 (what ``jax.grad`` computes
in iapf_jax), so results agree with iapf_jax up to rounding.

* ``numpy_loop``: a plain Python loop per run with NumPy (N, 2) arrays per step,
  like the paper's code.
* ``numpy_vectorized``: NumPy over the batch (and obstacles), a Python loop over
  steps; finished runs are masked, not removed.
* ``numba_parallel``: ``@njit(parallel=True)``, ``prange`` over runs, a scalar
  loop per run (compiled once per dtype; compile time reported apart).

Every function takes a :class:`Problem` of NumPy arrays and returns a dict of
NumPy arrays ``status``, ``steps``, ``final`` (B, 2).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

RUNNING, REACHED, TRAPPED, COLLIDED, MAX_STEPS = 0, 1, 2, 3, 4
_MIN_DIST = 1e-6


@dataclasses.dataclass(frozen=True)
class Problem:
    """A batch of I-APF runs as NumPy arrays of one float dtype.

    starts (B, 2); xi, eta, r, m, n_aux, n_adapt, c, tol (B,); goal (2,);
    obstacles (N, 2); obstacle_radius (N,); robot_radius, max_steps,
    trap_window, trap_ratio scalars.
    """

    starts: np.ndarray
    xi: np.ndarray
    eta: np.ndarray
    r: np.ndarray
    m: np.ndarray
    n_aux: np.ndarray
    n_adapt: np.ndarray
    c: np.ndarray
    tol: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray
    obstacle_radius: np.ndarray
    robot_radius: float
    max_steps: int
    trap_window: int = 100
    trap_ratio: float = 0.1

    @property
    def dtype(self):
        return self.starts.dtype


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def _adaptive(p: Problem, r, eta, n_adapt):
    """r_i, eta_i of eqs 20-21 for per-run scalars (or (B, 1) columns) r, eta, n_adapt."""
    s_og = np.sqrt(np.sum((p.obstacles - p.goal) ** 2, axis=-1)) - p.obstacle_radius
    r_i = r * _sigmoid(-n_adapt * (r - s_og))
    eta_i = np.where(r <= s_og, eta, eta * r_i / r)
    return r_i.astype(p.dtype), eta_i.astype(p.dtype)


def _repulsion_coef(nrm, radius, m, r_i, eta_i, f):
    """Surface distances s and the coefficient of d = q - o in the I-APF force, for any broadcast shape.

    F_rep = -sum_i coef_i d_i, coef = dU/dS / |d|, written out by hand (the peers do not use autodiff).
    """
    s = nrm - radius
    s_safe = np.maximum(s, f(_MIN_DIST))
    sig = _sigmoid(-m * (s_safe - r_i))
    du = 0.5 * eta_i * (-m * sig * (1 - sig) / s_safe - sig / (s_safe * s_safe))
    du = np.where(s > _MIN_DIST, du, f(0))
    return s, np.where(nrm > 0, du / np.where(nrm > 0, nrm, f(1)), f(0))


def numpy_loop(p: Problem) -> dict:
    """One run after the other, a Python loop over steps, NumPy per step."""
    b = p.starts.shape[0]
    status = np.zeros(b, np.int32)
    steps = np.zeros(b, np.int32)
    final = np.zeros((b, 2), p.dtype)
    f = p.dtype.type
    for k in range(b):
        xi, eta, r, m, n_aux, c, tol = (x[k] for x in (p.xi, p.eta, p.r, p.m, p.n_aux, p.c, p.tol))
        r_i, eta_i = _adaptive(p, r, eta, p.n_adapt[k])
        window = f(p.trap_ratio * p.trap_window) * c
        q = p.starts[k].copy()
        anchor = q.copy()
        n, st = 0, RUNNING
        while True:
            d = q - p.obstacles
            s, coef = _repulsion_coef(np.sqrt(np.sum(d * d, axis=1)), p.obstacle_radius, m, r_i, eta_i, f)
            f_rep = -np.sum(coef[:, None] * d, axis=0)
            fx, fy = -xi * (q - p.goal) + f_rep
            fynew = fy + f_rep[0] * _sigmoid(fy - n_aux * fx)
            clear = s.min() - p.robot_radius
            check = n > 0 and n % p.trap_window == 0
            if np.sqrt(np.sum((q - p.goal) ** 2)) < tol:
                st = REACHED
            elif clear <= 0:
                st = COLLIDED
            elif check and np.sqrt(np.sum((q - anchor) ** 2)) < window:
                st = TRAPPED
            elif n >= p.max_steps:
                st = MAX_STEPS
            if st != RUNNING:
                break
            if check:
                anchor = q.copy()
            norm = math.sqrt(fx * fx + fynew * fynew)
            h = np.array([fx / norm, fynew / norm], p.dtype) if norm > 0 else np.array([1, 0], p.dtype)
            q = q + c * h
            n += 1
        status[k], steps[k], final[k] = st, n, q
    return {"status": status, "steps": steps, "final": final}


def numpy_vectorized(p: Problem) -> dict:
    """All runs at once with NumPy; a Python loop over steps until every run has stopped."""
    f = p.dtype.type
    col = lambda x: x[:, None]  # noqa: E731
    r_i, eta_i = _adaptive(p, col(p.r), col(p.eta), col(p.n_adapt))  # (B, N)
    m, xi = col(p.m), col(p.xi)
    window = f(p.trap_ratio * p.trap_window) * p.c
    q = p.starts.copy()
    anchor = q.copy()
    b = q.shape[0]
    status = np.zeros(b, np.int32)
    steps = np.zeros(b, np.int32)
    n = 0
    while True:
        d = q[:, None, :] - p.obstacles  # (B, N, 2)
        s, coef = _repulsion_coef(np.sqrt(np.sum(d * d, axis=2)), p.obstacle_radius, m, r_i, eta_i, f)
        f_rep = -np.sum(coef[:, :, None] * d, axis=1)  # (B, 2)
        force = -xi * (q - p.goal) + f_rep
        fx, fy = force[:, 0], force[:, 1]
        fynew = fy + f_rep[:, 0] * _sigmoid(fy - p.n_aux * fx)
        clear = s.min(axis=1) - p.robot_radius
        check = n > 0 and n % p.trap_window == 0
        running = status == RUNNING
        dgoal = np.sqrt(np.sum((q - p.goal) ** 2, axis=1))
        trapped = check & (np.sqrt(np.sum((q - anchor) ** 2, axis=1)) < window)
        new = np.select(
            [dgoal < p.tol, clear <= 0, trapped, steps >= p.max_steps],
            [REACHED, COLLIDED, TRAPPED, MAX_STEPS],
            RUNNING,
        )
        status = np.where(running, new, status).astype(np.int32)
        move = status == RUNNING
        if not move.any():
            break
        if check:
            anchor = np.where(move[:, None], q, anchor)
        norm = np.sqrt(fx * fx + fynew * fynew)
        ok = norm > 0
        safe = np.where(ok, norm, f(1))
        h = np.stack([np.where(ok, fx / safe, f(1)), np.where(ok, fynew / safe, f(0))], axis=1)
        q = np.where(move[:, None], q + p.c[:, None] * h, q)
        steps = steps + move
        n += 1
    return {"status": status, "steps": steps.astype(np.int32), "final": q}


_NUMBA_KERNELS: dict = {}


def _numba_kernel(dtype):
    """The ``prange`` kernel for one float dtype (all constants cast to it)."""
    key = np.dtype(dtype).name
    if key in _NUMBA_KERNELS:
        return _NUMBA_KERNELS[key]
    import numba

    ft = np.float32 if key == "float32" else np.float64

    @numba.njit(parallel=True, cache=False)
    def kernel(
        starts,
        xi,
        eta,
        r,
        m,
        n_aux,
        n_adapt,
        c,
        tol,
        goal,
        obs,
        rad,
        robot_radius,
        max_steps,
        trap_window,
        trap_ratio,
        status,
        steps,
        final,
    ):
        b, n_obs = starts.shape[0], obs.shape[0]
        zero, one, half, min_dist = ft(0.0), ft(1.0), ft(0.5), ft(1e-6)
        for k in numba.prange(b):
            gx, gy = goal[0], goal[1]
            r_i = np.empty(n_obs, starts.dtype)
            eta_i = np.empty(n_obs, starts.dtype)
            for i in range(n_obs):
                s_og = math.sqrt((obs[i, 0] - gx) ** 2 + (obs[i, 1] - gy) ** 2) - rad[i]
                r_i[i] = r[k] * (one / (one + math.exp(n_adapt[k] * (r[k] - s_og))))
                eta_i[i] = eta[k] if r[k] <= s_og else eta[k] * r_i[i] / r[k]
            window = ft(trap_ratio * trap_window) * c[k]
            qx, qy = starts[k, 0], starts[k, 1]
            ax, ay = qx, qy
            n, st = 0, 0
            mk = m[k]
            while True:
                rx, ry, min_s = zero, zero, ft(np.inf)
                for i in range(n_obs):
                    dx, dy = qx - obs[i, 0], qy - obs[i, 1]
                    nrm = math.sqrt(dx * dx + dy * dy)
                    s = nrm - rad[i]
                    min_s = min(min_s, s)
                    if s > min_dist and nrm > zero:
                        sig = one / (one + math.exp(mk * (s - r_i[i])))
                        du = half * eta_i[i] * (-mk * sig * (one - sig) / s - sig / (s * s))
                        rx -= du * dx / nrm
                        ry -= du * dy / nrm
                fx = -xi[k] * (qx - gx) + rx
                fy = -xi[k] * (qy - gy) + ry
                fynew = fy + rx / (one + math.exp(-(fy - n_aux[k] * fx)))
                check = n > 0 and n % trap_window == 0
                if math.sqrt((qx - gx) ** 2 + (qy - gy) ** 2) < tol[k]:
                    st = 1
                elif min_s - robot_radius <= zero:
                    st = 3
                elif check and math.sqrt((qx - ax) ** 2 + (qy - ay) ** 2) < window:
                    st = 2
                elif n >= max_steps:
                    st = 4
                if st != 0:
                    break
                if check:
                    ax, ay = qx, qy
                norm = math.sqrt(fx * fx + fynew * fynew)
                if norm > zero:
                    qx += c[k] * (fx / norm)
                    qy += c[k] * (fynew / norm)
                else:
                    qx += c[k]
                n += 1
            status[k], steps[k] = st, n
            final[k, 0], final[k, 1] = qx, qy

    _NUMBA_KERNELS[key] = kernel
    return kernel


def numba_parallel(p: Problem) -> dict:
    """``prange`` over runs, a compiled scalar loop per run."""
    kernel = _numba_kernel(p.dtype)
    b = p.starts.shape[0]
    status = np.zeros(b, np.int32)
    steps = np.zeros(b, np.int32)
    final = np.zeros((b, 2), p.dtype)
    kernel(
        p.starts,
        p.xi,
        p.eta,
        p.r,
        p.m,
        p.n_aux,
        p.n_adapt,
        p.c,
        p.tol,
        p.goal,
        p.obstacles,
        p.obstacle_radius,
        p.dtype.type(p.robot_radius),
        p.max_steps,
        p.trap_window,
        p.trap_ratio,
        status,
        steps,
        final,
    )
    return {"status": status, "steps": steps, "final": final}


PEERS = {"numpy_loop": numpy_loop, "numpy_vectorized": numpy_vectorized, "numba_parallel": numba_parallel}
