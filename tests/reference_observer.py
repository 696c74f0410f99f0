"""Float64 reference of the periodic-disturbance EKF and its robustness gates, written from the
equations, not from swingjax/sim/observer.py: plain Python loops over axes, rows and columns, no JAX.

Equations (per axis, state x = [d, d_dot, c, omega], see docs/models.md, "sim/observer.py"
for their sources):
  hold    = freq_online == 0  or  sqrt(d^2 + (d_dot/max(omega,1e-3))^2) < amp_freeze   (at x_{k-1})
  predict w = clamp(omega); d_dot' = d_dot - dt w^2 d; d' = d + dt d_dot'; c' = c; omega' = w
          F = exact Jacobian (column omega zeroed in frozen mode)
          P' = F P F^T + diag(q_d, q_dd, q_c, q_w (1 - hold))
  update  r = clip(z - (d' + c'), +-inn_max); S = P'00 + P'02 + P'20 + P'22 + R
          K_i = (P'i0 + P'i2) / S, K_omega = 0 if hold
          x = x' + K r; omega clamped
          P = (I - K H) P' (I - K H)^T + R K K^T, symmetrised
Gates (each only when its flag is >= 0.5), in this order per step:
  energy  LowPassFilter2p (ArduPilot DigitalBiquadFilter, direct form II; both delays set to
          z/(1 + a1 + a2) on the first sample) at en_fast_hz and en_slow_hz of the raw z;
          power = EMA of (fast - slow)^2 with alpha = 1 - exp(-dt/en_tau), = that square on the
          first sample; trusted: 0 -> 1 at power >= en_on^2, 1 -> 0 at power <= min(en_off, en_on)^2.
          Not trusted (gate_energy): hold and z := 0.
  amp     |z| <= f_hold: hold and z := 0; |z| >= max(f_rej, f_hold + 1e-3): x, P = prediction.
          A gate hold or reject also withholds Q_W in the prediction.
  nis     nis = r_raw^2 / S (unclipped r, nominal R); nis > nis_max: R := R clamp(nis/nis_max, 1, 50)
          in S, K and the Joseph term; nis > nis_max max(1, rb_nis): x, P = prediction.
  shared  |r_raw| > inn_max: K_omega = 0 for that axis; afterwards both omegas := the
          1/P_omega,omega-weighted mean of the axes that updated omega (unchanged if none).
  nan     x or P not finite after the update: d = d_dot = c = 0, omega = clamp(omega before
          the step), P = p0 I. A z (or a result) that is not finite leaves the energy state as it was.
"""

import math

import numpy as np


def _on(flag):
    return float(flag) >= 0.5


def _clamp(v, lo, hi):
    return min(max(v, lo), hi)


class _LowPass2p:
    """ArduPilot LowPassFilter2p: 2nd-order Butterworth by bilinear transform, direct form II."""

    def __init__(self, cutoff_hz, sample_hz):
        fr = sample_hz / cutoff_hz
        ohm = math.tan(math.pi / fr)
        c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
        self.b0 = ohm * ohm / c
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (ohm * ohm - 1.0) / c
        self.a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
        self.d1 = self.d2 = 0.0

    def reset(self, value):
        self.d1 = self.d2 = value / (1.0 + self.a1 + self.a2)

    def apply(self, x):
        d0 = x - self.d1 * self.a1 - self.d2 * self.a2
        y = d0 * self.b0 + self.d1 * self.b1 + self.d2 * self.b2
        self.d2, self.d1 = self.d1, d0
        return y


class ReferenceObserver:
    def __init__(self, p):
        self.p = p
        w0 = min(max(float(p.w_init_rad_s), float(p.w_min_rad_s)), float(p.w_max_rad_s))
        self.x = [[0.0, 0.0, 0.0, w0] for _ in range(2)]
        self.P = [self._p0() for _ in range(2)]
        self.hold = [0.0, 0.0]
        fs = 1.0 / float(p.dt_s)
        self.fast = [_LowPass2p(float(p.en_fast_hz), fs) for _ in range(2)]
        self.slow = [_LowPass2p(float(p.en_slow_hz), fs) for _ in range(2)]
        self.power = [0.0, 0.0]
        self.trusted = [0.0, 0.0]
        self.started = [False, False]

    def _p0(self):
        return [[float(self.p.p0) if i == j else 0.0 for j in range(4)] for i in range(4)]

    @staticmethod
    def _amp(x):
        w = max(x[3], 1e-3)
        return math.sqrt(x[0] ** 2 + (x[1] / w) ** 2)

    def _energy(self, a, z):
        p = self.p
        fast, slow = self.fast[a], self.slow[a]
        saved = (fast.d1, fast.d2, slow.d1, slow.d2, self.power[a], self.trusted[a])
        if not self.started[a]:
            fast.reset(z)
            slow.reset(z)
        proxy_sq = (fast.apply(z) - slow.apply(z)) ** 2
        if self.started[a] and math.isfinite(self.power[a]):
            alpha = 1.0 - math.exp(-float(p.dt_s) / float(p.en_tau_s))
            self.power[a] = alpha * proxy_sq + (1.0 - alpha) * self.power[a]
        else:
            self.power[a] = proxy_sq
        on = float(p.en_on_n)
        off = min(float(p.en_off_n), on)
        if self.trusted[a] == 0.0 and self.power[a] >= on * on:
            self.trusted[a] = 1.0
        elif self.trusted[a] == 1.0 and self.power[a] <= off * off:
            self.trusted[a] = 0.0
        new = (fast.d1, fast.d2, slow.d1, slow.d2, self.power[a], self.trusted[a])
        if _on(p.gate_nan) and not all(math.isfinite(v) for v in (z,) + new):
            fast.d1, fast.d2, slow.d1, slow.d2, self.power[a], self.trusted[a] = saved
            return
        self.started[a] = True

    def step(self, z):
        p = self.p
        dt = float(p.dt_s)
        wmin, wmax = float(p.w_min_rad_s), float(p.w_max_rad_s)
        online = float(p.freq_online) >= 0.5
        used = [False, False]
        for a in range(2):
            za = float(z[a])
            self._energy(a, za)
            energy_hold = _on(p.gate_energy) and self.trusted[a] == 0.0
            amp_hold = _on(p.gate_amp) and abs(za) <= float(p.f_hold_n)
            reject = _on(p.gate_amp) and abs(za) >= max(float(p.f_rej_n), float(p.f_hold_n) + 1e-3)
            zero = energy_hold or amp_hold
            x, P = self.x[a], self.P[a]
            omega_before = x[3]
            hold = (not online) or self._amp(x) < float(p.amp_freeze_n) or zero or reject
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
            xn, Pn, used[a] = self._update(xp, Pp, 0.0 if zero else za, hold, reject)
            if xn is None:
                xn, Pn = xp, Pp
            # NaN guard
            finite = all(math.isfinite(v) for v in xn) and all(math.isfinite(v) for row in Pn for v in row)
            if _on(p.gate_nan) and not finite:
                xn = [0.0, 0.0, 0.0, min(max(omega_before, wmin), wmax)]
                Pn = self._p0()
                used[a] = False
            self.x[a], self.P[a] = xn, Pn
        if _on(p.shared_w):
            weights = [1.0 / self.P[a][3][3] if used[a] else 0.0 for a in range(2)]
            total = sum(weights)
            if total > 0.0:
                fused = sum(weights[a] * self.x[a][3] for a in range(2) if used[a]) / total
                for a in range(2):
                    self.x[a][3] = fused

    def _update(self, xp, Pp, z, hold, reject):
        """(x, P, omega updated) after the measurement update; (None, None, False) if skipped."""
        p = self.p
        if reject:
            return None, None, False
        R = float(p.r_meas)
        inn_max = float(p.inn_max_n)
        r_raw = z - (xp[0] + xp[2])
        r = min(max(r_raw, -inn_max), inn_max)
        PHt = [Pp[i][0] + Pp[i][2] for i in range(4)]
        S = PHt[0] + PHt[2] + R
        nis = r_raw * r_raw / S
        if _on(p.gate_nis):
            nis_max = float(p.nis_max)
            if nis > nis_max:
                R = R * min(max(nis / nis_max, 1.0), 50.0)
                S = PHt[0] + PHt[2] + R
            if nis > nis_max * max(1.0, float(p.rb_nis)):
                return None, None, False
        if _on(p.shared_w) and abs(r_raw) > inn_max:
            hold = True
        K = [PHt[i] / S for i in range(4)]
        if hold:
            K[3] = 0.0
        xn = [xp[i] + K[i] * r for i in range(4)]
        xn[3] = min(max(xn[3], float(p.w_min_rad_s)), float(p.w_max_rad_s))
        Hrow = [1.0, 0.0, 1.0, 0.0]
        A = [[(1.0 if i == j else 0.0) - K[i] * Hrow[j] for j in range(4)] for i in range(4)]
        AP = [[sum(A[i][k] * Pp[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
        Pn = [[sum(AP[i][k] * A[j][k] for k in range(4)) + R * K[i] * K[j] for j in range(4)]
              for i in range(4)]
        Pn = [[0.5 * (Pn[i][j] + Pn[j][i]) for j in range(4)] for i in range(4)]
        return xn, Pn, not hold

    def run(self, zs):
        """zs (T, 2) -> states (T, 2, 4) after each step."""
        out = np.empty((len(zs), 2, 4))
        for k, z in enumerate(np.asarray(zs, dtype=np.float64)):
            self.step(z)
            out[k] = self.x
        return out
