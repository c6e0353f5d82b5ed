"""The NumPy comparison of DESIGN.md ("Figures the project must reach"), checked, then timed.

A faithful NumPy implementation of the two workloads the design contract compares with NumPy,
written the way a competent NumPy user would (vectorised over vehicles, grid nodes,
candidates and perturbed runs; no Python loop over grid nodes, vehicles or candidates; the
only Python loops are over time steps, which are sequential):

(a) **a 50 s decision segment** of the paper scenario (N = 5, dt = 0.1, RK4, 50³ grid,
    σ = 0.1): every dt, one RK4 step of the closed loop (1) with Theorem 2 control (33)
    turned into a turn rate by the derived eq. (16) on the *estimated* flow, re-evaluated at
    every RK4 stage, with env_core's clipping (|f̂| ≤ 0.95, |u| ≤ 5); the true flow at every
    vehicle plus noise; the filter update (25); the MAP fed back as the estimate. The filter
    is env_core's exact **two-accumulator** filter (A = Σ w h², B = Σ c h over the
    (r_max, μ) grid, C = Σ α̃ᵀΣ⁻¹α̃; the r_max^μ table precomputed), its MAP found by the
    same algorithm as env_core's (the log posterior is a concave quadratic in v_max: the
    five nodes around B/A per row, whole rows where rounding could matter). Also timed, for
    information: the same filter with the MAP by a full-grid argmax of the materialised
    50³ log posterior.
(b) the same segment with a **brute-force** filter: the flow model evaluated at all 125 000
    nodes for every vehicle and the full 3-D log posterior updated every dt.
(c) **one planner sweep** of Table 1: 41 candidates ρ = 0, 2, …, 80, R = 10, from the
    current states on the estimate Ω̂ = (30, 0.5, 0.8); per candidate the 6 perturbed runs of
    eq. (21) (Ω̂ ± ε_i e_i, ε = 0.2 |Ω̂|, central differences, controller on Ω̂), 500 RK4
    steps, trapezoid rule; all 41 × 6 × 5 vehicles stepped as one array; ξ = 1/σ_min.

Order of the run:
1. Rust, first half: ``cargo run --release -p env_core --example bench_segment`` runs the
   segment from the paper scenario reset with seed 0 (formation ρ = 30, R = 10), checks its
   loop is ``Env::step``'s, records the start, the noise it drew (ChaCha8), the trajectory,
   the MAP after every step and the final posterior, runs the planner sweep, and times
   both (see that file for exactly what is timed).
2. **Agreement checks, before any NumPy timing** (the script stops on a failure): every
   NumPy version is fed the same start and the same noise and must reproduce Rust's
   trajectory (to 1e-9), its MAP sequence (identical), its counters, its final normalised
   log posterior; the accumulator and brute-force posteriors must agree (1e-9 in normalised
   log space); the 41 ξ values must agree with Rust (1e-6 relative) and pick the same ρ*.
3. NumPy timings: (a) and its full-argmax variant over the whole segment; (b) over the whole
   segment too by default (``--brute-steps S`` times its first S steps and scales to 500 —
   not the default: its cost per step falls by ~15 % over the segment, so a short prefix
   overstates it); (c).
4. Rust, second half: the same Rust timings again, so that Rust brackets NumPy in time and a
   change of the machine's load shows. Rust figures are medians over both halves.
5. A markdown table with ratios and PASS/FAIL against the DESIGN targets, the machine load
   (CPU busy while the script slept, and the load average) and the commands.

Same work on both sides: the Rust segment timed against NumPy reads the same pre-drawn
noise from memory (the variant drawing it from ChaCha8 is shown too); neither side computes
the gramian about the truth or the posterior summary that ``Env::step`` adds per segment.

    make bench-numpy          # = .venv/bin/python benches/numpy_reference.py
    .venv/bin/python benches/numpy_reference.py [--rust-repeats K] [--repeats R]
        [--brute-steps S] [--json PATH]

Needs cargo and NumPy (``.venv``); about 30 s on 2 quiet cores (plus the first build).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchutil import cpu_busy, loadavg, median, time_ms  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OUT_DIR = ROOT / "target" / "bench_numpy"
CARGO = ["cargo", "run", "--release", "--locked", "-q", "-p", "env_core", "--example", "bench_segment", "--"]

LOG_FLOOR = -1e300
LOG_CEIL = 1e300
EPS = float(np.finfo(np.float64).eps)
FOLD_UPDATES = 32  # env_core's two-level sums: block folded into total every 32 updates
SINGULAR_RTOL = 1e-12
PI = math.pi
TAU = 2.0 * math.pi

# DESIGN.md targets: Rust at least this many times faster.
TARGET_SEGMENT_ACC = 50.0
TARGET_SEGMENT_BRUTE = 500.0
TARGET_PLANNER = 20.0


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------
# Model: the Rankine vortex (eqs. 7-8), vehicles (9-18), Theorem 2 (33), closed loop (1)
# ------------------------------------------------------------------------------------------


class Settings:
    """The closed loop's constants (from the Rust record: the paper scenario's)."""

    def __init__(self, doc: dict[str, Any]) -> None:
        self.dt = float(doc["dt"])
        self.u_max = float(doc["turn_rate_limit"])
        self.f_max = float(doc["max_estimated_flow"])
        self.gain = float(doc["gain"])
        self.sigma = (float(doc["sigma"][0]), float(doc["sigma"][1]))
        t = [float(v) for v in doc["truth"]]
        self.truth: tuple[float, float, float] = (t[0], t[1], t[2])
        self.grid = [(float(lo), float(hi), int(n)) for lo, hi, n in doc["grid"]]


def axis_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """env_core's GridAxis nodes: lo + i·step, the last exactly hi."""
    if n == 1:
        return np.array([0.5 * (lo + hi)])
    step = (hi - lo) / (n - 1)
    x = lo + step * np.arange(n, dtype=np.float64)
    x[-1] = hi
    return x


def velocity(omega: tuple[Any, Any, Any], x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (7)-(8): f = v_max h(ρ) t̂, vectorised (Ω entries scalars or broadcastable)."""
    rm, vm, mu = omega
    rad2 = x * x + y * y
    rad = np.sqrt(rad2)
    outer = vm * (rad / rm) ** (-mu) / rad
    scale = np.where(rad2 <= rm * rm, vm / rm, outer)
    return -scale * y, scale * x


def sample(omega: tuple[Any, Any, Any], x: np.ndarray, y: np.ndarray):
    """Velocity and Jacobian of eqs. (7)-(8), env_core's formulas term by term (only the
    branch needed when every point is inside, or every point outside, the core)."""
    rm, vm, mu = omega
    rad2 = x * x + y * y
    inside = rad2 <= rm * rm
    if inside.all():
        a = np.broadcast_to(vm / rm, x.shape)
        zero = np.zeros(x.shape)
        return -a * y, a * x, zero, -a, a, zero
    rad = np.sqrt(rad2)
    a = vm * (rad / rm) ** (-mu) / rad
    k = (mu + 1.0) / rad2
    if not inside.any():
        axy = a * k * x * y
        return -a * y, a * x, axy, a * (k * y * y - 1.0), a * (1.0 - k * x * x), -a * k * x * y
    a = np.where(inside, vm / rm, a)
    j00 = np.where(inside, 0.0, a * k * x * y)
    j01 = np.where(inside, -a, a * (k * y * y - 1.0))
    j10 = np.where(inside, a, a * (1.0 - k * x * x))
    j11 = np.where(inside, 0.0, -a * k * x * y)
    return -a * y, a * x, j00, j01, j10, j11


def field(x, y, th, est, truth, rho, omega0: float, st: Settings):
    """The closed-loop vector field of eq. (1) (env_core::closed_loop, steps 1-5), vehicles
    along the last axis: (ẋ, ẏ, θ̇), saturated and clipped flags."""
    fx, fy, j00, j01, j10, j11 = sample(est, x, y)
    # Clip the estimated flow at |f̂| ≤ f_max (and its Jacobian by the same factor).
    speed = np.sqrt(fx * fx + fy * fy)
    clipped = speed > st.f_max
    if clipped.any():
        kf = np.where(clipped, st.f_max / np.where(clipped, speed, 1.0), 1.0)
        fx, fy, j00, j01, j10, j11 = fx * kf, fy * kf, j00 * kf, j01 * kf, j10 * kf, j11 * kf
    c, s = np.cos(th), np.sin(th)
    # Estimated inertial velocity (12)-(13) and the course-rate coefficients of eq. (16).
    vx, vy = c + fx, s + fy
    sp = np.sqrt(vx * vx + vy * vy)
    cg, sg = vx / sp, vy / sp
    fdx = j00 * vx + j01 * vy
    fdy = j10 * vx + j11 * vy
    gain = 1.0 - (fx * cg + fy * sg) / sp
    drift = (fdy * cg - fdx * sg) / sp
    # Circle centres (26) and Theorem 2 (33), all vehicles informed.
    w0s = omega0 * sp
    cx = x + (-vy) / w0s
    cy = y + vx / w0s
    n = x.shape[-1]
    mx = cx.sum(axis=-1, keepdims=True) / n
    my = cy.sum(axis=-1, keepdims=True) / n
    cn = np.sqrt(cx * cx + cy * cy)
    along = vx * cx + vy * cy
    radial = np.where(cn > 0.0, along - rho * along / np.where(cn > 0.0, cn, 1.0), 0.0)
    xx = vx * (cx - mx) + vy * (cy - my) + 1.0 * radial
    v = omega0 * sp * (1.0 + st.gain * xx)
    # Inverse of eq. (16), saturated at the turn-rate limit.
    u = (v - drift) / gain
    saturated = np.abs(u) > st.u_max
    if saturated.any():
        u = np.where(saturated, np.copysign(st.u_max, u), u)
    tfx, tfy = velocity(truth, x, y)
    return c + tfx, s + tfy, u, saturated, clipped


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Into [−π, π), env_core's formula: (a + π).rem_euclid(2π) − π outside the range."""
    ok = (a >= -PI) & (a < PI)
    if ok.all():
        return a
    r = np.fmod(a + PI, TAU)
    r = np.where(r < 0.0, r + TAU, r)
    return np.where(ok, a, r - PI)


def rk4_step(x, y, th, est, truth, rho, omega0: float, st: Settings):
    """One classical RK4 step of the closed loop, the control re-evaluated at every stage."""
    h = st.dt
    k1x, k1y, k1t, s1, c1 = field(x, y, th, est, truth, rho, omega0, st)
    hh = 0.5 * h  # env_core: state + (frac · h) · k
    k2x, k2y, k2t, s2, c2 = field(x + hh * k1x, y + hh * k1y, th + hh * k1t, est, truth, rho, omega0, st)
    k3x, k3y, k3t, s3, c3 = field(x + hh * k2x, y + hh * k2y, th + hh * k2t, est, truth, rho, omega0, st)
    h1 = 1.0 * h
    k4x, k4y, k4t, s4, c4 = field(x + h1 * k3x, y + h1 * k3y, th + h1 * k3t, est, truth, rho, omega0, st)
    x = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    y = y + h / 6.0 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
    th = wrap_angle(th + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t))
    return x, y, th, s1 | s2 | s3 | s4, c1 | c2 | c3 | c4


# ------------------------------------------------------------------------------------------
# Filters (eqs. 23-25)
# ------------------------------------------------------------------------------------------


def clamp_log(x: Any) -> Any:
    """env_core's clamp to [LOG_FLOOR, LOG_CEIL], NaN to the floor (fmax/fmin skip NaN)."""
    return np.fmin(np.fmax(x, LOG_FLOOR), LOG_CEIL)


def normalise_log(raw: np.ndarray) -> np.ndarray:
    """L − max − ln Σ exp(L − max): the normalised log posterior."""
    m = max(float(raw.max()), LOG_FLOOR)
    d = raw - m
    return d - math.log(float(np.exp(d).sum()))


class Grid:
    def __init__(self, st: Settings) -> None:
        (r0, r1, nr), (v0, v1, nv), (m0, m1, nm) = st.grid
        self.r, self.v, self.mu = axis_nodes(r0, r1, nr), axis_nodes(v0, v1, nv), axis_nodes(m0, m1, nm)
        self.shape = (nr, nv, nm)
        self.dv = (v1 - v0) / (nv - 1)
        self.ivx, self.ivy = 1.0 / (st.sigma[0] * st.sigma[0]), 1.0 / (st.sigma[1] * st.sigma[1])

    def node(self, flat: int) -> tuple[float, float, float]:
        ir, iv, im = np.unravel_index(flat, self.shape)
        return float(self.r[ir]), float(self.v[iv]), float(self.mu[im])


class AccumulatorFilter:
    """env_core's exact two-accumulator filter for the Rankine vortex: the log posterior is
    −½ v² A(r, μ) + v B(r, μ) − ½ C with A = Σ w h², B = Σ c h, C = Σ α̃ᵀΣ⁻¹α̃, kept over the
    50 × 50 (r_max, μ) grid in two-level sums. h = ρ/r inside the core, (ρ/r)^(−μ) =
    ρ^(−μ) · r^μ outside (the r^μ table is computed once)."""

    def __init__(self, grid: Grid, full_argmax: bool = False) -> None:
        self.g = grid
        nr, _, nm = grid.shape
        self.q = grid.r[:, None] ** grid.mu[None, :]
        self.a = [np.zeros((nr, nm)), np.zeros((nr, nm))]  # [total, block]
        self.b = [np.zeros((nr, nm)), np.zeros((nr, nm))]
        self.c = [0.0, 0.0]
        self.updates = 0
        self.full_argmax = full_argmax
        v = grid.v
        self.v_abs_max = max(abs(v[0]), abs(v[-1]))
        self.window_ok = len(v) > 5 and grid.dv > 0.0 and 400.0 * EPS * self.v_abs_max < grid.dv
        self.inv_dv = 1.0 / grid.dv
        if self.window_ok:
            self.windows = np.ascontiguousarray(np.lib.stride_tricks.sliding_window_view(v, 5).T)
        nr_, nv_, nm_ = grid.shape
        self.row_base = np.arange(nr_)[:, None] * nv_
        self.col = np.arange(nm_)[None, :]

    def update(self, px: np.ndarray, py: np.ndarray, mx: np.ndarray, my: np.ndarray) -> None:
        g = self.g
        rad = np.sqrt(px * px + py * py)
        safe = np.where(rad > 0.0, rad, 1.0)
        tx, ty = -py / safe, px / safe
        w = np.where(rad > 0.0, tx * tx * g.ivx + ty * ty * g.ivy, 0.0)
        c = np.where(rad > 0.0, tx * mx * g.ivx + ty * my * g.ivy, 0.0)
        p = safe[:, None] ** (-g.mu)[None, :]  # (N, n_mu): ρ_k^(−μ_l)
        inside = rad[:, None] <= g.r[None, :]  # (N, n_r)
        h = np.where(inside[:, :, None], (rad[:, None] / g.r[None, :])[:, :, None], p[:, None, :] * self.q[None, :, :])
        self.a[1] += np.tensordot(w, h * h, axes=1)
        self.b[1] += np.tensordot(c, h, axes=1)
        self.c[1] += float((mx * mx * g.ivx + my * my * g.ivy).sum())
        self.updates += 1
        if self.updates % FOLD_UPDATES == 0:
            for acc in (self.a, self.b):
                acc[0] += acc[1]
                acc[1][:] = 0.0
            self.c = [self.c[0] + self.c[1], 0.0]

    def _sums(self):
        return self.a[0] + self.a[1], self.b[0] + self.b[1], 0.5 * (self.c[0] + self.c[1])

    @staticmethod
    def amp_log(v, a, b, half_c):
        return clamp_log(v * b - 0.5 * (v * v) * a - half_c)

    def raw_log_posterior(self) -> np.ndarray:
        a, b, half_c = self._sums()
        return self.amp_log(self.g.v[None, :, None], a[:, None, :], b[:, None, :], half_c)

    def log_posterior(self) -> np.ndarray:
        return normalise_log(self.raw_log_posterior())

    def raw_at(self, flat: int) -> float:
        """The unnormalised log posterior of one node."""
        ir, iv, im = np.unravel_index(flat, self.g.shape)
        a, b, half_c = self._sums()
        return float(self.amp_log(self.g.v[iv], a[ir, im], b[ir, im], half_c))

    def map_index(self) -> int:
        if self.full_argmax:
            # The clamp is monotone: the argmax of the clamped grid is that of the raw one
            # unless the maximum itself is below the floor (then every node ties: node 0).
            a, b, half_c = self._sums()
            v = self.g.v[None, :, None]
            raw = v * b[:, None, :] - 0.5 * (v * v) * a[:, None, :] - half_c
            i = int(np.argmax(raw))
            return i if raw.flat[i] > LOG_FLOOR else int(np.argmax(clamp_log(raw)))
        return self._map_window()

    def _map_window(self) -> int:
        """env_core's O(grid²) MAP: per (r, μ) row the five v nodes around v* = B/A (whole
        rows where rounding could matter), then the best row, lowest flat index on ties.
        Rows are clamped after their maximum (the clamp is monotone: same result)."""
        g = self.g
        v, nv = g.v, len(g.v)
        a, b, half_c = self._sums()
        vm = self.v_abs_max
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            finite = (a > 0.0) & np.isfinite(a) & np.isfinite(b) & math.isfinite(half_c)
            scale = vm * np.abs(b) + 0.5 * vm * vm * a + abs(half_c)
            safe = finite & (scale < 1e299) & (16.0 * EPS * scale < a * g.dv * g.dv) & self.window_ok
            pos = np.clip((np.where(safe, b / np.where(safe, a, 1.0), v[0]) - v[0]) * self.inv_dv, 0.0, nv - 1)
        lo = np.minimum(np.maximum((pos + 0.5).astype(np.intp) - 2, 0), nv - 5)
        w = np.take(self.windows, lo, axis=1)  # (5, n_r, n_mu): the nodes v[lo], …, v[lo + 4]
        vals = w * b - 0.5 * (w * w) * a - half_c
        k = vals.argmax(axis=0)
        row_l = clamp_log(vals.max(axis=0))
        row_iv = lo + k
        redo = ~safe | (row_l <= LOG_FLOOR)
        if redo.any():
            ir, im = np.nonzero(redo)
            full = self.amp_log(v[None, :], a[ir, im][:, None], b[ir, im][:, None], half_c)
            kk = full.argmax(axis=-1)
            row_l[ir, im] = full[np.arange(len(kk)), kk]
            row_iv[ir, im] = kk
        best = row_l.max()
        flat = (self.row_base + row_iv) * g.shape[2] + self.col
        return int(flat[row_l == best].min())


class BruteForceFilter:
    """The brute-force path: the flow model at every node of the 50³ grid for every vehicle,
    the full 3-D log posterior updated (env_core's generic path, two-level sums)."""

    def __init__(self, grid: Grid) -> None:
        self.g = grid
        self.R = grid.r[:, None, None]
        self.R2 = self.R * self.R
        self.V = grid.v[None, :, None]
        self.MU = grid.mu[None, None, :]
        self.VR = self.V / self.R
        self.log = [np.zeros(grid.shape), np.zeros(grid.shape)]  # [total, block]
        self.updates = 0

    def update(self, px: np.ndarray, py: np.ndarray, mx: np.ndarray, my: np.ndarray) -> None:
        # One vehicle at a time over the whole grid: its temporaries (1 MB) stay in cache,
        # 2.5× faster than one (N, 50, 50, 50) broadcast (5 MB temporaries) on this machine.
        g = self.g
        chi2 = np.zeros(g.shape)
        for k in range(len(px)):
            rad2 = px[k] * px[k] + py[k] * py[k]
            rad = math.sqrt(rad2)
            pw = (rad / self.R) ** (-self.MU)  # (n_r, 1, n_mu)
            scale = np.where(rad2 <= self.R2, self.VR, self.V * pw / rad)  # (n_r, n_v, n_mu)
            dx = -scale * py[k] - mx[k]
            dy = scale * px[k] - my[k]
            chi2 += dx * dx * g.ivx + dy * dy * g.ivy
        blk = self.log[1]
        blk[:] = clamp_log(blk - 0.5 * chi2)
        self.updates += 1
        if self.updates % FOLD_UPDATES == 0:
            self.log[0] = clamp_log(self.log[0] + blk)
            blk[:] = 0.0

    def raw_log_posterior(self) -> np.ndarray:
        return clamp_log(self.log[0] + self.log[1])

    def log_posterior(self) -> np.ndarray:
        return normalise_log(self.raw_log_posterior())

    def raw_at(self, flat: int) -> float:
        return float(clamp_log(self.log[0].flat[flat] + self.log[1].flat[flat]))

    def map_index(self) -> int:
        return int(np.argmax(self.raw_log_posterior()))


# ------------------------------------------------------------------------------------------
# The segment and the planner sweep
# ------------------------------------------------------------------------------------------


def run_segment(doc: dict[str, Any], st: Settings, filt, noise: np.ndarray, steps: int, record: bool = False,
                reference: list[int] | None = None):  # fmt: skip
    """`steps` dt steps of the decision segment from the recorded start: RK4 step, true flow
    plus σ·η (η given), filter update, MAP as the new estimate. With `reference` (another
    implementation's MAP sequence), every step where the MAP differs records the log
    posterior of both nodes in this filter (`"differs"`)."""
    s0 = np.asarray(doc["start_states"], dtype=np.float64)
    x, y, th = s0[:, 0].copy(), s0[:, 1].copy(), s0[:, 2].copy()
    est = tuple(float(e) for e in doc["initial_estimate"])
    rho, omega0 = float(doc["rho"]), 1.0 / float(doc["radius"])
    truth, (sx, sy), g = st.truth, st.sigma, filt.g
    sat = clipped = 0
    traj, maps, differs = [np.stack([x, y, th], axis=-1)] if record else [], [], []
    for t in range(steps):
        x, y, th, s, c = rk4_step(x, y, th, est, truth, rho, omega0, st)
        sat += int(s.sum())
        clipped += int(c.sum())
        fx, fy = velocity(truth, x, y)
        filt.update(x, y, fx + sx * noise[t, :, 0], fy + sy * noise[t, :, 1])
        idx = filt.map_index()
        est = g.node(idx)
        if record:
            maps.append(idx)
            traj.append(np.stack([x, y, th], axis=-1))
        if reference is not None and reference[t] != idx:
            differs.append((t, idx, reference[t], filt.raw_at(idx), filt.raw_at(reference[t])))
    return {"trajectory": np.array(traj), "map_index": maps, "saturated": sat, "clipped": clipped,
            "differs": differs}  # fmt: skip


def planner_sweep(p: dict[str, Any], st: Settings, eps_fraction: float = 0.2, eps_floor: float = 1e-3):
    """ξ of every candidate (eq. 21 about the estimate, central differences), all candidates ×
    perturbed runs × vehicles as one (C, 6, N) array."""
    states = np.asarray(p["states"], dtype=np.float64)
    est = tuple(float(e) for e in p["estimate"])
    rho = np.asarray(p["rho"], dtype=np.float64)[:, None, None]
    omega0 = 1.0 / float(p["radius"])
    steps = int(p["horizon_steps"])
    m = len(est)
    eps = np.array([max(eps_fraction * abs(e), eps_floor) for e in est])
    perturbed = []
    for i in range(m):
        for sign in (1.0, -1.0):
            q = list(est)
            q[i] = est[i] + sign * eps[i]
            perturbed.append(q)
    runs = np.array(perturbed)  # (6, 3): +ε₀, −ε₀, +ε₁, …
    if not (np.all(runs[:, 0] > 0) and np.all(runs[:, 1] >= 0) and np.all(runs[:, 2] >= 0)):
        raise SystemExit("numpy_reference: a perturbation leaves the domain (one-sided differences not implemented)")
    truth = (runs[:, 0][None, :, None], runs[:, 1][None, :, None], runs[:, 2][None, :, None])
    shape = (rho.shape[0], runs.shape[0], states.shape[0])
    x = np.broadcast_to(states[:, 0], shape).copy()
    y = np.broadcast_to(states[:, 1], shape).copy()
    th = np.broadcast_to(states[:, 2], shape).copy()
    scale = (0.5 / eps)[None, :, None]
    acc = np.zeros((shape[0], m, m))
    out = np.empty(shape[:2] + (2 * shape[2],))
    for t in range(steps + 1):
        if t > 0:
            x, y, th, _, _ = rk4_step(x, y, th, est, truth, rho, omega0, st)
        fx, fy = velocity(truth, x, y)
        out[..., 0::2], out[..., 1::2] = fx, fy  # α = (f_x1, f_y1, f_x2, …), eq. (22)
        d = scale * (out[:, 0::2] - out[:, 1::2])  # (C, M, 2N): (α⁺ⁱ − α⁻ⁱ) / 2εᵢ
        w = 0.5 * st.dt if t == 0 or t == steps else st.dt
        acc += w * np.einsum("cik,cjk->cij", d, d)
    iu = np.triu_indices(m)
    wmat = np.zeros_like(acc)
    wmat[:, iu[0], iu[1]] = acc[:, iu[0], iu[1]]
    wmat[:, iu[1], iu[0]] = acc[:, iu[0], iu[1]]
    sv = np.maximum(np.linalg.eigvalsh(wmat), 0.0)
    lo, hi = sv.min(axis=1), sv.max(axis=1)
    singular = lo <= SINGULAR_RTOL * hi
    with np.errstate(divide="ignore"):
        xi = np.where(singular, np.inf, 1.0 / lo)
    return {"xi": xi, "sigma_min": lo, "sigma_max": hi, "singular": singular, "w": wmat}


# ------------------------------------------------------------------------------------------
# Rust side, load, timing helpers
# ------------------------------------------------------------------------------------------

COMMANDS: list[str] = []


def rust_run(args: argparse.Namespace, out: Path, record: bool) -> dict[str, Any]:
    cmd = CARGO + ["--repeats", str(args.rust_repeats), "--planner-repeats", str(args.planner_repeats)]
    cmd += ["--out", str(out)]
    if not record:
        cmd.append("--no-record")
    line = shlex.join(cmd)
    if line not in COMMANDS:
        COMMANDS.append(line)
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"numpy_reference: `{line}` failed ({res.returncode}):\n{res.stderr}")
    log("  " + res.stderr.strip().splitlines()[-1])
    return json.loads(out.read_text())


# ------------------------------------------------------------------------------------------
# Agreement checks
# ------------------------------------------------------------------------------------------


class Checks:
    def __init__(self) -> None:
        self.rows: list[tuple[str, str, bool]] = []

    def add(self, what: str, value: str, ok: bool) -> None:
        self.rows.append((what, value, ok))
        log(f"  [{'ok' if ok else 'FAIL'}] {what}: {value}")

    @property
    def ok(self) -> bool:
        return all(r[2] for r in self.rows)


def traj_diff(a: np.ndarray, b: np.ndarray) -> float:
    pos = np.abs(a[..., :2] - b[..., :2]).max()
    ang = np.abs(np.angle(np.exp(1j * (a[..., 2] - b[..., 2])))).max()
    return float(max(pos, ang))


def first_diff(a: list[int], b: list[int]) -> str:
    for t, (p, q) in enumerate(zip(a, b)):
        if p != q:
            return f"first difference after step {t + 1}: {p} vs {q}"
    return "identical" if len(a) == len(b) else "lengths differ"


def compare_maps(run: dict[str, Any], grid: Grid, tol_tie: float) -> tuple[bool, str, list[dict[str, Any]]]:
    """MAP sequence of `run` against the reference it was run with. Identical, or every
    difference an exact tie: the reference's node is also a maximiser of this filter's log
    posterior (to `tol_tie`), and the two nodes tie in exact arithmetic because every
    measurement so far was taken outside both cores and they share μ and v·r^μ (outside the
    core f = v r^μ ρ^(−μ) t̂, eqs. 7-8: PAPER_NOTES.md, "exact ties are common")."""
    if not run["differs"]:
        return True, "identical", []
    radii = np.hypot(run["trajectory"][1:, :, 0], run["trajectory"][1:, :, 1]).min(axis=1)  # per step
    ties, ok = [], True
    for t, own, ref, l_own, l_ref in run["differs"]:
        (r1, v1, m1), (r2, v2, m2) = grid.node(own), grid.node(ref)
        outside = float(radii[: t + 1].min())
        amp1, amp2 = v1 * r1**m1, v2 * r2**m2
        exact = m1 == m2 and abs(amp1 - amp2) <= 1e-12 * abs(amp1) and outside > max(r1, r2)
        close = 0.0 <= l_own - l_ref <= tol_tie
        ok &= exact and close
        ties.append({"step": t + 1, "numpy": [own, [r1, v1, m1]], "rust": [ref, [r2, v2, m2]],
                     "dL": l_own - l_ref, "v_r_mu": [amp1, amp2], "closest_vehicle_so_far": outside,
                     "explained": exact and close})  # fmt: skip
    steps = ", ".join(str(x["step"]) for x in ties)
    worst = max(x["dL"] for x in ties)
    text = (f"identical except {len(ties)} steps ({steps}): exact ties"
            f"{'' if ok else ' NOT all explained'} (same μ and v·r^μ, all data outside both cores; "
            f"L(NumPy MAP) − L(Rust MAP) ≤ {worst:.1e} in NumPy's posterior)")
    return ok, text, ties


def agreement(doc: dict[str, Any], st: Settings, grid: Grid, noise: np.ndarray, tol: argparse.Namespace
              ) -> tuple[Checks, dict[str, Any]]:  # fmt: skip
    chk = Checks()
    steps = int(doc["steps"])
    rust_traj = np.asarray(doc["trajectory"]).reshape(steps + 1, -1, 3)
    rust_maps = [int(i) for i in doc["map_index"]]
    rust_post = np.asarray(doc["final_log_posterior"]).reshape(grid.shape)
    rc = doc["counters"]
    info: dict[str, Any] = {}

    def segment_checks(tag: str, run: dict[str, Any], post: np.ndarray | None) -> None:
        d = traj_diff(run["trajectory"], rust_traj)
        chk.add(f"{tag} trajectory vs Rust, max |Δx|, |Δy|, |Δθ| over 501 states × 5 vehicles",
                f"{d:.1e} (tol {tol.tol_traj:g})", d <= tol.tol_traj)  # fmt: skip
        ok, text, ties = compare_maps(run, grid, tol.tol_tie)
        chk.add(f"{tag} MAP after each of the 500 steps vs Rust", text, ok)
        info[f"{tag} ties"] = ties
        counters = (run["saturated"], run["clipped"]), (rc["saturated"], rc["clipped"])
        chk.add(f"{tag} saturated / clipped (vehicle, step) counts vs Rust",
                f"{counters[0][0]} / {counters[0][1]} vs {counters[1][0]} / {counters[1][1]}",
                counters[0] == counters[1])  # fmt: skip
        if post is not None:
            d = float(np.abs(post - rust_post).max())
            chk.add(f"{tag} final normalised log posterior vs Rust, max |Δ| over 50³",
                    f"{d:.1e} (tol {tol.tol_log:g})", d <= tol.tol_log)  # fmt: skip

    log("check (a): two-accumulator filter, windowed MAP (the timed NumPy segment)")
    acc = AccumulatorFilter(grid)
    ra = run_segment(doc, st, acc, noise, steps, record=True, reference=rust_maps)
    la = acc.log_posterior()
    segment_checks("(a)", ra, la)

    log("check (a'): two-accumulator filter, full-grid argmax MAP")
    rf = run_segment(doc, st, AccumulatorFilter(grid, full_argmax=True), noise, steps, record=True,
                     reference=ra["map_index"])  # fmt: skip
    chk.add("(a') MAP sequence vs (a) (same sums: must be identical)",
            first_diff(rf["map_index"], ra["map_index"]), rf["map_index"] == ra["map_index"])  # fmt: skip

    log("check (b): brute-force 3-D filter (500 steps, a few seconds)")
    bf = BruteForceFilter(grid)
    t0 = time.perf_counter()
    rb = run_segment(doc, st, bf, noise, steps, record=True, reference=rust_maps)
    info["brute_check_s"] = time.perf_counter() - t0
    lb = bf.log_posterior()
    segment_checks("(b)", rb, lb)
    d = float(np.abs(lb - la).max())
    chk.add("(b) vs (a): final normalised log posterior, max |Δ| over 50³", f"{d:.1e} (tol {tol.tol_log:g})",
            d <= tol.tol_log)  # fmt: skip
    # For scale: where the posterior has its mass (within 50 nats of the MAP).
    near = la > -50.0
    info["near_nodes"] = int(near.sum())
    info["acc_vs_rust_log_near"] = float(np.abs(la - rust_post)[near].max())
    info["brute_vs_acc_log_near"] = float(np.abs(lb - la)[near].max())
    info["final_map"] = {"numpy_acc": grid.node(ra["map_index"][-1]), "numpy_brute": grid.node(rb["map_index"][-1]),
                         "rust": doc["final_map"]}  # fmt: skip

    log("check (c): planner sweep")
    p = doc["planner"]
    res = planner_sweep(p, st)
    rust_xi = np.array([np.inf if v is None else v for v in p["xi"]])
    rust_smin, rust_smax = np.asarray(p["sigma_min"]), np.asarray(p["sigma_max"])
    rust_sing = np.array(p["singular"])
    rust_w = np.asarray(p["w"]).reshape(-1, 3, 3)
    wrel = float((np.abs(res["w"] - rust_w).max(axis=(1, 2)) / np.abs(rust_w).max(axis=(1, 2))).max())
    chk.add("(c) 41 gramians W vs Rust, max over candidates of max |ΔW| / max |W|", f"{wrel:.1e} (tol 1e-12)",
            wrel <= 1e-12)  # fmt: skip
    chk.add("(c) singular flags vs Rust", f"{int((res['singular'] == rust_sing).sum())}/41 equal",
            bool(np.all(res["singular"] == rust_sing)))  # fmt: skip
    both = np.isfinite(rust_xi) & np.isfinite(res["xi"])
    rel = np.where(both, np.abs(res["xi"] - rust_xi) / np.where(both, rust_xi, 1.0), 0.0)
    # ξ = 1/σ_min of a gramian with σ_min/σ_max down to 1e-10 is only determined to a few ulps
    # of σ_max by any backward-stable symmetric eigen-solver (nalgebra's or LAPACK's).
    dsmin = np.abs(res["sigma_min"] - rust_smin)
    solver = dsmin <= tol.eig_ulps * EPS * rust_smax
    ok = (rel <= tol.tol_xi) | solver
    n_rel = int((rel <= tol.tol_xi).sum())
    well = rust_smin > 1e-6 * rust_smax
    chk.add("(c) 41 ξ values vs Rust",
            f"{n_rel}/41 within {tol.tol_xi:g} relative (max {rel.max():.1e}; well-conditioned σ_min/σ_max > 1e-6: "
            f"max {rel[well].max() if well.any() else 0.0:.1e}); "
            f"the other {41 - n_rel} within {tol.eig_ulps:g} ulps of "
            f"σ_max (max {float((dsmin / (EPS * rust_smax)).max()):.1f} ulps)", bool(ok.all()))  # fmt: skip
    # The solver alone: LAPACK on Rust's own gramians against nalgebra's ξ.
    lapack = np.maximum(np.linalg.eigvalsh(rust_w), 0.0).min(axis=1)
    info["xi_rel_lapack_on_rust_w"] = float((np.abs(1.0 / lapack - rust_xi) / rust_xi).max())
    chosen = int(np.argmin(np.where(np.isfinite(res["xi"]), res["xi"], np.inf)))
    chk.add("(c) chosen ρ* vs Rust", f"{p['rho'][chosen]:g} vs {p['rho'][p['chosen']]:g}", chosen == p["chosen"])
    info["xi_rel"] = rel.tolist()
    info["numpy_xi"] = [float(v) for v in res["xi"]]
    return chk, info


# ------------------------------------------------------------------------------------------
# Main
# ------------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rust-repeats", type=int, default=20, help="Rust segment repeats per half (default 20)")
    ap.add_argument("--planner-repeats", type=int, default=5,
                    help="Rust planner repeats per half and thread count (default 5)")  # fmt: skip
    ap.add_argument("--repeats", type=int, default=3, help="NumPy repeats of each timing (default 3)")
    ap.add_argument("--brute-steps", type=int, default=500,
                    help="steps of the timed brute-force segment, scaled to 500 if fewer (default: all)")  # fmt: skip
    ap.add_argument("--tol-traj", type=float, default=1e-9)
    ap.add_argument("--tol-log", type=float, default=1e-9)
    ap.add_argument("--tol-xi", type=float, default=1e-6)
    ap.add_argument("--tol-tie", type=float, default=1e-9, help="log-posterior gap accepted as an exact tie")
    ap.add_argument("--eig-ulps", type=float, default=16.0,
                    help="σ_min agreement, in ulps of σ_max, for ill-conditioned W")  # fmt: skip
    ap.add_argument("--json", type=Path, default=OUT_DIR / "numpy_reference.json", help="where to write all figures")
    args = ap.parse_args()
    t_start = time.perf_counter()
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    busy = {"start": cpu_busy()}
    load = {"start": loadavg()}

    log("Rust, first half (records the segment, times segment and planner):")
    doc = rust_run(args, OUT_DIR / "rust_1.json", record=True)
    st = Settings(doc)
    grid = Grid(st)
    steps = int(doc["steps"])
    n = int(doc["n_vehicles"])
    noise = np.asarray(doc["noise"], dtype=np.float64).reshape(steps, n, 2)
    if not doc["same_as_env_step"]:
        raise SystemExit("numpy_reference: the Rust segment is not Env::step's")

    log("agreement checks (before any NumPy timing):")
    chk, info = agreement(doc, st, grid, noise, args)
    if not chk.ok:
        log("numpy_reference: agreement checks FAILED; nothing timed")
        print("| check | value | |\n|---|---|---|")
        for what, value, ok in chk.rows:
            print(f"| {what} | {value} | {'ok' if ok else '**FAIL**'} |")
        return 1
    busy["after checks"] = cpu_busy()
    load["after checks"] = loadavg()

    log("NumPy timings:")
    reps = max(1, args.repeats)
    t_acc = time_ms(lambda: run_segment(doc, st, AccumulatorFilter(grid), noise, steps), reps)
    log(f"  (a) accumulator, windowed MAP: {median(t_acc):.1f} ms")
    t_accf = time_ms(lambda: run_segment(doc, st, AccumulatorFilter(grid, full_argmax=True), noise, steps), reps)
    log(f"  (a') accumulator, full-grid argmax MAP: {median(t_accf):.1f} ms")
    k = max(1, min(args.brute_steps, steps))
    t_brute_k = time_ms(lambda: run_segment(doc, st, BruteForceFilter(grid), noise, k), max(1, min(reps, 2)))
    t_brute = [t * steps / k for t in t_brute_k]
    log(f"  (b) brute force, {k} steps: {median(t_brute_k):.1f} ms"
        f" -> {median(t_brute):.0f} ms for {steps}")  # fmt: skip
    t_plan = time_ms(lambda: planner_sweep(doc["planner"], st), reps)
    log(f"  (c) planner sweep: {median(t_plan):.1f} ms")
    busy["after numpy"] = cpu_busy()
    load["after numpy"] = loadavg()

    log("Rust, second half:")
    doc2 = rust_run(args, OUT_DIR / "rust_2.json", record=False)
    busy["end"] = cpu_busy()
    load["end"] = loadavg()

    def pooled(path: Callable[[dict[str, Any]], list[float]]) -> list[float]:
        return path(doc) + path(doc2)

    r_seg = pooled(lambda d: d["timing"]["segment_predrawn"]["repeats_ms"])
    r_seg_drawn = pooled(lambda d: d["timing"]["segment_drawn"]["repeats_ms"])
    r_gen = pooled(lambda d: d["timing"]["segment_generic"]["stats"]["repeats_ms"])
    gen_steps = int(doc["timing"]["segment_generic"]["steps"])
    r_p1 = pooled(lambda d: d["planner"]["timing"]["threads_1"]["repeats_ms"])
    r_p2 = pooled(lambda d: d["planner"]["timing"]["threads_2"]["repeats_ms"])
    med = median
    halves = lambda key: " / ".join(f"{d['timing'][key]['median_ms']:.2f}" for d in (doc, doc2))  # noqa: E731
    phalves = lambda key: " / ".join(f"{d['planner']['timing'][key]['median_ms']:.0f}" for d in (doc, doc2))  # noqa: E731

    seg, plan1, plan2 = med(r_seg), med(r_p1), med(r_p2)
    rows = [
        ("(a) segment, two-accumulator filter (same MAP algorithm)", f"{seg:.2f} ms", f"{med(t_acc):.0f} ms",
         med(t_acc) / seg, TARGET_SEGMENT_ACC),
        ("(a') segment, two-accumulator filter, NumPy MAP by full-grid argmax (info)", f"{seg:.2f} ms",
         f"{med(t_accf):.0f} ms", med(t_accf) / seg, None),
        (f"(b) segment, NumPy brute-force 3-D update{'' if k == steps else f' (first {k} steps × {steps / k:g})'}",
         f"{seg:.2f} ms",
         f"{med(t_brute):.0f} ms", med(t_brute) / seg, TARGET_SEGMENT_BRUTE),
        (f"(b') Rust brute-force (generic path) vs NumPy brute force, per step (info; Rust {gen_steps} steps)",
         f"{med(r_gen) / gen_steps:.2f} ms/step", f"{med(t_brute) / steps:.2f} ms/step",
         (med(t_brute) / steps) / (med(r_gen) / gen_steps), None),
        ("(c) planner sweep, 41 ρ, Rust 2 threads", f"{plan2:.0f} ms", f"{med(t_plan):.0f} ms", med(t_plan) / plan2,
         TARGET_PLANNER),
        ("(c) planner sweep, 41 ρ, Rust 1 thread", f"{plan1:.0f} ms", f"{med(t_plan):.0f} ms", med(t_plan) / plan1,
         TARGET_PLANNER),
    ]  # fmt: skip
    busy_txt = ", ".join(f"{k}: {100 * v:.0f} %" for k, v in busy.items())
    load_txt = ", ".join(f"{k}: {v}" for k, v in load.items())
    cores = os.cpu_count()
    print("## NumPy comparison (DESIGN.md figures), one run\n")
    if max(busy.values()) > 0.25:
        print(f"**Warning: the machine was busy ({busy_txt}): other work competed with both sides.**\n")
    print("Agreement, checked before timing:\n")
    print("| check | value | |\n|---|---|---|")
    for what, value, ok in chk.rows:
        print(f"| {what} | {value} | {'ok' if ok else '**FAIL**'} |")
    print(f"\n(within 50 nats of the MAP: accumulator vs Rust {info['acc_vs_rust_log_near']:.1e}, "
          f"brute force vs accumulator {info['brute_vs_acc_log_near']:.1e})\n")  # fmt: skip
    print("| comparison | Rust | NumPy | NumPy / Rust | target | |")
    print("|---|---|---|---|---|---|")
    for what, rust, npy, ratio, target in rows:
        verdict = "" if target is None else ("PASS" if ratio >= target else "**FAIL**")
        tgt = "" if target is None else f"≥ {target:g}×"
        print(f"| {what} | {rust} | {npy} | {ratio:.1f}× | {tgt} | {verdict} |")
    print()
    print(f"- Rust segment: median of {len(r_seg)} runs over both halves (halves {halves('segment_predrawn')} ms); "
          f"drawing the noise from ChaCha8 as `Env::step` does: {med(r_seg_drawn):.2f} ms "
          f"(halves {halves('segment_drawn')} ms). Timed: 500 × (RK4 step, true flow + σ·η, filter update, "
          "MAP, estimate); no gramian about the truth, no posterior summary (on both sides).")  # fmt: skip
    print(f"- Rust planner: median of {len(r_p1)} sweeps per thread count over both halves "
          f"(halves 1 thread {phalves('threads_1')} ms, 2 threads {phalves('threads_2')} ms); "
          "`nominal_system` + `sweep_formations` + argmin ξ, as `ObservabilityPlanner::plan`.")  # fmt: skip
    runs_txt = "; ".join(f"{a}: " + ", ".join(f"{t:.0f}" for t in ts) + " ms"
                         for a, ts in (("(a)", t_acc), ("(a′)", t_accf), ("(c)", t_plan)))  # fmt: skip
    brute_txt = "the whole segment" if k == steps else f"its first {k} steps, × {steps}/{k}"
    print(f"- NumPy: median of {reps} runs ({runs_txt}); brute force {len(t_brute_k)} runs of {brute_txt} "
          f"({', '.join(f'{t:.0f}' for t in t_brute_k)} ms); its untimed 500-step check run took "
          f"{info['brute_check_s']:.1f} s. "
          "NumPy ufuncs single-threaded; AVX-512 kernels (SVML) dispatched at run time.")  # fmt: skip
    print(f"- Machine: {cores} CPUs ({platform.processor() or platform.machine()}), "
          f"Python {platform.python_version()}, NumPy {np.__version__}; CPU busy while this script slept: "
          f"{busy_txt}; load average: {load_txt}.")  # fmt: skip
    print(f"- Run: `make bench-numpy` (= `.venv/bin/python benches/numpy_reference.py`), "
          f"{time.perf_counter() - t_start:.0f} s. Rust side:")  # fmt: skip
    for c in COMMANDS:
        print(f"      {c}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        figures = {
            "checks": [{"what": w, "value": v, "ok": o} for w, v, o in chk.rows],
            "info": info,
            "numpy_ms": {"segment_acc": t_acc, "segment_acc_full_argmax": t_accf, "segment_brute_scaled": t_brute,
                         "segment_brute_steps": k, "planner": t_plan},
            "rust_ms": {"segment_predrawn": r_seg, "segment_drawn": r_seg_drawn, "segment_generic": r_gen,
                        "segment_generic_steps": gen_steps, "planner_1": r_p1, "planner_2": r_p2},
            "ratios": {w: r for w, _, _, r, _ in rows},
            "busy": busy, "load": load, "commands": COMMANDS,
        }  # fmt: skip
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
