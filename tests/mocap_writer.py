"""Synthetic OptiTrack rigid-body CSVs with a known pumped-then-decaying swing (MoCap axes, Y-up).

`Flight` is an analytic flight: ground, climb, hover with pump-and-release cycles, descent,
ground. d_rel = payload - vehicle; in each decay d_rel,x = A0 exp(-(t - t_r) / tau)
cos(2 pi f (t - t_r)), d_rel,z a quarter period behind at `z_share` of it, and the vehicle moves
`ratio` of d_rel at `phase_deg` (x and z alike). The cable is taut: |payload - vehicle| = L.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HEADER = "timestamp,rigid_body_id,pos_x,pos_y,pos_z,quat_x,quat_y,quat_z,quat_w"
RATE_HZ = 50.0
GROUND_Y_M = 0.12       # the vehicle's marker centroid on the floor
PAYLOAD_FLOOR_Y_M = 0.05


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class Flight:
    length_m: float = 1.0
    freq_hz: float = 0.5
    tau_s: float = 3.0
    a0_m: float = 0.6
    ratio: float = 0.12
    phase_deg: float = -30.0
    z_share: float = 0.2
    releases_s: tuple = (20.0, 50.0)
    pump_s: float = 8.0            # each pump grows the swing linearly over this long
    pump_a_m: float = 0.05         # from this amplitude
    takeoff_s: float = 4.0
    landing_s: float = 74.0
    duration_s: float = 80.0
    hover_y_m: float = 1.3
    hanging: bool = True           # False: the payload lies on the floor (not hanging)

    def amplitude(self, t):
        """Swing envelope and the phase reference time of each sample."""
        a = np.zeros_like(t)
        ref = np.zeros_like(t)
        for j, tr in enumerate(self.releases_s):
            nxt = self.releases_s[j + 1] - self.pump_s if j + 1 < len(self.releases_s) else np.inf
            pump = (t >= tr - self.pump_s) & (t < tr)
            dec = (t >= tr) & (t < nxt)
            a = np.where(pump, self.pump_a_m + (self.a0_m - self.pump_a_m) * (t - tr + self.pump_s) / self.pump_s, a)
            a = np.where(dec, self.a0_m * np.exp(-(t - tr) / self.tau_s), a)
            ref = np.where(pump | dec, tr, ref)
        return a, ref

    def positions(self, t):
        """(vehicle, payload) (n, 3) at times t [s]."""
        t = np.asarray(t, float)
        up = (_smoothstep((t - self.takeoff_s) / 3.0)
              * (1.0 - _smoothstep((t - self.landing_s) / 3.0)))
        y = GROUND_Y_M + (self.hover_y_m - GROUND_Y_M) * up
        a, ref = self.amplitude(t)
        w = 2.0 * np.pi * self.freq_hz
        ph = w * (t - ref)
        dx = a * np.cos(ph)
        dz = self.z_share * a * np.sin(ph)
        phi = np.radians(self.phase_deg)
        vx = 0.3 + self.ratio * a * np.cos(ph + phi)
        vz = -0.1 + self.ratio * self.z_share * a * np.sin(ph + phi)
        veh = np.stack([vx, y, vz], axis=1)
        if self.hanging:
            dy = -np.sqrt(self.length_m ** 2 - dx ** 2 - dz ** 2)
            pay = veh + np.stack([dx, dy, dz], axis=1)
            pay[:, 1] = np.maximum(pay[:, 1], PAYLOAD_FLOOR_Y_M)
        else:
            pay = np.stack([vx - 0.6, np.full_like(t, PAYLOAD_FLOOR_Y_M), vz], axis=1)
        return veh, pay

    def derivatives(self, t, h=1e-3):
        """Exact-to-O(h^2) r' and the vehicle's acceleration at t (central differences of the
        analytic positions, h = 1 ms), the reference for the pivot energy."""
        vm, pm = self.positions(t - h)
        v0, p0 = self.positions(t)
        vp, pp = self.positions(t + h)
        r_dot = ((pp - vp) - (pm - vm)) / (2 * h)
        a_veh = (vp - 2 * v0 + vm) / h ** 2
        return r_dot, a_veh, p0 - v0


def sample(flight: Flight, rate_hz: float = RATE_HZ, noise_m: float = 0.0, seed: int = 0):
    """(t, vehicle, payload) sampled at rate_hz, with white marker noise."""
    t = np.arange(int(round(flight.duration_s * rate_hz))) / rate_hz
    veh, pay = flight.positions(t)
    rng = np.random.default_rng(seed)
    return t, veh + noise_m * rng.standard_normal(veh.shape), pay + noise_m * rng.standard_normal(pay.shape)


def rows(t, veh, pay, order=(1, 2), t0_ns: int = 1_780_000_000_000_000_000, jitter_ns: int = 0,
         second_delay_ns: int = 0, late_share: float = 0.3, seed: int = 1) -> list[list]:
    """One row per body and frame, in file order, with receive-time jitter; in `late_share` of
    the frames the second body's row is stamped up to `second_delay_ns` later (the published
    files: the same stamp in ~2/3 of the frames, up to 16 ms later in the rest)."""
    rng = np.random.default_rng(seed)
    out = []
    q_level = [0.0, 0.0, 0.0, 1.0]
    for k in range(t.size):
        stamp = t0_ns + int(round(t[k] * 1e9)) + (int(rng.integers(-jitter_ns, jitter_ns + 1)) if jitter_ns else 0)
        late = int(rng.integers(0, second_delay_ns + 1)) if second_delay_ns and rng.random() < late_share else 0
        for j, body in enumerate(order):
            p = veh[k] if body == 1 else pay[k]
            out.append([stamp + (late if j else 0), body, *map(float, p), *q_level])
    return out


def write(path, table: list[list], header: str = HEADER) -> None:
    lines = [header] + [",".join(str(x) for x in r) for r in table]
    path.write_text("\n".join(lines) + "\n")


# The two time bases of the damped records (../shared/flightdata/mocap_damped/README.md).

def rows_frame_index(veh, pay, markers_after=(), order=(1, 2)) -> list[list]:
    """2026-01-14 style: timestamp -1 on every row, and an all-zero rigid-body-0 row after
    each frame index in `markers_after` (the frames before it)."""
    out = []
    q_level = [0.0, 0.0, 0.0, 1.0]
    marks = set(markers_after)
    for k in range(veh.shape[0]):
        if k in marks:
            out.append([0, 0, 0, 0, 0, 0, 0, 0, 0])
        for body in order:
            p = veh[k] if body == 1 else pay[k]
            out.append([-1, body, *map(float, p), *q_level])
    if veh.shape[0] in marks:
        out.append([0, 0, 0, 0, 0, 0, 0, 0, 0])
    return out


def rows_intervals(t, veh, pay, jitter_s: float = 0.0, second_s: float = 0.0005, seed: int = 2) -> list[list]:
    """2026-01-13 style: the vehicle row's timestamp is the time since the previous frame (the
    first one's a nominal period), the payload row's the time since the vehicle row; with
    `jitter_s` the frames' receive times jitter (intervals change, the clock does not drift)."""
    rng = np.random.default_rng(seed)
    recv = t + (rng.uniform(-jitter_s, jitter_s, t.size) if jitter_s else 0.0)
    iv = np.diff(recv, prepend=recv[0] - (t[1] - t[0]))
    out = []
    q_level = [0.0, 0.0, 0.0, 1.0]
    for k in range(t.size):
        out.append([float(iv[k]), 1, *map(float, veh[k]), *q_level])
        out.append([second_s, 2, *map(float, pay[k]), *q_level])
    return out


def write_manifest(folder, entries: dict, header: str = "file,date,k_c,notes") -> None:
    """MANIFEST.csv beside records: {file name: (date, k_c text)}."""
    lines = [header] + [f"{name},{date},{kc},synthetic" for name, (date, kc) in entries.items()]
    (folder / "MANIFEST.csv").write_text("\n".join(lines) + "\n")
