"""Float64 reference of the periodic-disturbance EKF, written from the equations, not from
swingjax/observer.py: plain Python loops over axes, rows and columns, no JAX.

Equations (per axis, state x = [d, d_dot, c, omega], see the module docstring of
swingjax/observer.py for their sources):
  hold    = freq_online == 0  or  sqrt(d^2 + (d_dot/max(omega,1e-3))^2) < amp_freeze   (at x_{k-1})
  predict w = clamp(omega); d_dot' = d_dot - dt w^2 d; d' = d + dt d_dot'; c' = c; omega' = w
          F = exact Jacobian (column omega zeroed in frozen mode)
          P' = F P F^T + diag(q_d, q_dd, q_c, q_w (1 - hold))
  update  r = clip(z - (d' + c'), +-inn_max); S = P'00 + P'02 + P'20 + P'22 + R
          K_i = (P'i0 + P'i2) / S, K_omega = 0 if hold
          x = x' + K r; omega clamped
          P = (I - K H) P' (I - K H)^T + R K K^T, symmetrised
"""

import math

import numpy as np


class ReferenceObserver:
    def __init__(self, p):
        self.p = p
        w0 = min(max(float(p.w_init_rad_s), float(p.w_min_rad_s)), float(p.w_max_rad_s))
        self.x = [[0.0, 0.0, 0.0, w0] for _ in range(2)]
        self.P = [[[float(p.p0) if i == j else 0.0 for j in range(4)] for i in range(4)]
                  for _ in range(2)]
        self.hold = [0.0, 0.0]

    @staticmethod
    def _amp(x):
        w = max(x[3], 1e-3)
        return math.sqrt(x[0] ** 2 + (x[1] / w) ** 2)

    def step(self, z):
        p = self.p
        dt = float(p.dt_s)
        wmin, wmax = float(p.w_min_rad_s), float(p.w_max_rad_s)
        online = float(p.freq_online) >= 0.5
        for a in range(2):
            x, P = self.x[a], self.P[a]
            hold = (not online) or self._amp(x) < float(p.amp_freeze_n)
            self.hold[a] = 1.0 if hold else 0.0
            # predict
            d, dd, c = x[0], x[1], x[2]
            w = min(max(x[3], wmin), wmax)
            dd_new = dd - dt * w * w * d
            d_new = d + dt * dd_new
            xp = [d_new, dd_new, c, w]
            F = [[1.0 - dt * dt * w * w, dt, 0.0, -2.0 * dt * dt * w * d],
                 [-dt * w * w, 1.0, 0.0, -2.0 * dt * w * d],
                 [0.0, 0.0, 1.0, 0.0],
                 [0.0, 0.0, 0.0, 1.0]]
            if not online:
                F[0][3] = 0.0
                F[1][3] = 0.0
            FP = [[sum(F[i][k] * P[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
            Pp = [[sum(FP[i][k] * F[j][k] for k in range(4)) for j in range(4)] for i in range(4)]
            q = [float(p.q_d), float(p.q_dd), float(p.q_c), 0.0 if hold else float(p.q_w)]
            for i in range(4):
                Pp[i][i] += q[i]
            Pp = [[0.5 * (Pp[i][j] + Pp[j][i]) for j in range(4)] for i in range(4)]
            # update
            R = float(p.r_meas)
            r = z[a] - (xp[0] + xp[2])
            r = min(max(r, -float(p.inn_max_n)), float(p.inn_max_n))
            PHt = [Pp[i][0] + Pp[i][2] for i in range(4)]
            S = PHt[0] + PHt[2] + R
            K = [PHt[i] / S for i in range(4)]
            if hold:
                K[3] = 0.0
            xn = [xp[i] + K[i] * r for i in range(4)]
            xn[3] = min(max(xn[3], wmin), wmax)
            Hrow = [1.0, 0.0, 1.0, 0.0]
            A = [[(1.0 if i == j else 0.0) - K[i] * Hrow[j] for j in range(4)] for i in range(4)]
            AP = [[sum(A[i][k] * Pp[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
            Pn = [[sum(AP[i][k] * A[j][k] for k in range(4)) + R * K[i] * K[j] for j in range(4)]
                  for i in range(4)]
            self.x[a] = xn
            self.P[a] = [[0.5 * (Pn[i][j] + Pn[j][i]) for j in range(4)] for i in range(4)]

    def run(self, zs):
        """zs (T, 2) -> states (T, 2, 4) after each step."""
        out = np.empty((len(zs), 2, 4))
        for k, z in enumerate(np.asarray(zs, dtype=np.float64)):
            self.step(z)
            out[k] = self.x
        return out
