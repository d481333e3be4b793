"""Ultrasonic frame renderer: scatterers -> complex polar image -> display chain -> 8-bit frame.

The complex image lives on the imager's polar grid (range x azimuth; range sampled
``range_oversample`` times finer than the 0.1 m bins). Every scatterer contributes a separable
term range_psf(r - r_k) * azimuth_psf(theta - theta_k) * a_k exp(i phi_k); the sum over
scatterers is a matrix product. The display chain is the sensor's: power, cell-averaging CFAR
along range (ratio from `SensorConfig`), norm2max, log conversion with the dB range of the
config, scan conversion to the Cartesian frame (cv2.remap, maps precomputed once), 8 bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.geometry import range_azimuth_grid
from pipeline.sim.physics import PhysicsParams, array_factor, azimuth_psf, range_psf

LABEL_BACKGROUND = 0
LABEL_NOISE = 1
LABEL_STATIC = 2
LABEL_GHOST = 3
LABEL_SPLASH = 4
LABEL_PEDESTRIAN_OFFSET = 10  # pedestrian id k has label 10 + k (ids up to 245)


@dataclass(frozen=True)
class PolarGrid:
    """The internal polar grid: ranges (Nr,) in metres and azimuths (Na,) in radians."""

    r: NDArray[np.float64]
    theta: NDArray[np.float64]

    @property
    def dr(self) -> float:
        return float(self.r[1] - self.r[0])

    @property
    def dtheta(self) -> float:
        return float(self.theta[1] - self.theta[0])


def make_grid(sensor: SensorConfig, prm: PhysicsParams) -> PolarGrid:
    """Polar grid from the sensor config: azimuth steps as configured, range finer by oversample."""
    dr = sensor.range_step / prm.range_oversample
    r_hi = min(sensor.range_max, prm.range_limit_m)
    n = int(math.floor((r_hi - sensor.range_min) / dr + 1e-9)) + 1
    r = np.asarray(sensor.range_min + dr * np.arange(n), dtype=np.float64)
    theta = np.linspace(sensor.azimuth_min, sensor.azimuth_max, sensor.azimuth_steps)
    return PolarGrid(r=r, theta=theta)


@dataclass(frozen=True)
class ScanMaps:
    """cv2.remap maps (fixed point) from the Cartesian frame into the polar grid and the pixel carrier phase 2kr in 1/256 turns (all (H, W))."""

    map1: NDArray[np.int16]
    map2: NDArray[np.uint16]
    q2kr: NDArray[np.uint8]


def make_scan_maps(sensor: SensorConfig, grid: PolarGrid, prm: PhysicsParams) -> ScanMaps:
    """Precompute the scan-conversion maps (pixels with r < range_min or outside the azimuth span map outside)."""
    rr, th = range_azimuth_grid(sensor)
    mr = (rr - grid.r[0]) / grid.dr
    mt = (th - grid.theta[0]) / grid.dtheta
    outside = (rr < sensor.range_min) | (th < sensor.azimuth_min) | (th > sensor.azimuth_max)
    mr = np.where(outside, -10.0, mr)
    mt = np.where(outside, -10.0, mt)
    k2 = 4.0 * math.pi / prm.wavelength
    m1, m2 = cv2.convertMaps(mt.astype(np.float32), mr.astype(np.float32), cv2.CV_16SC2)
    return ScanMaps(
        map1=np.asarray(m1),
        map2=np.asarray(m2),
        q2kr=(np.floor(np.mod(k2 * rr, 2 * math.pi) * (256.0 / (2 * math.pi))).astype(np.int64) % 256).astype(np.uint8),
    )


@dataclass(frozen=True)
class Echoes:
    """A set of point echoes (K of them) for one frame.

    Attributes:
        r: echo range (m, slant), (K,).
        theta: azimuth (rad), (K,).
        amp: complex amplitude (incl. spreading, absorption, shadowing, phase), (K,).
        label: label code per echo, (K,) int.
    """

    r: NDArray[np.float64]
    theta: NDArray[np.float64]
    amp: NDArray[np.complex128]
    label: NDArray[np.int64]

    @staticmethod
    def concat(parts: list[Echoes]) -> Echoes:
        if not parts:
            return Echoes(np.zeros(0), np.zeros(0), np.zeros(0, np.complex128), np.zeros(0, np.int64))
        return Echoes(
            np.concatenate([p.r for p in parts]),
            np.concatenate([p.theta for p in parts]),
            np.concatenate([p.amp for p in parts]),
            np.concatenate([p.label for p in parts]),
        )


@dataclass(frozen=True)
class FixedEchoes:
    """Echoes whose geometry is fixed for a session (static scene): PSFs precomputed.

    rpsf: (Nr, K) float32; apsf: (K, Na) float32; amp: (K,) real base amplitude; phase: (K,) rad;
    az: (K,) azimuth (rad).
    """

    rpsf: NDArray[np.float32]
    apsf: NDArray[np.float32]
    amp: NDArray[np.float64]
    phase: NDArray[np.float64]
    az: NDArray[np.float64]


def fix_echoes(r: NDArray[np.float64], theta: NDArray[np.float64], amp: NDArray[np.float64], phase: NDArray[np.float64], grid: PolarGrid, prm: PhysicsParams) -> FixedEchoes:
    """Precompute the PSFs of static echoes."""
    return FixedEchoes(
        rpsf=range_psf(grid.r, r, prm).astype(np.float32),
        apsf=azimuth_psf(grid.theta, theta, prm).astype(np.float32),
        amp=amp,
        phase=phase,
        az=theta,
    )


def field_from(rpsf: NDArray[np.float32], apsf: NDArray[np.float32], amp: NDArray[np.complex128]) -> NDArray[np.complex64]:
    """sum_k rpsf[:, k] apsf[k, :] amp[k] as one real matrix product: (Nr, Na) complex64."""
    na = apsf.shape[1]
    if rpsf.shape[1] == 0:
        return np.zeros((rpsf.shape[0], na), np.complex64)
    b = np.empty((apsf.shape[0], 2 * na), np.float32)
    b[:, :na] = apsf * amp.real.astype(np.float32)[:, None]
    b[:, na:] = apsf * amp.imag.astype(np.float32)[:, None]
    m = rpsf @ b
    out = np.empty((rpsf.shape[0], na), np.complex64)
    out.real = m[:, :na]
    out.imag = m[:, na:]
    return out


def cfar_mask(power: NDArray[np.float32], guard: int, train: int, ratio: float) -> NDArray[np.bool_]:
    """Cell-averaging CFAR along range (axis 0): keep cells above ratio x mean of the training cells.

    Training cells are ``train`` cells on each side beyond ``guard`` guard cells (edges reflected).
    """
    pad = guard + train
    p = np.pad(power.astype(np.float64), ((pad + 1, pad), (0, 0)), mode="reflect")
    c = np.cumsum(p, axis=0)
    n = power.shape[0]
    i = np.arange(n) + pad + 1

    def wsum(h: int) -> NDArray[np.float64]:
        return np.asarray(c[i + h] - c[i - h - 1])

    big = wsum(pad)
    small = wsum(guard)
    mean = (big - small) / (2.0 * train)
    return np.asarray(power > ratio * mean)


class Renderer:
    """Display chain and scan conversion for one sensor config (maps computed once)."""

    def __init__(self, sensor: SensorConfig, prm: PhysicsParams):
        self.sensor = sensor
        self.prm = prm
        self.grid = make_grid(sensor, prm)
        self.maps = make_scan_maps(sensor, self.grid, prm)
        self.guard = int(round(prm.cfar_guard_m / self.grid.dr))
        self.train = max(1, int(round(prm.cfar_train_m / self.grid.dr)))
        # lookup tables of the PSFs (exact functions in pipeline.sim.physics), sampled finely
        self._r_lo, self._r_step = -0.4, 0.0005
        d = np.asarray(self._r_lo + self._r_step * np.arange(int(1.6 / self._r_step) + 1), dtype=np.float64)
        self._rlut = range_psf(d, np.zeros(1), prm)[:, 0].astype(np.float32)
        self._rlut[-1] = 0.0
        self._u_step = 0.0005
        du = np.asarray(-2.5 + self._u_step * np.arange(int(5.0 / self._u_step) + 1), dtype=np.float64)
        self._alut = array_factor(du, prm.array_elements, prm.array_pitch_wavelengths)
        if prm.psf_power != 1.0:
            self._alut = np.sign(self._alut) * np.abs(self._alut) ** prm.psf_power
        self._alut = self._alut.astype(np.float32)
        self._sin_grid = np.sin(self.grid.theta)
        turns = np.arange(256) * (2 * math.pi / 256.0)
        fr = (1.0 - prm.fringe_depth) + prm.fringe_depth * np.abs(np.cos(turns))
        self.fringe_lut8 = np.clip(np.rint(fr * 255.0), 0, 255).astype(np.uint8)

    def dynamic_field(self, echoes: Echoes) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Range and azimuth PSFs of per-frame echoes: (Nr, K), (K, Na) float32 (table look-ups)."""
        return self.psfs(echoes.r, echoes.theta)

    def psfs(self, r: NDArray[np.float64], theta: NDArray[np.float64]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Range PSF (Nr, K) and azimuth PSF incl. element factor (K, Na) of echoes at (r, theta)."""
        n_r = self._rlut.size
        ir = np.rint((self.grid.r[:, None] - r[None, :] - self._r_lo) / self._r_step).astype(np.int64)
        np.clip(ir, 0, n_r - 1, out=ir)
        rp = self._rlut[ir]
        n_u = self._alut.size
        iu = np.rint((self._sin_grid[None, :] - np.sin(theta)[:, None] + 2.5) / self._u_step).astype(np.int64)
        np.clip(iu, 0, n_u - 1, out=iu)
        elem = (np.cos(np.clip(theta, -1.5707, 1.5707)) ** self.prm.element_exponent).astype(np.float32)
        ap = self._alut[iu] * elem[:, None]
        return np.asarray(rp, np.float32), np.asarray(ap, np.float32)

    def display(
        self,
        field: NDArray[np.complex64],
        dominant: NDArray[np.uint8],
    ) -> tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.float32]]:
        """Display chain of a complex polar field (Nr, Na).

        ``dominant`` (Nr, Na) is the label code of the echo group with the most power in each
        cell. Returns the 8-bit frame (H, W), the label frame (H, W) and the polar
        display values (Nr, Na) in 0..1.
        """
        s = self.sensor
        power = (field.real * field.real + field.imag * field.imag).astype(np.float32)
        pmax = float(power.max())
        if pmax <= 0:
            z = np.zeros((s.height, s.width), np.uint8)
            return z, z.copy(), np.zeros_like(power)
        keep = cfar_mask(power, self.guard, self.train, s.cfar_ratio) if s.cfar_enabled else np.ones(power.shape, bool)
        db = np.float32(10.0) * np.log10(np.maximum(power * np.float32(1.0 / pmax), np.float32(1e-12)))
        disp = np.clip((db - np.float32(s.db_scale)) * np.float32(-1.0 / s.db_scale), 0.0, 1.0).astype(np.float32)
        disp[~keep] = 0.0
        m = self.maps
        d_c = cv2.remap(disp, m.map1, m.map2, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        # residual carrier: phase of the nearest polar cell plus the pixel's own 2kr (uint8 turns)
        q = np.rint(np.angle(field) * (128.0 / math.pi)).astype(np.int64).astype(np.uint8)
        # labels: the dominant group of the nearest polar cell, only where the frame is lit
        lq = cv2.remap(cv2.merge([dominant, q]), m.map1, None, interpolation=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        lab_c, q_c = cv2.split(lq)
        turns = np.add(q_c, m.q2kr, dtype=np.uint8)  # wraps modulo 256 = one turn
        fringe = cv2.LUT(turns, self.fringe_lut8)  # (1 - depth + depth |cos|) * 255
        img = cv2.convertScaleAbs(cv2.multiply(d_c, fringe, dtype=cv2.CV_32F))
        lab = cv2.bitwise_and(lab_c, lab_c, mask=img)
        return np.asarray(img, np.uint8), np.asarray(lab, np.uint8), np.asarray(disp, np.float32)
