"""Synthetic ship motion from a sea state: Pierson-Moskowitz spectrum, random phases, RAOs.

The wave elevation is a sum of harmonic components with random phases from a seed,
synthesized by an inverse FFT on a grid of frequencies k dw, dw = 2 pi / T_rec, so the
record (T_rec >= the run) is exactly reproducible and its variance is the discrete
spectral moment m0 ~ Hs^2 / 16. Each DOF is the wave filtered by a response amplitude
operator: either a second-order response (static gain, natural period, damping ratio,
phase) scaled by a heading factor, or a table (amplitude, phase vs omega) from CSV as a
seakeeping code writes it. All quantities at the simulated scale.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from solver.textfile import read_text

#: heading factors: how strongly each DOF responds at heading beta (90 deg = beam seas)
_HEADING = {
    "surge": lambda b: abs(math.cos(b)),
    "sway": lambda b: abs(math.sin(b)),
    "heave": lambda b: 1.0,
    "roll": lambda b: abs(math.sin(b)),
    "pitch": lambda b: abs(math.cos(b)),
    "yaw": lambda b: abs(math.sin(2 * b)),
}
DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
#: smallest heading factor, so that off-axis DOFs stay small but not exactly zero
HEADING_FLOOR = 0.05


def pm_spectrum(omega: np.ndarray, hs: float, tz: float) -> np.ndarray:
    """Two-parameter Pierson-Moskowitz (ITTC) spectrum S(omega) [m^2 s]; m0 = Hs^2/16."""
    w = np.where(omega > 0, omega, np.inf)
    a = 4.0 * math.pi**3 * hs**2 / tz**4
    b = 16.0 * math.pi**3 / tz**4
    return np.where(omega > 0, a / w**5 * np.exp(-b / w**4), 0.0)


def second_order_rao(omega: np.ndarray, gain: float, period: float, damping: float, phase_deg: float) -> np.ndarray:
    """Complex RAO G wn^2 / (wn^2 - w^2 + 2 i zeta wn w) e^{i phase}; period <= 0 gives G e^{i phase}."""
    if period <= 0:
        return np.full(omega.shape, gain * np.exp(1j * math.radians(phase_deg)), dtype=complex)
    wn = 2 * math.pi / period
    return gain * wn**2 / (wn**2 - omega**2 + 2j * damping * wn * omega) * np.exp(1j * math.radians(phase_deg))


def table_rao(path: Path, omega: np.ndarray) -> dict[str, np.ndarray]:
    """RAOs from a CSV ``omega,<dof>_amp,<dof>_phase,...`` [rad/s, m/m or deg/m, deg]."""
    lines = [ln for ln in read_text(path, "motion.rao_table").splitlines() if ln.strip() and not ln.startswith("#")]
    if len(lines) < 3:
        raise ValueError(f"motion.rao_table: {path.name} needs a header line and at least two rows")
    header = [h.strip() for h in lines[0].split(",")]
    rows = []
    for n, ln in enumerate(lines[1:], start=2):
        parts = ln.split(",")
        try:
            row = [float(x) for x in parts]
        except ValueError:
            raise ValueError(f"motion.rao_table: line {n} of {path.name} is not numeric") from None
        if len(row) != len(header) or not all(math.isfinite(x) for x in row):
            raise ValueError(f"motion.rao_table: line {n} of {path.name} has {len(row)} fields (the header "
                             f"{len(header)}) or a non-finite value")
        rows.append(row)
    data = np.array(rows)
    col = {h: data[:, k] for k, h in enumerate(header)}
    if "omega" not in col:
        raise ValueError(f"motion.rao_table: {path.name} needs an omega column")
    out = {}
    for dof in DOFS:
        amp = np.interp(omega, col["omega"], col.get(f"{dof}_amp", np.zeros(len(data))), left=0.0, right=0.0)
        ph = np.interp(omega, col["omega"], col.get(f"{dof}_phase", np.zeros(len(data))))
        out[dof] = amp * np.exp(1j * np.radians(ph))
    return out


def synthesize(hs: float, tz: float, heading_deg: float, seed: int, duration: float, dt: float,
               raos: dict, rao_table: Path | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time [s] (n,), wave elevation [m] (n,) and the 6 DOFs (n, 6) [m, m, m, deg, deg, deg].

    ``raos`` maps a DOF name to (gain, period, damping, phase_deg) of ``second_order_rao``.
    """
    n = 1 << int(math.ceil(math.log2(max(duration / dt, 16))))
    t_rec = n * dt
    dw = 2 * math.pi / t_rec
    omega = np.arange(n // 2 + 1) * dw
    amp = np.sqrt(2.0 * pm_spectrum(omega, hs, tz) * dw)
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0.0, 2 * math.pi, omega.shape)
    wave = amp * np.exp(1j * phase)  # complex amplitude of each component
    beta = math.radians(heading_deg)
    table = table_rao(rao_table, omega) if rao_table is not None else None
    t = np.arange(n) * dt
    zeta = _to_time(wave, n)
    dofs = np.zeros((n, 6))
    for k, dof in enumerate(DOFS):
        if table is not None:
            h = table[dof]
        else:
            gain, period, damping, ph = raos.get(dof, (0.0, 0.0, 0.0, 0.0))
            h = second_order_rao(omega, gain, period, damping, ph) * max(_HEADING[dof](beta), HEADING_FLOOR)
        dofs[:, k] = _to_time(wave * h, n)
    keep = t <= duration + 1e-9
    return t[keep], zeta[keep], dofs[keep]


def _to_time(spec: np.ndarray, n: int) -> np.ndarray:
    """sum_k Re(c_k e^{i w_k t}) on the FFT grid."""
    full = np.zeros(n // 2 + 1, dtype=complex)
    full[:] = spec
    full[0] = 0.0
    return np.fft.irfft(full, n) * n / 2.0


def statistics(t: np.ndarray, dofs: np.ndarray) -> dict:
    return {dof: {"min": float(dofs[:, k].min()), "max": float(dofs[:, k].max()), "std": float(dofs[:, k].std())}
            for k, dof in enumerate(DOFS)}


def violent_window(t: np.ndarray, dofs: np.ndarray, window: float) -> float:
    """Start time of the window with the largest mean-square sway + heave velocity."""
    dt = t[1] - t[0]
    v = np.gradient(dofs[:, 1], dt) ** 2 + np.gradient(dofs[:, 2], dt) ** 2
    w = max(int(window / dt), 1)
    c = np.convolve(v, np.ones(w) / w, mode="valid")
    return float(t[int(np.argmax(c))])
