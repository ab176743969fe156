"""Parameters of the DEM of the planar bulldozer, in dimensionless units.

Units (paper, section 4.3): lengths in particle radii ``d/2``, speeds in
``sqrt(g d/2)``, times in ``sqrt(d/2g)``; the particle mass is 1, so forces are
in units of one particle's weight ``m g``.  Particles have radius 1 (diameter
2) and density ``3/(4 pi)``.  In LAMMPS this is ``units lj`` with gravity 1.

Contact model: a linear normal spring ``k_n`` with a dashpot set by a
coefficient of restitution (``damping coeff_restitution``); restitution exactly
0 gives NaN in ``pair_style granular``, so a tiny value (``1e-12``) is used:
the dashpot is then 99.4 % of critical and the measured restitution is ~0 (see
``tests/models/dem``).  Tangential force: ``linear_nohistory``, i.e. Coulomb
friction ``mu |F_n|`` capped below by a viscous law ``gamma_t |v_t|`` with
``gamma_t = x_gamma_t * eta_n`` (dynamic Coulomb friction above a slip speed
of order ``mu |F_n| / gamma_t``).

Time step: one tenth of the binary collision time ``t_c = pi sqrt(m_eff/k_n)``
(undamped half period of two mobile particles, ``m_eff = 1/2``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

__all__ = ["PAIR_STYLES", "DELTA", "PAPER_NX", "PAPER_PARTICLES", "PAPER_SPREAD_PARTICLES", "PAPER_SETTLE_STEPS", "ContactParams", "SlotParams", "collision_time"]

#: LAMMPS pair styles of the contact law (see ContactParams.style)
PAIR_STYLES = ("gran/hooke", "granular", "gran/hooke/history")

#: spacing of the immobile (blade and base) particles, in radii: 3 (2 + sqrt 3) / 5
DELTA = 3.0 * (2.0 + math.sqrt(3.0)) / 5.0


#: the paper's narrow slot (section 4.3): 150 x 5 DELTA ...
PAPER_NX = 150
#: ... with 20 000 mobile grains with the layer (blade base 20 radii up), 10 000 without
PAPER_PARTICLES = (20_000, 10_000)
#: the paper's lateral-spreading runs: about 1.2 million grains with the layer, 180 000 without
PAPER_SPREAD_PARTICLES = (1_200_000, 180_000)
#: steps of settling (base at rest) before a paper-size run: t = 44, several free-fall times of its packing
PAPER_SETTLE_STEPS = 20_000


def collision_time(k_n: float, *, m_eff: float = 0.5) -> float:
    """Undamped binary collision time ``pi sqrt(m_eff / k_n)`` (dimensionless)."""
    return math.pi * math.sqrt(m_eff / k_n)


@dataclass(frozen=True)
class ContactParams:
    """Contact law (dimensionless).

    Attributes
    ----------
    k_n : float
        Normal stiffness in ``m g / r``.  2e4 keeps overlaps below 1 % of a
        radius for impacts at relative speeds up to ~5 and far below for the
        static weight of a 100-radii column.
    restitution : float
        Requested coefficient of restitution (tiny, not 0: 0 gives NaN).
    mu : float
        Coulomb friction coefficient.
    x_gamma_t : float
        Tangential damping relative to the normal one (``linear_nohistory``).
    dt_fraction : float
        Time step as a fraction of :func:`collision_time`.
    style : {"gran/hooke", "granular"}
        LAMMPS pair style.  ``gran/hooke`` (default) is LAMMPS' classic
        no-history kernel, 1.7x faster here (``benchmarks/dem.py``) than the
        same law in ``granular`` (``hooke`` normal, ``linear_nohistory``
        tangential, ``coeff_restitution`` damping), which the bundled runs
        used: the normal dashpot ``m_eff gamma_n`` and the tangential
        ``m_eff gamma_t`` equal ``granular``'s between two mobile grains
        (:meth:`gamma_n`; trajectories of a sliding collision agree to 3e-4,
        ``tests/models/dem``); against an immobile grain (``m_eff = 1``) its
        dashpot is sqrt 2 stronger (already overdamped: restitution 0 either way).
        ``gran/hooke/history``: the same normal law with *static* friction (a tangential
        spring ``k_t = 2/7 k_n`` tracked over each contact, capped at ``mu |F_n|``), the
        paper's alternative "static friction model"; below the Coulomb cap the viscous
        law lets contacts creep at slip speeds ``< mu |F_n| / gamma_t``, the spring does not.
    """

    k_n: float = 2.0e4
    restitution: float = 1.0e-12
    mu: float = 0.3
    x_gamma_t: float = 1.0
    dt_fraction: float = 0.1
    style: str = "gran/hooke"

    def gamma_n(self, m_eff: float = 0.5) -> float:
        """Normal damping rate (1/time) of ``gran/hooke`` equal to ``granular``'s dashpot for ``m_eff``.

        ``granular``'s ``coeff_restitution`` damping is
        ``eta_n = sqrt(4 m_eff k_n / (1 + (pi / ln e)^2))``; ``gran/hooke``'s is
        ``m_eff gamma_n``.
        """
        ln_e = math.log(self.restitution)
        eta = math.sqrt(4.0 * m_eff * self.k_n / (1.0 + (math.pi / ln_e) ** 2))
        return eta / m_eff

    @property
    def dt(self) -> float:
        """The time step (dimensionless)."""
        return self.dt_fraction * collision_time(self.k_n)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad field."""
        if not self.k_n > 0:
            raise ValueError(f"k_n must be > 0, got {self.k_n}")
        if not 0 < self.restitution < 1:
            raise ValueError(f"restitution must be in (0, 1) (0 gives NaN in LAMMPS), got {self.restitution}")
        if not self.mu >= 0:
            raise ValueError(f"mu must be >= 0, got {self.mu}")
        if not self.x_gamma_t > 0:
            raise ValueError(f"x_gamma_t must be > 0, got {self.x_gamma_t}")
        if not 0 < self.dt_fraction <= 0.2:
            raise ValueError(f"dt_fraction must be in (0, 0.2], got {self.dt_fraction}")
        if self.style not in PAIR_STYLES:
            raise ValueError(f"style must be one of {', '.join(PAIR_STYLES)}, got {self.style!r}")


@dataclass(frozen=True)
class SlotParams:
    """The narrow slot: a fixed vertical blade, a base translating under it.

    The blade face is the plane x = 0 (docs/spec.md §1); the dune lies in x > 0
    and the base moves at ``-speed`` along x (towards the blade).  The domain
    is periodic in x (length ``nx * DELTA``) and y (width ``ny * DELTA``); the
    base plane's top is z = 0.

    Attributes
    ----------
    speed : float
        |U_b|, the base speed (units of sqrt(g r)).
    layer : bool
        With an underlying layer (blade base ``gap`` radii above the plane) or
        without (blade down to the plane, no gap).
    particles : int
        Number of mobile particles.
    nx, ny : int
        Slot length and width in units of DELTA (the paper: 150 x 5).
    gap : float
        Height of the blade's base above the plane when ``layer`` (radii).
    blade_height : float
        Height of the blade's top above the plane (radii).
    behind : int
        Length of the domain behind the blade (x < 0), in DELTA.
    steps : int
        Number of time steps to run (in total, counting earlier runs when resuming).
    sample_every : int
        Steps between samples of the blade force and wedge mass (averaged
        over each block) and between position dumps.
    seed : int
        Seed of the initial positions.
    contact : ContactParams
    """

    speed: float = 1.0
    layer: bool = True
    particles: int = 6500
    nx: int = 60
    ny: int = 5
    gap: float = 20.0
    blade_height: float = 160.0
    behind: int = 10
    steps: int = 200_000
    sample_every: int = 2000
    seed: int = 1
    contact: ContactParams = field(default_factory=ContactParams)

    @property
    def length(self) -> float:
        """Domain length along x (radii)."""
        return self.nx * DELTA

    @property
    def width(self) -> float:
        """Domain width along y (radii)."""
        return self.ny * DELTA

    @property
    def passes(self) -> float:
        """Number of passes of the base through the domain over ``steps``."""
        return self.steps * self.contact.dt * self.speed / self.length

    def replace(self, **changes) -> SlotParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad field."""
        self.contact.validate()
        if not self.speed > 0:
            raise ValueError(f"speed must be > 0, got {self.speed}")
        if self.particles < 1:
            raise ValueError(f"particles must be >= 1, got {self.particles}")
        if self.nx < 8 or self.ny < 1:
            raise ValueError(f"nx must be >= 8 and ny >= 1, got {self.nx}, {self.ny}")
        if not 0 < self.behind < self.nx - 4:
            raise ValueError(f"behind must be in (0, nx - 4), got {self.behind}")
        if self.layer and not self.gap >= 2.0:
            raise ValueError(f"gap must be >= 2 radii with a layer, got {self.gap}")
        if not self.blade_height > (self.gap if self.layer else 0) + 4:
            raise ValueError(f"blade_height must exceed the gap by 4 radii, got {self.blade_height}")
        if self.steps < 1 or self.sample_every < 1:
            raise ValueError(f"steps and sample_every must be >= 1, got {self.steps}, {self.sample_every}")

    def as_dict(self) -> dict:
        """All fields (the contact law nested) as plain Python values."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SlotParams:
        """Inverse of :meth:`as_dict` (unknown keys are an error)."""
        d = dict(d)
        c = dict(d.pop("contact", {}))
        c.setdefault("style", "granular")  # files written before the style was a parameter ran pair_style granular
        return cls(**d, contact=ContactParams(**c))
