"""Vertical track irregularities (longitudinal level): spectra, synthesis, import, evaluation.

The seed paper (Section 4, Fig. 3) excites the vehicle-track-ground model with vertical
irregularities measured by Banverket's recording car STRIX, amplified so that their largest
value is about 6 mm (the maintenance peak value of Swedish line class K0). Those data are not
public, so this module makes profiles of the same kind from standard spectra, and reads
measured profiles when a user has them.

Sign convention (the product's): the irregularity ``z`` is positive DOWNWARD, i.e. a positive
value lowers the rail surface (a dip). It is the :math:`x^{irr}` of the paper's Eq. (16), added
to the rail displacement under the wheel; its time derivatives under a wheel moving at constant
speed ``v`` follow Eq. (21): ``dz/dt = dz/dx * v`` and ``d2z/dt2 = d2z/dx2 * v**2``.

Spectra are ONE-SIDED power spectral densities in angular wavenumber
``Omega = 2*pi/wavelength`` (rad/m), in m^2/(rad/m), so that the variance over a band is
``integral of S(Omega) dOmega`` over that band. A PSD per cycle/m, ``G(n)`` with
``n = 1/wavelength``, is ``G = 2*pi*S``.

Pipeline (each step a small pure function; only ``read_*``/``write_*`` touch files)::

    spectrum = german_spectrum("low")                       # or fra_spectrum(5), ...
    profile = generate_profile(spectrum, ProfileSettings(length=80.0, max_abs=6e-3))
    track = SmoothProfile(profile)                          # C2 spline: z, dz/dx, d2z/dx2
    rail_vz = track.vertical_velocity(x, speed)             # Eq. (21)

    measured = import_measured_profile("strix.csv", spacing=0.05,
                                       min_wavelength=1.0, max_wavelength=25.0)
    write_profile_csv(profile, "results/irregularity.csv")
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import numpy as np

# Defined once in the track FMU's package (which must run without railcosim installed) and
# re-exported here; see that module's docstring.
from railcosim_fmus.track_ground.profile import (
    METADATA_PREFIX,
    IrregularityProfile,
    ProfileFileError,
    SmoothProfile,
    check_finite,
    check_positive_finite,
    invalid_description,
    invalid_value,
    read_profile_csv,
)
from scipy import integrate, interpolate, signal

__all__ = [
    "FRA_VERTICAL_ROUGHNESS",
    "GERMAN_VERTICAL_ROUGHNESS",
    "ISO8608_ROUGHNESS_DEGREE",
    "DEFAULT_PROFILE_NAME",
    "FraSpectrum",
    "GermanSpectrum",
    "Iso8608Spectrum",
    "IrregularitySpectrum",
    "ProfileSettings",
    "IrregularityProfile",
    "ProfileFileError",
    "SmoothProfile",
    "fra_spectrum",
    "german_spectrum",
    "iso8608_spectrum",
    "spectrum_to_dict",
    "spectrum_from_dict",
    "band_variance",
    "generate_profile",
    "resample_profile",
    "bandpass_profile",
    "read_profile_csv",
    "write_profile_csv",
    "import_measured_profile",
    "default_spectrum",
    "default_profile_settings",
    "generate_default_profile",
    "write_default_profile",
    "default_profile_path",
    "load_default_profile",
]

# ---------------------------------------------------------------------------------------------
# Spectra
# ---------------------------------------------------------------------------------------------

#: FRA vertical-profile roughness A_v per FRA track class, converted to m^2*rad/m.
#: The tables give A_v in cm^2*rad/m: 1.2107, 1.0181, 0.6816, 0.5376, 0.2095, 0.0339 for
#: classes 1 (worst) to 6 (best), with Omega_c = 0.8245 rad/m and k = 0.25; as tabulated by
#: Garg & Dukkipati, "Dynamics of Railway Vehicle Systems" (Academic Press, 1984) from the FRA
#: track-geometry studies (Hamid, Rasmussen, Baluja, Yang, "Analytical Descriptions of Track
#: Geometry Variations", FRA report DOT/FRA/ORD-83/03, 1983), and reproduced in Zhai,
#: "Vehicle-Track Coupled Dynamics" (Springer, 2020) and Lei, "High Speed Railway Track
#: Dynamics" (Springer, 2017), ch. 5. 1 cm^2 = 1e-4 m^2.
FRA_VERTICAL_ROUGHNESS: dict[int, float] = {
    1: 1.2107e-4,
    2: 1.0181e-4,
    3: 0.6816e-4,
    4: 0.5376e-4,
    5: 0.2095e-4,
    6: 0.0339e-4,
}

#: Roughness A_v (m^2*rad/m) of the German (DB) / ORE B176 longitudinal-level spectra, with
#: Omega_c = 0.8246 rad/m and Omega_r = 0.0206 rad/m: "low" disturbance 4.032e-7, "high"
#: disturbance 1.080e-6. Sources: Zhai (2020) and Lei (2017) as above (German high-speed
#: spectra from the DB ICE design specification); the high level agrees to 4 digits with the
#: ORE B176 high-level vertical table of the GENSYS manual (program TRC_IPSD,
#: www.gensys.se/doc_html/trc_ipsd.html), which tests/test_irregularity.py checks.
GERMAN_VERTICAL_ROUGHNESS: dict[str, float] = {"low": 4.032e-7, "high": 1.080e-6}

#: ISO 8608 road classes: geometric-mean degree of roughness G_d(n0) in m^3 (= m^2/(cycle/m))
#: at n0 = 0.1 cycle/m, waviness w = 2 (ISO 8608, road surface profiles). Roads, not tracks:
#: offered as a generic power-law spectrum for comparison.
ISO8608_ROUGHNESS_DEGREE: dict[str, float] = {
    letter: 16e-6 * 4.0**index for index, letter in enumerate("ABCDEFGH")
}


class IrregularitySpectrum(Protocol):
    """A one-sided longitudinal-level PSD S(Omega) in m^2/(rad/m), Omega in rad/m."""

    def psd(self, wavenumber: np.ndarray | float) -> np.ndarray:
        """S(Omega) in m^2/(rad/m) at angular wavenumbers Omega > 0 (rad/m)."""
        ...

    @property
    def label(self) -> str:
        """Short human-readable name, e.g. 'FRA class 5'."""
        ...


def _as_wavenumber(wavenumber: np.ndarray | float) -> np.ndarray:
    omega = np.asarray(wavenumber, dtype=float)
    if np.any(~np.isfinite(omega)) or np.any(omega <= 0.0):
        raise ValueError(
            "wavenumber must be positive and finite (rad/m); got values in "
            f"[{np.min(omega)!r}, {np.max(omega)!r}]"
        )
    return omega


@dataclass(frozen=True)
class FraSpectrum:
    """FRA vertical-profile PSD ``S(Omega) = k A_v Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2))``.

    One-sided, in m^2/(rad/m) (the FRA tables give cm^2/(rad/m); A_v is stored in m^2*rad/m).
    Fitted to US track recordings for wavelengths of about 1.5-300 m (5-1000 ft). Sources:
    see :data:`FRA_VERTICAL_ROUGHNESS`.
    """

    roughness: float
    """A_v, roughness parameter (m^2*rad/m); FRA class 1..6 values in FRA_VERTICAL_ROUGHNESS."""
    cutoff_wavenumber: float = 0.8245
    """Omega_c, cut-off angular wavenumber (rad/m); 0.8245 rad/m for all FRA classes."""
    coefficient: float = 0.25
    """k, dimensionless coefficient of the FRA form; 0.25 in the FRA tables (Garg & Dukkipati)."""
    track_class: int | None = None
    """FRA track class 1 (worst) .. 6 (best) the roughness was taken from; None if custom."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_positive_finite(owner, "roughness", self.roughness, "m^2*rad/m")
        check_positive_finite(owner, "cutoff_wavenumber", self.cutoff_wavenumber, "rad/m")
        check_positive_finite(owner, "coefficient", self.coefficient, "(dimensionless)")
        if self.track_class is not None and self.track_class not in FRA_VERTICAL_ROUGHNESS:
            raise invalid_value(owner, "track_class", self.track_class, "must be None or 1..6")

    @property
    def label(self) -> str:
        return f"FRA class {self.track_class}" if self.track_class else "FRA (custom A_v)"

    def psd(self, wavenumber: np.ndarray | float) -> np.ndarray:
        """S(Omega) in m^2/(rad/m) at angular wavenumbers Omega (rad/m, > 0)."""
        omega2 = _as_wavenumber(wavenumber) ** 2
        cut2 = self.cutoff_wavenumber**2
        return self.coefficient * self.roughness * cut2 / (omega2 * (omega2 + cut2))


@dataclass(frozen=True)
class GermanSpectrum:
    """German / ORE B176 longitudinal-level PSD.

    ``S(Omega) = A_v Omega_c^2 / ((Omega^2 + Omega_r^2) (Omega^2 + Omega_c^2))``, one-sided,
    m^2/(rad/m). Sources: see :data:`GERMAN_VERTICAL_ROUGHNESS`.
    """

    roughness: float
    """A_v, roughness parameter (m^2*rad/m): low disturbance 4.032e-7, high 1.080e-6."""
    cutoff_wavenumber: float = 0.8246
    """Omega_c, upper corner angular wavenumber (rad/m); 0.8246 rad/m (Zhai 2020, ORE B176)."""
    low_cutoff_wavenumber: float = 0.0206
    """Omega_r, lower corner angular wavenumber (rad/m); 0.0206 rad/m (Zhai 2020, ORE B176)."""
    level: str | None = None
    """'low' or 'high' disturbance level the roughness was taken from; None if custom."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_positive_finite(owner, "roughness", self.roughness, "m^2*rad/m")
        check_positive_finite(owner, "cutoff_wavenumber", self.cutoff_wavenumber, "rad/m")
        check_positive_finite(
            owner, "low_cutoff_wavenumber", self.low_cutoff_wavenumber, "rad/m"
        )
        if self.level is not None and self.level not in GERMAN_VERTICAL_ROUGHNESS:
            raise invalid_value(owner, "level", self.level, "must be None, 'low' or 'high'")

    @property
    def label(self) -> str:
        if self.level:
            return f"German {self.level} disturbance"
        return "German (custom A_v)"

    def psd(self, wavenumber: np.ndarray | float) -> np.ndarray:
        """S(Omega) in m^2/(rad/m) at angular wavenumbers Omega (rad/m, > 0)."""
        omega2 = _as_wavenumber(wavenumber) ** 2
        cut2 = self.cutoff_wavenumber**2
        return (
            self.roughness
            * cut2
            / ((omega2 + self.low_cutoff_wavenumber**2) * (omega2 + cut2))
        )


@dataclass(frozen=True)
class Iso8608Spectrum:
    """ISO 8608-like power law ``G_d(n) = G_d(n0) (n/n0)^-w`` (n in cycle/m), as S(Omega).

    ``S(Omega) = G_d(Omega/2pi) / (2pi)`` in m^2/(rad/m). ISO 8608 classifies ROAD profiles;
    it is offered as a generic power-law spectrum, not as a railway standard.
    """

    roughness_degree: float
    """G_d(n0), displacement PSD at the reference wavenumber (m^3 = m^2/(cycle/m))."""
    reference_wavenumber: float = 0.1
    """n0, reference (cyclic) wavenumber (cycle/m); 0.1 cycle/m in ISO 8608."""
    waviness: float = 2.0
    """w, exponent of the power law (dimensionless); 2 in ISO 8608's classification."""
    road_class: str | None = None
    """ISO 8608 class letter 'A'..'H' the roughness degree was taken from; None if custom."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_positive_finite(owner, "roughness_degree", self.roughness_degree, "m^3")
        check_positive_finite(
            owner, "reference_wavenumber", self.reference_wavenumber, "cycle/m"
        )
        check_positive_finite(owner, "waviness", self.waviness, "(dimensionless)")
        if self.road_class is not None and self.road_class not in ISO8608_ROUGHNESS_DEGREE:
            raise invalid_value(owner, "road_class", self.road_class, "must be None or 'A'..'H'")

    @property
    def label(self) -> str:
        return f"ISO 8608 class {self.road_class}" if self.road_class else "ISO 8608 (custom)"

    def psd(self, wavenumber: np.ndarray | float) -> np.ndarray:
        """S(Omega) in m^2/(rad/m) at angular wavenumbers Omega (rad/m, > 0)."""
        cyclic = _as_wavenumber(wavenumber) / (2.0 * np.pi)
        per_cycle = self.roughness_degree * (cyclic / self.reference_wavenumber) ** (
            -self.waviness
        )
        return per_cycle / (2.0 * np.pi)


_SPECTRUM_TYPES: dict[str, type] = {
    cls.__name__: cls for cls in (FraSpectrum, GermanSpectrum, Iso8608Spectrum)
}

_SPECTRUM_FORMULAS = {
    "FraSpectrum": "S(Omega) = k*A_v*Omega_c^2 / (Omega^2*(Omega^2 + Omega_c^2))",
    "GermanSpectrum": "S(Omega) = A_v*Omega_c^2 / ((Omega^2 + Omega_r^2)*(Omega^2 + Omega_c^2))",
    "Iso8608Spectrum": "S(Omega) = G_d(n0)*(Omega/(2*pi*n0))^-w / (2*pi)",
}


def fra_spectrum(track_class: int) -> FraSpectrum:
    """FRA vertical-profile spectrum of FRA track class 1 (worst) .. 6 (best)."""
    if isinstance(track_class, bool) or track_class not in FRA_VERTICAL_ROUGHNESS:
        raise ValueError(
            f"fra_spectrum: track_class = {track_class!r} is not allowed: must be an integer 1..6"
        )
    return FraSpectrum(roughness=FRA_VERTICAL_ROUGHNESS[track_class], track_class=track_class)


def german_spectrum(level: str) -> GermanSpectrum:
    """German / ORE B176 longitudinal-level spectrum, ``level`` 'low' or 'high' disturbance."""
    if level not in GERMAN_VERTICAL_ROUGHNESS:
        raise ValueError(
            f"german_spectrum: level = {level!r} is not allowed: must be 'low' or 'high'"
        )
    return GermanSpectrum(roughness=GERMAN_VERTICAL_ROUGHNESS[level], level=level)


def iso8608_spectrum(road_class: str) -> Iso8608Spectrum:
    """ISO 8608 road-profile spectrum of class 'A' (best) .. 'H' (worst), waviness 2."""
    if road_class not in ISO8608_ROUGHNESS_DEGREE:
        raise ValueError(
            f"iso8608_spectrum: road_class = {road_class!r} is not allowed: must be 'A'..'H'"
        )
    return Iso8608Spectrum(
        roughness_degree=ISO8608_ROUGHNESS_DEGREE[road_class], road_class=road_class
    )


def spectrum_to_dict(spectrum: IrregularitySpectrum) -> dict[str, Any]:
    """Plain-JSON description of a spectrum (type, parameters, formula, label)."""
    name = type(spectrum).__name__
    if name not in _SPECTRUM_TYPES:
        return {"type": name, "label": spectrum.label}
    return {
        "type": name,
        "label": spectrum.label,
        "formula": _SPECTRUM_FORMULAS[name],
        "units": "S in m^2/(rad/m), one-sided, Omega in rad/m",
        "parameters": asdict(spectrum),  # type: ignore[call-overload]
    }


def spectrum_from_dict(description: Mapping[str, Any]) -> IrregularitySpectrum:
    """Rebuild a spectrum from :func:`spectrum_to_dict` output (e.g. a sidecar JSON)."""
    name = description.get("type")
    if name not in _SPECTRUM_TYPES:
        raise ValueError(
            f"spectrum type = {name!r} is not allowed: must be one of {sorted(_SPECTRUM_TYPES)}"
        )
    cls = _SPECTRUM_TYPES[name]
    parameters = dict(description.get("parameters", {}))
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(parameters) - known)
    if unknown:
        raise ValueError(f"{name}: unknown parameter(s) {unknown}; allowed: {sorted(known)}")
    return cls(**parameters)


def band_variance(
    spectrum: IrregularitySpectrum, min_wavelength: float, max_wavelength: float
) -> float:
    """Variance (m^2) of the spectrum over wavelengths [min_wavelength, max_wavelength] (m).

    ``integral of S(Omega) dOmega`` from 2pi/max_wavelength to 2pi/min_wavelength, by adaptive
    quadrature (scipy.integrate.quad).
    """
    check_positive_finite("band_variance", "min_wavelength", min_wavelength, "m")
    check_positive_finite("band_variance", "max_wavelength", max_wavelength, "m")
    if not min_wavelength < max_wavelength:
        raise invalid_value(
            "band_variance", "max_wavelength", max_wavelength,
            f"must exceed min_wavelength = {min_wavelength!r} m",
        )
    low, high = 2.0 * np.pi / max_wavelength, 2.0 * np.pi / min_wavelength
    value, _ = integrate.quad(
        lambda omega: float(spectrum.psd(omega)), low, high, limit=200, epsrel=1e-12
    )
    return float(value)


# ---------------------------------------------------------------------------------------------
# Profiles (the profile type, the CSV reader and the C2 evaluation are in
# railcosim_fmus.track_ground.profile, imported above)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProfileSettings:
    """Settings of a synthetic profile (see :func:`generate_profile`)."""

    length: float
    """Profile length from first to last sample (m); a whole multiple of ``spacing``."""
    spacing: float = 0.05
    """Sample spacing (m); 0.05 m gives 20 samples on the shortest default wave (1 m)."""
    min_wavelength: float = 1.0
    """lambda_min, shortest wavelength of the band (m); at least 4 * spacing."""
    max_wavelength: float = 25.0
    """lambda_max, longest wavelength of the band (m); above lambda_min, at most ``length``."""
    seed: int = 0
    """Seed of numpy.random.default_rng for the random phases (non-negative integer)."""
    max_abs: float | None = None
    """If set, the profile is scaled so that max |z| over the samples equals this (m)."""
    start: float = 0.0
    """Distance of the first sample (m)."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_positive_finite(owner, "length", self.length, "m")
        check_positive_finite(owner, "spacing", self.spacing, "m")
        intervals = round(self.length / self.spacing)
        if intervals < 1 or abs(intervals * self.spacing - self.length) > 1e-9 * self.length:
            raise invalid_value(owner, "length", self.length,
                        f"must be a whole multiple of spacing = {self.spacing!r} m")
        check_positive_finite(owner, "min_wavelength", self.min_wavelength, "m")
        if self.min_wavelength < 4.0 * self.spacing:
            # Nyquist needs 2 samples per wave; 4 keeps the C2 spline accurate on the
            # shortest wave and keeps the band clear of the Nyquist wavenumber.
            raise invalid_value(owner, "min_wavelength", self.min_wavelength,
                        f"must be at least 4 * spacing = {4.0 * self.spacing!r} m")
        check_positive_finite(owner, "max_wavelength", self.max_wavelength, "m")
        if not self.min_wavelength < self.max_wavelength <= self.length:
            raise invalid_value(owner, "max_wavelength", self.max_wavelength,
                        f"must exceed min_wavelength = {self.min_wavelength!r} m and not "
                        f"exceed length = {self.length!r} m")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, (int, np.integer))
            or self.seed < 0
        ):
            raise invalid_value(owner, "seed", self.seed, "must be a non-negative integer")
        if self.max_abs is not None:
            check_positive_finite(owner, "max_abs", self.max_abs, "m")
        check_finite(owner, "start", self.start, "m")

    @property
    def sample_count(self) -> int:
        """Number of samples, ``length / spacing + 1``."""
        return round(self.length / self.spacing) + 1


# Gauss-Legendre nodes to integrate S over each wavenumber bin (S is smooth and a bin is
# narrow, so 8 nodes are exact to rounding for these rational spectra).
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(8)


def _bin_energies(
    spectrum: IrregularitySpectrum, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """integral of S over each [low_i, high_i] (m^2), by 8-point Gauss-Legendre."""
    half = 0.5 * (high - low)
    mid = 0.5 * (high + low)
    nodes = mid[:, None] + half[:, None] * _GAUSS_NODES[None, :]
    return half * (spectrum.psd(nodes) @ _GAUSS_WEIGHTS)


def generate_profile(
    spectrum: IrregularitySpectrum, settings: ProfileSettings
) -> IrregularityProfile:
    """Synthesise a random vertical irregularity profile with the given one-sided PSD.

    Spectral representation (sum of cosines with random phases) evaluated by FFT::

        z(x_j) = sum_k a_k cos(Omega_k (x_j - start) + phi_k),   a_k = sqrt(2 E_k)

    on the grid ``x_j = start + j*spacing`` (j = 0..N-1). The wavenumbers are the harmonics
    ``Omega_k = k * dOmega`` of the period ``P = N*spacing`` (dOmega = 2pi/P), so the
    profile is exactly periodic in P and its sample variance is exactly ``sum a_k^2 / 2``.
    Each harmonic carries the energy ``E_k`` = integral of S over its bin
    [Omega_k - dOmega/2, Omega_k + dOmega/2] clipped to the band
    [2pi/max_wavelength, 2pi/min_wavelength]; the bins tile the band, so the sample variance
    equals the band integral of S (:func:`band_variance`) for any length. The price: the
    outermost harmonics may lie up to dOmega/2 outside the nominal band. Phases phi_k are
    uniform on [0, 2pi) from ``numpy.random.default_rng(seed)``: same seed, same profile.

    If ``settings.max_abs`` is set, the profile is multiplied by ``max_abs / max|z|`` (the
    paper scales its measured profile to a 6 mm maximum); the factor is in the metadata.
    """
    n = settings.sample_count
    period = n * settings.spacing
    step = 2.0 * np.pi / period
    band_low = 2.0 * np.pi / settings.max_wavelength
    band_high = 2.0 * np.pi / settings.min_wavelength

    # Harmonics whose bins overlap the band; max_wavelength <= length < period keeps k >= 1,
    # min_wavelength >= 4*spacing keeps k well below the Nyquist index n/2.
    first = max(1, math.floor(band_low / step + 0.5))
    last = math.floor(band_high / step + 0.5)
    harmonic = np.arange(first, last + 1)
    bin_low = np.maximum((harmonic - 0.5) * step, band_low)
    bin_high = np.minimum((harmonic + 0.5) * step, band_high)
    keep = bin_high > bin_low
    harmonic, bin_low, bin_high = harmonic[keep], bin_low[keep], bin_high[keep]
    amplitude = np.sqrt(2.0 * _bin_energies(spectrum, bin_low, bin_high))

    rng = np.random.default_rng(settings.seed)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=harmonic.size)

    # irfft of (n/2) a e^{i phi} at index k gives a cos(2 pi k j / n + phi).
    coefficients = np.zeros(n // 2 + 1, dtype=complex)
    coefficients[harmonic] = 0.5 * n * amplitude * np.exp(1j * phase)
    unscaled = np.fft.irfft(coefficients, n)

    unscaled_max = float(np.max(np.abs(unscaled)))
    scale_factor = 1.0 if settings.max_abs is None else settings.max_abs / unscaled_max
    values = unscaled * scale_factor
    distance = settings.start + settings.spacing * np.arange(n)

    metadata: dict[str, Any] = {
        "kind": "synthetic",
        "sign_convention": "z positive downward (rail surface lowered), m",
        "spectrum": spectrum_to_dict(spectrum),
        "settings": asdict(settings),
        "seed": int(settings.seed),
        "band_wavelength_m": [float(settings.min_wavelength), float(settings.max_wavelength)],
        "band_wavenumber_rad_per_m": [float(band_low), float(band_high)],
        "method": (
            "sum of cosines with random phases on the harmonics 2*pi*k/P of the period "
            "P = N*spacing, evaluated by inverse real FFT; each harmonic carries the PSD "
            "integral over its band-clipped bin"
        ),
        "random_generator": f"numpy.random.default_rng (PCG64), numpy {np.__version__}",
        "period_m": float(period),
        "wavenumber_step_rad_per_m": float(step),
        "harmonic_count": int(harmonic.size),
        "harmonic_wavelength_range_m": [
            float(2.0 * np.pi / (harmonic[-1] * step)),
            float(2.0 * np.pi / (harmonic[0] * step)),
        ],
        "band_rms_of_spectrum_m": float(np.sqrt(np.sum(amplitude**2) / 2.0)),
        "unscaled_max_abs_m": unscaled_max,
        "scale_factor": float(scale_factor),
        "rms_m": float(np.sqrt(np.mean(values**2))),
        "max_abs_m": float(np.max(np.abs(values))),
    }
    return IrregularityProfile(distance=distance, irregularity=values, metadata=metadata)


def resample_profile(
    profile: IrregularityProfile, spacing: float, method: str = "cubic"
) -> IrregularityProfile:
    """Resample onto a uniform grid ``distance[0] + j*spacing`` that stays within the data.

    ``method`` 'cubic' (default) uses a not-a-knot cubic spline through the samples (C2, so a
    coarse measurement does not become a chain of kinks, whose slope jumps would excite the
    model through rail_vz); 'linear' joins the samples by straight lines (never overshoots).
    Neither low-pass filters: choose ``spacing`` no coarser than the measurement, or wavelengths
    shorter than 2*spacing alias.
    """
    check_positive_finite("resample_profile", "spacing", spacing, "m")
    if method not in ("cubic", "linear"):
        raise invalid_value("resample_profile", "method", method, "must be 'cubic' or 'linear'")
    if spacing > profile.length:
        raise invalid_value("resample_profile", "spacing", spacing,
                    f"must not exceed the profile length {profile.length!r} m")
    count = math.floor(profile.length / spacing * (1.0 + 1e-12)) + 1
    grid = profile.distance[0] + spacing * np.arange(count)
    grid[-1] = min(grid[-1], profile.distance[-1])  # rounding must not step outside the data
    if method == "cubic" and profile.distance.size >= 4:
        values = interpolate.CubicSpline(profile.distance, profile.irregularity)(grid)
    else:
        values = np.interp(grid, profile.distance, profile.irregularity)
    metadata = dict(profile.metadata)
    metadata["processing"] = [
        *profile.metadata.get("processing", []),
        {
            "step": "resample",
            "spacing_m": float(spacing),
            "method": method,
            "input_samples": int(profile.distance.size),
        },
    ]
    return IrregularityProfile(distance=grid, irregularity=values, metadata=metadata)


def bandpass_profile(
    profile: IrregularityProfile,
    min_wavelength: float | None = None,
    max_wavelength: float | None = None,
    order: int = 4,
) -> IrregularityProfile:
    """Zero-phase Butterworth band-pass in wavelength (scipy butter + sosfiltfilt).

    A high-pass at the cyclic wavenumber 1/max_wavelength and a low-pass at 1/min_wavelength
    (either may be None to skip it), each of ``order`` poles, applied forward and backward:
    no phase shift, amplitude response |H|^2, i.e. 0.5 (-6 dB) at each band edge and falling
    as (wavelength ratio)^(4*order) outside. The profile is extended by odd reflection about
    its end values before filtering; still, the first and last ~max_wavelength carry edge
    transients. Requires a uniformly sampled profile (see :func:`resample_profile`).
    """
    owner = "bandpass_profile"
    spacing = profile.spacing
    if spacing is None:
        raise invalid_description(owner, "profile", "a non-uniformly sampled profile",
                    "must be uniformly sampled; call resample_profile first")
    if min_wavelength is None and max_wavelength is None:
        raise invalid_value(owner, "min_wavelength", None,
                    "at least one of min_wavelength and max_wavelength must be given (m)")
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= 10:
        raise invalid_value(owner, "order", order, "must be an integer 1..10")
    sample_rate = 1.0 / spacing  # samples per metre
    sections = []
    if max_wavelength is not None:
        check_positive_finite(owner, "max_wavelength", max_wavelength, "m")
        if max_wavelength > profile.length:
            raise invalid_value(owner, "max_wavelength", max_wavelength,
                        f"must not exceed the profile length {profile.length!r} m")
        if max_wavelength <= 2.0 * spacing:
            raise invalid_value(owner, "max_wavelength", max_wavelength,
                        f"must exceed 2 * spacing = {2.0 * spacing!r} m (Nyquist)")
        sections.append(signal.butter(order, 1.0 / max_wavelength, btype="highpass",
                                      fs=sample_rate, output="sos"))
    if min_wavelength is not None:
        check_positive_finite(owner, "min_wavelength", min_wavelength, "m")
        if min_wavelength <= 2.0 * spacing:
            raise invalid_value(owner, "min_wavelength", min_wavelength,
                        f"must exceed 2 * spacing = {2.0 * spacing!r} m (Nyquist)")
        if max_wavelength is not None and not min_wavelength < max_wavelength:
            raise invalid_value(owner, "min_wavelength", min_wavelength,
                        f"must be below max_wavelength = {max_wavelength!r} m")
        sections.append(signal.butter(order, 1.0 / min_wavelength, btype="lowpass",
                                      fs=sample_rate, output="sos"))
    sos = np.vstack(sections)
    if max_wavelength is not None:
        longest = max_wavelength
    else:
        assert min_wavelength is not None  # one of the two is given (checked above)
        longest = float(min_wavelength)
    pad = min(profile.distance.size - 1, math.ceil(3.0 * longest / spacing))
    values = signal.sosfiltfilt(sos, profile.irregularity, padtype="odd", padlen=pad)
    metadata = dict(profile.metadata)
    metadata["processing"] = [
        *profile.metadata.get("processing", []),
        {
            "step": "bandpass",
            "filter": f"Butterworth order {order} per edge, zero-phase (scipy sosfiltfilt)",
            "min_wavelength_m": None if min_wavelength is None else float(min_wavelength),
            "max_wavelength_m": None if max_wavelength is None else float(max_wavelength),
        },
    ]
    return IrregularityProfile(distance=profile.distance, irregularity=values, metadata=metadata)


# ---------------------------------------------------------------------------------------------
# Files: CSV (distance m, irregularity m), metadata as a '# metadata:' comment and sidecar JSON.
# ---------------------------------------------------------------------------------------------


def write_profile_csv(
    profile: IrregularityProfile, path: str | Path, sidecar: bool = True
) -> Path:
    """Write a profile as CSV (distance_m, irregularity_m) with its metadata.

    Distances are written with 9 decimals (1 nm), values with 10 significant digits; the
    metadata goes into a '# metadata: {json}' comment and, if ``sidecar``, into a JSON file
    next to the CSV (same name, suffix .json). Returns the CSV path.
    """
    path = Path(path)
    metadata_json = json.dumps(profile.metadata, sort_keys=True)
    lines = [
        "# railcosim vertical track irregularity (longitudinal level) profile",
        "# columns: distance along track (m), irregularity (m, positive DOWNWARD = rail lowered)",
        f"{METADATA_PREFIX} {metadata_json}",
        "distance_m,irregularity_m",
    ]
    lines.extend(
        f"{x:.9f},{z:.9e}" for x, z in zip(profile.distance, profile.irregularity, strict=True)
    )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    if sidecar:
        path.with_suffix(".json").write_text(
            json.dumps(profile.metadata, sort_keys=True, indent=2) + "\n", encoding="utf-8"
        )
    return path


def import_measured_profile(
    path: str | Path,
    spacing: float,
    min_wavelength: float | None = None,
    max_wavelength: float | None = None,
    value_scale: float = 1.0,
) -> IrregularityProfile:
    """Read a measured profile, resample it to ``spacing`` (m) and optionally band-pass it.

    Convenience chain of :func:`read_profile_csv`, :func:`resample_profile` (cubic) and, if
    a wavelength limit is given, :func:`bandpass_profile`.
    """
    profile = resample_profile(read_profile_csv(path, value_scale=value_scale), spacing)
    if min_wavelength is None and max_wavelength is None:
        return profile
    return bandpass_profile(profile, min_wavelength, max_wavelength)


# ---------------------------------------------------------------------------------------------
# The shipped default profile (railcosim/data/irregularity_default.csv + .json)
# ---------------------------------------------------------------------------------------------

DEFAULT_PROFILE_NAME = "irregularity_default.csv"


def default_spectrum() -> GermanSpectrum:
    """Spectrum of the default profile: German low disturbance (European main-line spectrum;
    its level does not matter, the profile is scaled to 6 mm)."""
    return german_spectrum("low")


def default_profile_settings() -> ProfileSettings:
    """Settings of the default profile.

    80 m covers the paper's 100-bay track (100 * 0.65 m = 65 m) plus 15 m margin for the
    bogie's wheelbase and lead-in. Band 1-25 m: 25 m is the upper limit of the EN 13848 D1
    longitudinal-level band that recording cars such as STRIX report and maintenance limits
    refer to (and fits 2.6 times on the 65 m track); 1 m keeps the short waves that excite
    the track and ground up to v/1 m = 56 Hz at 200 km/h, while staying above the 0.65 m
    sleeper spacing, whose periodic excitation the track model produces itself. Spacing
    0.05 m: 20 samples on the shortest wave. Max |z| = 6 mm as in the paper (K0 peak).
    """
    return ProfileSettings(
        length=80.0,
        spacing=0.05,
        min_wavelength=1.0,
        max_wavelength=25.0,
        seed=7,
        max_abs=6.0e-3,
        start=0.0,
    )


def generate_default_profile() -> IrregularityProfile:
    """Regenerate the shipped default profile from :func:`default_spectrum` and settings."""
    profile = generate_profile(default_spectrum(), default_profile_settings())
    metadata = dict(profile.metadata)
    metadata["regenerate_with"] = "railcosim.irregularity.write_default_profile(directory)"
    return IrregularityProfile(profile.distance, profile.irregularity, metadata)


def write_default_profile(directory: str | Path) -> Path:
    """Write the default profile CSV and its sidecar JSON into ``directory``; returns the CSV."""
    return write_profile_csv(generate_default_profile(), Path(directory) / DEFAULT_PROFILE_NAME)


def default_profile_path() -> Path:
    """Path of the shipped default profile CSV (inside the installed package)."""
    return Path(str(resources.files("railcosim") / "data" / DEFAULT_PROFILE_NAME))


def load_default_profile() -> IrregularityProfile:
    """Read the shipped default profile."""
    return read_profile_csv(default_profile_path())
