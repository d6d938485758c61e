"""Typed, validated parameters of the track-ground model.

The model is the seed paper's (Chalmers 2003, "DIFF extended with the ground", Sections 2.2 and 4):
one rail (half of a symmetric track) on discrete pads and rigid sleepers, one ballast rod under
each sleeper, and a layered subsoil section along the track in 2D plane-strain finite elements.

Every field is in SI units. Values from the paper's Table 1 or Section 4 say so; everything the
paper leaves open carries its literature source. ``TrackParameters.paper(subsoil="stiff")``
gives the paper's case; ``TrackParameters()`` is the same stiff case.

All dataclasses are frozen and validate themselves on construction: an invalid value raises
``ParameterError`` naming the field, the value and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any

from ..common.errors import ParameterError
from ..common.schema import param
from .boundaries import (
    BottomBoundary,
    Boundary,
    FixedBottom,
    FreeRailEnds,
    RailEnds,
    SideBoundary,
    SoilBoundary,
    ViscousSides,
    rail_end_boundary,
    side_boundary,
)
from .sections import TrackSections

__all__ = [
    "ParameterError",
    "RailParameters",
    "PadParameters",
    "SleeperParameters",
    "BallastParameters",
    "SoilLayer",
    "SubsoilParameters",
    "MeshParameters",
    "TrackParameters",
    "STIFF_SUBSOIL_MODULUS",
    "SOFT_SUBSOIL_MODULUS",
    "MAX_SOIL_LAYERS",
]

#: Most subsoil layers the FMU parameters can describe (``subsoil.layers[0..5]``).
MAX_SOIL_LAYERS = 6
#: Young's modulus of the bottom subsoil layer for the paper's 'stiff' ground, Pa (Section 4).
STIFF_SUBSOIL_MODULUS = 1.2e9
#: Young's modulus of the bottom subsoil layer for the paper's 'soft' ground, Pa (Section 4).
SOFT_SUBSOIL_MODULUS = 1.2e7


def _check(owner: str, name: str, value: Any, *, positive: bool = False,
           nonnegative: bool = False, lt: float | None = None, integer: bool = False,
           minimum: float | None = None) -> None:
    """Validate one numeric field and raise ``ParameterError`` with a precise message."""
    where = f"{owner}.{name}"
    if integer:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{where} = {value!r}: must be an integer")
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{where} = {value!r}: must be a real number")
    if not math.isfinite(value):
        raise ParameterError(f"{where} = {value!r}: must be finite (not NaN or infinite)")
    if positive and not value > 0:
        raise ParameterError(f"{where} = {value!r}: must be > 0")
    if nonnegative and not value >= 0:
        raise ParameterError(f"{where} = {value!r}: must be >= 0")
    if lt is not None and not value < lt:
        raise ParameterError(f"{where} = {value!r}: must be < {lt}")
    if minimum is not None and not value >= minimum:
        raise ParameterError(f"{where} = {value!r}: must be >= {minimum}")


def _check_multiples(owner: str, name: str, value: Any, of: str) -> tuple[float, ...]:
    """``value`` as a tuple of positive floats (multiples of ``of``, e.g. 'the cut-off'), or a
    ``ParameterError`` naming ``owner.name`` (or the offending ``owner.name[k]``)."""
    try:
        values = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(f"{owner}.{name} = {value!r}: must be a sequence of positive "
                             f"numbers (multiples of {of})") from None
    for k, v in enumerate(values):
        _check(owner, f"{name}[{k}]", v, positive=True)
    return values


def _check_choice(owner: str, name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ParameterError(f"{owner}.{name} = {value!r}: must be one of {', '.join(allowed)}")


@dataclass(frozen=True)
class RailParameters:
    """Rayleigh-Timoshenko rail (paper Eqs. 3-4), UIC60 (60E1) by default.

    Attributes:
        mass_per_length: m_r, kg/m. Table 1: 60.34 kg/m.
        youngs_modulus: E_r, Pa. Table 1: 2.1e11 Pa.
        poissons_ratio: nu, dimensionless, gives the shear modulus G = E / (2 (1 + nu)).
            Table 1: 0.3.
        second_moment_of_area: I_r, m^4, about the horizontal axis. Table 1: 3.055e-5 m^4.
        density: rho_r, kg/m^3, of rail steel. 7850 kg/m^3. The cross-section follows as
            A_r = m_r / rho_r = 7.687e-3 m^2 (UIC 861-3 UIC60 nominal 76.86 cm^2), so mass and
            shear area stay consistent; it enters the shear stiffness kappa*G*A_r and the
            rotary inertia rho*I_r.
        shear_coefficient: kappa, dimensionless Timoshenko shear coefficient of the rail
            section. 0.34 (Knothe & Grassie 1993, Vehicle System Dynamics 22:209-262; literature
            range 0.34-0.40, which moves the pinned-pinned frequency by only 3 %).
    """

    mass_per_length: float = param(60.34, unit="kg/m", doc="Rail mass per length m_r",
                                   source="paper Table 1")
    youngs_modulus: float = param(2.1e11, unit="Pa", doc="Rail Young's modulus E_r",
                                  source="paper Table 1")
    poissons_ratio: float = param(0.3, unit="1", doc="Rail Poisson's ratio (G = E/2(1+nu))",
                                  source="paper Table 1")
    second_moment_of_area: float = param(3.055e-5, unit="m4",
                                         doc="Rail second moment of area I_r (horizontal axis)",
                                         source="paper Table 1")
    density: float = param(7850.0, unit="kg/m3",
                           doc="Rail steel density; cross-section A_r = m_r / density",
                           source="steel; A_r = 7.687e-3 m2 as UIC60 nominal 76.86 cm2")
    shear_coefficient: float = param(0.34, unit="1", doc="Timoshenko shear coefficient kappa",
                                     source="Knothe & Grassie 1993, VSD 22 (0.34-0.40)")

    def __post_init__(self) -> None:
        for name in ("mass_per_length", "youngs_modulus", "second_moment_of_area",
                     "density", "shear_coefficient"):
            _check("rail", name, getattr(self, name), positive=True)
        _check("rail", "poissons_ratio", self.poissons_ratio, lt=0.5)
        if self.poissons_ratio <= -1.0:
            raise ParameterError(f"rail.poissons_ratio = {self.poissons_ratio!r}: must be > -1")

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)), Pa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poissons_ratio))

    @property
    def bending_stiffness(self) -> float:
        """E I, N m^2."""
        return self.youngs_modulus * self.second_moment_of_area

    @property
    def shear_stiffness(self) -> float:
        """kappa G A, N."""
        return self.shear_coefficient * self.shear_modulus * self.cross_section_area

    @property
    def cross_section_area(self) -> float:
        """A_r = m_r / rho_r, m^2."""
        return self.mass_per_length / self.density

    @property
    def rotary_inertia_per_length(self) -> float:
        """mu_r = rho I, kg m (paper Eq. 4)."""
        return self.density * self.second_moment_of_area


@dataclass(frozen=True)
class PadParameters:
    """Rail pad as a discrete spring-damper between rail and sleeper (paper Eqs. 3, 5).

    Attributes:
        stiffness: k_p, N/m. Table 1: 500e6 N/m (Pandrol soft pad).
        damping: c_p, N s/m. Table 1: 30e3 N s/m.
    """

    stiffness: float = param(500e6, unit="N/m", doc="Rail pad stiffness k_p",
                             source="paper Table 1")
    damping: float = param(30e3, unit="N.s/m", doc="Rail pad damping c_p",
                           source="paper Table 1")

    def __post_init__(self) -> None:
        _check("pad", "stiffness", self.stiffness, positive=True)
        _check("pad", "damping", self.damping, nonnegative=True)


@dataclass(frozen=True)
class SleeperParameters:
    """Rigid sleepers (paper Eq. 5).

    Attributes:
        spacing: l_s, m. Table 1: 0.65 m.
        mass: m_s, kg, of the whole sleeper. Table 1: 300 kg (a Swedish concrete sleeper;
            the paper's model carries one rail, see ``rail_share``).
        rail_share: dimensionless share of the sleeper (and of its ballast and subsoil
            support) carried by the modelled rail. 0.5: the track is symmetric and the model
            is one rail, as in DIFF (Nielsen & Igeland 1995 use half a sleeper per rail).
        support_length: m, length along the sleeper (across the track) that bears on the
            ballast under one rail. 0.95 m (Zhai, Wang & Lin 2004, J. Sound Vib. 270:673-683,
            effective support length of half a sleeper).
        support_width: m, bottom width of the sleeper (along the track). 0.29 m (bottom width
            of a 2.5 m Nordic concrete monoblock sleeper; 0.25-0.30 m in the literature).
    """

    spacing: float = param(0.65, unit="m", doc="Sleeper spacing l_s (bay length)",
                           source="paper Table 1")
    mass: float = param(300.0, unit="kg", doc="Mass of a whole sleeper m_s",
                        source="paper Table 1 (Swedish concrete sleeper)")
    rail_share: float = param(0.5, unit="1",
                              doc="Share of the sleeper and its support carried by the rail",
                              source="one-rail model of a symmetric track, as DIFF "
                                     "(Nielsen & Igeland 1995)")
    support_length: float = param(0.95, unit="m",
                                  doc="Sleeper length bearing on the ballast under one rail",
                                  source="Zhai, Wang & Lin 2004, JSV 270")
    support_width: float = param(0.29, unit="m", doc="Sleeper bottom width along the track",
                                 source="Nordic 2.5 m concrete sleeper (0.25-0.30 m)")

    def __post_init__(self) -> None:
        for name in ("spacing", "mass", "rail_share", "support_length", "support_width"):
            _check("sleeper", name, getattr(self, name), positive=True)
        if self.rail_share > 1.0:
            raise ParameterError(f"sleeper.rail_share = {self.rail_share!r}: must be in (0, 1]")
        if self.support_width > self.spacing:
            raise ParameterError(
                f"sleeper.support_width = {self.support_width!r}: must not exceed "
                f"sleeper.spacing = {self.spacing!r}")

    @property
    def mass_per_rail(self) -> float:
        """Sleeper mass carried by the modelled rail, kg."""
        return self.mass * self.rail_share


@dataclass(frozen=True)
class BallastParameters:
    """Ballast under each sleeper as a vertical rod (paper Eq. 6), macadam bed.

    The rod's cross-section grows with depth as the load spreads at ``spread_angle``
    (the ballast pyramid of Zhai, Wang & Lin 2004): A(z) = (a + 2 z tan(alpha)) *
    min(b + 2 z tan(alpha), l_s), with a the sleeper support length and b its width; the
    width along the track is capped at the sleeper spacing so neighbouring rods do not overlap.

    Attributes:
        depth: h_b, m, ballast bed depth under the sleeper. 0.35 m (Zhai et al. 2004;
            Banverket's standard for main lines asks for at least 0.30 m under the sleeper).
        youngs_modulus: E_b, Pa. 1.1e8 Pa (Zhai et al. 2004, Table 1).
        density: rho_b, kg/m^3. 1800 kg/m^3 (Zhai et al. 2004, Table 1: bulk density of
            macadam ballast).
        damping: c_b, N s/m, viscous damping of the whole ballast column under one sleeper
            and one rail. 58.8e3 N s/m (Zhai et al. 2004, Table 1). Applied as Kelvin-Voigt
            damping of the rod (stiffness proportional, so that it acts on the compression of
            the ballast, not on its absolute velocity); a one-element rod is then exactly a
            spring k_b with dashpot c_b as in DIFF.
        spread_angle: alpha, rad, load distribution angle in the ballast. 35 deg (Zhai et al.
            2004).
        elements: number of 2-node rod elements over the depth (>= 1).
    """

    depth: float = param(0.35, unit="m", doc="Ballast bed depth under the sleeper h_b",
                         source="Zhai et al. 2004 (main lines 0.30-0.50 m)")
    youngs_modulus: float = param(1.1e8, unit="Pa", doc="Ballast Young's modulus E_b",
                                  source="Zhai et al. 2004, Table 1")
    density: float = param(1800.0, unit="kg/m3", doc="Ballast bulk density",
                           source="Zhai et al. 2004, Table 1")
    damping: float = param(58.8e3, unit="N.s/m",
                           doc="Damping of the ballast column under one sleeper and one rail "
                               "c_b (Kelvin-Voigt)", source="Zhai et al. 2004, Table 1")
    spread_angle: float = param(math.radians(35.0), unit="rad",
                                doc="Load spread angle of the ballast pyramid (35 deg)",
                                source="Zhai et al. 2004")
    elements: int = param(2, unit=None, doc="Rod elements over the ballast depth (>= 1)",
                          source="discretisation")

    def __post_init__(self) -> None:
        for name in ("depth", "youngs_modulus", "density"):
            _check("ballast", name, getattr(self, name), positive=True)
        _check("ballast", "damping", self.damping, nonnegative=True)
        _check("ballast", "spread_angle", self.spread_angle, nonnegative=True, lt=math.pi / 2)
        _check("ballast", "elements", self.elements, integer=True, minimum=1)


@dataclass(frozen=True)
class SoilLayer:
    """One horizontal subsoil layer: linear elastic, plane strain (paper Eq. 7).

    Attributes:
        thickness: m.
        youngs_modulus: E, Pa.
        poissons_ratio: nu, dimensionless, < 0.5 (plane strain needs nu < 0.5).
        density: rho, kg/m^3.
        damping_ratio: zeta, dimensionless material damping, applied as Rayleigh damping
            C = a M + b K fitted to zeta at the two frequencies of
            ``SubsoilParameters.damping_band``. Eq. 7's c*u_dot is the mass-proportional part.
    """

    thickness: float = param(unit="m", doc="Layer thickness",
                             source="paper Section 4 (4 m + 4 m)")
    youngs_modulus: float = param(unit="Pa", doc="Layer Young's modulus",
                                  source="paper Section 4 (8e7 Pa; 1.2e9 / 1.2e7 Pa)")
    poissons_ratio: float = param(0.3, unit="1", doc="Layer Poisson's ratio (< 0.5)",
                                  source="granular fill, dense till 0.30; soft clay 0.45 "
                                         "(Madshus & Kaynia 2000, JSV 231)")
    density: float = param(2000.0, unit="kg/m3", doc="Layer density",
                           source="fill 2000, till 2100, soft clay 1600 kg/m3 "
                                  "(Madshus & Kaynia 2000)")
    damping_ratio: float = param(0.03, unit="1",
                                 doc="Material damping ratio (Rayleigh, fitted on damping_band)",
                                 source="small-strain soil damping 2-5 % (Lombaert et al. 2015)")

    def __post_init__(self) -> None:
        for name in ("thickness", "youngs_modulus", "density"):
            _check("soil layer", name, getattr(self, name), positive=True)
        _check("soil layer", "poissons_ratio", self.poissons_ratio, minimum=0.0, lt=0.5)
        _check("soil layer", "damping_ratio", self.damping_ratio, nonnegative=True, lt=1.0)

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)), Pa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poissons_ratio))

    @property
    def shear_wave_speed(self) -> float:
        """c_s = sqrt(G / rho), m/s."""
        return math.sqrt(self.shear_modulus / self.density)

    @property
    def p_wave_speed(self) -> float:
        """c_p = sqrt(E (1 - nu) / ((1 + nu) (1 - 2 nu) rho)), m/s."""
        nu = self.poissons_ratio
        return math.sqrt(self.youngs_modulus * (1 - nu) / ((1 + nu) * (1 - 2 * nu) * self.density))


def _paper_layers(bottom_modulus: float) -> tuple[SoilLayer, ...]:
    # Section 4: 4 m embankment at 8e7 Pa over 4 m subsoil at 1.2e9 (stiff) or 1.2e7 Pa (soft).
    # Density and Poisson's ratio (not in the paper): granular fill 2000 kg/m^3, nu 0.30; dense
    # till (stiff) 2100 kg/m^3, nu 0.30; soft saturated clay 1600 kg/m^3, nu 0.45 (Madshus &
    # Kaynia 2000, J. Sound Vib. 231:689-701, for the soft-ground case near critical speed).
    if bottom_modulus >= 1e8:
        bottom = SoilLayer(thickness=4.0, youngs_modulus=bottom_modulus, poissons_ratio=0.30,
                           density=2100.0)
    else:
        bottom = SoilLayer(thickness=4.0, youngs_modulus=bottom_modulus, poissons_ratio=0.45,
                           density=1600.0)
    return (SoilLayer(thickness=4.0, youngs_modulus=8e7, poissons_ratio=0.30, density=2000.0),
            bottom)


@dataclass(frozen=True)
class SubsoilParameters:
    """Layered subsoil under the ballast, a 2D plane-strain section along the track.

    Attributes:
        layers: the layers from the top down. Default: the paper's 'stiff' ground (Section 4),
            see ``_paper_layers`` for the densities and Poisson's ratios; 3 % damping ratio is
            the small-strain damping of soils used in track-ground studies (2-5 %; Lombaert et
            al. 2015, Ground-borne vibration due to railway traffic, Springer NNFM 126).
        width: m, out-of-plane thickness of the 2D section carried by the modelled rail. 1.5 m:
            half the width over which the load of a 2.5 m sleeper has spread at the bottom of
            0.35 m of ballast at 35 deg (2.5 + 2*0.35*tan 35 = 2.99 m).
        enabled: False puts the ballast on a rigid base (the original DIFF track model).
        sides: boundary at the two vertical ends of the section, a ``SideBoundary``
            (module ``boundaries``) or its name: 'viscous' (dashpots of Lysmer & Kuhlemeyer
            1969, J. Eng. Mech. Div. ASCE 95:859-877: normal rho c_p and tangential rho c_s
            per unit area, absorbing waves that leave the section), 'roller' (horizontal
            displacement fixed), 'fixed' or 'free'. A name is replaced by its object on
            construction. The bottom of the last layer is always fixed (``bottom``).
        damping_band: (f1, f2) Hz, the frequencies at which the Rayleigh damping equals each
            layer's damping ratio. (5, 50) Hz: the band where the subgrade matters for the
            track (Knothe & Wu 1998: little influence above about 250 Hz); above 50 Hz the
            stiffness-proportional part damps more, which also tames the soil mesh's
            unresolved high modes.
    """

    layers: tuple[SoilLayer, ...] = param(
        default_factory=lambda: _paper_layers(STIFF_SUBSOIL_MODULUS), unit=None,
        doc="Subsoil layers from the top down", source="paper Section 4",
        max_items=MAX_SOIL_LAYERS, count="layer_count",
        count_doc=f"Number of subsoil layers used (1..{MAX_SOIL_LAYERS}): layers[0] at the "
                  "top; a layer beyond the preset's starts as a copy of its bottom layer")
    width: float = param(1.5, unit="m", doc="Out-of-plane width of the 2D soil section",
                         source="half the ballast pyramid base under a 2.5 m sleeper")
    enabled: bool = param(True, unit=None,
                          doc="false: the ballast stands on a rigid base (original DIFF)",
                          source="paper Section 2.2")
    sides: SideBoundary = param(ViscousSides(), unit=None,
                                doc="Boundary at both ends of the soil section",
                                source="viscous: Lysmer & Kuhlemeyer 1969",
                                choices=("viscous", "roller", "fixed", "free"))
    damping_band: tuple[float, float] = param(
        (5.0, 50.0), unit="Hz", doc="Frequencies f1, f2 of the Rayleigh damping fit",
        source="band where the subgrade matters (Knothe & Wu 1998)")

    def __post_init__(self) -> None:
        object.__setattr__(self, "layers", tuple(self.layers))
        object.__setattr__(self, "damping_band", tuple(self.damping_band))
        if self.enabled and len(self.layers) == 0:
            raise ParameterError("subsoil.layers = (): at least one layer is needed when the "
                                 "subsoil is enabled")
        for i, layer in enumerate(self.layers):
            if not isinstance(layer, SoilLayer):
                raise ParameterError(f"subsoil.layers[{i}] = {layer!r}: must be a SoilLayer")
        _check("subsoil", "width", self.width, positive=True)
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"subsoil.enabled = {self.enabled!r}: must be true or false")
        object.__setattr__(self, "sides", side_boundary(self.sides, "subsoil.sides"))
        if len(self.damping_band) != 2:
            raise ParameterError(f"subsoil.damping_band = {self.damping_band!r}: must be "
                                 "two frequencies (f1, f2) in Hz")
        f1, f2 = self.damping_band
        _check("subsoil", "damping_band[0]", f1, positive=True)
        _check("subsoil", "damping_band[1]", f2, positive=True)
        if not f2 > f1:
            raise ParameterError(f"subsoil.damping_band = {self.damping_band!r}: f2 must be "
                                 "greater than f1")

    @property
    def bottom(self) -> BottomBoundary:
        """Boundary under the last layer: always ``FixedBottom`` (bedrock under the paper's
        8 m of soil; a viscous bottom alone would leave the static problem without support).
        A property, not a field, so that the parameters and their cache key stay as they are
        until a second bottom exists."""
        return FixedBottom()

    @property
    def boundaries(self) -> tuple[SoilBoundary, ...]:
        """Every boundary of the soil section: (sides, bottom)."""
        return (self.sides, self.bottom)

    @property
    def depth(self) -> float:
        """Total depth of the layers, m."""
        return sum(layer.thickness for layer in self.layers)

    def rayleigh_coefficients(self, layer: SoilLayer) -> tuple[float, float]:
        """(a, b) of C = a M + b K giving ``layer.damping_ratio`` at both band frequencies.

        zeta(omega) = a / (2 omega) + b omega / 2; with zeta equal at omega1 and omega2:
        a = 2 zeta omega1 omega2 / (omega1 + omega2), b = 2 zeta / (omega1 + omega2).
        Returns (1/s, s).
        """
        w1, w2 = (2 * math.pi * f for f in self.damping_band)
        zeta = layer.damping_ratio
        return 2 * zeta * w1 * w2 / (w1 + w2), 2 * zeta / (w1 + w2)


@dataclass(frozen=True)
class MeshParameters:
    """Finite-element discretisation.

    Attributes:
        bays: number of sleeper bays (sleepers) of the track. Paper: 100.
        rail_elements_per_bay: Timoshenko beam elements between two sleepers (>= 1; default 4).
        soil_elements_per_bay: bilinear quads along the track per sleeper bay (>= 1).
        soil_element_depth: m, target height of the soil quads; each layer gets
            ceil(thickness / soil_element_depth) rows.
        rail_ends: boundary condition of the rail at both ends, a ``RailEnds`` (module
            ``boundaries``) or its name: 'free', 'pinned' (w = 0) or 'clamped' (w = 0 and
            rotation = 0). A name is replaced by its object on construction.
        soil_elements_per_wavelength: when > 0, the soil mesh is refined from the layers'
            properties so that every layer has at least this many elements per shear
            wavelength c_s / f at ``soil_mesh_frequency``: its rows from its own shear-wave
            speed, the columns along the track (shared by all layers) from the slowest layer;
            ``soil_element_depth`` and ``soil_elements_per_bay`` then act as the coarsest
            allowed. 0 (default): those two alone set the mesh. Bilinear quads need about 6
            per wavelength for a few per cent phase error (e.g. Kuhlemeyer & Lysmer 1973,
            J. Soil Mech. Found. Div. ASCE 99:421-427, who ask for 1/8-1/5 of a wavelength).
        soil_mesh_frequency: Hz, the frequency of that wavelength. 80 Hz (issue 14: the
            band where the soft ground matters for the track).
    """

    bays: int = param(100, unit=None, doc="Sleeper bays of the track; length = bays * "
                      "sleeper.spacing", source="paper Section 4")
    rail_elements_per_bay: int = param(4, unit=None,
                                       doc="Timoshenko rail elements between two sleepers",
                                       source="discretisation (pinned-pinned mode resolved)")
    soil_elements_per_bay: int = param(2, unit=None,
                                       doc="Soil quads along the track per sleeper bay",
                                       source="discretisation (0.325 m)")
    soil_element_depth: float = param(0.5, unit="m", doc="Target height of the soil quads",
                                      source="discretisation (8 rows per 4 m layer)")
    rail_ends: RailEnds = param(FreeRailEnds(), unit=None,
                                doc="Rail end condition",
                                source="free rail ends", choices=("free", "pinned", "clamped"))
    soil_elements_per_wavelength: float = param(
        0.0, unit="1", doc="Soil elements per shear wavelength at soil_mesh_frequency "
        "(0: off)", source="about 6 for bilinear quads (Kuhlemeyer & Lysmer 1973)")
    soil_mesh_frequency: float = param(80.0, unit="Hz",
                                       doc="Frequency of that wavelength",
                                       source="issue 14: band where soft ground matters")

    def __post_init__(self) -> None:
        _check("mesh", "bays", self.bays, integer=True, minimum=1)
        _check("mesh", "soil_elements_per_wavelength", self.soil_elements_per_wavelength,
               nonnegative=True)
        _check("mesh", "soil_mesh_frequency", self.soil_mesh_frequency, positive=True)
        _check("mesh", "rail_elements_per_bay", self.rail_elements_per_bay, integer=True,
               minimum=1)
        _check("mesh", "soil_elements_per_bay", self.soil_elements_per_bay, integer=True,
               minimum=1)
        _check("mesh", "soil_element_depth", self.soil_element_depth, positive=True)
        object.__setattr__(self, "rail_ends", rail_end_boundary(self.rail_ends, "mesh.rail_ends"))

    def soil_rows(self, layer: SoilLayer) -> int:
        """Element rows of a soil layer: from ``soil_element_depth``, refined to
        ``soil_elements_per_wavelength`` per shear wavelength at ``soil_mesh_frequency``."""
        rows = max(1, math.ceil(layer.thickness / self.soil_element_depth - 1e-9))
        if self.soil_elements_per_wavelength > 0:
            size = layer.shear_wave_speed / self.soil_mesh_frequency / \
                self.soil_elements_per_wavelength
            rows = max(rows, math.ceil(layer.thickness / size - 1e-9))
        return rows

    def soil_columns_per_bay(self, layers: tuple[SoilLayer, ...], spacing: float) -> int:
        """Soil elements along the track per sleeper bay of ``spacing`` m: from
        ``soil_elements_per_bay``, refined for the slowest of ``layers`` like ``soil_rows``."""
        columns = self.soil_elements_per_bay
        if self.soil_elements_per_wavelength > 0 and layers:
            slowest = min(layer.shear_wave_speed for layer in layers)
            size = slowest / self.soil_mesh_frequency / self.soil_elements_per_wavelength
            columns = max(columns, math.ceil(spacing / size - 1e-9))
        return columns

    def elements_per_wavelength(self, layers: tuple[SoilLayer, ...], spacing: float,
                                frequency: float) -> list[float]:
        """Per layer, the soil elements per shear wavelength c_s / frequency of this mesh: the
        wavelength over the larger side of the layer's quads (row height, column length)."""
        columns = self.soil_columns_per_bay(layers, spacing)
        out = []
        for layer in layers:
            size = max(layer.thickness / self.soil_rows(layer), spacing / columns)
            out.append(layer.shear_wave_speed / frequency / size)
        return out


@dataclass(frozen=True)
class TrackParameters:
    """All parameters of the track-ground model. Defaults: the paper's case on stiff ground."""

    rail: RailParameters = field(default_factory=RailParameters)
    pad: PadParameters = field(default_factory=PadParameters)
    sleeper: SleeperParameters = field(default_factory=SleeperParameters)
    ballast: BallastParameters = field(default_factory=BallastParameters)
    subsoil: SubsoilParameters = field(default_factory=SubsoilParameters)
    mesh: MeshParameters = field(default_factory=MeshParameters)
    sections: TrackSections = field(default_factory=TrackSections)
    """Properties varying along x and hanging sleepers (module ``sections``,
    docs/transitions.md); empty: the uniform track (and the same cache key as before the
    field existed)."""

    def __post_init__(self) -> None:
        expected = {"rail": RailParameters, "pad": PadParameters, "sleeper": SleeperParameters,
                    "ballast": BallastParameters, "subsoil": SubsoilParameters,
                    "mesh": MeshParameters, "sections": TrackSections}
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, expected[f.name]):
                raise ParameterError(f"track.{f.name} = {value!r}: must be a "
                                     f"{expected[f.name].__name__}")
        self.sections.check(self)

    @classmethod
    def paper(cls, subsoil: str = "stiff", **overrides: Any) -> TrackParameters:
        """The paper's track (Table 1, Section 4) on 'stiff', 'soft' or 'rigid' ground.

        'rigid' switches the subsoil off (ballast on a rigid base, as in the original DIFF).
        Keyword overrides replace whole groups, e.g. ``mesh=MeshParameters(bays=30)``.
        """
        _check_choice("TrackParameters.paper", "subsoil", subsoil, ("stiff", "soft", "rigid"))
        if subsoil == "rigid":
            ground = SubsoilParameters(enabled=False)
        else:
            modulus = STIFF_SUBSOIL_MODULUS if subsoil == "stiff" else SOFT_SUBSOIL_MODULUS
            ground = SubsoilParameters(layers=_paper_layers(modulus))
        return replace(cls(subsoil=ground), **overrides)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict of every parameter (for hashing, TOML and reports); a boundary
        appears as its name (``Boundary.to_value``), as the string fields did before. Empty
        ``sections`` are left out, so that a uniform track keeps its former dict (and cache
        key); otherwise they appear as their JSON-shaped list."""
        out = _plain(self)
        out.pop("sections")
        if self.sections:
            out["sections"] = self.sections.to_list()
        return out

    def model_dict(self) -> dict[str, Any]:
        """``to_dict`` without what the linear model does not depend on (a hanging sleeper's
        gap and contact stiffness): the payload of the modal cache key, so that a study of
        gaps reuses one reduction. Equal to ``to_dict`` for a track without hanging
        sleepers."""
        out = self.to_dict()
        if self.sections.hanging_sleepers:
            out["sections"] = self.sections.to_list(model_only=True)
        return out

    @property
    def track_length(self) -> float:
        """Length of the modelled rail, m: ``bays * sleeper.spacing``."""
        return self.mesh.bays * self.sleeper.spacing

    def sleeper_position(self, k: int) -> float:
        """Position x of sleeper k (1-based, as the paper's 'sleeper No. 30'), m.

        Sleepers sit at the middle of their bays: x_k = (k - 1/2) l_s.
        """
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= self.mesh.bays:
            raise ParameterError(f"sleeper index = {k!r}: must be an integer in "
                                 f"1..{self.mesh.bays}")
        return (k - 0.5) * self.sleeper.spacing


def _plain(value: Any) -> Any:
    """``dataclasses.asdict`` that writes boundary objects as their ``to_value``: asdict alone
    would give every field-less boundary the same empty dict (and one cache key)."""
    if isinstance(value, Boundary):
        return value.to_value()
    if is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (tuple, list)):
        return type(value)(_plain(v) for v in value)
    return value
