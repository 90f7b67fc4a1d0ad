"""The quadrotor as the project wrote it by hand before models were definitions: numpy F,
hand-derived Jacobians and second derivatives, and a hand-written numba step. Kept only as
the baseline of the benchmark "a definition against hand-written code" (benchmarks/cases.py);
quadrotor/model.py is the model.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from core_ddp import Dynamics
from core_ddp.models import CompiledStep
from quadrotor.model import Params

S2 = math.sqrt(2.0) / 2.0
ROTATIONS = ("transposed", "printed")


def _mixing(p: Params) -> np.ndarray:
    return np.array([
        [S2 * p.l / p.Ixx * s for s in (1, -1, 1, -1)],
        [S2 * p.l / p.Iyy * s for s in (-1, -1, 1, 1)],
        [p.kt / p.Izz * s for s in (1, -1, -1, 1)],
    ])


def _axis(k, a):
    """Passive rotation about axis k (1, 2, 3) by angles a [B]: R, R', R'' each [B, 3, 3]."""
    c, s = np.cos(a), np.sin(a)
    B = a.shape[0]
    R, dR, ddR = (np.zeros((B, 3, 3)) for _ in range(3))
    i, j = [(1, 2), (2, 0), (0, 1)][k - 1]   # R1: rows y,z; R2: z,x; R3: x,y
    R[:, k - 1, k - 1] = 1.0
    R[:, i, i] = R[:, j, j] = c
    R[:, i, j], R[:, j, i] = s, -s
    dR[:, i, i] = dR[:, j, j] = -s
    dR[:, i, j], dR[:, j, i] = c, -c
    ddR[:, i, i] = ddR[:, j, j] = -c
    ddR[:, i, j], ddR[:, j, i] = -s, s
    return R, dR, ddR


def _factors(eta, rotation):
    """The three factors of b = P_a P_b P_c e3, each (angle index, R, R', R'')."""
    r = {k: _axis(k, eta[:, k - 1]) for k in (1, 2, 3)}
    if rotation == "transposed":     # b = C^T e3 = R3^T R2^T R1^T e3
        order = (3, 2, 1)
        tr = lambda M: np.swapaxes(M, 1, 2)  # noqa: E731
        return [(k - 1, *(tr(M) for M in r[k])) for k in order]
    return [(k - 1, *r[k]) for k in (1, 2, 3)]  # printed: b = C e3 = R1 R2 R3 e3


def _thrust_direction(eta, rotation, order=2):
    """b [B, 3], db [B, 3, 3] (d b_i / d eta_k) and d2b [B, 3, 3, 3] (d2 b_i / d eta_k d eta_l).

    b = P_a P_b P_c e3; a derivative replaces a factor by its own derivative,
    so every term is a product of factor derivatives of total order <= 2,
    evaluated right to left as mat-vecs.
    """
    (ka, *Pa), (kb, *Pb), (kc, *Pc) = _factors(eta, rotation)
    B = eta.shape[0]
    vc = [P[:, :, 2] for P in Pc]                      # P_c^(w) e3
    vb = {(i, j): np.einsum("bij,bj->bi", Pb[i], vc[j])
          for i in range(3) for j in range(3) if i + j <= order}
    prod = {(h, i, j): np.einsum("bij,bj->bi", Pa[h], v)
            for (i, j), v in vb.items() for h in range(3) if h + i + j <= order}
    b = prod[(0, 0, 0)]
    db = np.zeros((B, 3, 3))
    d2b = np.zeros((B, 3, 3, 3))
    ks = (ka, kb, kc)
    for w, v in prod.items():
        if sum(w) == 1:
            db[:, :, ks[w.index(1)]] = v
        elif sum(w) == 2:
            hit = [f for f in range(3) for _ in range(w[f])]   # factors differentiated
            d2b[:, :, ks[hit[0]], ks[hit[1]]] = v
            d2b[:, :, ks[hit[1]], ks[hit[0]]] = v
    return b, db, d2b


class HandQuadrotor:
    """xdot = F(x, u) of eqs. 6-10, optionally with a constant external force.

    params: `Params`; rotation: "transposed" (default) or "printed";
    force: [3] constant inertial force (N) added to eq. 6 (wind for a plant,
    an estimate of it for an offset-free controller); theta_max: the largest
    |theta| (rad) where the model is trusted.
    """

    n, m = 12, 4

    def __init__(self, params: Params = Params(), rotation: str = "transposed",
                 force=(0.0, 0.0, 0.0), theta_max: float = math.radians(85.0)):
        if rotation not in ROTATIONS:
            raise ValueError(f"rotation must be one of {ROTATIONS}, got {rotation!r}")
        force = np.asarray(force, dtype=float)
        if force.shape != (3,) or not np.all(np.isfinite(force)):
            raise ValueError(f"force must be 3 finite numbers, got {force!r}")
        if not 0 < theta_max < math.pi / 2:
            raise ValueError(f"theta_max must be in (0, pi/2), got {theta_max!r}")
        self.params, self.rotation, self.force = params, rotation, force
        self.theta_max = theta_max
        self._cos_min = math.cos(theta_max)
        self._M = _mixing(params)
        p = params
        self._c1 = (p.Izz - p.Iyy) / p.Ixx   # eq. 7 gyroscopic coefficient
        self._c2 = (p.Izz - p.Ixx) / p.Iyy   # eq. 8
        self._m_p, self._m_q, self._m_r = self._M[0, 0], self._M[1, 2], self._M[2, 0]
        self._force_m = (self.force / p.m).tolist()
        self._kernel_params = np.array([p.m, p.g, self._cos_min, rotation == "transposed",
                                        self._m_p, self._m_q, self._m_r, self._c1, self._c2,
                                        *self._force_m])

    def F(self, X, U):
        p = self.params
        phi, theta = X[:, 6], X[:, 7]
        P, Qr, Rr = X[:, 9], X[:, 10], X[:, 11]
        b = _thrust_direction(X[:, 6:9], self.rotation, order=0)[0]
        T = U.sum(axis=1)
        cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
        a = sf * Qr + cf * Rr
        out = np.empty_like(X)
        out[:, 0:3] = X[:, 3:6]
        out[:, 3:6] = (T / p.m)[:, None] * b + self.force / p.m
        out[:, 5] -= p.g
        out[:, 6] = P + st / ct * a                       # eq. 10
        out[:, 7] = cf * Qr - sf * Rr
        out[:, 8] = a / ct
        out[:, 9:12] = U @ self._M.T                      # eqs. 7-9
        out[:, 9] -= self._c1 * Qr * Rr
        out[:, 10] += self._c2 * P * Rr
        out[np.abs(ct) < self._cos_min] = np.nan
        return out

    def _F_floats(self, xs, us):
        p = self.params
        _, _, _, vx, vy, vz, phi, theta, psi, P, Qr, Rr = xs
        u1, u2, u3, u4 = us
        if not math.isfinite(sum(xs) + sum(us)):   # NaN or inf anywhere
            return [math.nan] * 12
        cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        if abs(ct) < self._cos_min:
            return [math.nan] * 12
        cp, sp = math.cos(psi), math.sin(psi)
        if self.rotation == "transposed":
            b0, b1, b2 = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
        else:
            b0, b1, b2 = -st, sf * ct, cf * ct
        Tm = (u1 + u2 + u3 + u4) / p.m
        fx, fy, fz = self._force_m
        a = sf * Qr + cf * Rr
        return [vx, vy, vz,
                Tm * b0 + fx, Tm * b1 + fy, Tm * b2 + fz - p.g,
                P + st / ct * a, cf * Qr - sf * Rr, a / ct,
                self._m_p * (u1 - u2 + u3 - u4) - self._c1 * Qr * Rr,
                self._m_q * (u3 + u4 - u1 - u2) + self._c2 * P * Rr,
                self._m_r * (u1 - u2 - u3 + u4)]

    # ---- derivatives --------------------------------------------------------------
    def jacobians(self, X, U):
        p = self.params
        B = X.shape[0]
        phi, theta = X[:, 6], X[:, 7]
        P, Qr, Rr = X[:, 9], X[:, 10], X[:, 11]
        b, db, _ = _thrust_direction(X[:, 6:9], self.rotation, order=1)
        T = U.sum(axis=1)
        cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
        a, a_phi = sf * Qr + cf * Rr, cf * Qr - sf * Rr
        F_x = np.zeros((B, 12, 12))
        F_x[:, 0, 3] = F_x[:, 1, 4] = F_x[:, 2, 5] = 1.0
        F_x[:, 3:6, 6:9] = (T / p.m)[:, None, None] * db
        # eq. 10: d(W w)/d(phi, theta) and W
        F_x[:, 6, 6], F_x[:, 6, 7] = st / ct * a_phi, a / ct**2
        F_x[:, 7, 6] = -a
        F_x[:, 8, 6], F_x[:, 8, 7] = a_phi / ct, a * st / ct**2
        F_x[:, 6, 9], F_x[:, 6, 10], F_x[:, 6, 11] = 1.0, st / ct * sf, st / ct * cf
        F_x[:, 7, 10], F_x[:, 7, 11] = cf, -sf
        F_x[:, 8, 10], F_x[:, 8, 11] = sf / ct, cf / ct
        # eqs. 7-8 gyroscopic terms
        F_x[:, 9, 10], F_x[:, 9, 11] = -self._c1 * Rr, -self._c1 * Qr
        F_x[:, 10, 9], F_x[:, 10, 11] = self._c2 * Rr, self._c2 * P
        F_u = np.zeros((B, 12, 4))
        F_u[:, 3:6, :] = (b / p.m)[:, :, None]
        F_u[:, 9:12, :] = self._M
        return F_x, F_u

    def hessian_entries(self, X, U):
        """The nonzero second derivatives of F (`core_ddp.models.SecondOrder`), z = (x, u):

        eq. 6: (sum u / m) d2 b / d eta2 and d b / d eta / m between each u_j
        and the angles; eq. 10 over (phi, theta) and the body rates q, r;
        eqs. 7-8: the gyroscopic products. index [73, 3], values [B, 73].
        """
        p = self.params
        phi, theta = X[:, 6], X[:, 7]
        Qr, Rr = X[:, 10], X[:, 11]
        _, db, d2b = _thrust_direction(X[:, 6:9], self.rotation, order=2)
        cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
        a, a_phi = sf * Qr + cf * Rr, cf * Qr - sf * Rr
        T_m = U.sum(axis=1) / p.m
        tt, c2_ = st / ct, ct**2
        entries = {}
        for i in range(3):                      # rows xd, yd, zd of eq. 6
            for k in range(3):
                for l in range(k, 3):
                    entries[(3 + i, 6 + k, 6 + l)] = T_m * d2b[:, i, k, l]
                for j in range(4):
                    entries[(3 + i, 6 + k, 12 + j)] = db[:, i, k] / p.m
        # eq. 10 (phi = 6, theta = 7, q = 10, r = 11)
        entries.update({
            (6, 6, 6): -tt * a, (6, 6, 7): a_phi / c2_, (6, 7, 7): 2 * a * st / ct**3,
            (6, 6, 10): tt * cf, (6, 6, 11): -tt * sf, (6, 7, 10): sf / c2_, (6, 7, 11): cf / c2_,
            (7, 6, 6): -a_phi, (7, 6, 10): -sf, (7, 6, 11): -cf,
            (8, 6, 6): -a / ct, (8, 6, 7): a_phi * st / c2_, (8, 7, 7): a * (1 + st**2) / ct**3,
            (8, 6, 10): cf / ct, (8, 6, 11): -sf / ct, (8, 7, 10): sf * st / c2_,
            (8, 7, 11): cf * st / c2_,
        })
        ones = np.ones(X.shape[0])
        entries[(9, 10, 11)] = -self._c1 * ones   # eq. 7: -(Izz - Iyy)/Ixx q r
        entries[(10, 9, 11)] = self._c2 * ones    # eq. 8: (Izz - Ixx)/Iyy p r
        return np.array(list(entries), dtype=np.int64), np.stack(list(entries.values()), axis=1)



class HandEuler(Dynamics):
    """x+ = x + dt F(x, u) of `HandQuadrotor`, its derivatives and a numba step."""

    n, m = 12, 4

    def __init__(self, model: HandQuadrotor, dt: float):
        self.model, self.dt = model, float(dt)

    def f(self, X, U):
        return X + self.dt * self.model.F(X, U)

    def step(self, x, u, t=0):
        xs = x.tolist()
        return np.array([a + self.dt * b for a, b in zip(xs, self.model._F_floats(xs, u.tolist()))])

    def compiled_step(self):
        return CompiledStep(_euler_cfunc, np.r_[self.model._kernel_params, self.dt])

    def jacobians(self, X, U):
        F_x, F_u = self.model.jacobians(X, U)
        return np.eye(12) + self.dt * F_x, self.dt * F_u

    def hessian_entries(self, X, U):
        index, values = self.model.hessian_entries(X, U)
        return index, self.dt * values


@numba.njit(cache=True)
def _F_kernel(x, u, p, out):
    """`Quadrotor._F_floats` compiled: out = F(x, u), p = `Quadrotor._kernel_params`."""
    mass, g, cos_min, transposed = p[0], p[1], p[2], p[3]
    phi, theta, psi, P, Qr, Rr = x[6], x[7], x[8], x[9], x[10], x[11]
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    if abs(ct) < cos_min:
        out[:] = math.nan
        return
    cp, sp = math.cos(psi), math.sin(psi)
    if transposed > 0.0:
        b0, b1, b2 = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
    else:
        b0, b1, b2 = -st, sf * ct, cf * ct
    u1, u2, u3, u4 = u[0], u[1], u[2], u[3]
    Tm = (u1 + u2 + u3 + u4) / mass
    a = sf * Qr + cf * Rr
    out[0], out[1], out[2] = x[3], x[4], x[5]
    out[3] = Tm * b0 + p[9]
    out[4] = Tm * b1 + p[10]
    out[5] = Tm * b2 + p[11] - g
    out[6] = P + st / ct * a                                  # eq. 10
    out[7] = cf * Qr - sf * Rr
    out[8] = a / ct
    out[9] = p[4] * (u1 - u2 + u3 - u4) - p[7] * Qr * Rr     # eqs. 7-9
    out[10] = p[5] * (u3 + u4 - u1 - u2) + p[8] * P * Rr
    out[11] = p[6] * (u1 - u2 - u3 + u4)


@numba.cfunc(numba.types.void(numba.float64[::1], numba.float64[::1], numba.float64[::1],
                              numba.float64, numba.float64[::1]), cache=True)
def _euler_cfunc(x, u, p, t, out):
    """x + dt F(x, u) with F from `_F_kernel`, p = (kernel parameters, dt)."""
    _F_kernel(x, u, p, out)
    dt = p[p.shape[0] - 1]
    for i in range(12):
        out[i] = x[i] + dt * out[i]

