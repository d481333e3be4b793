"""Physical constants and point-spread functions of the ultrasonic imager model.

Units: metres, seconds, radians; amplitudes are linear (relative), powers are amplitude^2.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field


class PhysicsParams(BaseModel):
    """Constants of the sensor and propagation model (see docs/simulator.md for the sources)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    temperature_c: float = Field(default=20.0, ge=-30.0, le=50.0)
    frequency_hz: float = Field(default=40_000.0, gt=0.0)
    absorption_db_per_m: float = Field(default=1.3, ge=0.0, description="one way; applied over 2r")
    # azimuth point-spread: receive array factor of a small linear array
    array_elements: int = Field(default=14, ge=1, le=64)
    array_pitch_wavelengths: float = Field(default=0.42, gt=0.0, le=2.0)
    psf_power: float = Field(default=2, gt=0.0, le=2.0, description="1 = one-way array factor, 2 = two-way")
    element_exponent: float = Field(default=0.5, ge=0.0, description="element directivity cos(theta)^q (two-way)")
    # range point-spread: pulse envelope
    range_sigma_m: float = Field(default=0.035, gt=0.0, description="Gaussian attack/decay of the envelope")
    ringdown_m: float = Field(default=0.12, gt=0.0, description="exponential ring-down length behind the peak")
    ringdown_level: float = Field(default=0.5, ge=0.0, le=1.0)
    ringdown_period_m: float = Field(default=0.09, gt=0.0, description="beat period of the ring-down lobes")
    range_oversample: int = Field(default=5, ge=1, le=20, description="internal range samples per range bin")
    range_limit_m: float = Field(default=5.0, gt=1.0, description="internal polar grid reaches this range")
    fringe_depth: float = Field(default=0.6, ge=0.0, le=1.0, description="residual-carrier fringe modulation")
    # propagation and scattering
    floor_reflection: float = Field(default=0.35, ge=0.0, le=1.0)
    shadow_factor: float = Field(default=0.12, ge=0.0, le=1.0, description="amplitude left behind an occluder")
    noise_level: float = Field(default=0.0015, ge=0.0, description="receiver noise amplitude per cell")
    static_phase_jitter_rad: float = Field(default=0.05, ge=0.0)
    standing_phase_jitter_rad: float = Field(default=0.7, ge=0.0)
    glint_points: int = Field(default=3, ge=1, le=10, description="sub-glints of a specular zone")
    glint_spread_m: float = Field(default=0.12, ge=0.0, description="spread of the sub-glints along the face")
    facet_spacing_m: float = Field(default=0.06, gt=0.01)
    facet_lobe_exponent: float = Field(default=1.5, ge=0.0, description="diffuse facets ~ cos(incidence)^n")
    # pedestrians
    torso_strength: float = Field(default=0.35, ge=0.0)
    leg_strength: float = Field(default=0.2, ge=0.0)
    torso_height_m: float = 0.9
    leg_height_m: float = 0.45
    amplitude_fluct_db: float = Field(default=2.5, ge=0.0, description="per-frame log-normal spread per part")
    # near-field transmit ring-down
    splash_level: float = Field(default=0.06, ge=0.0)
    splash_length_m: float = Field(default=0.05, gt=0.0)
    splash_fluct_db: float = Field(default=4.0, ge=0.0)
    # display chain
    cfar_guard_m: float = Field(default=0.1, ge=0.0)
    cfar_train_m: float = Field(default=0.4, gt=0.0)
    # ground truth
    visible_min_pixels: int = Field(default=25, ge=1)

    @property
    def sound_speed(self) -> float:
        """c = 331.3 sqrt(1 + T/273.15) m/s."""
        return 331.3 * math.sqrt(1.0 + self.temperature_c / 273.15)

    @property
    def wavelength(self) -> float:
        """Wavelength (m) at ``frequency_hz``."""
        return self.sound_speed / self.frequency_hz


def array_factor(du: NDArray[np.float64], n: int, pitch_wl: float) -> NDArray[np.float64]:
    """Normalised array factor sin(N pi d du / lambda) / (N sin(pi d du / lambda)) (signed).

    ``du`` = u - u0 with u = sin(theta); any shape. 1 at du = 0 (and at grating lobes).
    """
    a = math.pi * pitch_wl * du
    num = np.sin(n * a)
    den = n * np.sin(a)
    small = np.abs(den) < 1e-9
    out = np.where(small, np.cos(n * a) / np.where(small, np.cos(a), 1.0), num / np.where(small, 1.0, den))
    return np.asarray(out, dtype=np.float64)


def azimuth_psf(theta_grid: NDArray[np.float64], theta0: NDArray[np.float64], prm: PhysicsParams) -> NDArray[np.float64]:
    """Azimuth point-spread of scatterers at ``theta0`` (K,) over ``theta_grid`` (Na,): (K, Na).

    Array factor in u = sin(theta) (so the main lobe widens ~1/cos(theta) off axis) raised to
    ``psf_power`` keeping its sign, times the element directivity at the scatterer.
    """
    du = np.sin(theta_grid)[None, :] - np.sin(theta0)[:, None]
    af = array_factor(du, prm.array_elements, prm.array_pitch_wavelengths)
    if prm.psf_power != 1.0:
        af = np.sign(af) * np.abs(af) ** prm.psf_power
    elem = np.cos(np.clip(theta0, -1.5707, 1.5707)) ** prm.element_exponent
    return np.asarray(af * elem[:, None], dtype=np.float64)


def range_psf(r_grid: NDArray[np.float64], r0: NDArray[np.float64], prm: PhysicsParams) -> NDArray[np.float64]:
    """Range point-spread (pulse envelope) of echoes at ranges ``r0`` (K,) over ``r_grid`` (Nr,): (Nr, K).

    A Gaussian attack/decay of width ``range_sigma_m`` plus an exponentially decaying ring-down
    behind it whose lobes beat with period ``ringdown_period_m`` (narrowband transducers ring
    for ~1 ms, i.e. ~0.17 m of range: bands ~10 px thick with parallel fringes).
    """
    d = r_grid[:, None] - r0[None, :]
    s = prm.range_sigma_m
    g = np.exp(-0.5 * (d / s) ** 2)
    dp = np.clip(d, 0.0, None)
    beat = np.sin(math.pi * dp / prm.ringdown_period_m) ** 2
    tail = prm.ringdown_level * np.exp(-dp / prm.ringdown_m) * beat
    env = g + np.where(d > 0, tail, 0.0)
    return np.asarray(env, dtype=np.float64)


def spreading(r: NDArray[np.float64], exponent: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Two-way amplitude spreading r^-exponent (point 2, cylinder 1.5, specular plane 1)."""
    return np.asarray(np.maximum(r, 0.05) ** (-np.asarray(exponent)), dtype=np.float64)


def absorption(r: NDArray[np.float64], prm: PhysicsParams) -> NDArray[np.float64]:
    """Amplitude factor of air absorption over the two-way path 2r."""
    return np.asarray(10.0 ** (-prm.absorption_db_per_m * 2.0 * r / 20.0), dtype=np.float64)
